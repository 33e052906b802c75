//! The [`DynamicsModel`] trait and [`Model`], its one implementation: the parts both models
//! share ([`Core`]) driven by a [`Dynamics`], the one thing in which the NN baseline
//! ([`OneStep`](crate::OneStep)) and DyNODE ([`NeuralOde`](crate::NeuralOde)) differ: the
//! control step and the training loss.

use dynode_autodiff::{Param, Scalar, Tape, Var};
use serde::{Deserialize, Serialize};

use crate::checkpoint::ModelCheckpoint;
use crate::config::ModelConfig;
use crate::dataset::{Dataset, Windows};
use crate::error::{DynamicsError, Result};
use crate::normalize::Normalizer;
use crate::shared::{Core, Prepared};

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
/// `actions` `[batch, act_dim]`, or step-major `steps x [batch, act_dim]` for rollouts.
/// Prediction records nothing on the model's tape.
pub trait DynamicsModel<T: Scalar = f32>: Send {
    /// The configuration it was built with.
    fn config(&self) -> &ModelConfig;
    /// The config's [`name`](ModelConfig::name): its label, or `nn`, `dynode-euler`, ...
    fn name(&self) -> &str {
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
    /// One optimisation step on a given batch (windows of any length >= 1).
    fn train_on_batch(&mut self, batch: &Windows) -> Result<TrainMetrics>;
    /// The loss on a batch without training (validation).
    fn loss_on_batch(&self, batch: &Windows) -> Result<f64>;
    /// Next observations `[batch, obs_dim]`.
    fn predict(&self, obs: &[f64], actions: &[f64], batch: usize) -> Result<Vec<f64>>;
    /// Open-loop prediction from `obs` through `actions` (`steps x [batch, act_dim]`):
    /// `steps x [batch, obs_dim]`, the observation after each action.
    fn rollout(&self, obs: &[f64], actions: &[f64], batch: usize) -> Result<Vec<f64>>;
    /// [`rollout`](Self::rollout) over irregular time steps: `dts` (`steps x [batch]`, finite
    /// and positive) is how long each action is held. DyNODE integrates over each step's own duration;
    /// the NN uses it only with [`time_input`](ModelConfig::time_input) (otherwise it assumes
    /// its fixed `dt`, which is what irregular data punish).
    /// The default (for models of fixed steps only) refuses.
    fn rollout_timed(
        &self,
        obs: &[f64],
        actions: &[f64],
        dts: &[f64],
        batch: usize,
    ) -> Result<Vec<f64>> {
        let _ = (obs, actions, dts, batch);
        Err(DynamicsError::Data(format!(
            "model `{}` predicts over fixed steps only",
            self.name()
        )))
    }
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

/// What makes a model the NN baseline or DyNODE: its control step and its training loss, in
/// normalised units. Sealed (this module is private): the crate's two kinds are
/// [`OneStep`](crate::OneStep) and [`NeuralOde`](crate::NeuralOde).
pub trait Dynamics: Send + Sized {
    /// The kind's settings, read off the config; an error when the config is of another kind.
    fn from_config(config: &ModelConfig) -> Result<Self>;
    /// One control step on the tape: normalised `(s̃, ã) -> s̃'`, over `dt` (`[batch, 1]`
    /// durations in seconds; `None`: the model's `dt`).
    fn step<'t, T: Scalar>(
        &self,
        core: &Core<T>,
        s: Var<'t, T>,
        a: Var<'t, T>,
        dt: Option<Var<'t, T>>,
    ) -> Result<Var<'t, T>>;
    /// The training loss of a prepared batch, recorded on `tape`.
    fn loss<'t, T: Scalar>(
        &self,
        core: &Core<T>,
        tape: &'t Tape<T>,
        batch: &Prepared<T>,
    ) -> Result<Var<'t, T>>;
}

/// A learned dynamics model: the network, its normalisation, optimiser and RNG,
/// driven by the kind `D`. Use it through its two names, [`NnModel`](crate::NnModel) and
/// [`DyNode`](crate::DyNode), or build either from a config with
/// [`build_model`](crate::build_model).
pub struct Model<D, T: Scalar = f32> {
    pub(crate) core: Core<T>,
    pub(crate) dynamics: D,
}

