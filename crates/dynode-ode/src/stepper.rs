//! [`ExplicitRk`]: the one explicit Runge-Kutta stepper that runs every [`ButcherTableau`], in
//! fixed-step and adaptive mode, keeping its stage buffers between calls.

use crate::controller::PidState;
use crate::{AdaptiveOptions, ButcherTableau, OdeError, OdeState, Stats, VectorField};

/// Stage buffers, created from the first state seen (any `S` works as a placeholder: every
/// buffer is written before it is read).
#[derive(Debug, Clone)]
struct Buffers<S> {
    /// Stage derivatives `kᵢ`.
    k: Vec<S>,
    /// Input of the current stage.
    stage: S,
    /// Trial state at the end of the step.
    new: S,
}

/// An explicit Runge-Kutta stepper for one tableau. Keep it between solves to reuse its stage
/// buffers: with `Vec<f64>` states and an in-place field ([`InPlace`](crate::InPlace)), or with
/// `[f64; N]` states, a fixed-step solve then performs no heap allocation at all.
///
/// The free functions [`solve_fixed`](crate::solve_fixed), [`solve_adaptive`](crate::solve_adaptive)
/// ... build a temporary stepper and call these methods.
///
/// ```
/// use dynode_ode::{ExplicitRk, Method};
/// let f = |_t: f64, y: &[f64; 1], _: &()| [-y[0]];
/// let mut rk = ExplicitRk::new(Method::Rk4.tableau());
/// let mut y = [1.0];
/// let stats = rk.integrate_fixed(&f, 0.0, 1.0, 10, &mut y, &()).unwrap();
/// assert_eq!(stats.function_evaluations, 40);
/// assert!((y[0] - (-1.0f64).exp()).abs() < 1e-6);
/// ```
#[derive(Debug, Clone)]
pub struct ExplicitRk<S> {
    tableau: ButcherTableau,
    bufs: Option<Buffers<S>>,
    /// Scratch for the coefficients of one linear combination.
    coef: Vec<f64>,
}

/// The buffers for `s` stages, (re)created from `y` when missing or of another stage count.
fn prepared<'a, S: Clone>(bufs: &'a mut Option<Buffers<S>>, s: usize, y: &S) -> &'a mut Buffers<S> {
    if bufs.as_ref().is_some_and(|b| b.k.len() != s) {
        *bufs = None;
    }
    bufs.get_or_insert_with(|| Buffers {
        k: vec![y.clone(); s],
        stage: y.clone(),
        new: y.clone(),
    })
}

/// A vector field with the arguments it is held at over a solve (in DyNODE, the action).
struct BoundField<'a, F: ?Sized, A: ?Sized> {
    field: &'a F,
    args: &'a A,
}

impl<F: ?Sized, A: ?Sized> BoundField<'_, F, A> {
    /// Evaluates the field at `(t, y)` into `out`, counting the evaluation and checking the
    /// shape.
    fn eval<S: OdeState>(
        &self,
        t: f64,
        y: &S,
        out: &mut S,
        stats: &mut Stats,
    ) -> Result<(), OdeError>
    where
        F: VectorField<S, A>,
    {
        self.field.eval_into(t, y, self.args, out);
        stats.function_evaluations += 1;
        let (expected, got) = (y.shape(), out.shape());
        if expected != got {
            return Err(OdeError::ShapeMismatch { t, expected, got });
        }
        Ok(())
    }
}

/// What `stages` computes: stages `from..to` of a step of size `h` from `(t, y)`.
struct StageSpan<'a, S> {
    t: f64,
    y: &'a S,
    h: f64,
    from: usize,
    to: usize,
}

/// The stages of `span`; stage 0 is evaluated when `span.from == 0`.
fn stages<S: OdeState, A: ?Sized, F: VectorField<S, A> + ?Sized>(
    tab: &ButcherTableau,
    bufs: &mut Buffers<S>,
    coef: &mut Vec<f64>,
    field: &BoundField<'_, F, A>,
    span: StageSpan<'_, S>,
    stats: &mut Stats,
) -> Result<(), OdeError> {
    let StageSpan { t, y, h, from, to } = span;
    if from == 0 {
        field.eval(t, y, &mut bufs.k[0], stats)?;
    }
    for i in from.max(1)..to {
        coef.clear();
        coef.extend(tab.a_row(i).iter().map(|a| a * h));
        y.lin_comb_into(coef, &bufs.k[..i], &mut bufs.stage);
        field.eval(t + tab.c()[i] * h, &bufs.stage, &mut bufs.k[i], stats)?;
    }
    Ok(())
}

