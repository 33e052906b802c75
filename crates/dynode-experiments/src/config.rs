//! Experiment configs: RON files in `configs/`, parsed strictly (unknown fields and wrong types
//! are errors with the file, line and column) and validated (impossible values are errors that
//! name the field and the reason).
//!
//! A [`ModelAccuracyConfig`] describes the model-accuracy experiments of the paper (Table 1,
//! Figures 2 and 4): every combination of task x model x sample size x seed is one run, a
//! [`RunSpec`] (a model run's `config.ron`). Agent configs and their run specs are in
//! [`agent`]; Figure 3's config is [`crate::fig3::Fig3Config`].

pub mod agent;
pub mod fit;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use dynode_dynamics::ModelConfig;
use serde::{Deserialize, Serialize};

use crate::rundir::DirSpec;

/// A config that could not be read, parsed or validated. The message names the file, the
/// position or field, and the reason.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read (the OS error is the source: `{:#}` prints it once).
    #[error("{path}: cannot read config")]
    Io {
        /// The file.
        path: PathBuf,
        /// The IO error.
        source: std::io::Error,
    },
    /// RON syntax, an unknown field, a missing field or a wrong type.
    #[error("{path}:{line}:{col}: {}{reason}", field.as_ref().map(|f| format!("field `{f}`: ")).unwrap_or_default())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        col: usize,
        /// Where in the config the error is (`rl.total_steps`, `seeds[1]`); `None` at the top
        /// level (a syntax error before the first field, a missing top-level field).
        field: Option<String>,
        /// What ron reported.
        reason: String,
    },
    /// A value that parses but is impossible (H = 0, negative noise, unknown task, ...).
    #[error("{path}: field `{field}`: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The field, e.g. `models[1].kind.window` or `eval.steps`.
        field: String,
        /// Why it is invalid.
        reason: String,
    },
}

impl ConfigError {
    /// An impossible value of `field` in the file at `path`.
    pub fn invalid(path: &Path, field: impl Into<String>, reason: impl Into<String>) -> Self {
        ConfigError::Invalid {
            path: path.to_path_buf(),
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// A library's validation error (model or agent config) as an error of the file at
    /// `path`, keeping its field path; place it in the file's structure with
    /// [`ConfigError::within`].
    pub fn from_library(path: &Path, e: impl Into<LibraryConfigError>) -> Self {
        let LibraryConfigError { field, reason } = e.into();
        ConfigError::invalid(path, field, reason)
    }

    /// This error with its field placed under `parent` (`kind.window` within `models[1]` is
    /// `models[1].kind.window`); IO and parse errors are returned unchanged.
    pub fn within(self, parent: &str) -> Self {
        match self {
            ConfigError::Invalid {
                path,
                field,
                reason,
            } => ConfigError::Invalid {
                path,
                field: dynode_dynamics::field_path(parent, &field),
                reason,
            },
            other => other,
        }
    }
}

/// A validation error of a library's config: the field path (empty when the error is not
/// about one field) and the reason.
#[derive(Debug)]
pub struct LibraryConfigError {
    /// The field, relative to the library's config.
    pub field: String,
    /// Why it is invalid.
    pub reason: String,
}

impl From<dynode_dynamics::DynamicsError> for LibraryConfigError {
    fn from(e: dynode_dynamics::DynamicsError) -> Self {
        match e {
            dynode_dynamics::DynamicsError::Config { field, why } => {
                LibraryConfigError { field, reason: why }
            }
            other => LibraryConfigError {
                field: String::new(),
                reason: other.to_string(),
            },
        }
    }
}

impl From<dynode_rl::RlError> for LibraryConfigError {
    fn from(e: dynode_rl::RlError) -> Self {
        match e {
            dynode_rl::RlError::Config { field, why } => LibraryConfigError { field, reason: why },
            other => LibraryConfigError {
                field: String::new(),
                reason: other.to_string(),
            },
        }
    }
}

/// How training data is collected: a uniform random policy from fresh resets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// Longest rollout, in transitions (the data set is several rollouts of at most this many
    /// steps, cut at the sample budget).
    #[serde(default = "default_max_len")]
    pub max_len: usize,
}

fn default_max_len() -> usize {
    200
}

impl Default for DataConfig {
    fn default() -> Self {
        DataConfig {
            max_len: default_max_len(),
        }
    }
}

/// The evaluation protocol: held-out random-policy sequences from fresh resets, the same for all
/// models and training seeds of a task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Number of held-out sequences (paper: 10).
    #[serde(default = "default_sequences")]
    pub sequences: usize,
    /// Steps of each sequence, predicted open loop (paper: 200). Configs of earlier versions
    /// call it `horizon`.
    #[serde(default = "default_steps", alias = "horizon")]
    pub steps: usize,
    /// Seed of the held-out sequences (kept apart from the training seeds; combined with the
    /// task name so that every task has its own fixed set).
    #[serde(default = "default_eval_seed")]
    pub seed: u64,
    /// Where the sequences come from: the first `steps` of episodes from fresh resets
    /// (default), or windows at random offsets of longer held-out episodes.
    #[serde(default, skip_serializing_if = "EvalWindows::is_fresh_resets")]
    pub windows: EvalWindows,
}

