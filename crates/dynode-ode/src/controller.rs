//! Step-size control for adaptive solves: [`PidController`] and the options of an adaptive
//! solve, [`AdaptiveOptions`]. Separate from the solver: the stepper reports an error norm, the
//! controller turns it into accept/reject and the next step size. All of it is plain `f64`
//! arithmetic on values, outside any gradient graph.

use serde::{Deserialize, Serialize};

use crate::OdeError;

/// A PID step-size controller (Söderlind; the parametrisation of diffrax's `PIDController`).
///
/// With `εₙ` the error norm of the step just taken (`<= 1` accepts) and `k` the order of the
/// embedded method plus one, the next step is `h · clamp(safety · εₙ^(-β₁/k) · εₙ₋₁^(-β₂/k) ·
/// εₙ₋₂^(-β₃/k), factor_min, factor_max)` with `β₁ = p + i + d`, `β₂ = -(p + 2d)`, `β₃ = d`.
/// After a rejection the step shrinks by `safety · εₙ^(-1/k)` (pure integral control, at least
/// `factor_min`) and the next accepted step may not grow (Hairer's rule).
///
/// The default is the PI controller of Hairer's `DOPRI5` code (`εₙ^-0.17 · εₙ₋₁^0.04` for
/// order 5): `pcoeff = 0.2`, `icoeff = 0.65`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PidController {
    /// Proportional coefficient.
    pub pcoeff: f64,
    /// Integral coefficient (`1` with the others `0`: the classic I controller).
    pub icoeff: f64,
    /// Derivative coefficient.
    pub dcoeff: f64,
    /// Safety factor applied to every proposal.
    pub safety: f64,
    /// Smallest factor by which a step may shrink.
    pub factor_min: f64,
    /// Largest factor by which a step may grow.
    pub factor_max: f64,
}

impl Default for PidController {
    fn default() -> Self {
        Self::pi()
    }
}

impl PidController {
    /// Hairer's PI controller for Dopri5 (the default).
    pub fn pi() -> Self {
        Self::pid(0.2, 0.65, 0.0)
    }

    /// The classic integral controller `h · safety · ε^(-1/k)`.
    pub fn integral() -> Self {
        Self::pid(0.0, 1.0, 0.0)
    }

    /// A PID controller with the given coefficients, safety 0.9 and factors in `[0.2, 10]`.
    pub fn pid(pcoeff: f64, icoeff: f64, dcoeff: f64) -> Self {
        Self {
            pcoeff,
            icoeff,
            dcoeff,
            safety: 0.9,
            factor_min: 0.2,
            factor_max: 10.0,
        }
    }

    pub(crate) fn validate(&self) -> Result<(), OdeError> {
        let ok = [self.pcoeff, self.icoeff, self.dcoeff]
            .iter()
            .all(|x| x.is_finite())
            && self.safety > 0.0
            && self.safety <= 1.0
            && self.factor_min > 0.0
            && self.factor_min < 1.0
            && self.factor_max > 1.0
            && self.factor_max.is_finite();
        if ok {
            Ok(())
        } else {
            Err(OdeError::InvalidOptions {
                reason: format!(
                    "controller {self:?}: need finite coefficients, 0 < safety <= 1, 0 < factor_min < 1 < factor_max"
                ),
            })
        }
    }
}

/// The controller's memory during one solve: the last two accepted error norms.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PidState {
    prev: f64,
    prev2: f64,
    rejected_last: bool,
}

impl PidState {
    pub(crate) fn new() -> Self {
        Self {
            prev: 1.0,
            prev2: 1.0,
            rejected_last: false,
        }
    }

    /// Given the error norm `err` of a trial step (finite), whether to accept it and the factor
    /// for the next step size. `k` is the embedded order plus one.
    pub(crate) fn decide(&mut self, c: &PidController, err: f64, k: f64) -> (bool, f64) {
        // Guard the powers: a zero error (e.g. a linear problem solved exactly) may grow the step
        // by at most factor_max.
        let e = err.max(1e-10);
        if err <= 1.0 {
            let b1 = c.pcoeff + c.icoeff + c.dcoeff;
            let b2 = -(c.pcoeff + 2.0 * c.dcoeff);
            let b3 = c.dcoeff;
            let raw =
                c.safety * e.powf(-b1 / k) * self.prev.powf(-b2 / k) * self.prev2.powf(-b3 / k);
            let max = if self.rejected_last {
                1.0
            } else {
                c.factor_max
            };
            let factor = raw.clamp(c.factor_min, max);
            self.prev2 = self.prev;
            // Hairer keeps the remembered error away from zero.
            self.prev = e.max(1e-4);
            self.rejected_last = false;
            (true, factor)
        } else {
            self.rejected_last = true;
            let factor = (c.safety * e.powf(-1.0 / k)).clamp(c.factor_min, 1.0);
            (false, factor)
        }
    }