fn check_interval(t0: f64, t1: f64) -> Result<(), OdeError> {
    if t0.is_finite() && t1.is_finite() && t0 <= t1 {
        Ok(())
    } else {
        Err(OdeError::InvalidInterval { t0, t1 })
    }
}

/// Output times must be finite, non-decreasing and inside `[t0, t1]`.
pub(crate) fn check_save_at(t0: f64, t1: f64, save_at: &[f64]) -> Result<(), OdeError> {
    let bad = |reason: String| Err(OdeError::InvalidOutputTimes { reason });
    for (i, &t) in save_at.iter().enumerate() {
        if !t.is_finite() || t < t0 || t > t1 {
            return bad(format!(
                "save_at[{i}] = {t} is not a finite time in [{t0}, {t1}]"
            ));
        }
        if i > 0 && t < save_at[i - 1] {
            return bad(format!(
                "save_at[{i}] = {t} < save_at[{}] = {}: times must be sorted",
                i - 1,
                save_at[i - 1]
            ));
        }
    }
    Ok(())
}

/// True when `t + h` does not advance `t` in floating point.
fn cannot_advance(t: f64, h: f64) -> bool {
    h.is_nan() || h <= 0.0 || t + h <= t
}

impl<S: OdeState> ExplicitRk<S> {
    /// A stepper for `tableau` (cloned: the built-in tableaus are borrowed statics, so this is
    /// cheap). Buffers are allocated on first use.
    pub fn new(tableau: &ButcherTableau) -> Self {
        Self {
            tableau: tableau.clone(),
            bufs: None,
            coef: Vec::with_capacity(crate::tableau::MAX_STAGES),
        }
    }

    /// The tableau this stepper runs.
    pub fn tableau(&self) -> &ButcherTableau {
        &self.tableau
    }

    /// Drops the stage buffers (for tensors: releases the handles; they are recreated on use).
    pub fn clear(&mut self) {
        self.bufs = None;
    }

    /// Integrates from `t0` to `t1` in `n_steps` equal steps, replacing `y` (the state at `t0`)
    /// by the state at `t1`. The field is evaluated at `t0 + i·h + cⱼh`.
    ///
    /// Zero-weight trailing stages are skipped (Dopri5 run fixed-step costs 6 evaluations per
    /// step). On [`OdeError::NonFiniteState`], `y` holds the first non-finite state.
    pub fn integrate_fixed<A: ?Sized, F: VectorField<S, A> + ?Sized>(
        &mut self,
        field: &F,
        t0: f64,
        t1: f64,
        n_steps: usize,
        y: &mut S,
        args: &A,
    ) -> Result<Stats, OdeError> {
        check_interval(t0, t1)?;
        if n_steps == 0 {
            return Err(OdeError::InvalidOptions {
                reason: "n_steps = 0: a fixed-step solve needs at least one step".into(),
            });
        }
        let mut stats = Stats::default();
        if !y.is_finite() {
            return Err(OdeError::NonFiniteState { t: t0, stats });
        }
        let field = BoundField { field, args };
        self.fixed_loop(&field, t0, t1, n_steps, y, &mut stats)?;
        Ok(stats)
    }

