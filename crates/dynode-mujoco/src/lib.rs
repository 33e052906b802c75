//! The MuJoCo engine behind dynode-envs' [`Env`] trait: dm_control's
//! cheetah-run and walker-walk (the paper's two multibody tasks), and a generic env for any
//! MuJoCo XML.
//!
//! MuJoCo is not a build dependency: the C library of the `mujoco` Python wheel is loaded at run
//! time, and a tiny C shim compiled against that wheel's headers (when build.rs finds them)
//! tells where the fields of `mjModel` / `mjData` are. Without MuJoCo the crate still builds,
//! and every constructor returns a [`MujocoError`] naming what is missing and the `pip install`
//! that fixes it. See [`locate`] for where things are looked for, and `docs/mujoco.md`.
//!
//! - [`make`], [`TASKS`], [`task_info`], [`list`]: the task registry, shaped like dynode-envs'.
//! - [`MujocoEnv`]: the env (dm_control's stepping, reset and observation conventions).
//! - [`reference`](mod@reference): replaying dm_control's recorded trajectories (dynode-envs' replay logic).
//! - [`Sim`]: safe bindings of the part of the MuJoCo C API the envs use.
//!
//! ```no_run
//! use dynode_envs::Env;
//!
//! let mut env = dynode_mujoco::make("cheetah-run")?;
//! let obs0 = env.reset(Some(1)).to_vec();
//! assert_eq!(obs0.len(), 17);
//! let out = env.step(&[0.5; 6])?;
//! assert!(!out.terminated);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod env;
mod error;
mod ffi;
pub mod locate;
pub mod reference;

pub use env::{
    CHEETAH_RUN_SPEED, InitialState, MujocoEnv, RewardFn, TIME_LIMIT, WALKER_CONTROL_TIMESTEP,
    WALKER_STAND_HEIGHT, WALKER_WALK_SPEED, XmlEnvConfig, walker_reward,
};
pub use error::{INSTALL_HINT, MujocoError};
pub use ffi::{Actuator, Joint, JointKind, Lib, Object, Sim, Sizes, library};

use dynode_envs::{Env, EnvError, TaskInfo};

/// The task names, in a stable order.
pub const TASKS: &[&str] = &["cheetah-run", "walker-walk"];

const CHEETAH_STATE: &[&str] = &[
    "rootx",
    "rootz",
    "rooty",
    "bthigh",
    "bshin",
    "bfoot",
    "fthigh",
    "fshin",
    "ffoot",
    "rootx_vel",
    "rootz_vel",
    "rooty_vel",
    "bthigh_vel",
    "bshin_vel",
    "bfoot_vel",
    "fthigh_vel",
    "fshin_vel",
    "ffoot_vel",
];
const WALKER_STATE: &[&str] = &[
    "rootz",
    "rootx",
    "rooty",
    "right_hip",
    "right_knee",
    "right_ankle",
    "left_hip",
    "left_knee",
    "left_ankle",
    "rootz_vel",
    "rootx_vel",
    "rooty_vel",
    "right_hip_vel",
    "right_knee_vel",
    "right_ankle_vel",
    "left_hip_vel",
    "left_knee_vel",
    "left_ankle_vel",
];

fn canonical(name: &str) -> Option<&'static str> {
    let n = name.trim().to_ascii_lowercase().replace('_', "-");
    TASKS.iter().copied().find(|t| *t == n)
}

/// Creates the env of a task (also accepts `_` for `-`), in its initial state for seed 0.
/// Unknown names are [`MujocoError::Env`]`(`[`EnvError::UnknownTask`]`)`; a missing MuJoCo or
/// dm_control is an error naming what is missing.
pub fn make(name: &str) -> Result<Box<dyn Env>, MujocoError> {
    let task = canonical(name).ok_or_else(|| EnvError::UnknownTask {
        name: name.to_string(),
        known: TASKS.join(", "),
    })?;
    Ok(match task {
        "cheetah-run" => Box::new(MujocoEnv::cheetah_run()?),
        _ => Box::new(MujocoEnv::walker_walk()?),
    })
}

/// The description of one task (needs MuJoCo: the specs come from the model).
pub fn task_info(name: &str) -> Result<TaskInfo, MujocoError> {
    let env = make(name)?;
    let name = canonical(name).expect("make succeeded");
    let (peer, state_names) = match name {
        "cheetah-run" => ("dm_control cheetah run (MuJoCo)", CHEETAH_STATE),
        _ => ("dm_control walker walk (MuJoCo)", WALKER_STATE),
    };
    Ok(TaskInfo {
        name,
        peer,
        observation_spec: env.observation_spec().clone(),
        action_spec: env.action_spec().clone(),
        state_names: state_names.to_vec(),
        control_timestep: env.control_timestep(),
        max_episode_steps: env.max_episode_steps(),
    })
}

/// All tasks with their specs, in [`TASKS`] order.
pub fn list() -> Result<Vec<TaskInfo>, MujocoError> {
    TASKS.iter().map(|t| task_info(t)).collect()
}
