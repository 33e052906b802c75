//! `dynode fit`'s config: a model trained on logged data ([`crate::logdata`]), as RON
//! (`dynode fit --config FILE`) or built from the command's flags; either becomes one model run's
//! [`RunSpec`] (its `config.ron`) once the data are read and validated.

use std::path::Path;

use dynode_dynamics::{ModelConfig, ModelKind};
use serde::{Deserialize, Serialize};

use super::{ConfigError, ConfigFile, EvalConfig, OutputConfig, RunSpec, check_model, check_name};
use crate::logdata::{FitData, LogRun, LogSource};

/// A model fitted to logged data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitConfig {
    /// The data set's name: the run's "task" in its summary, reports and recording.
    pub name: String,
    /// Where the data are and how to read them.
    pub data: LogSource,
    /// The model (`nn`, `dynode-euler`, `dynode-rk4` presets, or any [`ModelConfig`]). On data
    /// with a time column the NN always gets `dt` as an input
    /// ([`ModelConfig::time_input`]), so that it is compared with DyNODE fairly.
    pub model: ModelConfig,
    /// Seed of the model's initialisation and batches.
    #[serde(default)]
    pub seed: u64,
    /// The held-out evaluation: up to `sequences` consecutive sequences of `steps` steps from
    /// the held-out episodes (`seed` and `windows` are unused: the logs are the sequences).
    #[serde(default = "default_eval")]
    pub eval: EvalConfig,
    /// Checkpoints, metrics and recording.
    #[serde(default)]
    pub output: OutputConfig,
}

/// The evaluation of logged data by default: 10 sequences of 50 steps.
pub fn default_eval() -> EvalConfig {
    EvalConfig {
        steps: 50,
        ..EvalConfig::default()
    }
}

impl ConfigFile for FitConfig {
    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        check_name(&self.name, path).map_err(|e| e.within("name"))?;
        self.data
            .check()
            .map_err(|(f, why)| ConfigError::invalid(path, format!("data.{f}"), why))?;
        check_fit(&self.model, &self.eval, &self.output, path)
    }
}

/// The checks of a fit's model, evaluation and output settings (of a [`FitConfig`] and of the
/// [`RunSpec`] it becomes); fields relative to either.
pub(super) fn check_fit(
    model: &ModelConfig,
    eval: &EvalConfig,
    output: &OutputConfig,
    path: &Path,
) -> Result<(), ConfigError> {
    output.check(path).map_err(|e| e.within("output"))?;
    check_model(model, Some(output.log_every), path).map_err(|e| e.within("model"))?;
    if eval.sequences == 0 || eval.steps == 0 {
        let why = "sequences and steps must be at least 1";
        return Err(ConfigError::invalid(path, "eval", why));
    }
    eval.check_sizes()
        .map_err(|(f, why)| ConfigError::invalid(path, format!("eval.{f}"), why))
}

impl FitConfig {
    /// Reads and validates the data (errors name the file, row and column) and returns the
    /// run's spec with them. `path` names the config in messages.
    pub fn spec(&self, path: &Path) -> anyhow::Result<(RunSpec, FitData)> {
        self.validate(path)?;
        let mut model = self.model.clone();
        model.seed = self.seed;
        if model.kind == ModelKind::Nn && self.data.time.is_some() {
            model.time_input = true;
        }
        let (logs, data) = LogRun::read(
            self.data.clone(),
            model.window(),
            self.eval.steps,
            self.eval.sequences,
        )?;
        let spec = RunSpec {
            experiment: "fit".into(),
            task: self.name.clone(),
            model,
            samples: data.train.transitions(),
            seed: self.seed,
            data: super::DataConfig::default(),
            eval: self.eval.clone(),
            output: self.output.clone(),
            logs: Some(logs),
        };
        spec.validate(path)?;
        Ok((spec, data))
    }
}
