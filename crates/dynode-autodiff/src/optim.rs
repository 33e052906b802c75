//! Optimisers ([`Adam`], [`Sgd`]) and gradient clipping by global norm.
//!
//! An optimiser owns the list of parameters it updates. `step` first checks that every
//! gradient is finite (a non-finite gradient is an error and nothing is updated), then
//! applies the update and zeroes the gradients, ready for the next backward.

use serde::{Deserialize, Serialize};

use crate::arrays::Arrays;
use crate::error::{AutodiffError, Result};
use crate::kernels::{self, AdamHyper};
use crate::scalar::Scalar;
use crate::tape::{Param, Tape};

/// Adam's hyper-parameters (PyTorch's defaults).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// Decay of the first moment.
    pub beta1: f64,
    /// Decay of the second moment.
    pub beta2: f64,
    /// Added to the denominator.
    pub eps: f64,
    /// Weight decay: L2 added to the gradient (PyTorch `Adam`), or, with `decoupled`,
    /// `p -= lr · wd · p` (PyTorch `AdamW`).
    pub weight_decay: f64,
    /// Decoupled weight decay (AdamW).
    pub decoupled: bool,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            decoupled: false,
        }
    }
}

impl AdamConfig {
    /// Defaults with learning rate `lr`.
    pub fn with_lr(lr: f64) -> Self {
        AdamConfig {
            lr,
            ..Self::default()
        }
    }

    /// Checks ranges: lr > 0, betas in [0, 1), eps > 0, weight decay >= 0.
    pub fn validate(&self) -> Result<()> {
        let ok = self.lr > 0.0
            && self.lr.is_finite()
            && (0.0..1.0).contains(&self.beta1)
            && (0.0..1.0).contains(&self.beta2)
            && self.eps > 0.0
            && self.weight_decay >= 0.0
            && self.weight_decay.is_finite();
        if ok {
            Ok(())
        } else {
            Err(AutodiffError::InvalidArgument {
                op: "AdamConfig",
                why: format!(
                    "{self:?}: need lr > 0, 0 <= beta1, beta2 < 1, eps > 0, weight_decay >= 0"
                ),
            })
        }
    }
}

/// Adam (Kingma & Ba), with PyTorch's bias correction:
/// `m = b1 m + (1-b1) g`, `v = b2 v + (1-b2) g²`,
/// `p -= (lr / (1 - b1^t)) · m / (sqrt(v) / sqrt(1 - b2^t) + eps)`; one fused, SIMD-dispatched
/// pass per parameter (decay, moments, step, gradient zeroed).
pub struct Adam<T: Scalar = f32> {
    params: Vec<Param>,
    config: AdamConfig,
    state: AdamState<T>,
}

/// Adam's moments and step count, serialisable so a run can resume exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(bound = "T: Scalar")]
pub struct AdamState<T: Scalar> {
    /// Steps taken.
    pub t: u64,
    /// First moments, one vector per parameter (empty while held in [`Arrays`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub m: Vec<Vec<T>>,
    /// Second moments (empty while held in [`Arrays`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub v: Vec<Vec<T>>,
}

impl<T: Scalar> AdamState<T> {
    /// Moves the moments into `arrays` as 1-D arrays `{prefix}.m.{i}` and `{prefix}.v.{i}`
    /// (`i`: the parameter's index), leaving the step count.
    pub fn take_arrays(&mut self, prefix: &str, arrays: &mut Arrays) -> Result<()> {
        arrays.push_seq(&format!("{prefix}.m"), std::mem::take(&mut self.m))?;
        arrays.push_seq(&format!("{prefix}.v"), std::mem::take(&mut self.v))
    }

    /// Takes back what [`take_arrays`](Self::take_arrays) moved out (their sizes are checked
    /// against the parameters by [`Adam::load_state`]).
    pub fn put_arrays(&mut self, prefix: &str, arrays: &mut Arrays) -> Result<()> {
        self.m = arrays.take_seq(&format!("{prefix}.m"))?;
        self.v = arrays.take_seq(&format!("{prefix}.v"))?;
        Ok(())
    }
}