    /// [`integrate_fixed`](Self::integrate_fixed) between consecutive breakpoints
    /// `t0, save_at…, t1` with `steps_per_interval` steps in each non-empty interval; returns
    /// the states at `save_at` (sorted, inside `[t0, t1]`) and leaves the state at `t1` in `y`.
    // diffrax's driver signature: field, solver, interval, initial state, args, save times and
    // step control are independent pieces a caller always names; a bundle would only rename them.
    #[allow(clippy::too_many_arguments)]
    pub fn integrate_fixed_saveat<A: ?Sized, F: VectorField<S, A> + ?Sized>(
        &mut self,
        field: &F,
        t0: f64,
        t1: f64,
        steps_per_interval: usize,
        y: &mut S,
        args: &A,
        save_at: &[f64],
    ) -> Result<(Vec<S>, Stats), OdeError> {
        check_interval(t0, t1)?;
        check_save_at(t0, t1, save_at)?;
        if steps_per_interval == 0 {
            return Err(OdeError::InvalidOptions {
                reason: "steps_per_interval = 0".into(),
            });
        }
        let mut stats = Stats::default();
        if !y.is_finite() {
            return Err(OdeError::NonFiniteState { t: t0, stats });
        }
        let field = BoundField { field, args };
        let mut ys = Vec::with_capacity(save_at.len());
        let mut t = t0;
        for &ts in save_at.iter().chain(std::iter::once(&t1)) {
            if ts > t {
                self.fixed_loop(&field, t, ts, steps_per_interval, y, &mut stats)?;
                t = ts;
            }
            if ys.len() < save_at.len() {
                ys.push(y.clone());
            }
        }
        Ok((ys, stats))
    }

    fn fixed_loop<A: ?Sized, F: VectorField<S, A> + ?Sized>(
        &mut self,
        field: &BoundField<'_, F, A>,
        t0: f64,
        t1: f64,
        n_steps: usize,
        y: &mut S,
        stats: &mut Stats,
    ) -> Result<(), OdeError> {
        if t1 == t0 {
            return Ok(());
        }
        let h = (t1 - t0) / n_steps as f64;
        let n = self.tableau.fixed_stages();
        let (tab, coef) = (&self.tableau, &mut self.coef);
        let bufs = prepared(&mut self.bufs, tab.stages(), y);
        for i in 0..n_steps {
            let t = t0 + i as f64 * h;
            let span = StageSpan {
                t,
                y,
                h,
                from: 0,
                to: n,
            };
            stages(tab, bufs, coef, field, span, stats)?;
            coef.clear();
            coef.extend(tab.b()[..n].iter().map(|b| b * h));
            y.lin_comb_into(coef, &bufs.k[..n], &mut bufs.new);
            std::mem::swap(y, &mut bufs.new);
            stats.steps += 1;
            if !y.is_finite() {
                let t = if i + 1 == n_steps { t1 } else { t + h };
                return Err(OdeError::NonFiniteState { t, stats: *stats });
            }
        }
        Ok(())
    }