    /// A rejection for a non-finite trial state: shrink as much as allowed.
    pub(crate) fn reject_non_finite(&mut self, c: &PidController) -> f64 {
        self.rejected_last = true;
        c.factor_min
    }
}

/// Options of an adaptive solve ([`solve_adaptive`](crate::solve_adaptive)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AdaptiveOptions {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance. May be 0 (pure relative control) only while no state component is
    /// exactly 0 across a step: such a component fails the solve with
    /// [`OdeError::ZeroErrorScale`].
    pub atol: f64,
    /// First step size; `None` estimates one (Hairer's `hinit`, one extra field evaluation).
    pub dt0: Option<f64>,
    /// Smallest step the controller may propose; below it the solve fails with
    /// [`OdeError::StepSizeUnderflow`]. Steps shortened to land on an output time or `t1` are
    /// exempt.
    pub dt_min: f64,
    /// Largest step size.
    pub dt_max: f64,
    /// Most steps attempted (accepted plus rejected) before [`OdeError::MaxStepsExceeded`].
    pub max_steps: usize,
    /// The step-size controller.
    pub controller: PidController,
    /// Use the tableau's dense output for output times (when it has one). When `false`, or the
    /// tableau has none, steps are shortened to land exactly on every output time.
    pub dense_output: bool,
}

impl Default for AdaptiveOptions {
    fn default() -> Self {
        Self {
            rtol: 1e-6,
            atol: 1e-9,
            dt0: None,
            dt_min: 0.0,
            dt_max: f64::INFINITY,
            max_steps: 100_000,
            controller: PidController::default(),
            dense_output: true,
        }
    }
}

impl AdaptiveOptions {
    /// Default options with the given tolerances.
    pub fn with_tolerances(rtol: f64, atol: f64) -> Self {
        Self {
            rtol,
            atol,
            ..Self::default()
        }
    }

    pub(crate) fn validate(&self) -> Result<(), OdeError> {
        let bad = |reason: String| Err(OdeError::InvalidOptions { reason });
        if !(self.rtol >= 0.0 && self.atol >= 0.0 && self.rtol.is_finite() && self.atol.is_finite())
            || self.rtol + self.atol <= 0.0
        {
            return bad(format!(
                "tolerances rtol = {}, atol = {}: need finite, >= 0, not both 0",
                self.rtol, self.atol
            ));
        }
        if let Some(dt0) = self.dt0
            && !(dt0 > 0.0 && dt0.is_finite())
        {
            return bad(format!("dt0 = {dt0}: need a finite positive step"));
        }
        if !(self.dt_min >= 0.0 && self.dt_max > 0.0 && self.dt_min <= self.dt_max) {
            return bad(format!(
                "dt_min = {}, dt_max = {}: need 0 <= dt_min <= dt_max, dt_max > 0",
                self.dt_min, self.dt_max
            ));
        }
        if self.max_steps == 0 {
            return bad("max_steps = 0".into());
        }
        self.controller.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pi_controller_matches_hairer_exponents() {
        let c = PidController::pi();
        let mut s = PidState::new();
        let (acc, f) = s.decide(&c, 0.5, 5.0);
        assert!(acc);
        assert!((f - 0.9 * 0.5f64.powf(-0.17)).abs() < 1e-12);
        let (_, f2) = s.decide(&c, 0.25, 5.0);
        assert!((f2 - 0.9 * 0.25f64.powf(-0.17) * 0.5f64.powf(0.04)).abs() < 1e-12);
    }

    #[test]
    fn rejection_shrinks_and_blocks_growth_of_next_step() {
        let c = PidController::pi();
        let mut s = PidState::new();
        let (acc, f) = s.decide(&c, 32.0, 5.0);
        assert!(!acc);
        assert!((f - 0.9 * 0.5).abs() < 1e-12);
        let (acc, f) = s.decide(&c, 1e-6, 5.0);
        assert!(acc && f <= 1.0);
        let (_, f) = s.decide(&c, 1e-6, 5.0);
        assert!(f > 1.0);
    }

    #[test]
    fn options_are_validated() {
        assert!(AdaptiveOptions::default().validate().is_ok());
        let bad = [
            AdaptiveOptions::with_tolerances(0.0, 0.0),
            AdaptiveOptions::with_tolerances(-1.0, 1e-6),
            AdaptiveOptions {
                dt0: Some(-1.0),
                ..Default::default()
            },
            AdaptiveOptions {
                dt_min: 1.0,
                dt_max: 0.5,
                ..Default::default()
            },
            AdaptiveOptions {
                max_steps: 0,
                ..Default::default()
            },
            AdaptiveOptions {
                controller: PidController {
                    factor_min: 2.0,
                    ..PidController::pi()
                },
                ..Default::default()
            },
        ];
        for o in bad {
            assert!(
                matches!(o.validate(), Err(OdeError::InvalidOptions { .. })),
                "{o:?}"
            );
        }
    }
}
