//! The [`DynamicsModel`] trait, its checkpoint, and the machinery both models share: the
//! network on its tape, normalisation, the optimiser, batch sampling, the reward head.
//!
//! A model works in normalised coordinates. One control step maps a normalised state `s̃`
//! and action `ã` to the next normalised state; the NN baseline and DyNODE differ only in that
//! step and in their training loss (see `one_step.rs` and `dynode.rs`).

use dynode_autodiff::{
    Activation, Adam, AdamState, Mlp, MlpConfig, Module, Param, ParamSnapshot, Scalar, Tape, Var,
    clip_grad_norm,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::config::{Loss, ModelConfig, ModelKind};
use crate::dataset::{Dataset, Windows, check_finite};
use crate::error::{DynamicsError, Result};
use crate::normalize::Normalizer;

/// What one training step reports.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainMetrics {
    /// Iterations done, this one included.
    pub iteration: u64,
    /// The dynamics loss (path loss for DyNODE, one-step loss for the NN), normalised units.
    pub loss: f64,
    /// The reward head's MSE, when there is one.
    pub reward_loss: Option<f64>,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
}

/// A learned model of `s_{t+1} = F(s_t, a_t)` over one control step.
///
/// Observations and actions are flat row-major `f64` batches: `obs` is `[batch, obs_dim]`,
/// `actions` `[batch, act_dim]`, or step-major `horizon x [batch, act_dim]` for rollouts.
/// Prediction records nothing on the model's tape.
pub trait DynamicsModel<T: Scalar = f32>: Send {
    /// The configuration it was built with.
    fn config(&self) -> &ModelConfig;
    /// `nn`, `dynode-euler`, `dynode-rk4`, ...
    fn name(&self) -> &'static str {
        self.config().name()
    }
    /// Observation width.
    fn obs_dim(&self) -> usize;
    /// Action width.
    fn act_dim(&self) -> usize;
    /// The control interval one prediction steps over.
    fn dt(&self) -> f64;
    /// Normalisation statistics in use.
    fn normalizer(&self) -> &Normalizer;
    /// Fits the normalisation statistics on `data` (call once, before training; a no-op when
    /// the config turns normalisation off).
    fn fit_normalizer(&mut self, data: &Dataset) -> Result<()>;
    /// One optimisation step on a batch sampled from `data` with the model's own seeded RNG.
    fn train_step(&mut self, data: &Dataset) -> Result<TrainMetrics>;
    /// One optimisation step on a given batch (any horizon >= 1).
    fn train_on_batch(&mut self, batch: &Windows) -> Result<TrainMetrics>;
    /// The loss on a batch without training (validation).
    fn loss_on_batch(&self, batch: &Windows) -> Result<f64>;
    /// Next observations `[batch, obs_dim]`.
    fn predict(&self, obs: &[f64], actions: &[f64], batch: usize) -> Result<Vec<f64>>;
    /// Open-loop prediction from `obs` through `actions` (`horizon x [batch, act_dim]`):
    /// `horizon x [batch, obs_dim]`, the observation after each action.
    fn rollout(&self, obs: &[f64], actions: &[f64], batch: usize) -> Result<Vec<f64>>;
    /// The learned reward of `(obs, action)`, `[batch]`, if the model has a reward head.
    fn predict_reward(
        &self,
        obs: &[f64],
        actions: &[f64],
        batch: usize,
    ) -> Result<Option<Vec<f64>>>;
    /// Training steps taken.
    fn iteration(&self) -> u64;
    /// Number of trainable scalars.
    fn num_parameters(&self) -> usize;
    /// Everything needed to restore the model and resume its training exactly.
    fn checkpoint(&self) -> ModelCheckpoint<T>;
    /// Restores a checkpoint of a model with the same config and sizes.
    fn restore(&mut self, checkpoint: &ModelCheckpoint<T>) -> Result<()>;
    /// Runs the model's large matrix products on `threads` threads
    /// ([`Tape::set_matmul_threads`](dynode_autodiff::Tape::set_matmul_threads); bitwise the
    /// same results). A no-op for models without a tape.
    fn set_matmul_threads(&self, threads: usize) {
        let _ = threads;
    }
}

