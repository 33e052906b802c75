//! # dynode-dynamics
//!
//! Learned dynamics models for continuous control, as in DyNODE (Martinez Alvarez et al.):
//!
//! - [`DyNode`]: a neural network is the time derivative of the state, `ds/dt = f(s, a)`,
//!   with the action held constant over a control step; the next state is the integral of `f`
//!   over `dt`, by Euler or RK4 with `m` sub-steps (from `dynode-ode`). It is trained with the
//!   **path loss**: roll out open-loop from `s_t` through a window of `H` recorded actions and
//!   minimise the mean absolute error over all `H` predicted states; gradients flow back
//!   through every solver stage.
//! - [`NnModel`]: the baseline, an MLP on `(s, a)` predicting the normalised state change,
//!   trained on single transitions.
//!
//! Both are the one generic [`Model`], whose kind ([`OneStep`] or [`NeuralOde`], read from
//! [`ModelConfig::kind`] by [`build_model`]) supplies the control step and the training loss;
//! it implements [`DynamicsModel`] (predict, roll out, train, checkpoint). Around them:
//! [`Dataset`]s of rollouts with window sampling, [`Normalizer`] statistics fitted on the
//! training data and stored with the model, the one [`train`] loop (a callback sees every
//! step: log, checkpoint, stop), and the paper's evaluation protocol ([`EvalSet`], [`evaluate`]: MPE over held-out open-loop
//! predictions, per-step error curves). Everything the paper and the reference code vary is a
//! field of [`ModelConfig`].
//!
//! **Irregular time steps.** A dataset may be *timed* ([`Dataset::push_timed`]: each
//! transition with its own duration, as logged data sampled at jittery times are): DyNODE then
//! integrates each transition over its own `dt`, the NN takes `dt` as an input when its config
//! says [`time_input`](ModelConfig::time_input), and [`DynamicsModel::rollout_timed`] and
//! [`EvalSet::with_durations`] predict and evaluate over given durations. Fixed-step data (the
//! built-in tasks) take exactly the fixed-step code path.
//!
//! **Exported models** (feature `export`): [`export::export`] writes a trained model as
//! safetensors weights and a JSON description that other tools read, and
//! [`export::ExportedModel::load`] gives a downstream crate the model back, predicting bit for
//! bit what the trained one predicts (`cargo run -p dynode-dynamics --features export --example
//! predict_exported -- DIR`).
//!
//! This crate knows nothing of environments or RL: rollouts are plain arrays.
//!
//! ## Example: learn a damped oscillator
//!
//! ```
//! use dynode_dynamics::{build_model, evaluate, Dataset, EvalSet, ModelConfig, Rollout};
//!
//! // x'' = -x - 0.1 x' + u, observed as (x, x'), control step 0.1 s.
//! let dt = 0.1;
//! let rollout = |x0: f64, phase: f64, len: usize| {
//!     let (mut obs, mut actions) = (vec![x0, 0.0], Vec::new());
//!     let (mut x, mut v) = (x0, 0.0);
//!     for t in 0..len {
//!         let u = (0.7 * t as f64 + phase).sin();
//!         for _ in 0..100 {
//!             let a = -x - 0.1 * v + u;
//!             v += 0.001 * a;
//!             x += 0.001 * v;
//!         }
//!         actions.push(u);
//!         obs.extend([x, v]);
//!     }
//!     Rollout { observations: obs, actions, rewards: vec![0.0; len] }
//! };
//! let mut data = Dataset::new(2, 1);
//! for i in 0..8 {
//!     data.push(rollout(0.2 * i as f64 - 0.8, i as f64, 50)).unwrap();
//! }
//!
//! let mut config = ModelConfig::dynode_rk4();
//! config.hidden = vec![32, 32];
//! let mut model = build_model(&config, 2, 1, dt).unwrap();
//! model.fit_normalizer(&data).unwrap();
//! for _ in 0..300 {
//!     model.train_step(&data).unwrap();
//! }
//! let held_out = EvalSet::from_rollouts(&[rollout(0.5, 9.0, 40)], 2, 1, 40).unwrap();
//! let report = evaluate(model.as_ref(), &held_out).unwrap();
//! assert!(report.mpe < 0.1, "MPE {}", report.mpe);
//! ```

mod checkpoint;
mod config;
mod dataset;
mod dynode;
mod error;
mod evaluate;
#[cfg(feature = "export")]
pub mod export;
pub mod limits;
mod model;
mod normalize;
mod one_step;
mod shared;
mod train;

pub use checkpoint::{CHECKPOINT_VERSION, CorruptCheckpoint, ModelCheckpoint};
pub use config::{Loss, ModelConfig, ModelKind, RewardHeadConfig, Solver, TRAINING_RULES};
pub use dataset::{Dataset, Rollout, Windows};
pub use dynode::{DyNode, NeuralOde};
pub use error::{DynamicsError, Result, field_path};
pub use evaluate::{
    EvalReport, EvalSet, constant_prediction, evaluate, null_as_nan, predict, score,
};
pub use model::{DynamicsModel, Model, TrainMetrics};
pub use normalize::{MAX_STAT, MIN_STD, Normalizer, NormalizerError};
pub use one_step::{NnModel, OneStep};
pub use train::{TrainSummary, train};

/// Builds the model a config describes: [`NnModel`] or [`DyNode`]. `env_dt` is the env's
/// control timestep (used unless the config sets `dt`).
pub fn build_model(
    config: &ModelConfig,
    obs_dim: usize,
    act_dim: usize,
    env_dt: f64,
) -> Result<Box<dyn DynamicsModel>> {
    Ok(match config.kind {
        ModelKind::Nn => Box::new(NnModel::new(config, obs_dim, act_dim, env_dt)?),
        ModelKind::DyNode { .. } => Box::new(DyNode::new(config, obs_dim, act_dim, env_dt)?),
    })
}

/// Rebuilds a model from a checkpoint (parameters, normalisation, optimiser and RNG state).
pub fn load_model(checkpoint: &ModelCheckpoint) -> Result<Box<dyn DynamicsModel>> {
    let mut model = build_model(
        &checkpoint.config,
        checkpoint.obs_dim,
        checkpoint.act_dim,
        checkpoint.dt,
    )?;
    model.restore(checkpoint)?;
    Ok(model)
}
