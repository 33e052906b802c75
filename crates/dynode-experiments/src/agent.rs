//! Agent runs: SAC, MVE-SAC and DyNODE-SAC (dynode-rl) on one task and seed, each in its own
//! directory, like the model runs of [`crate::run`] (and through the same [`crate::rundir`]:
//! lock, atomic files, cross-checks).
//!
//! An [`AgentConfig`] (RON: tasks x algorithms x seeds over one base [`RlConfig`]) expands to
//! [`AgentRunSpec`]s. A run directory `runs/<task>/<algorithm>/seed<seed>` holds
//! - `config.ron`: the [`AgentRunSpec`] actually used (a directory holding another run is
//!   refused),
//! - `metrics.csv`: `step,metric,value` on the env-step axis: every `episode/*`, `eval/*` and
//!   `model/*` value as recorded, and the `train/*` losses averaged over windows of
//!   `output.log_every` env steps,
//! - `checkpoint.json`: the trainer's full state ([`dynode_rl::Checkpoint`]) and the run's
//!   [`Stamp`] (spec hash, metrics rows covered and their digest), written every
//!   `output.checkpoint_every` env steps and at the end, atomically (metrics first),
//! - `recording.rrd`: every metric as a scalar on the `step` timeline (see [`crate::record`]),
//! - `summary.json`: the evaluations ([`AgentSummary`], with the spec hash), written last: a
//!   finished run is skipped when run again (after checking it is this run's).
//!
//! An interrupted run (even killed) resumes from its checkpoint bit for bit: the checkpoint
//! restores every network, optimiser, RNG stream, the replay buffer and the episode in
//! progress, and the metrics windows are aligned to `log_every` so that no partial window is
//! ever saved; metrics.csv must hold exactly the rows the checkpoint covers (later ones are
//! dropped).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dynode_rl::{Algorithm, EvalRecord, MetricsSink, RlConfig, Trainer};
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, ConfigFile, LibraryConfigError};
use crate::run::RunOptions;
use crate::rundir::{
    DirSpec, RunDir, SUMMARY_REMEDY, Stamp, check_summary, claim_dir, files, load_json, read_csv3,
    resume_metrics, save_json, write_atomic,
};

/// What an agent run writes besides its metrics and summary.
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
}

impl DirSpec for AgentRunSpec {
    fn experiment(&self) -> &str {
        &self.experiment
    }
    fn set_experiment(&mut self, name: &str) {
        self.experiment = name.to_string();
    }
}

impl AgentRunSpec {
    /// The run's directory relative to an output directory:
    /// `runs/<task>/<algorithm>/seed<seed>`.
    pub fn rel_dir(&self) -> PathBuf {
        PathBuf::from("runs")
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

/// Checks the output settings; errors name `path` and the field.
fn validate_output(o: &AgentOutputConfig, path: &Path) -> Result<(), ConfigError> {
    let bad = |field: &str, reason: String| ConfigError::Invalid {
        path: path.to_path_buf(),
        field: field.into(),
        reason,
    };
    if o.log_every == 0 {
        return Err(bad("output.log_every", "must be at least 1".into()));
    }
    if !o.checkpoint_every.is_multiple_of(o.log_every) {
        return Err(bad(
            "output.checkpoint_every",
            format!(
                "{}: must be a multiple of output.log_every ({}), so that checkpoints fall on \
                 metrics-window boundaries",
                o.checkpoint_every, o.log_every
            ),
        ));
    }
    Ok(())
}

impl ConfigFile for AgentConfig {
    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |field: String, reason: String| {
            Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                field,
                reason,
            })
        };
        if self.name.trim().is_empty() || self.name.contains(['/', '\\']) {
            return bad(
                "name".into(),
                format!("{:?}: must be a non-empty name without slashes", self.name),
            );
        }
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
        validate_output(&self.output, path)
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
                    out.push(AgentRunSpec {
                        experiment: self.name.clone(),
                        task: task.clone(),
                        rl,
                        output: self.output.clone(),
                    });
                }
            }
        }
        out
    }
}

/// Wall-clock timings of an agent run (not part of its reproducible results).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentTiming {
    /// Seconds of training, over all sessions of a resumed run.
    pub train_seconds: f64,
    /// Environment steps per second over the run.
    pub steps_per_second: f64,
}

/// What a finished agent run reports (`summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentSummary {
    /// Task.
    pub task: String,
    /// `sac`, `mve-sac` or `dynode-sac`.
    pub algorithm: String,
    /// Seed.
    pub seed: u64,
    /// Environment steps done.
    pub steps: u64,
    /// Finished training episodes.
    pub episodes: u64,
    /// Mean return of the last evaluation.
    pub final_eval_return: Option<f64>,
    /// Best mean evaluation return.
    pub best_eval_return: Option<f64>,
    /// Every evaluation (step and the episodes' returns).
    pub evals: Vec<EvalRecord>,
    /// Timings (differ between identical runs).
    pub timing: AgentTiming,
    /// [`RunDir::spec_hash`] of the run (empty in summaries of older versions).
    #[serde(default)]
    pub spec_hash: String,
}

