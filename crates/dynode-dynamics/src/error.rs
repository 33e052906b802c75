//! Errors of the dynamics crate.

use thiserror::Error;

/// Everything that can go wrong when building, training, evaluating or loading a model.
#[derive(Debug, Error)]
pub enum DynamicsError {
    /// A config value is impossible; names the field.
    #[error("invalid model config: `{field}`: {why}")]
    Config {
        /// The field, e.g. `kind.window` or `hidden[1]`.
        field: String,
        /// Why it is invalid.
        why: String,
    },
    /// Data of the wrong size or with non-finite values.
    #[error("invalid data: {0}")]
    Data(String),
    /// The dataset cannot provide what was asked (e.g. no rollout as long as the training window).
    #[error("dataset: {0}")]
    Dataset(String),
    /// The training loss became NaN or infinite. The tape's finding is the error's
    /// [`source`](std::error::Error::source) (not repeated in this message, so that a printer
    /// of the error chain shows it once).
    #[error("non-finite training loss at iteration {iteration}")]
    NonFiniteLoss {
        /// The iteration (0-based) that produced it.
        iteration: u64,
        /// What the tape found (the op that produced the first non-finite value).
        source: dynode_autodiff::AutodiffError,
    },
    /// A tensor or optimiser error.
    #[error(transparent)]
    Autodiff(#[from] dynode_autodiff::AutodiffError),
    /// The ODE solver failed (e.g. the learned field blew up).
    #[error(transparent)]
    Ode(#[from] dynode_ode::OdeError),
    /// An open-loop prediction became NaN or infinite.
    #[error(
        "the model's open-loop prediction diverged (non-finite value) at step {step}, element \
         {index}, after {iteration} training iterations"
    )]
    Diverged {
        /// The model's training iterations so far (which checkpoint diverged).
        iteration: u64,
        /// The rollout step (0-based).
        step: usize,
        /// The flat index in that step's `[batch, obs_dim]` output.
        index: usize,
    },
    /// The solver failed in an open-loop prediction (the learned field blew up).
    #[error(
        "the model's open-loop prediction failed at step {step}, after {iteration} training \
         iterations"
    )]
    RolloutFailed {
        /// The model's training iterations so far.
        iteration: u64,
        /// The rollout step (0-based).
        step: usize,
        /// What the solver found.
        source: dynode_ode::OdeError,
    },
    /// A checkpoint that does not fit this model.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// Training a model restored from a checkpoint made under another revision of the
    /// training rules ([`ModelConfig::training_rules`](crate::ModelConfig::training_rules)):
    /// training on would give a model of two rules. Predicting with it is allowed.
    #[error(
        "this model's checkpoint was trained under revision {recorded} of the training rules, \
         this build trains its config under revision {current}: training on would mix the two \
         (predicting with it is fine); train it with the build that made it, or anew"
    )]
    OtherTrainingRules {
        /// The revision the checkpoint records.
        recorded: u32,
        /// The revision this build gives the model's config.
        current: u32,
    },
    /// A checkpoint (or an exported model) whose values cannot be a model's: hand-edited or
    /// damaged. Nothing was restored. (The message includes what is wrong, so it is not also a
    /// `source`.)
    #[error("corrupt checkpoint: {0}")]
    CorruptCheckpoint(crate::checkpoint::CorruptCheckpoint),
}

impl From<crate::checkpoint::CorruptCheckpoint> for DynamicsError {
    fn from(e: crate::checkpoint::CorruptCheckpoint) -> Self {
        DynamicsError::CorruptCheckpoint(e)
    }
}

impl DynamicsError {
    /// This error with its config field placed under `parent`, for a caller that validates a
    /// model inside a larger config: `kind.window` within `models[1]` is
    /// `models[1].kind.window`. Other errors are returned unchanged.
    pub fn within(self, parent: &str) -> Self {
        match self {
            DynamicsError::Config { field, why } => DynamicsError::Config {
                field: field_path(parent, &field),
                why,
            },
            other => other,
        }
    }
}

/// A field path below `parent`: `a` and `b.c` give `a.b.c`, `a` and `[2]` give `a[2]`, and an
/// empty field gives `a` (the one joining rule of every config error's `within`).
pub fn field_path(parent: &str, field: &str) -> String {
    match (
        parent.is_empty(),
        field.is_empty() || field.starts_with('['),
    ) {
        (true, _) => field.to_string(),
        (false, true) => format!("{parent}{field}"),
        (false, false) => format!("{parent}.{field}"),
    }
}

/// Shorthand for results of this crate.
pub type Result<T, E = DynamicsError> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_paths_compose() {
        assert_eq!(
            field_path("models[1]", "kind.window"),
            "models[1].kind.window"
        );
        assert_eq!(field_path("hidden", "[2]"), "hidden[2]");
        assert_eq!(field_path("model", ""), "model");
        assert_eq!(field_path("", "batch_size"), "batch_size");
        let e = DynamicsError::Config {
            field: "hidden[0]".into(),
            why: "0".into(),
        };
        let nested = e.within("model").within("agents[3]");
        assert!(
            nested
                .to_string()
                .contains("`agents[3].model.hidden[0]`: 0"),
            "{nested}"
        );
        let data = DynamicsError::Data("x".into()).within("model");
        assert_eq!(data.to_string(), "invalid data: x");
    }
}
