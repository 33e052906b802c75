//! One-call solves: [`solve_fixed`], [`solve_fixed_saveat`], [`solve_adaptive`], returning a
//! [`Solution`]. Each builds a temporary [`ExplicitRk`]; keep a stepper yourself to reuse its
//! buffers across many solves.

use crate::{AdaptiveOptions, ButcherTableau, ExplicitRk, OdeError, OdeState, Stats, VectorField};

/// The result of a solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution<S> {
    /// The requested output times (`save_at`; empty for [`solve_fixed`]).
    pub ts: Vec<f64>,
    /// The states at `ts`.
    pub ys: Vec<S>,
    /// The state at the end time `t1`.
    pub y1: S,
    /// Steps, rejected steps and field evaluations.
    pub stats: Stats,
}

/// Integrates `dy/dt = field(t, y, args)` from `(t0, y0)` to `t1` in `n_steps` equal steps of
/// the method `tableau` (DyNODE: one control step `dt` with `m` sub-steps, the action as `args`).
///
/// ```
/// use dynode_ode::{solve_fixed, EULER};
/// let sol = solve_fixed(&|_t: f64, y: &Vec<f64>, _: &()| vec![-y[0]], &EULER, 0.0, 1.0, &vec![1.0], &(), 4)?;
/// assert_eq!(sol.y1, vec![0.75f64.powi(4)]);
/// assert_eq!(sol.stats.steps, 4);
/// # Ok::<(), dynode_ode::OdeError>(())
/// ```
pub fn solve_fixed<S, A, F>(
    field: &F,
    tableau: &ButcherTableau,
    t0: f64,
    t1: f64,
    y0: &S,
    args: &A,
    n_steps: usize,
) -> Result<Solution<S>, OdeError>
where
    S: OdeState,
    A: ?Sized,
    F: VectorField<S, A> + ?Sized,
{
    let mut y = y0.clone();
    let stats = ExplicitRk::new(tableau).integrate_fixed(field, t0, t1, n_steps, &mut y, args)?;
    Ok(Solution {
        ts: Vec::new(),
        ys: Vec::new(),
        y1: y,
        stats,
    })
}

/// Fixed steps between consecutive breakpoints `t0, save_at…, t1`, `steps_per_interval` in each;
/// the solution holds the states at `save_at` (sorted, inside `[t0, t1]`).
// diffrax's driver signature: field, solver, interval, initial state, args, save times and
// step control are independent pieces a caller always names; a bundle would only rename them.
#[allow(clippy::too_many_arguments)]
pub fn solve_fixed_saveat<S, A, F>(
    field: &F,
    tableau: &ButcherTableau,
    t0: f64,
    t1: f64,
    y0: &S,
    args: &A,
    save_at: &[f64],
    steps_per_interval: usize,
) -> Result<Solution<S>, OdeError>
where
    S: OdeState,
    A: ?Sized,
    F: VectorField<S, A> + ?Sized,
{
    let mut y = y0.clone();
    let (ys, stats) = ExplicitRk::new(tableau).integrate_fixed_saveat(
        field,
        t0,
        t1,
        steps_per_interval,
        &mut y,
        args,
        save_at,
    )?;
    Ok(Solution {
        ts: save_at.to_vec(),
        ys,
        y1: y,
        stats,
    })
}

/// Adaptive integration from `(t0, y0)` to `t1` with error control: `tableau` needs an embedded
/// error estimate ([`DOPRI5`](crate::DOPRI5)). States at `save_at` come from dense output (see
/// [`ExplicitRk::solve_adaptive`] for the details and the gradient semantics on tensors).
///
/// ```
/// use dynode_ode::{solve_adaptive, AdaptiveOptions, DOPRI5};
/// let f = |_t: f64, y: &[f64; 2], _: &()| [y[1], -y[0]];
/// let opts = AdaptiveOptions::with_tolerances(1e-8, 1e-10);
/// let sol = solve_adaptive(&f, &DOPRI5, 0.0, 10.0, &[1.0, 0.0], &(), &[5.0], &opts)?;
/// assert!((sol.ys[0][0] - 5.0f64.cos()).abs() < 1e-6);
/// assert!((sol.y1[0] - 10.0f64.cos()).abs() < 1e-6);
/// # Ok::<(), dynode_ode::OdeError>(())
/// ```
// diffrax's driver signature: field, solver, interval, initial state, args, save times and
// step control are independent pieces a caller always names; a bundle would only rename them.
#[allow(clippy::too_many_arguments)]
pub fn solve_adaptive<S, A, F>(
    field: &F,
    tableau: &ButcherTableau,
    t0: f64,
    t1: f64,
    y0: &S,
    args: &A,
    save_at: &[f64],
    opts: &AdaptiveOptions,
) -> Result<Solution<S>, OdeError>
where
    S: OdeState,
    A: ?Sized,
    F: VectorField<S, A> + ?Sized,
{
    let mut y = y0.clone();
    let (ys, stats) =
        ExplicitRk::new(tableau).solve_adaptive(field, t0, t1, &mut y, args, save_at, opts)?;
    Ok(Solution {
        ts: save_at.to_vec(),
        ys,
        y1: y,
        stats,
    })
}
