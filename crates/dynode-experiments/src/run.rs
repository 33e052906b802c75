//! One run: (task, model, samples, seed) trained and evaluated in its own directory.
//!
//! A run directory (see [`crate::rundir`] for its lock, atomic writes and cross-checks) holds
//! - `config.ron`: the [`RunSpec`] actually used (written first; a directory holding a
//!   different spec is refused, never overwritten),
//! - `metrics.csv`: `iteration,loss,grad_norm` every `log_every` iterations,
//! - `checkpoint.json`: the model, optimiser and RNG state, the last loss and the run's
//!   [`Stamp`] (spec hash, metrics rows covered and their digest), written every
//!   `checkpoint_every` iterations and at the end, atomically, after the metrics,
//! - `recording.rrd`: the Rerun recording (see [`crate::record`]),
//! - `summary.json`: the evaluation ([`RunSummary`], with the spec hash), written last: its
//!   presence marks a finished run, which re-running skips (after checking it is this run's).
//!
//! An interrupted run (even killed) resumes from its checkpoint and ends bit for bit where an
//! uninterrupted run would: the data are regenerated from their seeds and the checkpoint
//! restores the parameters, the optimiser, the model's RNG and the last loss; metrics.csv must
//! hold exactly the rows the checkpoint covers (and may hold later ones, which are dropped).

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dynode_dynamics::{
    DynamicsModel, EvalReport, ModelCheckpoint, ModelConfig, build_model, constant_prediction,
    evaluate, load_model, null_as_nan, score, train,
};
use serde::{Deserialize, Serialize};

use crate::config::{DataConfig, EvalConfig, OutputConfig};
use crate::data;
use crate::rundir::{
    self, DirSpec, RunDir, SUMMARY_REMEDY, Stamp, check_summary, claim_dir, files, load_json,
    read_csv3, resume_metrics, save_json, write_atomic,
};

/// Everything that determines a run's results.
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
}

impl RunSpec {
    /// The run's directory relative to a sweep's output: `runs/<task>/<model>/n<samples>/seed<seed>`.
    pub fn rel_dir(&self) -> PathBuf {
        PathBuf::from("runs")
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
}

/// Wall-clock timings of a run (not part of its reproducible results).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Seconds of training, over all sessions of a resumed run.
    pub train_seconds: f64,
    /// Seconds of evaluation.
    pub eval_seconds: f64,
}

/// What a finished run reports (`summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Task.
    pub task: String,
    /// Model name.
    pub model: String,
    /// Training transitions.
    pub samples: usize,
    /// Seed.
    pub seed: u64,
    /// Iterations trained.
    pub iterations: u64,
    /// Training loss of the last iteration (NaN if training diverged: see
    /// [`null_as_nan`], which keeps such a summary readable).
    #[serde(deserialize_with = "null_as_nan::f64")]
    pub final_loss: f64,
    /// Trainable scalars.
    pub num_parameters: usize,
    /// MPE of predicting "no change" on the same sequences (a reference point).
    #[serde(deserialize_with = "null_as_nan::f64")]
    pub no_change_mpe: f64,
    /// The evaluation (MPE, normalised MPE, per-step curve, cumulative curve, per dimension,
    /// per sequence).
    pub eval: EvalReport,
    /// Timings (differ between identical runs).
    pub timing: Timing,
    /// [`RunDir::spec_hash`] of the run (empty in summaries of older versions).
    #[serde(default)]
    pub spec_hash: String,
}

/// One row of `metrics.csv`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricsRow {
    /// Iterations done.
    pub iteration: u64,
    /// Training loss.
    pub loss: f64,
    /// Gradient norm.
    pub grad_norm: f64,
}

/// What `checkpoint.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunCheckpoint {
    /// The model's full state.
    pub model: ModelCheckpoint,
    /// Training seconds so far.
    pub train_seconds: f64,
    /// Training loss of the last iteration (NaN before the first), so that the summary never
    /// depends on metrics.csv. Older checkpoints lack it (then the last metrics row is used).
    #[serde(default = "nan", deserialize_with = "null_as_nan::f64")]
    pub last_loss: f64,
    /// What the checkpoint covers (empty in checkpoints of older versions).
    #[serde(default)]
    pub stamp: Stamp,
}

fn nan() -> f64 {
    f64::NAN
}

/// How to execute a run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Stop (after writing a checkpoint) once this many iterations are done: simulates an
    /// interruption (used by tests and `--stop-after`).
    pub stop_after: Option<u64>,
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum RunOutcome {
    /// Trained (possibly resumed) and evaluated.
    Finished(Box<RunSummary>),
    /// Already finished earlier: nothing was recomputed.
    Skipped(Box<RunSummary>),
    /// Stopped by [`RunOptions::stop_after`] after this many iterations (checkpoint written).
    Stopped(u64),
}

/// Reads a run's `summary.json`.
pub fn read_summary(dir: &Path) -> Result<RunSummary> {
    load_json(
        &dir.join(files::SUMMARY),
        "a dynode model-run summary",
        SUMMARY_REMEDY,
    )
}