/// Where held-out sequences come from (docs/reproduction.md discusses the choice).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum EvalWindows {
    /// Each sequence is the first `steps` steps of an episode from a fresh reset (ours: the
    /// paper says only "10 sequences of length 200 were collected").
    #[default]
    FreshResets,
    /// Each sequence is a window of `steps` steps at a uniformly random offset (seeded) of a
    /// held-out episode of `episode_steps` steps (the authors' environment wrapper runs
    /// 1000-step dm_control episodes), so it starts anywhere in an episode, not at a reset.
    Offsets {
        /// Length of each held-out episode (at least `steps`; an env whose episodes are
        /// shorter, like mountain car's 999 steps, gives episodes of its own length).
        episode_steps: usize,
    },
}

impl EvalWindows {
    fn is_fresh_resets(&self) -> bool {
        *self == EvalWindows::FreshResets
    }

    /// Steps of each held-out episode for sequences of `steps` steps.
    pub fn episode_steps(&self, steps: usize) -> usize {
        match *self {
            EvalWindows::FreshResets => steps,
            EvalWindows::Offsets { episode_steps } => episode_steps,
        }
    }
}

fn default_sequences() -> usize {
    10
}
fn default_steps() -> usize {
    200
}
fn default_eval_seed() -> u64 {
    1_000_003
}

impl EvalConfig {
    /// Checks the memory `sequences x steps` held-out steps need ([`dynode_dynamics::limits`]);
    /// the error names the field (`sequences` or `steps`, whichever is larger).
    pub fn check_sizes(&self) -> Result<(), (&'static str, String)> {
        use dynode_dynamics::limits::{TRANSITION_BYTES, check, product};
        let (n, h) = (self.sequences as u128, self.steps as u128);
        let field = if self.sequences > self.steps {
            "sequences"
        } else {
            "steps"
        };
        check(
            product(&[n, h, TRANSITION_BYTES]),
            "held-out data and predictions",
            || format!("{n} sequences x {h} steps"),
        )
        .map_err(|why| (field, why))
    }
}

/// Checks the memory a training set of `samples` transitions needs
/// ([`dynode_dynamics::limits`]).
pub fn check_samples(samples: usize) -> Result<(), String> {
    use dynode_dynamics::limits::{TRANSITION_BYTES, check, product};
    check(
        product(&[samples as u128, TRANSITION_BYTES]),
        "training data",
        || format!("{samples} transitions"),
    )
}

/// Checks an experiment's `name`: non-empty, no slashes, no control characters (it goes into
/// run directories' configs, reports and Slurm scripts).
pub fn validate_name(name: &str, path: &Path) -> Result<(), ConfigError> {
    check_name(name, path).map_err(|e| e.within("name"))
}

/// [`validate_name`]'s rule; the error's field is the value itself.
fn check_name(name: &str, path: &Path) -> Result<(), ConfigError> {
    if name.trim().is_empty() || name.contains(['/', '\\']) || name.chars().any(char::is_control) {
        return Err(ConfigError::invalid(
            path,
            "",
            format!(
                "{name:?}: must be a non-empty name without slashes or control characters \
                 (newlines, tabs, ...)"
            ),
        ));
    }
    Ok(())
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            sequences: default_sequences(),
            steps: default_steps(),
            seed: default_eval_seed(),
            windows: EvalWindows::FreshResets,
        }
    }
}

/// What each model run writes besides its metrics and summary.
///
/// Not the same type as the agent runs' [`agent::AgentOutputConfig`], though the fields have the
/// same names: here they count training iterations (a metrics row every `log_every`), there env
/// steps (`train/*` losses averaged over windows of `log_every`, checkpoints on window
/// boundaries), and the defaults differ accordingly (500 and 10 here, 5000 and 100 there).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// Write a checkpoint every this many iterations (0: only at the end).
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: u64,
    /// Append a metrics row every this many iterations (and at the last one).
    #[serde(default = "default_log_every")]
    pub log_every: u64,
    /// Write a Rerun recording (`recording.rrd`) per run.
    #[serde(default = "default_true")]
    pub recording: bool,
}

