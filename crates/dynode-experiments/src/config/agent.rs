//! Agent configs: an [`AgentConfig`] (RON: tasks x algorithms x seeds over one base
//! [`RlConfig`], `dynode train-agent`, Figure 8) expands to [`AgentRunSpec`]s, each one agent
//! run's `config.ron` (run by [`crate::agent`]).

use std::path::{Path, PathBuf};

use dynode_rl::{Algorithm, RlConfig};
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, ConfigFile, LibraryConfigError, TrainingRules};

/// What an agent run writes besides its metrics and summary.
///
/// Not the model runs' [`crate::config::OutputConfig`]: the same field names, but counted in
/// env steps, with `train/*` losses averaged over windows of `log_every` and checkpoints on
/// window boundaries (hence the multiple-of rule), and other defaults (5000 and 100).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentOutputConfig {
    /// Write a checkpoint every this many env steps (0: only at the end); a multiple of
    /// `log_every`.
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: u64,
    /// Average the `train/*` losses over windows of this many env steps.
    #[serde(default = "default_log_every")]
    pub log_every: u64,
    /// Write a Rerun recording (`recording.rrd`) per run.
    #[serde(default = "default_true")]
    pub recording: bool,
}

fn default_checkpoint_every() -> u64 {
    5000
}
fn default_log_every() -> u64 {
    100
}
fn default_true() -> bool {
    true
}

impl Default for AgentOutputConfig {
    fn default() -> Self {
        AgentOutputConfig {
            checkpoint_every: default_checkpoint_every(),
            log_every: default_log_every(),
            recording: true,
        }
    }
}

/// An RL experiment (`dynode train-agent`, Figure 8): every task x algorithm x seed is one run
/// of the base `rl` config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// A name for the experiment.
    pub name: String,
    /// Task names (see [`crate::tasks`]).
    pub tasks: Vec<String>,
    /// `sac`, `mve-sac`, `dynode-sac`.
    pub algorithms: Vec<String>,
    /// Seeds (each run's `rl.seed`).
    pub seeds: Vec<u64>,
    /// Every other setting ([`RlConfig`]; leave out `algorithm` and `seed`, they come from
    /// `algorithms` and `seeds`).
    #[serde(default)]
    pub rl: RlConfig,
    /// Checkpoints, metrics and recording.
    #[serde(default)]
    pub output: AgentOutputConfig,
}

/// Everything that determines an agent run's results (a run directory's `config.ron`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentRunSpec {
    /// The experiment it belongs to.
    pub experiment: String,
    /// Canonical task name.
    pub task: String,
    /// The full RL config (algorithm and seed set).
    pub rl: RlConfig,
    /// Checkpoints, metrics, recording.
    pub output: AgentOutputConfig,
    /// The revision of the training rules the run is made under: its model's
    /// [`ModelConfig::training_rules`](dynode_dynamics::ModelConfig::training_rules), 1 for
    /// SAC (see [`TrainingRules`]).
    #[serde(
        default = "TrainingRules::first",
        skip_serializing_if = "TrainingRules::is_first"
    )]
    pub training_rules: u32,
}

impl AgentRunSpec {
    /// The run of `rl` on `task`, under this build's training rules. A learned reward head
    /// that cannot reach the task's rewards ([`crate::tasks::reward_range`]; mountain car's
    /// goal reward of 100 against the preset tanh head's `[-1, 1]`) gets the
    /// `mve.reward_scale` that covers them, when the config sets none: written in the run's
    /// config.ron (so its spec is not the capped head's run of older builds).
    pub fn new(experiment: &str, task: &str, mut rl: RlConfig, output: AgentOutputConfig) -> Self {
        if rl.mve.reward_scale.is_none() {
            rl.mve.reward_scale = rl.covering_reward_scale(crate::tasks::reward_range(task));
        }
        let training_rules = Self::rules_of(&rl);
        AgentRunSpec {
            experiment: experiment.to_string(),
            task: task.to_string(),
            rl,
            output,
            training_rules,
        }
    }

    /// The revision of the training rules this build makes a run of `rl` under.
    pub fn rules_of(rl: &RlConfig) -> u32 {
        rl.model_config()
            .map_or(TrainingRules::first(), |m| m.training_rules())
    }

