//! # dynode-rl
//!
//! Soft actor-critic and model-based value expansion, as in the DyNODE paper's second
//! result (Martinez Alvarez et al.): a DyNODE dynamics model used for model-based value
//! expansion (MVE, Feinberg et al. 2018) makes SAC more sample efficient.
//!
//! - [`Algorithm::Sac`]: twin Q critics with Polyak-averaged targets ([`Critic`]), a
//!   tanh-squashed Gaussian actor with bounded log-std and a numerically stable
//!   log-probability ([`Actor`]), a learned temperature (`log α`, target entropy `-|A|`),
//!   the update in [`Sac`].
//! - [`Algorithm::MveSac`] and [`Algorithm::DynodeSac`]: SAC whose critic trains with the
//!   TD-k trick on `H`-step imagined targets ([`expand`]) from a dynamics model
//!   (`dynode-dynamics`: the NN baseline or DyNODE) trained online from the replay
//!   buffer ([`ReplayBuffer`]); imagined rewards from the env's reward function or a learned reward head.
//! - [`Trainer`]: the loop (random initial steps, update-to-data ratio, model schedule,
//!   deterministic evaluation), generic over any [`dynode_envs::Env`]; metrics through a
//!   [`MetricsSink`]; exact [`Checkpoint`]s (a resumed run equals an uninterrupted one bit
//!   for bit).
//! - [`RlConfig`]: every setting, defaults from the reference code, serde with
//!   `deny_unknown_fields`, validated with errors naming the field.
//!
//! Observations and actions are `f64` at the env boundary and `f32` inside the networks;
//! the policy acts in `[-1, 1]^A`, scaled to the env's action bounds.
//!
//! ## Example: a short SAC run on cartpole-swingup
//!
//! ```
//! use dynode_rl::{Algorithm, RlConfig, Trainer, VecSink};
//!
//! let mut config = RlConfig::new(Algorithm::Sac);
//! config.total_steps = 300;
//! config.initial_random_steps = 200;
//! config.learning_starts = 200;
//! config.sac.hidden = vec![32, 32];
//! config.sac.batch_size = 32;
//! config.eval.episodes = 1;
//! let env = dynode_envs::make("cartpole-swingup").unwrap();
//! let mut trainer = Trainer::new(config, env).unwrap();
//! let mut sink = VecSink::new();
//! let summary = trainer.train(&mut sink).unwrap();
//! assert_eq!(summary.steps, 300);
//! assert_eq!(trainer.agent().updates(), 101);
//! assert!(summary.final_eval_return().unwrap().is_finite());
//! assert!(sink.last("train/critic_loss").unwrap().is_finite());
//!
//! // Resume exactly: checkpoint, restore on a fresh env, continue.
//! let ckpt = trainer.checkpoint();
//! let env = dynode_envs::make("cartpole-swingup").unwrap();
//! let resumed = Trainer::from_checkpoint(&ckpt, env).unwrap();
//! assert_eq!(resumed.step_count(), 300);
//! ```

mod actor;
mod checkpoint;
mod config;
mod critic;
mod error;
mod metrics;
mod replay;
mod sac;
mod trainer;
mod value_expansion;

pub use actor::{Actor, squashed_gaussian_log_prob};
pub use checkpoint::{
    CHECKPOINT_FORMAT, CHECKPOINT_VERSION, Checkpoint, CorruptCheckpoint, EpisodeState, EvalRecord,
    MODEL_ARRAYS, REPLAY_ARRAYS, RngStreams, SAC_ARRAYS,
};
pub use config::{
    Algorithm, ModelTrainingConfig, MveConfig, PolicyEvalConfig, RewardSource, RlConfig, SacConfig,
    TwinPolicy,
};
pub use critic::Critic;
pub use error::{Result, RlError};
pub use metrics::{MetricsSink, NullSink, VecSink};
pub use replay::{ActionScale, Batch, ReplayBuffer, Transition};
pub use sac::{ActorStats, CriticTargets, Sac, SacState, UpdateStats};
pub use trainer::{AgentResult, ThreadPlan, Trainer};
pub use value_expansion::{ExpansionBuffers, ImaginedWorld, TdKTerms, expand, td_k_targets};

/// Runs `config` on the registered task `task` (see [`dynode_envs::TASKS`]) for
/// `config.total_steps` steps and returns the evaluations.
pub fn run_task(config: RlConfig, task: &str, sink: &mut dyn MetricsSink) -> Result<AgentResult> {
    let env = dynode_envs::make(task)?;
    Trainer::new(config, env)?.train(sink)
}