const CHECKPOINT_FORMAT: &str = "dynode-model";
/// Version of [`ModelCheckpoint`]'s format.
pub const CHECKPOINT_VERSION: u32 = 1;

/// A model's full state: config, sizes, normalisation, parameters, optimiser and RNG state.
/// Serialisable with serde; restoring it resumes training bit for bit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(bound = "T: Scalar")]
pub struct ModelCheckpoint<T: Scalar = f32> {
    /// Always `"dynode-model"`.
    pub format: String,
    /// [`CHECKPOINT_VERSION`] when written.
    pub version: u32,
    /// The model's config.
    pub config: ModelConfig,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Control interval.
    pub dt: f64,
    /// Normalisation.
    pub normalizer: Normalizer,
    /// Network (and reward head) parameters.
    pub params: ParamSnapshot<T>,
    /// Adam's moments.
    pub optimizer: AdamState<T>,
    /// The batch-sampling RNG.
    pub rng: ChaCha8Rng,
    /// Training steps taken.
    pub iteration: u64,
}

/// Inputs of one training step, normalised, as `f32`.
pub(crate) struct Prepared<T> {
    pub batch: usize,
    pub horizon: usize,
    /// `[batch, obs]`, with training noise.
    pub start: Vec<T>,
    /// `horizon x [batch, act]`.
    pub actions: Vec<T>,
    /// `horizon x [batch, obs]`.
    pub targets: Vec<T>,
    /// `horizon x [batch]`.
    pub rewards: Vec<T>,
}

impl<T> Prepared<T> {
    fn empty(batch: usize, horizon: usize) -> Self {
        Prepared {
            batch,
            horizon,
            start: Vec::new(),
            actions: Vec::new(),
            targets: Vec::new(),
            rewards: Vec::new(),
        }
    }
}

/// The control-step function of a model: normalised `(s̃, ã) -> s̃'` on the tape.
pub(crate) type StepFn<T> = for<'t> fn(&Core<T>, Var<'t, T>, Var<'t, T>) -> Result<Var<'t, T>>;
/// The training loss of a model on a prepared batch.
pub(crate) type LossFn<T> = for<'t> fn(&Core<T>, &'t Tape<T>, &Prepared<T>) -> Result<Var<'t, T>>;

/// What both models are made of.
pub(crate) struct Core<T: Scalar> {
    pub config: ModelConfig,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub dt: f64,
    pub tape: Tape<T>,
    pub net: Mlp,
    pub reward: Option<Mlp>,
    pub adam: Adam<T>,
    pub norm: Normalizer,
    /// The step's output map: `s̃' = s̃ + shift + scale ⊙ net` (NN) or
    /// `ds̃/dt = shift + scale ⊙ f` (DyNODE); `None` when it is the identity.
    pub out_affine: Option<OutMap<T>>,
    pub rng: ChaCha8Rng,
    pub iteration: u64,
    prepared: Prepared<T>,
}

/// The step's output map `shift + scale ⊙ y`, with `1 / scale` for the NN's loss targets.
pub(crate) struct OutMap<T> {
    pub shift: Vec<T>,
    pub scale: Vec<T>,
    pub inv_scale: Vec<T>,
}