/// Reads a run's `config.ron`.
pub fn read_spec(dir: &Path) -> Result<RunSpec> {
    rundir::read_spec(dir)
}

/// Parses `metrics.csv`.
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsRow>> {
    read_csv3(path, |f| {
        Ok(MetricsRow {
            iteration: f[0].parse()?,
            loss: f[1].parse()?,
            grad_norm: f[2].parse()?,
        })
    })
}

/// The canonical CSV of metrics rows (what `metrics.csv` holds; `f64`'s `Display` round-trips,
/// so rows read back serialise to the same text).
fn metrics_csv(rows: &[MetricsRow]) -> String {
    let mut s = String::from("iteration,loss,grad_norm\n");
    for r in rows {
        s.push_str(&format!("{},{},{}\n", r.iteration, r.loss, r.grad_norm));
    }
    s
}

fn save_checkpoint(
    dir: &RunDir,
    spec_hash: &str,
    model: &dyn DynamicsModel,
    rows: &[MetricsRow],
    last_loss: f64,
    train_seconds: f64,
) -> Result<()> {
    // Metrics first: a checkpoint never refers to rows that are not on disk.
    let csv = metrics_csv(rows);
    write_atomic(&dir.file(files::METRICS), csv.as_bytes())?;
    let ck = RunCheckpoint {
        model: model.checkpoint(),
        train_seconds,
        last_loss,
        stamp: Stamp::new(spec_hash.to_string(), rows.len(), &csv),
    };
    save_json(&dir.file(files::CHECKPOINT), &ck, false)
}

/// Checks that the summary `s`, read from `path`, is `spec`'s, whose run directory has the
/// identity `spec_hash` ([`RunDir::spec_hash`], [`crate::rundir::stored_spec_hash`]): by its
/// spec hash, or for a summary of an older version by its task, model, samples and seed.
pub fn check_summary_of(
    spec: &RunSpec,
    spec_hash: &str,
    s: &RunSummary,
    path: &Path,
) -> Result<()> {
    let same = s.task == spec.task
        && s.model == spec.model.name()
        && s.samples == spec.samples
        && s.seed == spec.seed;
    check_summary(path, &s.spec_hash, spec_hash, same)
}

/// Loads `checkpoint.json`; a corrupt file is an error naming it, followed by `remedy` (what to
/// do about it where the caller knows, e.g. that deleting it restarts the run).
pub fn load_checkpoint(path: &Path, remedy: &str) -> Result<RunCheckpoint> {
    load_json(path, "a dynode model-run checkpoint", remedy)
}

/// Checks that the checkpoint at `path` belongs to `spec` (run-directory identity `spec_hash`),
/// on a task of `obs_dim` and `act_dim`: the same model config and sizes, and (if stamped) the
/// same run.
pub fn check_checkpoint(
    spec: &RunSpec,
    spec_hash: &str,
    ck: &RunCheckpoint,
    path: &Path,
    obs_dim: usize,
    act_dim: usize,
) -> Result<()> {
    let m = &ck.model;
    if m.config != spec.model || m.obs_dim != obs_dim || m.act_dim != act_dim {
        let same_name = m.config.name() == spec.model.name();
        bail!(
            "{} belongs to another model: it holds {}{} (obs {}, act {}), this directory's \
             config.ron is {} (obs {obs_dim}, act {act_dim}); put this run's checkpoint back, or \
             delete it to restart this run from scratch",
            path.display(),
            m.config.name(),
            if same_name {
                " with other settings"
            } else {
                ""
            },
            m.obs_dim,
            m.act_dim,
            spec.model.name(),
        );
    }
    ck.stamp.check_owner(path, spec_hash)
}

impl DirSpec for RunSpec {
    fn experiment(&self) -> &str {
        &self.experiment
    }
    fn set_experiment(&mut self, name: &str) {
        self.experiment = name.to_string();
    }
}

/// Executes (or resumes, or skips) one run in `dir`.
pub fn execute(spec: &RunSpec, dir: &Path, opts: &RunOptions) -> Result<RunOutcome> {
    let ctx = || format!("run {} in {}", spec.label(), dir.display());
    execute_inner(spec, dir, opts).with_context(ctx)
}