    /// The run's directory relative to an output directory:
    /// `runs/<task>/<algorithm>/seed<seed>`.
    pub fn rel_dir(&self) -> PathBuf {
        PathBuf::from(crate::rundir::files::RUNS)
            .join(&self.task)
            .join(self.rl.algorithm.name())
            .join(format!("seed{}", self.rl.seed))
    }

    /// A one-line label for logs.
    pub fn label(&self) -> String {
        format!(
            "{} {} seed={} ({} steps)",
            self.task,
            self.rl.algorithm.name(),
            self.rl.seed,
            self.rl.total_steps
        )
    }
}

impl AgentOutputConfig {
    /// Checks the settings; fields relative to the output config.
    pub(crate) fn check(&self, path: &Path) -> Result<(), ConfigError> {
        if self.log_every == 0 {
            return Err(ConfigError::invalid(
                path,
                "log_every",
                "must be at least 1",
            ));
        }
        if !self.checkpoint_every.is_multiple_of(self.log_every) {
            return Err(ConfigError::invalid(
                path,
                "checkpoint_every",
                format!(
                    "{}: must be a multiple of log_every ({}), so that checkpoints fall on \
                     metrics-window boundaries",
                    self.checkpoint_every, self.log_every
                ),
            ));
        }
        Ok(())
    }
}

impl ConfigFile for AgentConfig {
    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |field: String, reason: String| Err(ConfigError::invalid(path, field, reason));
        crate::config::validate_name(&self.name, path)?;
        if self.tasks.is_empty() {
            return bad("tasks".into(), "need at least one task".into());
        }
        let mut seen = std::collections::BTreeSet::new();
        for (i, t) in self.tasks.iter().enumerate() {
            match crate::tasks::canonical(t) {
                Ok(name) if !seen.insert(name) => {
                    return bad(format!("tasks[{i}]"), format!("{t:?} is listed twice"));
                }
                Ok(_) => {}
                Err(e) => return bad(format!("tasks[{i}]"), e.to_string()),
            }
        }
        if self.algorithms.is_empty() {
            return bad("algorithms".into(), "need at least one algorithm".into());
        }
        let mut algos = std::collections::BTreeSet::new();
        for (i, a) in self.algorithms.iter().enumerate() {
            match Algorithm::parse(a) {
                Ok(a) if !algos.insert(a.name()) => {
                    return bad(
                        format!("algorithms[{i}]"),
                        format!("{} is listed twice", a.name()),
                    );
                }
                Ok(_) => {}
                Err(e) => {
                    let reason = LibraryConfigError::from(e).reason;
                    return bad(format!("algorithms[{i}]"), reason);
                }
            }
        }
        if self.seeds.is_empty() {
            return bad("seeds".into(), "need at least one seed".into());
        }
        if std::collections::BTreeSet::from_iter(&self.seeds).len() != self.seeds.len() {
            return bad("seeds".into(), "seeds must be distinct".into());
        }
        if self.rl.algorithm != Algorithm::Sac {
            return bad(
                "rl.algorithm".into(),
                "set by `algorithms`: leave it out of `rl`".into(),
            );
        }
        if self.rl.seed != 0 {
            return bad(
                "rl.seed".into(),
                "set by `seeds`: leave it out of `rl`".into(),
            );
        }
        if self.rl.total_steps == 0 {
            return bad("rl.total_steps".into(), "must be at least 1".into());
        }
        for spec in self.runs() {
            if let Err(e) = spec.rl.validate() {
                let LibraryConfigError { field, reason } = e.into();
                let reason = format!("({}) {reason}", spec.rl.algorithm.name());
                return Err(ConfigError::invalid(path, field, reason).within("rl"));
            }
        }
        self.output.check(path).map_err(|e| e.within("output"))
    }
}