impl<T: Scalar> Core<T> {
    /// Builds the network (`obs + act -> hidden -> obs`) and the optional reward head.
    pub fn new(config: &ModelConfig, obs_dim: usize, act_dim: usize, env_dt: f64) -> Result<Self> {
        config.validate()?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(DynamicsError::Config {
                field: "obs_dim/act_dim".into(),
                why: format!("obs_dim {obs_dim}, act_dim {act_dim}: both must be >= 1"),
            });
        }
        let dt = config.dt.unwrap_or(env_dt);
        if !(dt.is_finite() && dt > 0.0) {
            return Err(DynamicsError::Config {
                field: "dt".into(),
                why: format!("{dt}: the control interval must be finite and > 0"),
            });
        }
        let mut init_rng = ChaCha8Rng::seed_from_u64(config.seed);
        let tape = Tape::<T>::new();
        let net_cfg = MlpConfig::new(
            obs_dim + act_dim,
            &config.hidden,
            obs_dim,
            config.activation(),
            Activation::Identity,
        )
        .with_init(config.init);
        let net = Mlp::try_new(&tape, "net", &net_cfg, &mut init_rng)?;
        let reward = match &config.reward_head {
            None => None,
            Some(r) => {
                let cfg = MlpConfig::new(
                    obs_dim + act_dim,
                    &r.hidden,
                    1,
                    r.activation,
                    r.output_activation,
                )
                .with_init(config.init);
                Some(Mlp::try_new(&tape, "reward", &cfg, &mut init_rng)?)
            }
        };
        let mut params = net.params();
        if let Some(r) = &reward {
            params.extend(r.params());
        }
        let adam = Adam::try_new(&tape, params, config.optimizer)?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        rng.set_stream(1);
        let mut core = Core {
            config: config.clone(),
            obs_dim,
            act_dim,
            dt,
            tape,
            net,
            reward,
            adam,
            norm: Normalizer::identity(obs_dim, act_dim),
            out_affine: None,
            rng,
            iteration: 0,
            prepared: Prepared::empty(0, 0),
        };
        core.set_normalizer(Normalizer::identity(obs_dim, act_dim));
        Ok(core)
    }

    pub fn params(&self) -> Vec<Param> {
        self.adam.params().to_vec()
    }

    /// Installs normalisation statistics and derives the step's output map from them.
    pub fn set_normalizer(&mut self, norm: Normalizer) {
        let identity = norm == Normalizer::identity(self.obs_dim, self.act_dim);
        let per_time = match self.config.kind {
            ModelKind::Nn => 1.0,
            ModelKind::DyNode { .. } => 1.0 / self.dt,
        };
        self.out_affine = (!identity).then(|| {
            let f = |j: usize, v: f64| T::from_f64(v / norm.obs_std[j] * per_time);
            let shift = (0..self.obs_dim)
                .map(|j| f(j, norm.delta_mean[j]))
                .collect();
            let scale: Vec<T> = (0..self.obs_dim).map(|j| f(j, norm.delta_std[j])).collect();
            let inv_scale = scale.iter().map(|&s| T::ONE / s).collect();
            OutMap {
                shift,
                scale,
                inv_scale,
            }
        });
        self.norm = norm;
    }

    pub fn fit_normalizer(&mut self, data: &Dataset) -> Result<()> {
        self.check_dims(data.obs_dim(), data.act_dim())?;
        if self.config.normalize {
            self.set_normalizer(Normalizer::fit(data)?);
        }
        Ok(())
    }

    fn check_dims(&self, obs_dim: usize, act_dim: usize) -> Result<()> {
        if obs_dim != self.obs_dim || act_dim != self.act_dim {
            return Err(DynamicsError::Data(format!(
                "data has obs_dim {obs_dim}, act_dim {act_dim}; the model was built for \
                 obs_dim {}, act_dim {}",
                self.obs_dim, self.act_dim
            )));
        }
        Ok(())
    }

    /// `shift + scale ⊙ y` as recorded ops, or `y` for the identity map.
    pub fn out_map<'t>(&self, y: Var<'t, T>) -> Var<'t, T> {
        match &self.out_affine {
            None => y,
            Some(m) => {
                let t = y.tape();
                let n = self.obs_dim;
                y * t.constant(&m.scale, 1, n) + t.constant(&m.shift, 1, n)
            }
        }
    }

    /// The network on `concat(s̃, ã)`.
    pub fn net_on<'t>(&self, s: Var<'t, T>, a: Var<'t, T>) -> Var<'t, T> {
        self.net.forward(s.tape().concat_cols(&[s, a]))
    }

    /// Normalised, noisy `f32` copies of a batch's arrays in the reusable buffers.
    fn prepare(&mut self, w: &Windows) -> Result<()> {
        w.validate()?;
        self.check_dims(w.obs_dim, w.act_dim)?;
        if w.batch == 0 || w.horizon == 0 {
            return Err(DynamicsError::Data(format!(
                "empty batch: {} windows of {} steps",
                w.batch, w.horizon
            )));
        }
        let n = &self.norm;
        let p = &mut self.prepared;
        p.batch = w.batch;
        p.horizon = w.horizon;
        Normalizer::normalize_into(&w.start, &n.obs_mean, &n.obs_std, &mut p.start);
        if self.config.state_noise_std > 0.0 {
            let noise = Normal::new(0.0, self.config.state_noise_std).expect("validated std");
            for (i, x) in p.start.iter_mut().enumerate() {
                let e: f64 = noise.sample(&mut self.rng);
                *x += T::from_f64(e / n.obs_std[i % self.obs_dim]);
            }
        }
        Normalizer::normalize_into(&w.actions, &n.act_mean, &n.act_std, &mut p.actions);
        Normalizer::normalize_into(&w.targets, &n.obs_mean, &n.obs_std, &mut p.targets);
        p.rewards.clear();
        p.rewards.extend(w.rewards.iter().map(|&r| T::from_f64(r)));
        Ok(())
    }

    /// The reward head's MSE on the first step of every window.
    fn reward_loss<'t>(&self, tape: &'t Tape<T>, p: &Prepared<T>) -> Option<Var<'t, T>> {
        let head = self.reward.as_ref()?;
        let (b, o, a) = (p.batch, self.obs_dim, self.act_dim);
        let s = tape.constant(&p.start, b, o);
        let act = tape.constant(&p.actions[..b * a], b, a);
        let r = tape.constant(&p.rewards[..b], b, 1);
        Some(
            (head.forward(tape.concat_cols(&[s, act])) - r)
                .square()
                .mean(),
        )
    }

    /// One optimisation step: prepare, record the loss, backward, clip, Adam.
    pub fn train_on_batch(&mut self, w: &Windows, loss_fn: LossFn<T>) -> Result<TrainMetrics> {
        self.prepare(w)?;
        self.tape.reset();
        let tape = &self.tape;
        let (loss_v, reward_v) = {
            let loss = loss_fn(self, tape, &self.prepared)?;
            let reward = self.reward_loss(tape, &self.prepared);
            let total = match reward {
                Some(r) => loss + r,
                None => loss,
            };
            let values = (loss.item().to_f64(), reward.map(|r| r.item().to_f64()));
            tape.backward(total)
                .map_err(|source| DynamicsError::NonFiniteLoss {
                    iteration: self.iteration,
                    source,
                })?;
            values
        };
        let params = self.adam.params().to_vec();
        // Without clipping the norm is still measured (an infinite bound scales nothing), so
        // that training curves show gradient health in every run.
        let grad_norm = clip_grad_norm(
            &self.tape,
            &params,
            self.config.grad_clip.unwrap_or(f64::INFINITY),
        );
        self.adam
            .step(&self.tape)
            .map_err(|source| DynamicsError::NonFiniteLoss {
                iteration: self.iteration,
                source,
            })?;
        self.iteration += 1;
        Ok(TrainMetrics {
            iteration: self.iteration,
            loss: loss_v,
            reward_loss: reward_v,
            grad_norm,
        })
    }

    /// A batch normalised without noise, in a fresh buffer.
    fn prepare_clean(&self, w: &Windows) -> Result<Prepared<T>> {
        w.validate()?;
        self.check_dims(w.obs_dim, w.act_dim)?;
        let n = &self.norm;
        let mut p = Prepared::empty(w.batch, w.horizon);
        Normalizer::normalize_into(&w.start, &n.obs_mean, &n.obs_std, &mut p.start);
        Normalizer::normalize_into(&w.actions, &n.act_mean, &n.act_std, &mut p.actions);
        Normalizer::normalize_into(&w.targets, &n.obs_mean, &n.obs_std, &mut p.targets);
        Ok(p)
    }

    /// The loss on a batch, recording nothing and changing nothing (no noise either).
    pub fn loss_on_batch(&self, w: &Windows, loss_fn: LossFn<T>) -> Result<f64> {
        let p = self.prepare_clean(w)?;
        self.tape
            .no_grad(|| loss_fn(self, &self.tape, &p).map(|l| l.item().to_f64()))
    }

    /// The loss graph on a batch, recorded on the tape (no noise).
    pub fn training_loss<'t>(&'t self, w: &Windows, loss_fn: LossFn<T>) -> Result<Var<'t, T>> {
        let p = self.prepare_clean(w)?;
        loss_fn(self, &self.tape, &p)
    }

    fn check_batch(&self, obs: &[f64], actions: &[f64], batch: usize) -> Result<usize> {
        if batch == 0 || obs.len() != batch * self.obs_dim {
            return Err(DynamicsError::Data(format!(
                "observations: {} values for batch {batch} x obs_dim {}",
                obs.len(),
                self.obs_dim
            )));
        }
        let per_step = batch * self.act_dim;
        if actions.is_empty() || !actions.len().is_multiple_of(per_step) {
            return Err(DynamicsError::Data(format!(
                "actions: {} values is not a whole number of steps of batch {batch} x act_dim {}",
                actions.len(),
                self.act_dim
            )));
        }
        check_finite("observations", obs)?;
        check_finite("actions", actions)?;
        Ok(actions.len() / per_step)
    }

    /// Open-loop rollout; each control step in its own `no_grad` scope, so nothing
    /// accumulates on the tape however long the horizon.
    pub fn rollout(
        &self,
        obs: &[f64],
        actions: &[f64],
        batch: usize,
        step: StepFn<T>,
    ) -> Result<Vec<f64>> {
        let horizon = self.check_batch(obs, actions, batch)?;
        let (o, a) = (self.obs_dim, self.act_dim);
        let n = &self.norm;
        let mut s = Vec::new();
        Normalizer::normalize_into(obs, &n.obs_mean, &n.obs_std, &mut s);
        let mut act = Vec::new();
        Normalizer::normalize_into(actions, &n.act_mean, &n.act_std, &mut act);
        let mut out = Vec::with_capacity(horizon * batch * o);
        for k in 0..horizon {
            let next = self
                .tape
                .no_grad(|| -> Result<Vec<T>> {
                    let sv = self.tape.constant(&s, batch, o);
                    let av = self
                        .tape
                        .constant(&act[k * batch * a..(k + 1) * batch * a], batch, a);
                    Ok(step(self, sv, av)?.to_vec())
                })
                .map_err(|e| match e {
                    DynamicsError::Ode(source) => DynamicsError::RolloutFailed {
                        iteration: self.iteration,
                        step: k,
                        source,
                    },
                    other => other,
                })?;
            if let Some(i) = next.iter().position(|v| !v.is_finite()) {
                return Err(DynamicsError::Diverged {
                    iteration: self.iteration,
                    step: k,
                    index: i,
                });
            }
            out.extend(Normalizer::denormalize(&next, &n.obs_mean, &n.obs_std));
            s = next;
        }
        Ok(out)
    }

    pub fn predict_reward(
        &self,
        obs: &[f64],
        actions: &[f64],
        batch: usize,
    ) -> Result<Option<Vec<f64>>> {
        let Some(head) = &self.reward else {
            return Ok(None);
        };
        if self.check_batch(obs, actions, batch)? != 1 {
            return Err(DynamicsError::Data(
                "predict_reward takes one step of actions".into(),
            ));
        }
        let n = &self.norm;
        let (mut s, mut act) = (Vec::new(), Vec::new());
        Normalizer::normalize_into(obs, &n.obs_mean, &n.obs_std, &mut s);
        Normalizer::normalize_into(actions, &n.act_mean, &n.act_std, &mut act);
        let r = self.tape.no_grad(|| {
            let t = &self.tape;
            let x = t.concat_cols(&[
                t.constant(&s, batch, self.obs_dim),
                t.constant(&act, batch, self.act_dim),
            ]);
            head.forward(x).to_vec()
        });
        Ok(Some(r.into_iter().map(T::to_f64).collect()))
    }

    pub fn num_parameters(&self) -> usize {
        self.params()
            .iter()
            .map(|&p| {
                let (r, c) = self.tape.param_shape(p);
                r * c
            })
            .sum()
    }

    pub fn checkpoint(&self) -> ModelCheckpoint<T> {
        ModelCheckpoint {
            format: CHECKPOINT_FORMAT.into(),
            version: CHECKPOINT_VERSION,
            config: self.config.clone(),
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            dt: self.dt,
            normalizer: self.norm.clone(),
            params: self.tape.snapshot(&self.params()),
            optimizer: self.adam.state().clone(),
            rng: self.rng.clone(),
            iteration: self.iteration,
        }
    }

    pub fn restore(&mut self, c: &ModelCheckpoint<T>) -> Result<()> {
        if c.format != CHECKPOINT_FORMAT || c.version != CHECKPOINT_VERSION {
            return Err(DynamicsError::Checkpoint(format!(
                "format `{}` version {}, this build reads `{CHECKPOINT_FORMAT}` version \
                 {CHECKPOINT_VERSION}",
                c.format, c.version
            )));
        }
        if c.config != self.config || c.obs_dim != self.obs_dim || c.act_dim != self.act_dim {
            return Err(DynamicsError::Checkpoint(format!(
                "checkpoint of a `{}` model with obs_dim {}, act_dim {} (and its config) does \
                 not match this `{}` model with obs_dim {}, act_dim {}",
                c.config.name(),
                c.obs_dim,
                c.act_dim,
                self.config.name(),
                self.obs_dim,
                self.act_dim
            )));
        }
        if c.normalizer.obs_dim() != self.obs_dim || c.normalizer.act_dim() != self.act_dim {
            return Err(DynamicsError::Checkpoint("normalizer sizes differ".into()));
        }
        // Check everything before changing anything: parameters are validated by restore's
        // own checks, the optimiser state by a trial load into a copy.
        let params = self.params();
        let mut adam = Adam::try_new(&self.tape, params.clone(), self.config.optimizer)?;
        adam.load_state(c.optimizer.clone())?;
        self.tape.restore(&params, &c.params)?;
        self.adam = adam;
        self.set_normalizer(c.normalizer.clone());
        self.dt = c.dt;
        self.rng = c.rng.clone();
        self.iteration = c.iteration;
        Ok(())
    }
}