fn default_checkpoint_every() -> u64 {
    500
}
fn default_log_every() -> u64 {
    10
}
fn default_true() -> bool {
    true
}

impl OutputConfig {
    /// Checks the settings; fields relative to the output config.
    fn check(&self, path: &Path) -> Result<(), ConfigError> {
        if self.log_every == 0 {
            return Err(ConfigError::invalid(
                path,
                "log_every",
                "must be at least 1",
            ));
        }
        Ok(())
    }
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            checkpoint_every: default_checkpoint_every(),
            log_every: default_log_every(),
            recording: true,
        }
    }
}

/// A model-accuracy experiment (Table 1, Figures 2 and 4): every task x model x samples x seed
/// combination is one run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelAccuracyConfig {
    /// A name for the experiment (used in reports).
    pub name: String,
    /// Task names (see [`crate::tasks`]; the MuJoCo ones need the `mujoco` feature to run).
    pub tasks: Vec<String>,
    /// The models; their names (`nn`, `dynode-euler`, `dynode-rk4`, ...) must be distinct.
    pub models: Vec<ModelConfig>,
    /// Training-set sizes, in transitions.
    pub samples: Vec<usize>,
    /// Training seeds (data collection and model initialisation).
    pub seeds: Vec<u64>,
    /// Data collection.
    #[serde(default)]
    pub data: DataConfig,
    /// Evaluation protocol.
    #[serde(default)]
    pub eval: EvalConfig,
    /// Checkpoints, metrics and recording.
    #[serde(default)]
    pub output: OutputConfig,
}

/// Checks a config's `models` list: at least one, each valid with at least one iteration,
/// names distinct, and (with the `log_every` of their metrics) a metrics table that fits in
/// memory; errors name `path` and `models[i].field`.
pub fn validate_models(
    models: &[ModelConfig],
    log_every: Option<u64>,
    path: &Path,
) -> Result<(), ConfigError> {
    if models.is_empty() {
        return Err(ConfigError::invalid(
            path,
            "models",
            "need at least one model",
        ));
    }
    let mut names = BTreeSet::new();
    for (i, m) in models.iter().enumerate() {
        let within = |e: ConfigError| e.within(&format!("models[{i}]"));
        check_model(m, log_every, path).map_err(within)?;
        if !names.insert(m.name()) {
            let reason = format!(
                "a second `{}` model: model names must be distinct (they name the run \
                 directories); give the models that differ a `label`, e.g. \
                 `label: Some(\"{}-2\")`",
                m.name(),
                m.kind_name()
            );
            return Err(within(ConfigError::invalid(path, "", reason)));
        }
    }
    Ok(())
}

/// Checks one model: valid, at least one iteration, and (with the `log_every` of its metrics)
/// a metrics table that fits in memory; fields relative to the model.
fn check_model(m: &ModelConfig, log_every: Option<u64>, path: &Path) -> Result<(), ConfigError> {
    m.validate()
        .map_err(|e| ConfigError::from_library(path, e))?;
    if m.iterations == 0 {
        return Err(ConfigError::invalid(
            path,
            "iterations",
            "must be at least 1",
        ));
    }
    if let Some(log_every) = log_every {
        use dynode_dynamics::limits::{ROW_BYTES, check, product};
        let rows = u128::from(m.iterations / log_every.max(1)) + 1;
        check(product(&[rows, ROW_BYTES]), "metrics rows", || {
            format!(
                "{} iterations logged every {log_every} (output.log_every)",
                m.iterations
            )
        })
        .map_err(|why| ConfigError::invalid(path, "iterations", why))?;
    }
    Ok(())
}

/// A config read from a RON file: parsed (unknown fields and wrong types are errors with the
/// file, line and column), then validated (impossible values name the file and the field).
pub trait ConfigFile: serde::de::DeserializeOwned {
    /// Checks every value; errors name `path` and the field.
    fn validate(&self, path: &Path) -> Result<(), ConfigError>;

    /// Reads, parses and validates a config file.
    fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_ron(&text, path)
    }

    /// Parses and validates a RON text; `path` is only used in messages.
    fn from_ron(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let config: Self = parse_ron(text, path)?;
        config.validate(path)?;
        Ok(config)
    }
}