    /// Adaptive integration from `t0` to `t1` with error control (the tableau needs an embedded
    /// method, e.g. [`DOPRI5`](crate::DOPRI5)). Replaces `y` by the state at `t1` and returns the
    /// states at `save_at` (sorted, inside `[t0, t1]`), by dense output when the tableau has it
    /// and `opts.dense_output` is set, else by landing steps exactly on them.
    ///
    /// Step-size decisions read values only. For autodiff states the result is differentiable
    /// through every stage of the accepted steps (and the dense output), with the step sizes
    /// treated as constants ("discretise-then-optimise"); rejected trial steps leave nodes on the
    /// tape that the loss does not reach.
    ///
    /// A trial state that is not finite is rejected and the step shrunk by
    /// `controller.factor_min`; if that drives the step below `dt_min` the solve fails with
    /// [`OdeError::NonFiniteState`] at the time of that trial state. A field that is not finite
    /// at the current point itself fails at once, at that point's time. With `atol = 0`, a
    /// state component that is exactly 0 at both ends of a trial step fails at once with
    /// [`OdeError::ZeroErrorScale`] (its error scale is 0 at every step size).
    // diffrax's driver signature: field, solver, interval, initial state, args, save times and
    // step control are independent pieces a caller always names; a bundle would only rename them.
    #[allow(clippy::too_many_arguments)]
    pub fn solve_adaptive<A: ?Sized, F: VectorField<S, A> + ?Sized>(
        &mut self,
        field: &F,
        t0: f64,
        t1: f64,
        y: &mut S,
        args: &A,
        save_at: &[f64],
        opts: &AdaptiveOptions,
    ) -> Result<(Vec<S>, Stats), OdeError> {
        check_interval(t0, t1)?;
        check_save_at(t0, t1, save_at)?;
        opts.validate()?;
        let (Some(err_w), Some(emb_order)) =
            (self.tableau.error_weights(), self.tableau.embedded_order())
        else {
            return Err(OdeError::NoErrorEstimate {
                tableau: self.tableau.name().to_string(),
            });
        };
        let err_w = err_w.to_vec();
        let mut stats = Stats::default();
        if !y.is_finite() {
            return Err(OdeError::NonFiniteState { t: t0, stats });
        }
        let mut ys = Vec::with_capacity(save_at.len());
        let mut next_out = 0;
        while next_out < save_at.len() && save_at[next_out] <= t0 {
            ys.push(y.clone());
            next_out += 1;
        }
        if t0 == t1 {
            return Ok((ys, stats));
        }

        let s = self.tableau.stages();
        let fsal = self.tableau.is_fsal();
        let use_dense = opts.dense_output && self.tableau.has_dense_output();
        // Exponent denominator: order of the error estimate's leading term.
        let k_order = (emb_order.min(self.tableau.order()) + 1) as f64;
        let ctrl = &opts.controller;

        let (tab, coef) = (&self.tableau, &mut self.coef);
        let bufs = prepared(&mut self.bufs, tab.stages(), y);
        let field = BoundField { field, args };

        field.eval(t0, y, &mut bufs.k[0], &mut stats)?;
        let mut k0_valid = true;
        let mut h = match opts.dt0 {
            Some(h) => h,
            None => initial_step(tab, bufs, &field, t0, y, opts, &mut stats)?,
        };
        h = h.min(opts.dt_max).min(t1 - t0);
        let mut pid = PidState::new();
        let mut t = t0;
        loop {
            if stats.attempted_steps() >= opts.max_steps {
                return Err(OdeError::MaxStepsExceeded {
                    t,
                    max_steps: opts.max_steps,
                    stats,
                });
            }
            // Where this step may not go past: t1, or the next output time when landing on them.
            let stop = if use_dense || next_out >= save_at.len() {
                t1
            } else {
                save_at[next_out].min(t1)
            };
            // Stretch by up to 1% rather than leave a sliver (Hairer's rule).
            let (h_try, clipped) = if t + 1.01 * h >= stop {
                (stop - t, true)
            } else {
                (h, false)
            };
            let span = StageSpan {
                t,
                y,
                h: h_try,
                from: if k0_valid { 1 } else { 0 },
                to: s,
            };
            stages(tab, bufs, coef, &field, span, &mut stats)?;
            k0_valid = true;
            if fsal {
                // The last stage's input is exactly y + h Σ bᵢ kᵢ.
                std::mem::swap(&mut bufs.stage, &mut bufs.new);
            } else {
                coef.clear();
                coef.extend(tab.b().iter().map(|b| b * h_try));
                y.lin_comb_into(coef, &bufs.k, &mut bufs.new);
            }
            coef.clear();
            coef.extend(err_w.iter().map(|e| e * h_try));
            let err = y.error_norm(&bufs.new, coef, &bufs.k, opts.rtol, opts.atol);

            if !(err.is_finite() && bufs.new.is_finite()) {
                stats.rejected_steps += 1;
                // The field at the accepted point itself (stage 0) is not finite: no smaller
                // step can help, so fail here rather than shrink down to `dt_min`.
                if !bufs.k[0].is_finite() {
                    return Err(OdeError::NonFiniteState { t, stats });
                }
                // With atol = 0, a component that is 0 at both ends has a zero error scale:
                // its error ratio is 0/0 or e/0 whatever the step, so shrinking cannot help.
                if opts.atol == 0.0
                    && bufs.new.is_finite()
                    && has_zero_error_scale(y, &bufs.new, opts.rtol)
                {
                    return Err(OdeError::ZeroErrorScale { t, stats });
                }
                h = h_try * pid.reject_non_finite(ctrl);
                if h < opts.dt_min || cannot_advance(t, h) {
                    return Err(OdeError::NonFiniteState {
                        t: t + h_try,
                        stats,
                    });
                }
                continue;
            }

            let (accept, factor) = pid.decide(ctrl, err, k_order);
            let mut h_next = h_try * factor;
            if accept {
                let t_new = if clipped { stop } else { t + h_try };
                while next_out < save_at.len() && save_at[next_out] <= t_new {
                    let tout = save_at[next_out];
                    if tout == t_new || !use_dense {
                        ys.push(bufs.new.clone());
                    } else {
                        tab.dense_weights((tout - t) / h_try, h_try, coef);
                        ys.push(y.lin_comb(coef, &bufs.k));
                    }
                    next_out += 1;
                }
                std::mem::swap(y, &mut bufs.new);
                t = t_new;
                stats.steps += 1;
                if fsal {
                    bufs.k.swap(0, s - 1);
                } else {
                    k0_valid = false;
                }
                if t >= t1 {
                    return Ok((ys, stats));
                }
                if clipped {
                    // A step shortened to land on an output time says nothing against the
                    // step size the controller had proposed.
                    h_next = h_next.max(h);
                }
            } else {
                stats.rejected_steps += 1;
            }
            h = h_next.min(opts.dt_max);
            if h < opts.dt_min || cannot_advance(t, h) {
                return Err(OdeError::StepSizeUnderflow { t, dt: h, stats });
            }
        }
    }
}