/// `mean |p - t|` or `mean (p - t)²`.
pub(crate) fn loss_between<'t, T: Scalar>(
    kind: Loss,
    pred: Var<'t, T>,
    target: Var<'t, T>,
) -> Var<'t, T> {
    let d = pred - target;
    match kind {
        Loss::L1 => d.abs().mean(),
        Loss::Mse => d.square().mean(),
    }
}

/// Implements [`DynamicsModel`] for a model struct with a `core: Core` field, given its
/// step and loss functions.
macro_rules! impl_dynamics_model {
    ($ty:ident, $step:expr, $loss:expr) => {
        impl<T: dynode_autodiff::Scalar> $ty<T> {
            /// The tape holding the model's parameters (for inspection and gradient checks).
            pub fn tape(&self) -> &dynode_autodiff::Tape<T> {
                &self.core.tape
            }

            /// Changes the optimiser's learning rate (schedules).
            pub fn set_learning_rate(&mut self, lr: f64) {
                self.core.adam.set_lr(lr);
            }

            /// The trainable parameters (network, then reward head), in checkpoint order.
            pub fn params(&self) -> Vec<dynode_autodiff::Param> {
                self.core.params()
            }

            /// Records the training loss on `batch` on the model's tape (no noise, no step):
            /// the graph `train_on_batch` differentiates.
            pub fn training_loss<'t>(
                &'t self,
                batch: &$crate::dataset::Windows,
            ) -> $crate::Result<dynode_autodiff::Var<'t, T>> {
                self.core.training_loss(batch, $loss)
            }
        }

        impl<T: dynode_autodiff::Scalar> $crate::model::DynamicsModel<T> for $ty<T> {
            fn config(&self) -> &$crate::config::ModelConfig {
                &self.core.config
            }
            fn set_matmul_threads(&self, threads: usize) {
                self.core.tape.set_matmul_threads(threads);
            }
            fn obs_dim(&self) -> usize {
                self.core.obs_dim
            }
            fn act_dim(&self) -> usize {
                self.core.act_dim
            }
            fn dt(&self) -> f64 {
                self.core.dt
            }
            fn normalizer(&self) -> &$crate::normalize::Normalizer {
                &self.core.norm
            }
            fn fit_normalizer(&mut self, data: &$crate::dataset::Dataset) -> $crate::Result<()> {
                self.core.fit_normalizer(data)
            }
            fn train_step(
                &mut self,
                data: &$crate::dataset::Dataset,
            ) -> $crate::Result<$crate::model::TrainMetrics> {
                let h = self.core.config.horizon();
                let b = self.core.config.batch_size;
                let w = data.sample_windows(b, h, &mut self.core.rng)?;
                self.core.train_on_batch(&w, $loss)
            }
            fn train_on_batch(
                &mut self,
                batch: &$crate::dataset::Windows,
            ) -> $crate::Result<$crate::model::TrainMetrics> {
                self.core.train_on_batch(batch, $loss)
            }
            fn loss_on_batch(&self, batch: &$crate::dataset::Windows) -> $crate::Result<f64> {
                self.core.loss_on_batch(batch, $loss)
            }
            fn predict(
                &self,
                obs: &[f64],
                actions: &[f64],
                batch: usize,
            ) -> $crate::Result<Vec<f64>> {
                let per_step = batch * self.core.act_dim;
                if actions.len() != per_step {
                    return Err($crate::DynamicsError::Data(format!(
                        "predict: {} action values for batch {batch} x act_dim {}",
                        actions.len(),
                        self.core.act_dim
                    )));
                }
                self.core.rollout(obs, actions, batch, $step)
            }
            fn rollout(
                &self,
                obs: &[f64],
                actions: &[f64],
                batch: usize,
            ) -> $crate::Result<Vec<f64>> {
                self.core.rollout(obs, actions, batch, $step)
            }
            fn predict_reward(
                &self,
                obs: &[f64],
                actions: &[f64],
                batch: usize,
            ) -> $crate::Result<Option<Vec<f64>>> {
                self.core.predict_reward(obs, actions, batch)
            }
            fn iteration(&self) -> u64 {
                self.core.iteration
            }
            fn num_parameters(&self) -> usize {
                self.core.num_parameters()
            }
            fn checkpoint(&self) -> $crate::model::ModelCheckpoint<T> {
                self.core.checkpoint()
            }
            fn restore(&mut self, c: &$crate::model::ModelCheckpoint<T>) -> $crate::Result<()> {
                self.core.restore(c)
            }
        }
    };
}
pub(crate) use impl_dynamics_model;
