//! Errors of the RL crate: bad configs (naming the field), bad data from the environment,
//! failures of the networks, the dynamics model or the environment, bad checkpoints.

use thiserror::Error;

/// Everything that can go wrong when building, running, checkpointing or restoring an agent.
#[derive(Debug, Error)]
pub enum RlError {
    /// A config value is impossible; names the field (e.g. `sac.tau`).
    #[error("invalid RL config: `{field}`: {why}")]
    Config {
        /// The field, dotted path from the top of [`RlConfig`](crate::RlConfig), e.g.
        /// `sac.hidden[0]`.
        field: String,
        /// Why it is invalid.
        why: String,
    },
    /// The environment does not fit the agent (unbounded actions, wrong dimensions, ...).
    #[error("environment `{env}`: {why}")]
    EnvMismatch {
        /// The env's name.
        env: String,
        /// What does not fit.
        why: String,
    },
    /// The environment returned a NaN or infinite observation or reward.
    #[error("environment returned a non-finite {what} at step {step} (index {index}: {value})")]
    NonFiniteEnv {
        /// `"observation"` or `"reward"`.
        what: &'static str,
        /// The global environment step.
        step: u64,
        /// Index of the first bad component.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// An input slice of the wrong size (observation or action dims).
    #[error("bad input: {0}")]
    Input(String),
    /// A training quantity became non-finite (loss, target, imagined state).
    #[error("non-finite {what} at update {update}")]
    NonFinite {
        /// What it was.
        what: String,
        /// The update counter.
        update: u64,
    },
    /// An environment error.
    #[error(transparent)]
    Env(#[from] dynode_envs::EnvError),
    /// A dynamics-model error (its config errors become [`RlError::Config`]).
    #[error(transparent)]
    Dynamics(dynode_dynamics::DynamicsError),
    /// A tensor or optimiser error.
    #[error(transparent)]
    Autodiff(#[from] dynode_autodiff::AutodiffError),
    /// A checkpoint that does not fit this config or environment.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// A checkpoint whose values cannot be a run's: hand-edited or damaged. Nothing was
    /// restored. (The message includes what is wrong, so it is not also a `source`.)
    #[error("corrupt checkpoint: {0}")]
    CorruptCheckpoint(crate::checkpoint::CorruptCheckpoint),
}

impl From<crate::checkpoint::CorruptCheckpoint> for RlError {
    fn from(e: crate::checkpoint::CorruptCheckpoint) -> Self {
        RlError::CorruptCheckpoint(e)
    }
}

impl RlError {
    /// This error with its config field placed under `parent` (`tau` within `sac` is
    /// `sac.tau`); other errors are returned unchanged.
    pub fn within(self, parent: &str) -> Self {
        match self {
            RlError::Config { field, why } => RlError::Config {
                field: dynode_dynamics::field_path(parent, &field),
                why,
            },
            other => other,
        }
    }
}

impl From<dynode_dynamics::DynamicsError> for RlError {
    /// A model config error is a config error of the agent (place it with
    /// [`RlError::within`]); any other error is kept as [`RlError::Dynamics`].
    fn from(e: dynode_dynamics::DynamicsError) -> Self {
        match e {
            dynode_dynamics::DynamicsError::Config { field, why } => RlError::Config { field, why },
            other => RlError::Dynamics(other),
        }
    }
}

/// Shorthand for results of this crate.
pub type Result<T, E = RlError> = std::result::Result<T, E>;
