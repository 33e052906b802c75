//! Checkpoints: everything needed to resume a run exactly — networks, optimisers, the replay
//! buffer, the dynamics model (with its optimiser and RNG), every RNG stream, the counters and
//! the environment's episode in progress (its reset seed and physics state).
//!
//! A [`Checkpoint`] is plain serde data; the experiments crate chooses the file format. Its
//! bulk (parameters, optimiser moments, the replay buffer) can be moved out as named arrays
//! ([`Checkpoint::take_arrays`]) for a tensor format, leaving small metadata for serde; use a
//! lossless format for both (e.g. `serde_json` with its `float_roundtrip` feature): the
//! in-memory value restores bit for bit.

use dynode_autodiff::Arrays;
use dynode_dynamics::ModelCheckpoint;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::config::RlConfig;
use crate::error::Result;
use crate::replay::ReplayBuffer;
use crate::sac::SacState;

/// The checkpoint format's name.
pub const CHECKPOINT_FORMAT: &str = "dynode-rl";
/// Version of [`Checkpoint`]'s format.
pub const CHECKPOINT_VERSION: u32 = 1;

/// The run's RNG streams (all ChaCha8, seeded from the run seed on separate streams).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RngStreams {
    /// Exploration: random initial actions and the policy's action noise.
    pub explore: ChaCha8Rng,
    /// SAC minibatch sampling.
    pub batch: ChaCha8Rng,
    /// Reset seeds of the training episodes.
    pub episodes: ChaCha8Rng,
    /// The model's training windows.
    pub model: ChaCha8Rng,
}

/// The training episode in progress.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeState {
    /// Episode index (0-based).
    pub id: u64,
    /// The seed it was reset with.
    pub seed: u64,
    /// Steps taken in it.
    pub steps: u64,
    /// Return so far.
    pub ret: f64,
    /// The current observation.
    pub obs: Vec<f64>,
    /// The env's physics state (in checkpoints; empty while running).
    pub physics: Vec<f64>,
    /// The env's constraint-solver warm start (`Env::solver_state`; in checkpoints, empty while
    /// running). Checkpoints of older versions lack it: they resume with the warm start that
    /// `reset` + `set_state` leave, which differs from the saved run's only while a constraint
    /// (e.g. cartpole's slider limit) is active.
    #[serde(default)]
    pub solver: Vec<f64>,
}

/// One evaluation: the step and the returns of its episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    /// Environment steps when it ran.
    pub step: u64,
    /// Return of each evaluation episode.
    pub returns: Vec<f64>,
}

impl EvalRecord {
    /// Mean return.
    pub fn mean(&self) -> f64 {
        self.returns.iter().sum::<f64>() / self.returns.len().max(1) as f64
    }
}

/// A run's full state. Restore with [`Trainer::from_checkpoint`](crate::Trainer::from_checkpoint).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Always [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// [`CHECKPOINT_VERSION`] when written.
    pub version: u32,
    /// The run's config.
    pub config: RlConfig,
    /// The env's task name.
    pub env_name: String,
    /// Environment steps done.
    pub step: u64,
    /// Finished training episodes.
    pub episodes_done: u64,
    /// The SAC agent.
    pub sac: SacState,
    /// The replay buffer.
    pub replay: ReplayBuffer,
    /// The dynamics model, for `mve-sac` / `dynode-sac`.
    pub model: Option<ModelCheckpoint>,
    /// Whether the model's normaliser is fitted and its warm-up done.
    pub model_ready: bool,
    /// The RNG streams.
    pub rngs: RngStreams,
    /// The episode in progress.
    pub episode: EpisodeState,
    /// Evaluations so far.
    pub evals: Vec<EvalRecord>,
}

/// What makes a checkpoint's values impossible for the run it describes (a hand-edited or
/// damaged file): found by [`Checkpoint::validate`] before anything is restored.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum CorruptCheckpoint {
    /// The dynamics model's state (e.g. its normaliser). (The message includes the model's
    /// error, so it is not also a `source`.)
    #[error("model: {0}")]
    Model(dynode_dynamics::CorruptCheckpoint),
    /// An evaluation with another number of returns than the config's episodes (none, say).
    #[error(
        "evals[{index}] (env step {step}) has {returns} returns, but the run's eval.episodes is \
         {episodes}"
    )]
    EvalReturns {
        /// The evaluation.
        index: usize,
        /// Its env step.
        step: u64,
        /// How many returns it has.
        returns: usize,
        /// How many every evaluation has.
        episodes: usize,
    },
    /// An evaluation later than the checkpoint, or before the one it follows.
    #[error("evals[{index}] is at env step {eval_step}, {why}")]
    EvalStep {
        /// The evaluation.
        index: usize,
        /// Its env step.
        eval_step: u64,
        /// What it contradicts.
        why: String,
    },
}

