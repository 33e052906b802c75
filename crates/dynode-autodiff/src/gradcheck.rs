//! Finite-difference gradient checking, in `f64`: the test every op and composite graph in the
//! workspace is held to.

use crate::error::{AutodiffError, Result};
use crate::tape::{Param, Tape};
use crate::var::Var;

/// Step and tolerances of [`gradcheck`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GradcheckConfig {
    /// Central-difference step.
    pub eps: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Relative tolerance (to the numerical derivative).
    pub rtol: f64,
}

impl Default for GradcheckConfig {
    fn default() -> Self {
        GradcheckConfig {
            eps: 1e-6,
            atol: 1e-7,
            rtol: 1e-5,
        }
    }
}

/// What [`gradcheck`] compared.
#[derive(Clone, Debug, PartialEq)]
pub struct GradcheckReport {
    /// Parameter elements checked.
    pub checked: usize,
    /// Largest `|analytic - numeric|`.
    pub max_abs_err: f64,
    /// Largest `|analytic - numeric| / max(|numeric|, 1e-12)` seen.
    pub max_rel_err: f64,
}

/// Compares the backward gradient of `loss` with respect to every element of `params` with
/// central finite differences `(L(p + eps) - L(p - eps)) / 2 eps`.
///
/// `loss` builds the scalar loss on the tape it is given; it is called once with gradients (its
/// nodes stay on the tape) and `2 × elements` times under [`Tape::no_grad`]. The gradients of
/// `params` are zeroed before and after, and their values restored exactly. Fails with the
/// first element outside `atol + rtol |numeric|`.
pub fn gradcheck<'t>(
    tape: &'t Tape<f64>,
    params: &[Param],
    mut loss: impl FnMut(&'t Tape<f64>) -> Var<'t, f64>,
    config: GradcheckConfig,
) -> Result<GradcheckReport> {
    tape.zero_grad(params);
    {
        let l = loss(tape);
        tape.backward(l)?;
    }
    let analytic: Vec<Vec<f64>> = params.iter().map(|&p| tape.grad(p).to_vec()).collect();
    tape.zero_grad(params);
    let mut report = GradcheckReport {
        checked: 0,
        max_abs_err: 0.0,
        max_rel_err: 0.0,
    };
    for (pi, &p) in params.iter().enumerate() {
        let original = tape.param_value(p).to_vec();
        let mut probe = original.clone();
        for k in 0..original.len() {
            let mut eval = |x: f64| {
                probe[k] = x;
                tape.set_param_value(p, &probe)?;
                Ok::<f64, AutodiffError>(tape.no_grad(|| loss(tape).item()))
            };
            let plus = eval(original[k] + config.eps)?;
            let minus = eval(original[k] - config.eps)?;
            probe[k] = original[k];
            tape.set_param_value(p, &original)?;
            let numeric = (plus - minus) / (2.0 * config.eps);
            let a = analytic[pi][k];
            let err = (a - numeric).abs();
            report.checked += 1;
            report.max_abs_err = report.max_abs_err.max(err);
            report.max_rel_err = report.max_rel_err.max(err / numeric.abs().max(1e-12));
            // NaN compares false, so a NaN error fails too.
            let within = err <= config.atol + config.rtol * numeric.abs();
            if !within {
                return Err(AutodiffError::InvalidArgument {
                    op: "gradcheck",
                    why: format!(
                        "parameter `{}` element {k}: backward gives {a:e}, finite differences \
                         {numeric:e} (|diff| {err:e} > atol {} + rtol {} * |numeric|)",
                        tape.param_name(p),
                        config.atol,
                        config.rtol
                    ),
                });
            }
        }
    }
    Ok(report)
}
