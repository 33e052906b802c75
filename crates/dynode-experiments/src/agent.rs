//! Agent runs: SAC, MVE-SAC and DyNODE-SAC (dynode-rl) on one task and seed, each in its own
//! directory, like the model runs of [`crate::run`] (and through the same [`crate::rundir`]:
//! lock, atomic files, cross-checks).
//!
//! An [`AgentConfig`](crate::config::agent::AgentConfig) expands to [`AgentRunSpec`]s. A run
//! directory `runs/<task>/<algorithm>/seed<seed>` holds
//! - `config.ron`: the [`AgentRunSpec`] actually used (a directory holding another run is
//!   refused),
//! - `metrics.csv`: `step,metric,value` on the env-step axis: every `episode/*`, `eval/*` and
//!   `model/*` value as recorded, and the `train/*` losses averaged over windows of
//!   `output.log_every` env steps,
//! - `checkpoint.json`: the trainer's state ([`dynode_rl::Checkpoint`]: config, counters, RNG
//!   streams, the episode in progress, evaluations) and the run's [`Stamp`] (spec hash, metrics
//!   rows covered and their digest), with the networks' parameters and Adam's moments (SAC's
//!   and the model's) in `checkpoint.<sha>.safetensors` and the replay buffer in
//!   `replay.<sha>.npz` (each recorded with its size and SHA-256), written every
//!   `output.checkpoint_every` env steps and at the end, atomically (metrics first),
//! - `recording.rrd`: every metric as a scalar on the `step` timeline (see [`crate::record`]),
//! - `summary.json`: the evaluations ([`AgentSummary`], `"kind": "agent"`, with the spec
//!   hash), written last: a finished run is skipped when run again (after checking it is this
//!   run's).
//!
//! An interrupted run (even killed) resumes from its checkpoint bit for bit: the checkpoint
//! restores every network, optimiser, RNG stream, the replay buffer and the episode in
//! progress, and the metrics windows are aligned to `log_every` so that no partial window is
//! ever saved; metrics.csv must hold exactly the rows the checkpoint covers (later ones are
//! dropped).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dynode_autodiff::Arrays;
use dynode_rl::{EvalRecord, MetricsSink, REPLAY_ARRAYS, Trainer};
use serde::{Deserialize, Serialize};

use crate::arrayfile::{ArrayFile, ArrayFormat};
use crate::config::agent::AgentRunSpec;
use crate::provenance::{self, Stretch};
use crate::results::{AgentMetric, AgentSummary, AgentTiming};
use crate::run::RunOptions;
use crate::rundir::{
    CheckpointFile, DirSpec, RunDir, Stamp, claim_dir, files, label_mismatch, load_checkpoint,
    mismatches,
};