/// Parses a RON text of type `T` strictly; errors name `path`, the line and column, and the
/// field the error is in (tracked by `serde_path_to_error`: ron's own messages name the field only
/// for an unknown one).
pub fn parse_ron<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
) -> Result<T, ConfigError> {
    let parse_error = |e: ron::error::SpannedError, field: Option<String>| ConfigError::Parse {
        path: path.to_path_buf(),
        line: e.position.line,
        col: e.position.col,
        field,
        // ron writes names that are not Rust identifiers (`mve-sac`) as raw identifiers
        // (`r#mve-sac`), which is not what a config may contain.
        reason: match e.code {
            // An optional field's value must be written `Some(...)` (or `None`) in RON.
            ron::Error::ExpectedOption => "Expected option: write `Some(...)` or `None`".into(),
            code => code.to_string().replace("`r#", "`"),
        },
    };
    let options = ron::Options::default();
    let mut de = ron::Deserializer::from_str_with_options(text, &options)
        .map_err(|e| parse_error(e, None))?;
    let mut track = serde_path_to_error::Track::new();
    let value = T::deserialize(serde_path_to_error::Deserializer::new(&mut de, &mut track))
        .map_err(|e| {
            // An error between fields (a bad separator after a value that parsed) ends the
            // path in an unknown segment, `?`: the struct it is in is what can be named.
            let field = track.path().to_string().replace("r#", "");
            let field = field.trim_end_matches(".?");
            let field = (!matches!(field, "." | "?")).then(|| field.to_string());
            parse_error(de.span_error(e), field)
        })?;
    de.end().map_err(|e| parse_error(de.span_error(e), None))?;
    Ok(value)
}

/// Serialises a value as pretty RON (the form written into run directories).
pub fn to_ron<T: Serialize>(value: &T) -> String {
    let pretty = ron::ser::PrettyConfig::new()
        .depth_limit(6)
        .struct_names(false)
        .separate_tuple_members(false);
    let mut s = ron::ser::to_string_pretty(value, pretty).expect("config types serialise");
    s.push('\n');
    s
}

impl ConfigFile for ModelAccuracyConfig {
    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |field: &str, reason: &str| Err(ConfigError::invalid(path, field, reason));
        validate_name(&self.name, path)?;
        if self.tasks.is_empty() {
            return bad("tasks", "need at least one task");
        }
        let mut seen = BTreeSet::new();
        for (i, t) in self.tasks.iter().enumerate() {
            let name = check_task(t, path).map_err(|e| e.within(&format!("tasks[{i}]")))?;
            if !seen.insert(name) {
                return bad(&format!("tasks[{i}]"), &format!("{t:?} is listed twice"));
            }
        }
        self.output.check(path).map_err(|e| e.within("output"))?;
        validate_models(&self.models, Some(self.output.log_every), path)?;
        if self.samples.is_empty() {
            return bad("samples", "need at least one sample size");
        }
        let window = self.models.iter().map(|m| m.window()).max().unwrap_or(1);
        for (i, &n) in self.samples.iter().enumerate() {
            check_sample_size(n, window, path).map_err(|e| e.within(&format!("samples[{i}]")))?;
        }
        if BTreeSet::from_iter(&self.samples).len() != self.samples.len() {
            return bad("samples", "sample sizes must be distinct");
        }
        if self.seeds.is_empty() {
            return bad("seeds", "need at least one seed");
        }
        if BTreeSet::from_iter(&self.seeds).len() != self.seeds.len() {
            return bad("seeds", "seeds must be distinct");
        }
        self.data
            .check(window, path)
            .map_err(|e| e.within("data"))?;
        self.eval
            .check(&self.seeds, path)
            .map_err(|e| e.within("eval"))
    }
}

/// Checks a task name (the error's field is the value itself: place it with
/// [`ConfigError::within`]); returns its canonical name.
fn check_task(task: &str, path: &Path) -> Result<&'static str, ConfigError> {
    crate::tasks::canonical(task).map_err(|e| ConfigError::invalid(path, "", e.to_string()))
}

/// Checks a sample size: at least one training `window`, and data that fit in memory (the
/// error's field is the value itself).
fn check_sample_size(n: usize, window: usize, path: &Path) -> Result<(), ConfigError> {
    let bad = |reason: String| Err(ConfigError::invalid(path, "", reason));
    if n == 0 {
        return bad("must be at least 1".into());
    }
    if let Err(why) = check_samples(n) {
        return bad(why);
    }
    if n < window {
        return bad(format!(
            "{n} transitions cannot hold one training window of {window} steps"
        ));
    }
    Ok(())
}

