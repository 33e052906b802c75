//! Errors of the solvers, and the statistics every solve reports (also carried by its errors).

use serde::{Deserialize, Serialize};

/// Counters of one solve: returned with the solution, and carried by every error so a failed
/// solve still tells how far it got.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stats {
    /// Accepted steps (for fixed-step solves: every step taken).
    pub steps: usize,
    /// Rejected trial steps of an adaptive solve (error too large, or a non-finite trial state).
    pub rejected_steps: usize,
    /// Evaluations of the vector field.
    pub function_evaluations: usize,
}

impl Stats {
    /// Steps attempted: accepted plus rejected.
    pub fn attempted_steps(&self) -> usize {
        self.steps + self.rejected_steps
    }
}

/// Why a solve failed. Solvers never panic on bad input: they return one of these.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OdeError {
    /// The state (or a trial state of an adaptive solve that could not be rescued by shrinking
    /// the step) stopped being finite. `t` is the time of the first non-finite state.
    #[error("non-finite state at t = {t} (after {} steps)", stats.steps)]
    NonFiniteState {
        /// Time at which the non-finite state appeared.
        t: f64,
        /// Statistics up to the failure.
        stats: Stats,
    },
    /// An adaptive solve with `atol = 0` reached a state component that is exactly 0 before
    /// and after a trial step: its error scale `atol + rtol * max(|y0|, |y1|)` is 0, so the
    /// error cannot be measured against the tolerance at any step size. Use `atol > 0`.
    #[error(
        "zero error scale at t = {t}: with atol = 0, a state component that is exactly 0 has \
         atol + rtol * |y| = 0 (after {} steps); use atol > 0",
        stats.steps
    )]
    ZeroErrorScale {
        /// Time of the step that could not be measured.
        t: f64,
        /// Statistics up to the failure.
        stats: Stats,
    },
    /// The adaptive controller asked for a step smaller than `dt_min` (or too small to advance
    /// `t` in floating point): the problem is probably stiff or singular near `t`.
    #[error("step size {dt:e} underflowed at t = {t} (after {} steps)", stats.steps)]
    StepSizeUnderflow {
        /// Time reached.
        t: f64,
        /// The rejected step size.
        dt: f64,
        /// Statistics up to the failure.
        stats: Stats,
    },
    /// `max_steps` (accepted plus rejected) were attempted before reaching the end time.
    #[error("max_steps = {max_steps} exceeded at t = {t}")]
    MaxStepsExceeded {
        /// Time reached.
        t: f64,
        /// The limit that was hit.
        max_steps: usize,
        /// Statistics up to the failure.
        stats: Stats,
    },
    /// The vector field returned a value whose shape differs from the state's.
    #[error("vector field at t = {t} returned shape {got:?}, state has shape {expected:?}")]
    ShapeMismatch {
        /// Time of the evaluation.
        t: f64,
        /// Shape of the state.
        expected: (usize, usize),
        /// Shape returned by the field.
        got: (usize, usize),
    },
    /// The interval is not finite or runs backwards (`t1 < t0`).
    #[error("invalid interval [{t0}, {t1}]: times must be finite with t0 <= t1")]
    InvalidInterval {
        /// Start time.
        t0: f64,
        /// End time.
        t1: f64,
    },
    /// Output times are not finite, not sorted (non-decreasing), or outside `[t0, t1]`.
    #[error("invalid output times: {reason}")]
    InvalidOutputTimes {
        /// What is wrong.
        reason: String,
    },
    /// A solver option is out of range (zero steps, non-positive tolerance, ...).
    #[error("invalid option: {reason}")]
    InvalidOptions {
        /// What is wrong.
        reason: String,
    },
    /// An adaptive solve was asked of a tableau without an embedded error estimate.
    #[error("tableau `{tableau}` has no embedded error estimate: it cannot be used adaptively")]
    NoErrorEstimate {
        /// Name of the tableau.
        tableau: String,
    },
    /// A user-supplied Butcher tableau is malformed.
    #[error("invalid Butcher tableau: {reason}")]
    InvalidTableau {
        /// What is wrong.
        reason: String,
    },
}