impl DirSpec for AgentRunSpec {
    type Summary = AgentSummary;
    type Checkpoint = AgentCheckpoint;
    type Metric = AgentMetric;
    fn experiment(&self) -> &str {
        &self.experiment
    }
    fn set_experiment(&mut self, name: &str) {
        self.experiment = name.to_string();
    }
    fn training_rules(&self) -> u32 {
        self.training_rules
    }
    fn current_training_rules(&self) -> u32 {
        Self::rules_of(&self.rl)
    }
    fn summary_mismatch(&self, s: &AgentSummary) -> Option<String> {
        mismatches([
            label_mismatch("task", s.task.as_str(), "task", &self.task),
            label_mismatch(
                "algorithm",
                s.algorithm.as_str(),
                "rl.algorithm",
                self.rl.algorithm.name(),
            ),
            label_mismatch("seed", s.seed, "rl.seed", self.rl.seed),
            // A finished run has taken exactly its env steps.
            label_mismatch("steps", s.steps, "rl.total_steps", self.rl.total_steps),
        ])
    }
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
    /// The array files holding the networks, optimisers and replay buffer (none in
    /// checkpoints of older versions, which hold them inline).
    #[serde(default)]
    pub files: Vec<ArrayFile>,
    /// The machines and versions that computed its env steps ([`crate::provenance`]; empty in
    /// checkpoints of older versions).
    #[serde(default)]
    pub computed_on: Vec<Stretch>,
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

impl CheckpointFile for AgentCheckpoint {
    const WHAT: &'static str = "a dynode agent checkpoint";
    /// The replay buffer's arrays go to the npz file, the networks' to the safetensors file.
    fn take_arrays(&mut self) -> Result<Vec<(&'static str, ArrayFormat, Arrays)>> {
        let (mut weights, mut replay) = (Vec::new(), Vec::new());
        let replay_prefix = format!("{REPLAY_ARRAYS}.");
        for a in self.trainer.take_arrays()?.into_vec() {
            if a.name.starts_with(&replay_prefix) {
                replay.push(a);
            } else {
                weights.push(a);
            }
        }
        Ok(vec![
            (
                files::WEIGHTS_STEM,
                ArrayFormat::Safetensors,
                Arrays::from_vec(weights)?,
            ),
            (
                files::REPLAY_STEM,
                ArrayFormat::Npz,
                Arrays::from_vec(replay)?,
            ),
        ])
    }
    fn put_arrays(&mut self, arrays: Arrays) -> Result<()> {
        Ok(self.trainer.put_arrays(arrays)?)
    }
    fn array_files(&self) -> &[ArrayFile] {
        &self.files
    }
    fn set_array_files(&mut self, files: Vec<ArrayFile>) {
        self.files = files;
    }
    /// The trainer's values ([`dynode_rl::Checkpoint::validate`]), and its env step within
    /// the run's (a run takes exactly `rl.total_steps`: beyond them it would be finalised as
    /// if it had taken them).
    fn validate(&self) -> Result<()> {
        self.trainer.validate()?;
        let (step, total) = (self.trainer.step, self.trainer.config.total_steps);
        if step > total {
            bail!("its step is {step}, beyond the run's {total} env steps (rl.total_steps)");
        }
        Ok(())
    }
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

/// Writes the metrics, then the checkpoint of `trainer`.
fn save(
    dir: &RunDir<AgentRunSpec>,
    trainer: &Trainer,
    rows: &[AgentMetric],
    train_seconds: f64,
    computed_on: Vec<Stretch>,
) -> Result<()> {
    dir.save_checkpoint(rows, |stamp| AgentCheckpoint {
        trainer: trainer.checkpoint(),
        train_seconds,
        stamp,
        files: Vec::new(),
        computed_on,
    })
}

/// Refuses a summary with a non-finite evaluation return: JSON would store it as `null`, which
/// reads back as no value (or fails), so the run's result would be lost or unreadable. Returns
/// are finite unless the policy itself produced NaN (a diverged agent, worth stopping on).
fn check_finite_returns(s: &AgentSummary) -> Result<()> {
    if let Some((i, j, e)) = first_non_finite_return(&s.evals) {
        bail!(
            "summary field evals[{i}].returns[{j}] (env step {}) is {}: the agent diverged; \
             summary.json is not written",
            e.step,
            e.returns[j]
        );
    }
    Ok(())
}

/// The first evaluation return that is not finite: `(evaluation, episode, evaluation)`.
fn first_non_finite_return(evals: &[EvalRecord]) -> Option<(usize, usize, &EvalRecord)> {
    evals.iter().enumerate().find_map(|(i, e)| {
        let j = e.returns.iter().position(|r| !r.is_finite())?;
        Some((i, j, e))
    })
}

/// Checks that the checkpoint `ck` at `ck_path` is this run's: `spec`'s RL config and (if
/// stamped) the run directory's identity `spec_hash`.
fn check_owner(
    spec: &AgentRunSpec,
    spec_hash: &str,
    ck: &AgentCheckpoint,
    ck_path: &Path,
) -> Result<()> {
    if ck.trainer.config != spec.rl {
        bail!(
            "{} belongs to another run (its RL config differs from this directory's \
             config.ron: {}, the checkpoint's vs config.ron's); put this run's checkpoint \
             back, or delete it to restart this run from scratch",
            ck_path.display(),
            crate::rundir::differing_settings(&ck.trainer.config, &spec.rl)
        );
    }
    ck.stamp.check_owner(ck_path, spec_hash)
}

/// Executes (or resumes, or skips) one agent run in `dir`.
pub fn execute(spec: &AgentRunSpec, dir: &Path, opts: &RunOptions) -> Result<AgentOutcome> {
    let ctx = || format!("agent run {} in {}", spec.label(), dir.display());
    execute_inner(spec, dir, opts).with_context(ctx)
}

fn execute_inner(spec: &AgentRunSpec, dir: &Path, opts: &RunOptions) -> Result<AgentOutcome> {
    let dir = claim_dir(spec, dir)?;
    if let Some(s) = dir.finished(spec)? {
        return Ok(AgentOutcome::Skipped(Box::new(s)));
    }
    let env = crate::tasks::make(&spec.task)?;
    let ck_path = dir.file(files::CHECKPOINT);
    let log_every = spec.output.log_every.max(1);
    let check = |ck: &AgentCheckpoint| check_owner(spec, dir.spec_hash(), ck, &ck_path);
    let (mut trainer, rows, mut train_seconds, earlier) = if let Some(ck) = dir.checkpoint(check)? {
        let trainer = Trainer::from_checkpoint(&ck.trainer, env)
            .with_context(|| format!("restoring checkpoint {}", ck_path.display()))?;
        let step = trainer.step_count();
        let rows = dir.resume_metrics(&ck.stamp, |r| r.step <= step)?;
        (trainer, rows, ck.train_seconds, ck.computed_on)
    } else {
        (
            Trainer::new(spec.rl.clone(), env)?,
            Vec::new(),
            0.0,
            Vec::new(),
        )
    };
    // Where this process took the run up, and who it is ([`crate::provenance`]).
    let session_part = provenance::Session::start(earlier, trainer.step_count());
    let computed_on = |to: u64| session_part.history(to);
    if spec.rl.matmul_threads >= 2 {
        // Decided on this machine at start (results never depend on it).
        eprintln!(
            "{}: threads: {}",
            dir.path().display(),
            trainer.thread_plan()
        );
    }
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
            save(&dir, &trainer, &sink.rows, train_seconds, computed_on(s))?;
        }
        if stop {
            return Ok(AgentOutcome::Stopped(s));
        }
    }
    sink.flush();
    let run = trainer.train(&mut sink)?;
    sink.flush();
    train_seconds += session.elapsed().as_secs_f64();
    let computed_on = computed_on(trainer.step_count());
    save(
        &dir,
        &trainer,
        &sink.rows,
        train_seconds,
        computed_on.clone(),
    )?;
    let summary = summary_of(
        spec,
        (run.steps, run.episodes),
        run.evals,
        train_seconds,
        dir.spec_hash().to_string(),
        computed_on,
    );
    check_finite_returns(&summary)?;
    if spec.output.recording {
        crate::record::write_agent_recording(&dir.file(files::RECORDING), spec, &sink.rows)?;
    }
    dir.save_summary(&summary)?;
    Ok(AgentOutcome::Finished(Box::new(summary)))
}