impl DataConfig {
    /// Checks the rollout length against the longest training `window`; fields relative to
    /// the data config.
    fn check(&self, window: usize, path: &Path) -> Result<(), ConfigError> {
        if self.max_len < window {
            return Err(ConfigError::invalid(
                path,
                "max_len",
                format!(
                    "{}: rollouts must be at least as long as the longest training window \
                     ({window})",
                    self.max_len
                ),
            ));
        }
        Ok(())
    }
}

impl EvalConfig {
    /// Checks the protocol, and that its seed is none of the `training_seeds` (the held-out
    /// data stay apart); fields relative to the evaluation config.
    fn check(&self, training_seeds: &[u64], path: &Path) -> Result<(), ConfigError> {
        let bad = |field: &str, reason: String| Err(ConfigError::invalid(path, field, reason));
        if self.sequences == 0 {
            return bad("sequences", "must be at least 1".into());
        }
        if self.steps == 0 {
            return bad("steps", "must be at least 1 (paper: 200)".into());
        }
        if let Err((field, why)) = self.check_sizes() {
            return bad(field, why);
        }
        if let EvalWindows::Offsets { episode_steps } = self.windows {
            if episode_steps < self.steps {
                return bad(
                    "windows.episode_steps",
                    format!(
                        "{episode_steps}: held-out episodes must be at least as long as a \
                         sequence ({} steps)",
                        self.steps
                    ),
                );
            }
            let episodes = EvalConfig {
                steps: episode_steps,
                ..self.clone()
            };
            if let Err((_, why)) = episodes.check_sizes() {
                return bad("windows.episode_steps", why);
            }
        }
        if training_seeds.contains(&self.seed) {
            return bad(
                "seed",
                format!(
                    "{} is also a training seed: keep the held-out data apart",
                    self.seed
                ),
            );
        }
        Ok(())
    }
}

impl ModelAccuracyConfig {
    /// Every run of the experiment, in a fixed order (task, samples, model, seed).
    pub fn runs(&self) -> Vec<RunSpec> {
        let mut out = Vec::new();
        for task in &self.tasks {
            let task = crate::tasks::canonical(task)
                .map(str::to_string)
                .unwrap_or_else(|_| task.clone());
            for &samples in &self.samples {
                for model in &self.models {
                    for &seed in &self.seeds {
                        let mut model = model.clone();
                        model.seed = seed;
                        out.push(RunSpec {
                            training_rules: model.training_rules(),
                            experiment: self.name.clone(),
                            task: task.clone(),
                            model,
                            samples,
                            seed,
                            data: self.data.clone(),
                            eval: self.eval.clone(),
                            output: self.output.clone(),
                            logs: None,
                        });
                    }
                }
            }
        }
        out
    }
}

/// Everything that determines a model run's results (a run directory's `config.ron`): one run
/// of a [`ModelAccuracyConfig`] ([`ModelAccuracyConfig::runs`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    /// The experiment it belongs to.
    pub experiment: String,
    /// Canonical task name.
    pub task: String,
    /// The model (its `seed` is the run's seed).
    pub model: ModelConfig,
    /// Training transitions.
    pub samples: usize,
    /// Training seed (data collection and model).
    pub seed: u64,
    /// Data collection.
    pub data: DataConfig,
    /// Evaluation protocol.
    pub eval: EvalConfig,
    /// Checkpoints, metrics, recording.
    pub output: OutputConfig,
    /// Logged data (`dynode fit`) instead of the task's env: `task` then names the data set,
    /// `samples` counts its training transitions, and `data` is unused. Absent from the
    /// specs of the built-in tasks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub logs: Option<crate::logdata::LogRun>,
    /// The revision of the training rules the run is made under: its model's
    /// [`ModelConfig::training_rules`] (see [`TrainingRules`]).
    #[serde(
        default = "TrainingRules::first",
        skip_serializing_if = "TrainingRules::is_first"
    )]
    pub training_rules: u32,
}

/// How a run spec records the revision of the training rules its results are made under
/// ([`ModelConfig::training_rules`]), so that a run directory made by a build whose rules for
/// that run have changed since is refused rather than resumed (or skipped as finished) under
/// other rules. The field is written only above revision 1: the `config.ron` of a run that no
/// revision has changed (and its spec hash) stays what older builds wrote.
pub struct TrainingRules;

impl TrainingRules {
    /// Revision 1, which a `config.ron` without the field was written under.
    pub fn first() -> u32 {
        1
    }