impl From<dynode_dynamics::CorruptCheckpoint> for CorruptCheckpoint {
    fn from(e: dynode_dynamics::CorruptCheckpoint) -> Self {
        CorruptCheckpoint::Model(e)
    }
}

impl Checkpoint {
    /// Checks the values a trainer would use without further checks: the model's
    /// ([`ModelCheckpoint::validate`]) and the evaluations' (each with `eval.episodes`
    /// returns, at steps in order and not after the checkpoint's). The networks, optimisers
    /// and replay buffer are checked against the run when restored.
    /// [`Trainer::from_checkpoint`](crate::Trainer::from_checkpoint) calls it first; a loader
    /// calls it to say which file is corrupt.
    pub fn validate(&self) -> std::result::Result<(), CorruptCheckpoint> {
        if let Some(m) = &self.model {
            m.validate()?;
        }
        self.validate_evals()
    }

    /// The evaluations' part of [`validate`](Self::validate): each has the run's
    /// `eval.episodes` returns, and they are in step order up to the checkpoint's step (needs
    /// no arrays: a reader of `checkpoint.json` alone can check it).
    pub fn validate_evals(&self) -> std::result::Result<(), CorruptCheckpoint> {
        let mut previous = None;
        for (index, e) in self.evals.iter().enumerate() {
            if e.returns.len() != self.config.eval.episodes {
                return Err(CorruptCheckpoint::EvalReturns {
                    index,
                    step: e.step,
                    returns: e.returns.len(),
                    episodes: self.config.eval.episodes,
                });
            }
            let why = if e.step > self.step {
                format!("after the checkpoint's step {}", self.step)
            } else if let Some(p) = previous.filter(|&p| e.step < p) {
                format!("before evals[{}]'s {p}", index - 1)
            } else {
                previous = Some(e.step);
                continue;
            };
            return Err(CorruptCheckpoint::EvalStep {
                index,
                eval_step: e.step,
                why,
            });
        }
        Ok(())
    }
}

/// Prefix of the SAC agent's arrays in [`Checkpoint::take_arrays`].
pub const SAC_ARRAYS: &str = "sac";
/// Prefix of the dynamics model's arrays.
pub const MODEL_ARRAYS: &str = "model";
/// Prefix of the replay buffer's arrays.
pub const REPLAY_ARRAYS: &str = "replay";

impl Checkpoint {
    /// Moves the bulk out as named arrays, leaving the metadata: the SAC agent's parameters and
    /// optimiser moments (`sac.params.NAME`, `sac.actor_opt.m.I`, ...), the dynamics model's
    /// (`model.params.NAME`, `model.adam.m.I`, ...) and the replay buffer's columns
    /// (`replay.obs`, ...; see [`ReplayBuffer::take_arrays`]).
    pub fn take_arrays(&mut self) -> Result<Arrays> {
        let mut arrays = Arrays::new();
        self.sac.take_arrays(SAC_ARRAYS, &mut arrays)?;
        if let Some(m) = &mut self.model {
            m.take_arrays(MODEL_ARRAYS, &mut arrays)?;
        }
        self.replay.take_arrays(REPLAY_ARRAYS, &mut arrays)?;
        Ok(arrays)
    }

    /// Takes back what [`take_arrays`](Self::take_arrays) moved out; an error for a missing,
    /// mistyped, misshapen or unexpected array.
    pub fn put_arrays(&mut self, mut arrays: Arrays) -> Result<()> {
        self.sac.put_arrays(SAC_ARRAYS, &mut arrays)?;
        if let Some(m) = &mut self.model {
            m.put_arrays(MODEL_ARRAYS, &mut arrays)?;
        }
        self.replay.put_arrays(REPLAY_ARRAYS, &mut arrays)?;
        Ok(arrays.finish()?)
    }
}