/// One zeroed buffer per parameter, of its size (an optimiser's moments or velocity); a
/// parameter of another tape is `op`'s [`AutodiffError::InvalidArgument`].
fn zero_buffers<T: Scalar>(
    tape: &Tape<T>,
    params: &[Param],
    op: &'static str,
) -> Result<Vec<Vec<T>>> {
    params
        .iter()
        .map(|&p| {
            tape.try_param_index(p, op)?;
            let (r, c) = tape.param_shape(p);
            Ok(vec![T::ZERO; r * c])
        })
        .collect()
}

impl<T: Scalar> Adam<T> {
    /// An optimiser for `params` (all of one tape).
    ///
    /// # Panics
    /// When the config is invalid or a parameter belongs to another tape; see
    /// [`Adam::try_new`].
    #[track_caller]
    pub fn new(tape: &Tape<T>, params: Vec<Param>, config: AdamConfig) -> Self {
        Self::try_new(tape, params, config).unwrap_or_else(|e| panic!("{e}"))
    }

    /// An optimiser, or an error for an invalid config or a parameter of another tape.
    pub fn try_new(tape: &Tape<T>, params: Vec<Param>, config: AdamConfig) -> Result<Self> {
        config.validate()?;
        let zeros = zero_buffers(tape, &params, "Adam")?;
        Ok(Adam {
            params,
            config,
            state: AdamState {
                t: 0,
                m: zeros.clone(),
                v: zeros,
            },
        })
    }