/// One row of an agent run's `metrics.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentMetric {
    /// Environment step.
    pub step: u64,
    /// Metric name (`eval/return`, `train/critic_loss`, ...; see [`dynode_rl::metrics`]).
    pub name: String,
    /// Value.
    pub value: f64,
}

/// What `checkpoint.json` of an agent run holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentCheckpoint {
    /// The trainer's full state.
    pub trainer: dynode_rl::Checkpoint,
    /// Training seconds so far.
    pub train_seconds: f64,
    /// What the checkpoint covers (empty in checkpoints of older versions).
    #[serde(default)]
    pub stamp: Stamp,
}

/// How an agent run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum AgentOutcome {
    /// Trained (possibly resumed) and evaluated.
    Finished(Box<AgentSummary>),
    /// Already finished earlier: nothing was recomputed.
    Skipped(Box<AgentSummary>),
    /// Stopped by [`RunOptions::stop_after`] at this env step (checkpoint written).
    Stopped(u64),
}

/// Collects a run's metrics: everything as recorded, except `train/*` values, averaged over
/// windows of `log_every` env steps (emitted by [`MetricsRecorder::flush`]).
struct MetricsRecorder {
    rows: Vec<AgentMetric>,
    log_every: u64,
    /// Per `train/*` name: (window end step, sum, count).
    pending: BTreeMap<String, (u64, f64, u64)>,
}

impl MetricsRecorder {
    /// Emits the averages of the windows collected so far.
    fn flush(&mut self) {
        for (name, (step, sum, n)) in std::mem::take(&mut self.pending) {
            self.rows.push(AgentMetric {
                step,
                name,
                value: sum / n as f64,
            });
        }
    }
}

impl MetricsSink for MetricsRecorder {
    fn record(&mut self, step: u64, name: &str, value: f64) {
        if !name.starts_with("train/") {
            self.rows.push(AgentMetric {
                step,
                name: name.to_string(),
                value,
            });
            return;
        }
        let end = step.div_ceil(self.log_every) * self.log_every;
        if self.pending.get(name).is_some_and(|p| p.0 != end) {
            self.flush();
        }
        let p = self
            .pending
            .entry(name.to_string())
            .or_insert((end, 0.0, 0));
        p.1 += value;
        p.2 += 1;
    }
}

/// Parses an agent run's `metrics.csv`.
pub fn read_agent_metrics(path: &Path) -> Result<Vec<AgentMetric>> {
    read_csv3(path, |f| {
        Ok(AgentMetric {
            step: f[0].parse()?,
            name: f[1].to_string(),
            value: f[2].parse()?,
        })
    })
}

/// The canonical CSV of metrics rows (what `metrics.csv` holds; rows read back serialise to
/// the same text).
fn metrics_csv(rows: &[AgentMetric]) -> String {
    let mut s = String::from("step,metric,value\n");
    for r in rows {
        s.push_str(&format!("{},{},{}\n", r.step, r.name, r.value));
    }
    s
}

fn save(
    dir: &RunDir,
    spec_hash: &str,
    trainer: &Trainer,
    rows: &[AgentMetric],
    train_seconds: f64,
) -> Result<()> {
    // Metrics first: a checkpoint never refers to rows that are not on disk.
    let csv = metrics_csv(rows);
    write_atomic(&dir.file(files::METRICS), csv.as_bytes())?;
    let ck = AgentCheckpoint {
        trainer: trainer.checkpoint(),
        train_seconds,
        stamp: Stamp::new(spec_hash.to_string(), rows.len(), &csv),
    };
    save_json(&dir.file(files::CHECKPOINT), &ck, false)
}

/// Loads an agent run's `checkpoint.json`; a corrupt file is an error naming it, followed by
/// `remedy` (what to do about it, where the caller knows).
pub fn load_agent_checkpoint(path: &Path, remedy: &str) -> Result<AgentCheckpoint> {
    load_json(path, "a dynode agent checkpoint", remedy)
}

/// Reads an agent run's `summary.json`.
pub fn read_agent_summary(dir: &Path) -> Result<AgentSummary> {
    load_json(
        &dir.join(files::SUMMARY),
        "a dynode agent-run summary",
        SUMMARY_REMEDY,
    )
}

/// Checks that the summary `s`, read from `path`, is `spec`'s, whose run directory has the
/// identity `spec_hash`: by its spec hash, or for a summary of an older version by its task,
/// algorithm and seed.
pub fn check_agent_summary_of(
    spec: &AgentRunSpec,
    spec_hash: &str,
    s: &AgentSummary,
    path: &Path,
) -> Result<()> {
    let same =
        s.task == spec.task && s.algorithm == spec.rl.algorithm.name() && s.seed == spec.rl.seed;
    check_summary(path, &s.spec_hash, spec_hash, same)
}