    /// Whether `r` is revision 1 (the field is then left out).
    pub fn is_first(r: &u32) -> bool {
        *r == 1
    }

    /// Checks that the revision `spec` records is the one this build makes its run under
    /// ([`DirSpec::current_training_rules`]); errors name `path` and field `training_rules`.
    pub fn check(spec: &impl DirSpec, path: &Path) -> Result<(), ConfigError> {
        let (recorded, current) = (spec.training_rules(), spec.current_training_rules());
        if recorded == current {
            return Ok(());
        }
        Err(ConfigError::invalid(
            path,
            "training_rules",
            format!(
                "{recorded}: this run is made under revision {current} of the training rules by \
                 this build{}, whose results are not the recorded revision's: run it with \
                 the build that wrote it, or write `training_rules: {current}` to make it anew \
                 under this build's rules (in a new directory)",
                if recorded < current {
                    " (a learned reward head now trains on every step of a model window, not \
                     the first only)"
                } else {
                    ""
                }
            ),
        ))
    }
}

impl RunSpec {
    /// The run's directory relative to a sweep's output: `runs/<task>/<model>/n<samples>/seed<seed>`.
    pub fn rel_dir(&self) -> PathBuf {
        PathBuf::from(crate::rundir::files::RUNS)
            .join(&self.task)
            .join(self.model.name())
            .join(format!("n{}", self.samples))
            .join(format!("seed{}", self.seed))
    }

    /// A one-line label for logs.
    pub fn label(&self) -> String {
        format!(
            "{} {} n={} seed={}",
            self.task,
            self.model.name(),
            self.samples,
            self.seed
        )
    }

    /// Checks the spec by the rules of the experiment configs, value by value (the checks
    /// [`ModelAccuracyConfig`]'s validation applies to each of its values). Errors name `path`
    /// and the spec's field (`task`, `model.iterations`, `samples`, `eval.seed`, ...).
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        check_name(&self.experiment, path).map_err(|e| e.within("experiment"))?;
        TrainingRules::check(self, path)?;
        if let Some(logs) = &self.logs {
            check_name(&self.task, path).map_err(|e| e.within("task"))?;
            logs.source
                .check()
                .map_err(|(f, why)| ConfigError::invalid(path, format!("logs.source.{f}"), why))?;
            return fit::check_fit(&self.model, &self.eval, &self.output, path);
        }
        check_task(&self.task, path).map_err(|e| e.within("task"))?;
        self.output.check(path).map_err(|e| e.within("output"))?;
        check_model(&self.model, Some(self.output.log_every), path)
            .map_err(|e| e.within("model"))?;
        let window = self.model.window();
        check_sample_size(self.samples, window, path).map_err(|e| e.within("samples"))?;
        self.data
            .check(window, path)
            .map_err(|e| e.within("data"))?;
        self.eval
            .check(&[self.seed], path)
            .map_err(|e| e.within("eval"))
    }
}

