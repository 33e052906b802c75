//! Pure-Rust environments that reproduce the ones the DyNODE paper used: dm_control's cartpole
//! (swingup, balance) and reacher (easy, hard), and gymnasium's continuous mountain car.
//!
//! The dynamics, observations, rewards and initial-state distributions follow the peers exactly
//! (MuJoCo's RK4 / semi-implicit Euler with its soft joint limits, gymnasium's float32 state); the
//! crate's integration test `tests/reference.rs` replays trajectories recorded from the real
//! environments (`tests/fixtures/`) and checks every step (see `docs/envs.md`, `docs/results.md`).
//!
//! - [`Env`]: gymnasium / dm_env-style trait: `reset(seed)`, `step(action)`, specs, physics state
//!   get/set, the reward as a pure function of observations, and a [`Drawing`] of the state.
//! - [`make`], [`TASKS`], [`list`]: the registry of task names.
//! - [`random_rollouts`]: seeded random-policy rollouts ([`Trajectory`]).
//! - [`reference`](mod@reference): replaying recorded trajectories (shared by the test and the
//!   `replay` example, reusable by any crate implementing [`Env`]).
//!
//! ```
//! use dynode_envs::{Env, make};
//!
//! let mut env = make("cartpole-swingup").unwrap();
//! let obs0 = env.reset(Some(42)).to_vec();
//! assert_eq!(obs0.len(), 5); // [x, cos th, sin th, xd, thd]
//! let out = env.step(&[0.5]).unwrap();
//! let (next, reward) = (out.obs.to_vec(), out.reward);
//! assert!(!out.terminated && !out.truncated);
//! // The reward is a function of (obs, action, next_obs): usable on a model's predictions.
//! assert_eq!(env.reward(&obs0, &[0.5], &next).unwrap(), reward);
//! // Bad input is an error and leaves the env unchanged.
//! assert!(env.step(&[f64::NAN]).is_err());
//! assert_eq!(env.observation(), &next[..]);
//! // Same seed, same bits.
//! let mut again = make("cartpole-swingup").unwrap();
//! assert_eq!(again.reset(Some(42)), &obs0[..]);
//! ```

pub mod cartpole;
pub mod check;
pub mod dmc;
mod draw;
mod env;
pub mod mountaincar;
mod numpy_rng;
pub mod reacher;
pub mod reference;
mod registry;
mod rollout;

pub use draw::{Color, Drawing, Shape};
pub use env::{BoxSpec, Env, EnvError, StepOutcome};
pub use registry::{TASKS, TaskInfo, list, make, task_info};
pub use rollout::{Budget, Trajectory, random_rollouts, uniform_action};
