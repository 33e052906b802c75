//! Explicit Runge-Kutta ODE solvers, fixed-step and adaptive, over a small state trait, so the
//! same code integrates plain `f64` vectors and differentiable autodiff tensors.
//!
//! The pieces (after diffrax's term / solver / controller split):
//! - **vector field** [`VectorField`]: `dy/dt = f(t, y, args)`, where `args` is held constant
//!   over a solve (in DyNODE, the action over a control step). Closures are vector fields;
//!   [`InPlace`] wraps allocation-free fields on `Vec<f64>`.
//! - **state** [`OdeState`]: `y + Σ cᵢ kᵢ` as one fused operation, an error norm from values, a
//!   finiteness check. Implemented for `f64`, `Vec<f64>`, `[f64; N]`, and (feature `autodiff`,
//!   off by default; it brings in dynode-autodiff and faer) for `dynode_autodiff::Var` tensors:
//!   see the `tensor` module.
//! - **solver** [`ButcherTableau`]: methods as data ([`EULER`], [`MIDPOINT`], [`RK4`],
//!   [`DOPRI5`], or your own), all run by one stepper, [`ExplicitRk`].
//! - **step-size controller** [`PidController`] in [`AdaptiveOptions`] (rtol, atol, dt0,
//!   dt_min, dt_max, max_steps, dense output): plain `f64` arithmetic on values, outside any
//!   gradient graph.
//! - **drivers** [`solve_fixed`], [`solve_fixed_saveat`], [`solve_adaptive`] returning a
//!   [`Solution`] with [`Stats`]; every failure is an [`OdeError`] carrying the stats so far.
//!
//! # Choosing a solver
//!
//! | method | order | evaluations / step | error control | use it for |
//! |---|---|---|---|---|
//! | [`EULER`] | 1 | 1 | no | DyNODE-Euler; cheapest gradients; long horizons of a learned field |
//! | [`MIDPOINT`] | 2 | 2 | no | a cheap step up from Euler |
//! | [`RK4`] | 4 | 4 | no | DyNODE-RK4; smooth fields at a fixed cost per control step |
//! | [`DOPRI5`] | 5 (4) | 6 (FSAL) | yes | reference solutions, physics, unknown time scales; fixed-step too |
//!
//! Fixed steps have a known cost and a fixed graph, which is what training wants; the adaptive
//! solver spends evaluations where the solution needs them and meets a tolerance.
//!
//! # Example: a pendulum
//!
//! `θ'' = -(g/l) sin θ - b θ' + u`, with the torque `u` held constant (the "action"):
//!
//! ```
//! use dynode_ode::{solve_adaptive, solve_fixed, AdaptiveOptions, DOPRI5, RK4};
//!
//! struct Pendulum { g_over_l: f64, damping: f64 }
//! let p = Pendulum { g_over_l: 9.81, damping: 0.1 };
//! let field = |_t: f64, y: &[f64; 2], u: &f64| {
//!     [y[1], -p.g_over_l * y[0].sin() - p.damping * y[1] + u]
//! };
//! let y0 = [1.0, 0.0];
//!
//! // One control step of 0.05 s with 4 RK4 sub-steps (how DyNODE steps its model).
//! let step = solve_fixed(&field, &RK4, 0.0, 0.05, &y0, &0.5, 4)?;
//! assert_eq!(step.stats.function_evaluations, 16);
//!
//! // Adaptive Dopri5 over 10 s, sampled every second.
//! let ts: Vec<f64> = (0..=10).map(f64::from).collect();
//! let opts = AdaptiveOptions::with_tolerances(1e-9, 1e-12);
//! let sol = solve_adaptive(&field, &DOPRI5, 0.0, 10.0, &y0, &0.5, &ts, &opts)?;
//! assert_eq!(sol.ys.len(), 11);
//!
//! // Both agree over the first control step.
//! let fine = solve_adaptive(&field, &DOPRI5, 0.0, 0.05, &y0, &0.5, &[], &opts)?;
//! assert!((fine.y1[0] - step.y1[0]).abs() < 1e-7);
//! # Ok::<(), dynode_ode::OdeError>(())
//! ```
//!
//! # Allocation-free `f64` stepping
//!
//! Keep an [`ExplicitRk`] and use `[f64; N]` states, or `Vec<f64>` states with an [`InPlace`]
//! field: after the first call no solve allocates (the crate's `tests/alloc.rs` checks this).
//!
//! # Gradients
//!
//! On tensors every stage is `lin_comb` node(s) and field evaluations on the tape, so reverse
//! mode differentiates the discretised solve exactly ("discretise-then-optimise"). Step sizes,
//! times and the adaptive controller's decisions are `f64` values outside the graph: an
//! adaptive solve is differentiated as the sequence of accepted steps it took.

mod controller;
mod error;
mod field;
mod solve;
mod state;
mod stepper;
mod tableau;
#[cfg(feature = "autodiff")]
pub mod tensor;

pub use controller::{AdaptiveOptions, PidController};
pub use error::{OdeError, Stats};
pub use field::{InPlace, VectorField};
pub use solve::{Solution, solve_adaptive, solve_fixed, solve_fixed_saveat};
pub use state::OdeState;
pub use stepper::ExplicitRk;
pub use tableau::{ButcherTableau, DOPRI5, EULER, MAX_STAGES, MIDPOINT, Method, RK4};