/// The directory holding the shipped configs (`configs/` at the workspace root), as built.
pub fn configs_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"(
        name: "t",
        tasks: ["cartpole-swingup"],
        models: [(kind: Nn, iterations: 10)],
        samples: [200],
        seeds: [0],
    )"#;

    #[test]
    fn good_config_parses_with_defaults() {
        let c = ModelAccuracyConfig::from_ron(GOOD, Path::new("good.ron")).unwrap();
        assert_eq!(c.eval.steps, 200);
        assert_eq!(c.runs().len(), 1);
        let again = ModelAccuracyConfig::from_ron(&to_ron(&c), Path::new("x.ron")).unwrap();
        assert_eq!(again, c);
    }

    /// A run's spec is checked value by value with the experiment's rules, and its errors
    /// name the spec's own fields.
    #[test]
    fn run_spec_errors_name_the_spec_fields() {
        let c = ModelAccuracyConfig::from_ron(GOOD, Path::new("good.ron")).unwrap();
        let spec = c.runs().remove(0);
        spec.validate(Path::new("s.ron")).unwrap();
        let field = |f: &dyn Fn(&mut RunSpec)| {
            let mut s = spec.clone();
            f(&mut s);
            match s.validate(Path::new("s.ron")) {
                Err(ConfigError::Invalid { field, .. }) => field,
                other => panic!("{other:?}"),
            }
        };
        assert_eq!(field(&|s| s.samples = 0), "samples");
        assert_eq!(field(&|s| s.task = "pendulum".into()), "task");
        assert_eq!(field(&|s| s.model.hidden = vec![8, 0]), "model.hidden");
        assert_eq!(field(&|s| s.model.iterations = 0), "model.iterations");
        assert_eq!(field(&|s| s.eval.seed = s.seed), "eval.seed");
        assert_eq!(field(&|s| s.data.max_len = 0), "data.max_len");
        assert_eq!(field(&|s| s.output.log_every = 0), "output.log_every");
        assert_eq!(field(&|s| s.experiment = "a/b".into()), "experiment");
    }

    /// A run spec whose recorded training rules are not the ones this build gives its model
    /// (an older build's config.ron, run with `train-model --config`) is an error naming the
    /// field; a model without a reward head, or with one-step windows, is at revision 1.
    #[test]
    fn run_specs_record_their_training_rules() {
        let c = ModelAccuracyConfig::from_ron(GOOD, Path::new("good.ron")).unwrap();
        let mut spec = c.runs().remove(0);
        assert_eq!(spec.training_rules, 1);
        spec.model.reward_head = Some(Default::default());
        assert_eq!(
            spec.model.training_rules(),
            1,
            "the NN's windows are one step"
        );
        spec.model = ModelConfig::dynode_rk4();
        spec.model.reward_head = Some(Default::default());
        let e = spec.validate(Path::new("s.ron")).unwrap_err().to_string();
        assert!(
            e.starts_with("s.ron: field `training_rules`: 1: this run is made under revision 2"),
            "{e}"
        );
        spec.training_rules = spec.model.training_rules();
        let e = spec.validate(Path::new("s.ron"));
        assert!(
            !matches!(&e, Err(ConfigError::Invalid { field, .. }) if field == "training_rules"),
            "{e:?}"
        );
    }

    /// Configs (and run directories' config.ron) of earlier versions, which called the
    /// training window and the evaluation length `horizon`, read as the same config.
    #[test]
    fn old_field_names_still_read() {
        let new = GOOD.replace(
            "models: [(kind: Nn, iterations: 10)],",
            "models: [(kind: DyNode(solver: Rk4, window: 7, substeps: 1))],\n        \
             eval: (steps: 50),",
        );
        let old = new
            .replace("window: 7", "horizon: 7")
            .replace("steps: 50", "horizon: 50");
        let (new, old) = (
            ModelAccuracyConfig::from_ron(&new, Path::new("new.ron")).unwrap(),
            ModelAccuracyConfig::from_ron(&old, Path::new("old.ron")).unwrap(),
        );
        assert_eq!(new, old);
        assert_eq!((old.models[0].window(), old.eval.steps), (7, 50));
        assert!(to_ron(&old).contains("window: 7") && to_ron(&old).contains("steps: 50"));
    }

    /// A value of the wrong type names the field it is in, nested or in a list, beside the line
    /// and column (ron's own message names the field only when the field is unknown).
    #[test]
    fn parse_errors_name_the_field() {
        // The error of GOOD with `from` replaced by `to`: its field and its message.
        let err = |from: &str, to: &str| {
            let text = GOOD.replace(from, to);
            assert_ne!(text, GOOD, "{from} is in GOOD");
            match ModelAccuracyConfig::from_ron(&text, Path::new("p.ron")) {
                Err(e @ ConfigError::Parse { .. }) => {
                    let message = e.to_string();
                    let ConfigError::Parse { field, .. } = e else {
                        unreachable!()
                    };
                    (field, message)
                }
                other => panic!("{to}: not a parse error: {other:?}"),
            }
        };
        for (from, to, want) in [
            ("seeds: [0]", "seeds: [0, -1]", "seeds[1]"),
            (
                "iterations: 10",
                "iterations: \"10\"",
                "models[0].iterations",
            ),
            (
                "samples: [200],",
                "samples: [200], eval: (steps: \"200\"),",
                "eval.steps",
            ),
            // `1.5` for an integer: ron reads `1`, then fails on `.5` where a comma should
            // be, so the error is between fields of `eval`.
            (
                "samples: [200],",
                "samples: [200], eval: (steps: 1.5),",
                "eval",
            ),
            ("name: \"t\"", "name: 5", "name"),
        ] {
            assert_eq!(err(from, to).0.as_deref(), Some(want), "{to}");
        }
        // An optional field written without `Some(...)`: the error says how to write it.
        let (field, message) = err("iterations: 10", "iterations: 10, loss: Mse");
        assert_eq!(field.as_deref(), Some("models[0].loss"));
        assert!(message.contains("write `Some(...)` or `None`"), "{message}");
        // A typo is named by ron itself, and the path too.
        let (field, message) = err("seeds: [0],", "seeds: [0], sedes: [1],");
        assert_eq!(field.as_deref(), Some("sedes"));
        assert!(message.starts_with("p.ron:"), "{message}");
        // A file cut short: a parse error with its position.
        assert!(matches!(
            ModelAccuracyConfig::from_ron("(name: ", Path::new("p.ron")),
            Err(ConfigError::Parse { .. })
        ));
    }

    /// Offset windows parse, serialise only when chosen (older run directories keep their
    /// config text), and need episodes at least a sequence long.
    #[test]
    fn evaluation_windows_are_configurable() {
        let c = ModelAccuracyConfig::from_ron(GOOD, Path::new("a.ron")).unwrap();
        assert_eq!(c.eval.windows, EvalWindows::FreshResets);
        assert!(!to_ron(&c).contains("windows"));
        let offsets = GOOD.replace(
            "seeds: [0],",
            "seeds: [0], eval: (windows: Offsets(episode_steps: 1000)),",
        );
        let c = ModelAccuracyConfig::from_ron(&offsets, Path::new("b.ron")).unwrap();
        assert_eq!(
            c.eval.windows,
            EvalWindows::Offsets {
                episode_steps: 1000
            }
        );
        assert!(to_ron(&c).contains("Offsets"));
        let short = offsets.replace("1000", "100");
        let e = ModelAccuracyConfig::from_ron(&short, Path::new("c.ron"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("eval.windows.episode_steps"), "{e}");
    }

    /// An ablation over one kind's settings lives in one experiment once its models carry
    /// labels; without them the second model is refused, naming the remedy.
    #[test]
    fn models_of_one_kind_need_labels() {
        let two = |a: &str, b: &str| {
            GOOD.replace(
                "models: [(kind: Nn, iterations: 10)]",
                &format!(
                    "models: [(kind: DyNode(solver: Rk4, window: 7, substeps: 1){a}), \
                     (kind: DyNode(solver: Rk4, window: 14, substeps: 1){b})]"
                ),
            )
        };
        let e = ModelAccuracyConfig::from_ron(&two("", ""), Path::new("a.ron"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("field `models[1]`") && e.contains("`label`"),
            "{e}"
        );
        let c = ModelAccuracyConfig::from_ron(
            &two("", r#", label: Some("dynode-rk4-h14")"#),
            Path::new("b.ron"),
        )
        .unwrap();
        let dirs: Vec<_> = c.runs().iter().map(|r| r.rel_dir()).collect();
        assert_eq!(dirs.len(), 2);
        assert!(dirs[0].ends_with("dynode-rk4/n200/seed0"), "{dirs:?}");
        assert!(dirs[1].ends_with("dynode-rk4-h14/n200/seed0"), "{dirs:?}");
        let bad = two("", r#", label: Some("../x")"#);
        let e = ModelAccuracyConfig::from_ron(&bad, Path::new("c.ron"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("models[1].label"), "{e}");
    }

    #[test]
    fn errors_name_file_position_field() {
        let unknown = GOOD.replace("seeds: [0],", "seeds: [0],\n        colour: 3,");
        let e = ModelAccuracyConfig::from_ron(&unknown, Path::new("a.ron"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("a.ron:7:"), "{e}");
        assert!(e.contains("colour"), "{e}");
        let wrong = GOOD.replace("samples: [200]", "samples: [\"many\"]");
        let e = ModelAccuracyConfig::from_ron(&wrong, Path::new("b.ron"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("b.ron:5:"), "{e}");
        let task = GOOD.replace("cartpole-swingup", "pendulum");
        let e = ModelAccuracyConfig::from_ron(&task, Path::new("c.ron"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.ron: field `tasks[0]`") && e.contains("pendulum"),
            "{e}"
        );
        let h0 = GOOD.replace(
            "(kind: Nn, iterations: 10)",
            "(kind: DyNode(solver: Euler, window: 0, substeps: 1))",
        );
        let e = ModelAccuracyConfig::from_ron(&h0, Path::new("d.ron"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("models[0].kind.window"), "{e}");
        let noise = GOOD.replace("iterations: 10", "iterations: 10, state_noise_std: -0.5");
        let e = ModelAccuracyConfig::from_ron(&noise, Path::new("e.ron"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("models[0].state_noise_std"), "{e}");
        let eval = GOOD.replace("seeds: [0],", "seeds: [0], eval: (steps: 0),");
        let e = ModelAccuracyConfig::from_ron(&eval, Path::new("f.ron"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("eval.steps"), "{e}");
    }
}