/// An unfinished agent run's evaluations so far, read from its `checkpoint.json` alone (the
/// networks and the replay buffer are not loaded): a summary at the checkpoint's env step, for
/// `dynode report --partial`, with the run's total env steps. `None` when `dir` is not an
/// agent run or has no checkpoint yet; an error when the checkpoint is another run's or its
/// evaluations are impossible.
pub fn partial_summary(dir: &Path) -> Result<Option<(AgentSummary, u64)>> {
    let Ok(spec) = crate::rundir::read_spec::<AgentRunSpec>(dir) else {
        return Ok(None);
    };
    let ck_path = dir.join(files::CHECKPOINT);
    if !ck_path.exists() {
        return Ok(None);
    }
    let ck: AgentCheckpoint = crate::rundir::load_json(&ck_path, AgentCheckpoint::WHAT, "")?;
    check_owner(&spec, &crate::rundir::stored_spec_hash(dir)?, &ck, &ck_path)?;
    let t = &ck.trainer;
    t.validate_evals()
        .map_err(|e| anyhow::anyhow!("{} is corrupt: {e}", ck_path.display()))?;
    if let Some((i, _, e)) = first_non_finite_return(&t.evals) {
        bail!(
            "{} is corrupt: evals[{i}] (env step {}) has a return that is not finite",
            ck_path.display(),
            e.step
        );
    }
    let summary = summary_of(
        &spec,
        (t.step, t.episodes_done),
        t.evals.clone(),
        ck.train_seconds,
        ck.stamp.spec_hash.clone(),
        ck.computed_on,
    );
    Ok(Some((summary, spec.rl.total_steps)))
}

/// [`crate::results::collect`], with every unfinished agent run that has a checkpoint reported
/// at it ([`partial_summary`]): a look at a long experiment while it runs, or between its parts
/// (`dynode report --partial`).
pub fn collect_partial(paths: &[std::path::PathBuf]) -> Result<crate::results::Collection> {
    crate::results::collect_with(paths, Some(partial_summary))
}

/// The summary of `spec`'s run at `(steps, episodes)` with its evaluations so far.
fn summary_of(
    spec: &AgentRunSpec,
    (steps, episodes): (u64, u64),
    evals: Vec<EvalRecord>,
    train_seconds: f64,
    spec_hash: String,
    computed_on: Vec<Stretch>,
) -> AgentSummary {
    AgentSummary {
        task: spec.task.clone(),
        algorithm: spec.rl.algorithm.name().to_string(),
        seed: spec.rl.seed,
        steps,
        episodes,
        final_eval_return: evals.last().map(EvalRecord::mean),
        best_eval_return: evals.iter().map(EvalRecord::mean).reduce(f64::max),
        evals,
        timing: AgentTiming {
            train_seconds,
            steps_per_second: steps as f64 / train_seconds.max(1e-9),
        },
        spec_hash,
        computed_on,
    }
}

/// Restores a finished (or checkpointed) agent run's trainer, e.g. to act with its policy.
pub fn load_trainer(dir: &Path) -> Result<Trainer> {
    let ck_path = dir.join(files::CHECKPOINT);
    let ck: AgentCheckpoint = load_checkpoint(&ck_path, "", |_| Ok(()))?;
    let env = crate::tasks::make(&ck.trainer.env_name)?;
    Trainer::from_checkpoint(&ck.trainer, env)
        .with_context(|| format!("restoring checkpoint {}", ck_path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both the summary check and `--partial` name the first non-finite return by its
    /// evaluation and episode.
    #[test]
    fn the_first_non_finite_return_is_found() {
        let eval = |step, returns: &[f64]| EvalRecord {
            step,
            returns: returns.to_vec(),
        };
        let good = [eval(10, &[1.0, 2.0]), eval(20, &[3.0, -4.0])];
        assert!(first_non_finite_return(&good).is_none());
        let bad = [
            eval(10, &[1.0, 2.0]),
            eval(20, &[3.0, f64::NAN]),
            eval(30, &[f64::INFINITY, 0.0]),
        ];
        let (i, j, e) = first_non_finite_return(&bad).unwrap();
        assert_eq!((i, j, e.step), (1, 1, 20));
    }
}
