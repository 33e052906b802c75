//! `dynode fit`'s config: a model trained on logged data ([`crate::logdata`]), as RON
//! (`dynode fit --config FILE`) or built from the command's flags; either becomes one model run's
//! [`RunSpec`] (its `config.ron`) once the data are read and validated.

use std::path::Path;

use dynode_dynamics::{ModelConfig, ModelKind};
use serde::{Deserialize, Serialize};

use super::{
    ConfigError, ConfigFile, EvalConfig, EvalWindows, OutputConfig, RunSpec, check_model,
    check_name,
};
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
    /// the held-out episodes (the logs are the sequences, so `seed` and `windows`, which
    /// choose the built-in tasks' sequences, are refused if set).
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
        // Settings that would be silently ignored are errors: they choose simulated sequences.
        if self.eval.seed != super::default_eval_seed() {
            let why = "logged data are evaluated on their held-out episodes, not on seeded \
                       simulated ones: remove `seed` from `eval`";
            return Err(ConfigError::invalid(path, "eval.seed", why));
        }
        if self.eval.windows != EvalWindows::FreshResets {
            let why = "logged data are evaluated on consecutive sequences of their held-out \
                       episodes; `windows` applies to the built-in tasks only: remove it";
            return Err(ConfigError::invalid(path, "eval.windows", why));
        }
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
            training_rules: model.training_rules(),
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

#[cfg(test)]
mod tests {
    use super::*;

    const FIT: &str = r#"(
        name: "pendulum",
        data: (path: "log.csv", state: ["x", "v"], action: ["u"], time: Some("t")),
        model: (kind: Nn),
        eval: (steps: 20),
    )"#;

    #[test]
    fn evaluation_settings_that_logged_data_ignore_are_errors() {
        let path = Path::new("fit.ron");
        let ok = FitConfig::from_ron(FIT, path).unwrap();
        assert_eq!(ok.eval.steps, 20);
        for (field, eval) in [
            ("eval.seed", "eval: (steps: 20, seed: 7),"),
            (
                "eval.windows",
                "eval: (steps: 20, windows: Offsets(episode_steps: 1000)),",
            ),
        ] {
            let text = FIT.replace("eval: (steps: 20),", eval);
            let e = FitConfig::from_ron(&text, path).unwrap_err().to_string();
            assert!(e.contains("fit.ron") && e.contains(field), "{e}");
        }
    }
}