fn execute_inner(spec: &RunSpec, dir: &Path, opts: &RunOptions) -> Result<RunOutcome> {
    let dir = claim_dir(spec, dir)?;
    let hash = dir.spec_hash().to_string();
    let summary_path = dir.file(files::SUMMARY);
    if summary_path.exists() {
        let s = read_summary(dir.path())?;
        check_summary_of(spec, &hash, &s, &summary_path)?;
        return Ok(RunOutcome::Skipped(Box::new(s)));
    }
    let mut env = crate::tasks::make(&spec.task)?;
    let env_dt = env.control_timestep();
    let train_trajs = data::training_data(
        env.as_mut(),
        &spec.task,
        spec.samples,
        spec.data.max_len,
        spec.seed,
    )?;
    let dataset = data::to_dataset(&train_trajs)?;
    let (od, ad) = (dataset.obs_dim(), dataset.act_dim());

    let ck_path = dir.file(files::CHECKPOINT);
    let (mut model, mut rows, mut last_loss, mut train_seconds) = if ck_path.exists() {
        let ck = load_checkpoint(&ck_path, "delete it to restart this run from scratch")?;
        check_checkpoint(spec, &hash, &ck, &ck_path, od, ad)?;
        let model = load_model(&ck.model)
            .with_context(|| format!("restoring checkpoint {}", ck_path.display()))?;
        let it = model.iteration();
        let rows = resume_metrics(
            &dir,
            &ck.stamp,
            read_metrics,
            |r| r.iteration <= it,
            metrics_csv,
        )?;
        let last_loss = if ck.stamp.is_legacy() {
            rows.last().map_or(f64::NAN, |r| r.loss)
        } else {
            ck.last_loss
        };
        (model, rows, last_loss, ck.train_seconds)
    } else {
        let mut model = build_model(&spec.model, od, ad, env_dt)?;
        model.fit_normalizer(&dataset)?;
        (model, Vec::new(), f64::NAN, 0.0)
    };

    let total = spec.model.iterations;
    let (log_every, ck_every) = (spec.output.log_every, spec.output.checkpoint_every);
    let mut session = Instant::now();
    let trained = train(model.as_mut(), &dataset, total, |model, m| {
        let it = m.iteration;
        last_loss = m.loss;
        if it % log_every == 0 || it == total {
            rows.push(MetricsRow {
                iteration: it,
                loss: m.loss,
                grad_norm: m.grad_norm,
            });
        }
        let stop = opts.stop_after.is_some_and(|s| it >= s) && it < total;
        if (ck_every > 0 && it % ck_every == 0 && it < total) || stop {
            train_seconds += session.elapsed().as_secs_f64();
            session = Instant::now();
            if let Err(e) = save_checkpoint(&dir, &hash, model, &rows, last_loss, train_seconds) {
                return ControlFlow::Break(Err(e));
            }
        }
        if stop {
            return ControlFlow::Break(Ok(it));
        }
        ControlFlow::Continue(())
    })?;
    if let Some(stopped) = trained.stopped {
        return Ok(RunOutcome::Stopped(stopped?));
    }
    train_seconds += session.elapsed().as_secs_f64();
    save_checkpoint(&dir, &hash, model.as_ref(), &rows, last_loss, train_seconds)?;

    let t_eval = Instant::now();
    let eval_trajs = data::eval_trajectories(
        env.as_mut(),
        &spec.task,
        spec.eval.sequences,
        spec.eval.horizon,
        spec.eval.seed,
    )?;
    let set = data::eval_set(&eval_trajs, spec.eval.horizon)?;
    let report = evaluate(model.as_ref(), &set).context("evaluating the model")?;
    let no_change = score(&set, &constant_prediction(&set)).mpe;
    let eval_seconds = t_eval.elapsed().as_secs_f64();
    let summary = RunSummary {
        task: spec.task.clone(),
        model: spec.model.name().to_string(),
        samples: spec.samples,
        seed: spec.seed,
        iterations: model.iteration(),
        final_loss: last_loss,
        num_parameters: model.num_parameters(),
        no_change_mpe: no_change,
        eval: report,
        timing: Timing {
            train_seconds,
            eval_seconds,
        },
        spec_hash: hash,
    };
    if spec.output.recording {
        let pred = model
            .rollout(&set.start, &set.actions, set.sequences)
            .context("predicting the evaluation sequences for the recording")?;
        crate::record::write_run_recording(
            &dir.file(files::RECORDING),
            spec,
            &rows,
            &summary,
            &set,
            &pred,
            &train_trajs,
        )?;
    }
    save_json(&summary_path, &summary, true)?;
    Ok(RunOutcome::Finished(Box::new(summary)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A diverged model's summary (NaN loss, infinite errors: JSON `null`) reads back, as NaN.
    #[test]
    fn summaries_with_non_finite_values_stay_readable() {
        let dir = std::env::temp_dir().join(format!("dynode-nan-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let summary = RunSummary {
            task: "t".into(),
            model: "nn".into(),
            samples: 1,
            seed: 2,
            iterations: 3,
            final_loss: f64::NAN,
            num_parameters: 4,
            no_change_mpe: 0.5,
            eval: EvalReport {
                mpe: f64::INFINITY,
                normalized_mpe: f64::NAN,
                per_step: vec![1.0, f64::INFINITY],
                mpe_up_to: vec![1.0, f64::NAN],
                per_dim: vec![f64::NEG_INFINITY],
                per_sequence: vec![2.0],
            },
            timing: Timing {
                train_seconds: 1.0,
                eval_seconds: 2.0,
            },
            spec_hash: "h".into(),
        };
        save_json(&dir.join(files::SUMMARY), &summary, true).unwrap();
        let back = read_summary(&dir).unwrap();
        assert!(back.final_loss.is_nan() && back.eval.mpe.is_nan());
        assert_eq!(back.eval.per_step[0], 1.0);
        assert!(back.eval.per_step[1].is_nan() && back.eval.per_dim[0].is_nan());
        assert_eq!(back.no_change_mpe, 0.5);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