impl AgentConfig {
    /// Every run, in a fixed order (task, algorithm, seed).
    pub fn runs(&self) -> Vec<AgentRunSpec> {
        let mut out = Vec::new();
        for task in &self.tasks {
            let task = crate::tasks::canonical(task)
                .map(str::to_string)
                .unwrap_or_else(|_| task.clone());
            for algo in &self.algorithms {
                let Ok(algorithm) = Algorithm::parse(algo) else {
                    continue;
                };
                for &seed in &self.seeds {
                    let mut rl = self.rl.clone();
                    rl.algorithm = algorithm;
                    rl.seed = seed;
                    out.push(AgentRunSpec::new(
                        &self.name,
                        &task,
                        rl,
                        self.output.clone(),
                    ));
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{parse_ron, to_ron};

    const GOOD: &str = r#"(
        name: "t",
        tasks: ["mountaincar-continuous"],
        algorithms: ["sac", "dynode-sac"],
        seeds: [0, 1],
        rl: (total_steps: 300, learning_starts: 100, mve: (start_step: 200), sac: (hidden: [16, 16])),
    )"#;

    #[test]
    fn config_expands_and_round_trips() {
        let c = AgentConfig::from_ron(GOOD, Path::new("a.ron")).unwrap();
        let runs = c.runs();
        assert_eq!(runs.len(), 4);
        assert_eq!(runs[2].rl.algorithm, Algorithm::DynodeSac);
        assert_eq!(runs[3].rl.seed, 1);
        assert_eq!(
            runs[3].rel_dir(),
            PathBuf::from("runs/mountaincar-continuous/dynode-sac/seed1")
        );
        let text = to_ron(&runs[3]);
        let back: AgentRunSpec = parse_ron(&text, Path::new("x.ron")).unwrap();
        assert_eq!(back, runs[3]);
    }

    /// On mountain car the learned reward head is scaled to reach the goal reward of 100, in
    /// the spec; a dm_control task's specs (and their hashes) are what they were, and a scale
    /// the config sets is kept.
    #[test]
    fn a_learned_reward_is_scaled_to_the_tasks_rewards() {
        let text = GOOD.replace(
            r#"tasks: ["mountaincar-continuous"]"#,
            r#"tasks: ["mountaincar-continuous", "cartpole-swingup"]"#,
        );
        let runs = AgentConfig::from_ron(&text, Path::new("a.ron"))
            .unwrap()
            .runs();
        let scale = |task: &str, algorithm| {
            let r = runs
                .iter()
                .find(|r| r.task == task && r.rl.algorithm == algorithm)
                .unwrap();
            (r.rl.mve.reward_scale, to_ron(r).contains("reward_scale"))
        };
        assert_eq!(
            scale("mountaincar-continuous", Algorithm::DynodeSac),
            (Some(100.0), true)
        );
        assert_eq!(
            scale("mountaincar-continuous", Algorithm::Sac),
            (None, false)
        );
        assert_eq!(
            scale("cartpole-swingup", Algorithm::DynodeSac),
            (None, false)
        );
        let set = text.replace(
            "mve: (start_step: 200)",
            "mve: (start_step: 200, reward_scale: Some(150.0))",
        );
        let runs = AgentConfig::from_ron(&set, Path::new("a.ron"))
            .unwrap()
            .runs();
        assert!(
            runs.iter()
                .filter(|r| r.rl.algorithm == Algorithm::DynodeSac)
                .all(|r| r.rl.mve.reward_scale == Some(150.0))
        );
    }

    #[test]
    fn errors_name_file_and_field() {
        let cases = [
            ("\"dynode-sac\"", "\"ppo\"", "algorithms[1]"),
            ("total_steps: 300", "total_steps: 300, seed: 4", "rl.seed"),
            (
                "hidden: [16, 16]",
                "hidden: [16, 16], tau: 2.0",
                "rl.sac.tau",
            ),
            (
                "seeds: [0, 1],",
                "seeds: [0, 1], output: (log_every: 7),",
                "output.checkpoint_every",
            ),
        ];
        for (from, to, field) in cases {
            let e = AgentConfig::from_ron(&GOOD.replace(from, to), Path::new("b.ron"))
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("b.ron: field `") && e.contains(field), "{e}");
        }
        let e = AgentConfig::from_ron(&GOOD.replace("seeds", "sedes"), Path::new("c.ron"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("c.ron:5:"), "{e}");
    }
}