/// Refuses a summary with a non-finite evaluation return: JSON would store it as `null`, which
/// reads back as no value (or fails), so the run's result would be lost or unreadable. Returns
/// are finite unless the policy itself produced NaN (a diverged agent, worth stopping on).
fn check_finite_returns(s: &AgentSummary) -> Result<()> {
    for (i, e) in s.evals.iter().enumerate() {
        if let Some((j, r)) = e.returns.iter().enumerate().find(|(_, r)| !r.is_finite()) {
            bail!(
                "summary field evals[{i}].returns[{j}] (env step {}) is {r}: the agent diverged; \
                 summary.json is not written",
                e.step
            );
        }
    }
    Ok(())
}

/// Executes (or resumes, or skips) one agent run in `dir`.
pub fn execute(spec: &AgentRunSpec, dir: &Path, opts: &RunOptions) -> Result<AgentOutcome> {
    let ctx = || format!("agent run {} in {}", spec.label(), dir.display());
    execute_inner(spec, dir, opts).with_context(ctx)
}

fn execute_inner(spec: &AgentRunSpec, dir: &Path, opts: &RunOptions) -> Result<AgentOutcome> {
    let dir = claim_dir(spec, dir)?;
    let hash = dir.spec_hash().to_string();
    let summary_path = dir.file(files::SUMMARY);
    if summary_path.exists() {
        let s = read_agent_summary(dir.path())?;
        check_agent_summary_of(spec, &hash, &s, &summary_path)?;
        return Ok(AgentOutcome::Skipped(Box::new(s)));
    }
    let env = crate::tasks::make(&spec.task)?;
    let ck_path = dir.file(files::CHECKPOINT);
    let log_every = spec.output.log_every.max(1);
    let (mut trainer, rows, mut train_seconds) = if ck_path.exists() {
        let ck = load_agent_checkpoint(&ck_path, "delete it to restart this run from scratch")?;
        if ck.trainer.config != spec.rl {
            bail!(
                "{} belongs to another run (its RL config differs from this directory's \
                 config.ron); put this run's checkpoint back, or delete it to restart this run \
                 from scratch",
                ck_path.display()
            );
        }
        ck.stamp.check_owner(&ck_path, &hash)?;
        let trainer = Trainer::from_checkpoint(&ck.trainer, env)
            .with_context(|| format!("restoring checkpoint {}", ck_path.display()))?;
        let step = trainer.step_count();
        let rows = resume_metrics(
            &dir,
            &ck.stamp,
            read_agent_metrics,
            |r| r.step <= step,
            metrics_csv,
        )?;
        (trainer, rows, ck.train_seconds)
    } else {
        (Trainer::new(spec.rl.clone(), env)?, Vec::new(), 0.0)
    };
    let mut sink = MetricsRecorder {
        rows,
        log_every,
        pending: BTreeMap::new(),
    };
    let total = spec.rl.total_steps;
    let ck_every = spec.output.checkpoint_every;
    let mut session = Instant::now();
    while trainer.step_count() < total {
        trainer.step_once(&mut sink)?;
        let s = trainer.step_count();
        if !s.is_multiple_of(log_every) {
            continue;
        }
        sink.flush();
        // Stops fall on window boundaries (so no partial window is ever saved).
        let stop = opts.stop_after.is_some_and(|x| s >= x) && s < total;
        if (ck_every > 0 && s.is_multiple_of(ck_every) && s < total) || stop {
            train_seconds += session.elapsed().as_secs_f64();
            session = Instant::now();
            save(&dir, &hash, &trainer, &sink.rows, train_seconds)?;
        }
        if stop {
            return Ok(AgentOutcome::Stopped(s));
        }
    }
    sink.flush();
    let run = trainer.train(&mut sink)?;
    sink.flush();
    train_seconds += session.elapsed().as_secs_f64();
    save(&dir, &hash, &trainer, &sink.rows, train_seconds)?;
    let summary = AgentSummary {
        task: spec.task.clone(),
        algorithm: spec.rl.algorithm.name().to_string(),
        seed: spec.rl.seed,
        steps: run.steps,
        episodes: run.episodes,
        final_eval_return: run.final_eval_return(),
        best_eval_return: run.evals.iter().map(EvalRecord::mean).reduce(f64::max),
        evals: run.evals,
        timing: AgentTiming {
            train_seconds,
            steps_per_second: run.steps as f64 / train_seconds.max(1e-9),
        },
        spec_hash: hash,
    };
    check_finite_returns(&summary)?;
    if spec.output.recording {
        crate::record::write_agent_recording(&dir.file(files::RECORDING), spec, &sink.rows)?;
    }
    save_json(&summary_path, &summary, true)?;
    Ok(AgentOutcome::Finished(Box::new(summary)))
}

/// Restores a finished (or checkpointed) agent run's trainer, e.g. to act with its policy.
pub fn load_trainer(dir: &Path) -> Result<Trainer> {
    let ck_path = dir.join(files::CHECKPOINT);
    let ck = load_agent_checkpoint(&ck_path, "")?;
    let env = crate::tasks::make(&ck.trainer.env_name)?;
    Trainer::from_checkpoint(&ck.trainer, env)
        .with_context(|| format!("restoring checkpoint {}", ck_path.display()))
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
        rl: (total_steps: 300, sac: (hidden: [16, 16])),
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