    /// The parameters it updates.
    pub fn params(&self) -> &[Param] {
        &self.params
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Changes the learning rate (schedules): finite and >= 0 (0 pauses the updates), else an
    /// error that changes nothing (a NaN would make every weight NaN, a negative rate ascend).
    pub fn set_lr(&mut self, lr: f64) -> Result<()> {
        if !(lr.is_finite() && lr >= 0.0) {
            return Err(AutodiffError::InvalidArgument {
                op: "Adam::set_lr",
                why: format!("learning rate {lr}: must be finite and >= 0"),
            });
        }
        self.config.lr = lr;
        Ok(())
    }

    /// One update from the accumulated gradients, which are then zeroed. A non-finite
    /// gradient is an error and changes nothing.
    pub fn step(&mut self, tape: &Tape<T>) -> Result<()> {
        tape.check_grads_finite(&self.params)?;
        let c = self.config;
        self.state.t += 1;
        let t = self.state.t as i32;
        let step_size = T::from_f64(c.lr / (1.0 - c.beta1.powi(t)));
        let bc2_sqrt = T::from_f64((1.0 - c.beta2.powi(t)).sqrt());
        let (b1, b2) = (T::from_f64(c.beta1), T::from_f64(c.beta2));
        let (one_b1, one_b2) = (T::from_f64(1.0 - c.beta1), T::from_f64(1.0 - c.beta2));
        let hyper = AdamHyper {
            step_size,
            bc2_sqrt,
            b1,
            b2,
            one_b1,
            one_b2,
            eps: T::from_f64(c.eps),
            l2: if c.decoupled {
                T::ZERO
            } else {
                T::from_f64(c.weight_decay)
            },
            decay_first: c.weight_decay > 0.0 && c.decoupled,
            decay: T::from_f64(1.0 - c.lr * c.weight_decay),
        };
        for (k, &p) in self.params.iter().enumerate() {
            let (m, v) = (&mut self.state.m[k], &mut self.state.v[k]);
            tape.with_param_mut(p, |w, g| kernels::adam_update(w, g, m, v, &hyper));
        }
        Ok(())
    }

    /// A copy of the moments and step count (for checkpoints).
    pub fn state(&self) -> &AdamState<T> {
        &self.state
    }

    /// Restores a state saved by [`Adam::state`]; an error (and no change) when its sizes do
    /// not match this optimiser's parameters.
    pub fn load_state(&mut self, state: AdamState<T>) -> Result<()> {
        let fits = state.m.len() == self.state.m.len()
            && state.v.len() == self.state.v.len()
            && state
                .m
                .iter()
                .zip(&state.v)
                .zip(&self.state.m)
                .all(|((m, v), own)| m.len() == own.len() && v.len() == own.len());
        if !fits {
            return Err(AutodiffError::Checkpoint(format!(
                "Adam state for {} parameters of sizes {:?}, optimiser has {} of sizes {:?}",
                state.m.len(),
                state.m.iter().map(Vec::len).collect::<Vec<_>>(),
                self.state.m.len(),
                self.state.m.iter().map(Vec::len).collect::<Vec<_>>()
            )));
        }
        self.state = state;
        Ok(())
    }
}

/// Stochastic gradient descent with optional momentum and L2 weight decay.
pub struct Sgd<T: Scalar = f32> {
    params: Vec<Param>,
    /// Learning rate.
    pub lr: f64,
    /// Momentum (0: plain SGD).
    pub momentum: f64,
    /// L2 weight decay added to the gradient.
    pub weight_decay: f64,
    velocity: Vec<Vec<T>>,
}

impl<T: Scalar> Sgd<T> {
    /// Plain SGD on `params` with learning rate `lr`.
    ///
    /// # Panics
    /// If `lr` is not finite and >= 0 (a programming error: a NaN rate would make every weight
    /// NaN, a negative one ascend), or a parameter was created by another tape; see
    /// [`Sgd::try_new`].
    #[track_caller]
    pub fn new(tape: &Tape<T>, params: Vec<Param>, lr: f64) -> Self {
        Self::try_new(tape, params, lr).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Plain SGD, or an error for a learning rate that is not finite and >= 0 or a parameter of
    /// another tape.
    pub fn try_new(tape: &Tape<T>, params: Vec<Param>, lr: f64) -> Result<Self> {
        if !(lr.is_finite() && lr >= 0.0) {
            return Err(AutodiffError::InvalidArgument {
                op: "Sgd",
                why: format!("learning rate {lr} must be finite and >= 0"),
            });
        }
        let velocity = zero_buffers(tape, &params, "Sgd")?;
        Ok(Sgd {
            params,
            lr,
            momentum: 0.0,
            weight_decay: 0.0,
            velocity,
        })
    }

    /// With momentum `mu` (PyTorch's formulation: `b = mu b + g`, `p -= lr b`).
    pub fn with_momentum(mut self, mu: f64) -> Self {
        self.momentum = mu;
        self
    }

    /// One update; gradients are then zeroed. A non-finite gradient is an error.
    pub fn step(&mut self, tape: &Tape<T>) -> Result<()> {
        tape.check_grads_finite(&self.params)?;
        let (lr, mu, wd) = (
            T::from_f64(self.lr),
            T::from_f64(self.momentum),
            T::from_f64(self.weight_decay),
        );
        for (k, &p) in self.params.iter().enumerate() {
            let b = &mut self.velocity[k];
            tape.with_param_mut(p, |w, g| kernels::sgd_update(w, g, b, lr, mu, wd));
        }
        Ok(())
    }
}

/// Scales the gradients of `params` so that their global L2 norm is at most `max_norm`
/// (PyTorch's `clip_grad_norm_`, with its `1e-6` guard). Returns the norm before clipping.
/// `max_norm` must be > 0 (`f64::INFINITY`: measure only); a negative bound would flip the
/// gradients' sign and NaN would silently not clip, so both are errors that change nothing, as
/// is a parameter of another tape.
pub fn clip_grad_norm<T: Scalar>(tape: &Tape<T>, params: &[Param], max_norm: f64) -> Result<f64> {
    if max_norm.is_nan() || max_norm <= 0.0 {
        return Err(AutodiffError::InvalidArgument {
            op: "clip_grad_norm",
            why: format!("max_norm {max_norm}: must be > 0 (infinity: no clipping)"),
        });
    }
    for &p in params {
        tape.try_param_index(p, "clip_grad_norm")?;
    }
    let mut sq = 0.0f64;
    for &p in params {
        sq += tape
            .grad(p)
            .iter()
            .map(|g| g.to_f64() * g.to_f64())
            .sum::<f64>();
    }
    let norm = sq.sqrt();
    if norm > max_norm {
        let s = T::from_f64(max_norm / (norm + 1e-6));
        for &p in params {
            tape.with_param_mut(p, |_, g| g.iter_mut().for_each(|x| *x *= s));
        }
    }
    Ok(norm)
}