impl<D: Dynamics, T: Scalar> Model<D, T> {
    /// A new, untrained model; the config's kind must be `D`'s. `env_dt` is the control
    /// timestep, used when the config does not set `dt`.
    pub fn new(config: &ModelConfig, obs_dim: usize, act_dim: usize, env_dt: f64) -> Result<Self> {
        let dynamics = D::from_config(config)?;
        Ok(Model {
            core: Core::new(config, obs_dim, act_dim, env_dt)?,
            dynamics,
        })
    }

    /// The tape holding the model's parameters (for inspection and gradient checks).
    pub fn tape(&self) -> &Tape<T> {
        &self.core.tape
    }

    /// Changes the optimiser's learning rate (schedules); finite and >= 0, else an error that
    /// changes nothing.
    pub fn set_learning_rate(&mut self, lr: f64) -> Result<()> {
        Ok(self.core.adam.set_lr(lr)?)
    }

    /// The trainable parameters (network, then reward head), in checkpoint order.
    pub fn params(&self) -> Vec<Param> {
        self.core.params()
    }

    /// Records the training loss on `batch` on the model's tape (no noise, no step): the graph
    /// `train_on_batch` differentiates.
    pub fn training_loss<'t>(&'t self, batch: &Windows) -> Result<Var<'t, T>> {
        self.core.training_loss(batch, &self.dynamics)
    }
}

impl<D: Dynamics, T: Scalar> DynamicsModel<T> for Model<D, T> {
    fn config(&self) -> &ModelConfig {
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
    fn normalizer(&self) -> &Normalizer {
        &self.core.norm
    }
    fn fit_normalizer(&mut self, data: &Dataset) -> Result<()> {
        self.core.fit_normalizer(data)
    }
    fn train_step(&mut self, data: &Dataset) -> Result<TrainMetrics> {
        // Before sampling: a refused step leaves the RNG where it was.
        self.core.check_trainable()?;
        let h = self.core.config.window();
        let b = self.core.config.batch_size;
        let w = data.sample_windows(b, h, &mut self.core.rng)?;
        self.core.train_on_batch(&w, &self.dynamics)
    }
    fn train_on_batch(&mut self, batch: &Windows) -> Result<TrainMetrics> {
        self.core.train_on_batch(batch, &self.dynamics)
    }
    fn loss_on_batch(&self, batch: &Windows) -> Result<f64> {
        self.core.loss_on_batch(batch, &self.dynamics)
    }
    fn predict(&self, obs: &[f64], actions: &[f64], batch: usize) -> Result<Vec<f64>> {
        let per_step = batch * self.core.act_dim;
        if actions.len() != per_step {
            return Err(DynamicsError::Data(format!(
                "predict: {} action values for batch {batch} x act_dim {}",
                actions.len(),
                self.core.act_dim
            )));
        }
        self.core.rollout(obs, actions, None, batch, &self.dynamics)
    }
    fn rollout(&self, obs: &[f64], actions: &[f64], batch: usize) -> Result<Vec<f64>> {
        self.core.rollout(obs, actions, None, batch, &self.dynamics)
    }
    fn rollout_timed(
        &self,
        obs: &[f64],
        actions: &[f64],
        dts: &[f64],
        batch: usize,
    ) -> Result<Vec<f64>> {
        self.core
            .rollout(obs, actions, Some(dts), batch, &self.dynamics)
    }
    fn predict_reward(
        &self,
        obs: &[f64],
        actions: &[f64],
        batch: usize,
    ) -> Result<Option<Vec<f64>>> {
        self.core.predict_reward(obs, actions, batch)
    }
    fn iteration(&self) -> u64 {
        self.core.iteration
    }
    fn num_parameters(&self) -> usize {
        self.core.num_parameters()
    }
    fn checkpoint(&self) -> ModelCheckpoint<T> {
        self.core.checkpoint()
    }
    fn restore(&mut self, checkpoint: &ModelCheckpoint<T>) -> Result<()> {
        self.core.restore(checkpoint)
    }
}