/// Whether some component is exactly 0 in both the finite states `y0` and `y1`, i.e. has a
/// zero error scale `rtol * max(|y0|, |y1|)` when `atol = 0` (and `rtol > 0`): the norm of `y0`
/// itself at that scale has the ratio `0/0` there, and only there (elsewhere it is at most
/// `1/rtol`, or 0 where `y0` is 0 and `y1` is not).
fn has_zero_error_scale<S: OdeState>(y0: &S, y1: &S, rtol: f64) -> bool {
    y0.error_norm(y1, &[1.0], std::slice::from_ref(y0), rtol, 0.0)
        .is_nan()
}

/// Hairer's starting step (`hinit`, *Solving ODEs I*, II.4): from the norms of `y0`, `f(t0, y0)`
/// (already in `k[0]`) and a finite-difference estimate of the second derivative (one more
/// evaluation, into `k[1]`). Values only.
fn initial_step<S: OdeState, A: ?Sized, F: VectorField<S, A> + ?Sized>(
    tab: &ButcherTableau,
    bufs: &mut Buffers<S>,
    field: &BoundField<'_, F, A>,
    t0: f64,
    y0: &S,
    opts: &AdaptiveOptions,
    stats: &mut Stats,
) -> Result<f64, OdeError> {
    let (rtol, atol) = (opts.rtol, opts.atol);
    let d0 = y0.error_norm(y0, &[1.0], std::slice::from_ref(y0), rtol, atol);
    let d1 = y0.error_norm(y0, &[1.0], &bufs.k[..1], rtol, atol);
    let mut h0 = if d0 < 1e-5 || d1 < 1e-5 || !d1.is_finite() {
        1e-6
    } else {
        0.01 * d0 / d1
    };
    h0 = h0.min(opts.dt_max);
    // A field infinite relative to the error scale (with atol = 0: non-zero where a component
    // is 0) would make the estimate below exactly 0, a step that cannot advance: keep the small
    // first step. (A NaN `d1`, from 0/0, is skipped by `max` below, as before.)
    if bufs.k.len() < 2 || d1 == f64::INFINITY {
        return Ok(h0);
    }
    y0.lin_comb_into(&[h0], &bufs.k[..1], &mut bufs.stage);
    field.eval(t0 + h0, &bufs.stage, &mut bufs.k[1], stats)?;
    let d2 = y0.error_norm(
        &bufs.stage,
        &[-1.0 / h0, 1.0 / h0],
        &bufs.k[..2],
        rtol,
        atol,
    );
    if !d2.is_finite() {
        return Ok(h0);
    }
    let dmax = d1.max(d2);
    let h1 = if dmax <= 1e-15 {
        (h0 * 1e-3).max(1e-6)
    } else {
        (0.01 / dmax).powf(1.0 / (tab.order() as f64 + 1.0))
    };
    Ok((100.0 * h0).min(h1))
}
