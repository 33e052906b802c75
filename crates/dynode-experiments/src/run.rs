//! One run: (task, model, samples, seed) trained and evaluated in its own directory.
//!
//! A run directory holds
//! - `config.ron`: the [`RunSpec`] actually used (written first; a directory holding a
//!   different spec is refused, never overwritten),
//! - `metrics.csv`: `iteration,loss,grad_norm` every `log_every` iterations,
//! - `checkpoint.json`: the model, optimiser and RNG state, written every `checkpoint_every`
//!   iterations and at the end, atomically (temporary file, then rename),
//! - `recording.rrd`: the Rerun recording (see [`crate::record`]),
//! - `summary.json`: the evaluation ([`RunSummary`]), written last: its presence marks a
//!   finished run, which re-running skips.
//!
//! An interrupted run resumes from its checkpoint and ends bit for bit where an uninterrupted
//! run would: the data are regenerated from their seeds and the checkpoint restores the
//! parameters, the optimiser and the model's RNG.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dynode_dynamics::{
    DynamicsModel, EvalReport, ModelCheckpoint, ModelConfig, build_model, constant_prediction,
    evaluate, load_model, score,
};
use serde::{Deserialize, Serialize};

use crate::config::{DataConfig, EvalConfig, OutputConfig, parse_ron, to_ron};
use crate::data;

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
    /// Training loss of the last iteration.
    pub final_loss: f64,
    /// Trainable scalars.
    pub num_parameters: usize,
    /// MPE of predicting "no change" on the same sequences (a reference point).
    pub no_change_mpe: f64,
    /// The evaluation (MPE, normalised MPE, per-step curve, cumulative curve, per dimension,
    /// per sequence).
    pub eval: EvalReport,
    /// Timings (differ between identical runs).
    pub timing: Timing,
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

/// File names inside a run directory.
pub mod files {
    /// The spec.
    pub const CONFIG: &str = "config.ron";
    /// Metrics.
    pub const METRICS: &str = "metrics.csv";
    /// Checkpoint.
    pub const CHECKPOINT: &str = "checkpoint.json";
    /// Summary.
    pub const SUMMARY: &str = "summary.json";
    /// Rerun recording.
    pub const RECORDING: &str = "recording.rrd";
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, then a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    {
        let mut f =
            std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        f.write_all(bytes)
            .and_then(|_| f.sync_all())
            .with_context(|| format!("writing {}", tmp.display()))?;
    }
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

/// Reads a run's `summary.json`.
pub fn read_summary(dir: &Path) -> Result<RunSummary> {
    let path = dir.join(files::SUMMARY);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| {
        format!(
            "{} is corrupt (delete it to re-evaluate the run)",
            path.display()
        )
    })
}

/// Reads a run's `config.ron`.
pub fn read_spec(dir: &Path) -> Result<RunSpec> {
    let path = dir.join(files::CONFIG);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok(parse_ron(&text, &path)?)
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

/// Reads a three-column CSV file with a header line, one value per row from `row`; a row
/// that does not parse is an error naming the file, the line and the row.
pub(crate) fn read_csv3<T>(path: &Path, row: impl Fn(&[&str]) -> Result<T>) -> Result<Vec<T>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let bad = || {
            format!(
                "{}:{}: malformed metrics row {line:?}",
                path.display(),
                i + 1
            )
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 3 {
            bail!(bad());
        }
        rows.push(row(&f).with_context(bad)?);
    }
    Ok(rows)
}

fn metrics_csv(rows: &[MetricsRow]) -> String {
    let mut s = String::from("iteration,loss,grad_norm\n");
    for r in rows {
        s.push_str(&format!("{},{},{}\n", r.iteration, r.loss, r.grad_norm));
    }
    s
}

fn save_checkpoint(
    dir: &Path,
    model: &dyn DynamicsModel,
    rows: &[MetricsRow],
    train_seconds: f64,
) -> Result<()> {
    // Metrics first: a checkpoint never refers to rows that are not on disk.
    write_atomic(&dir.join(files::METRICS), metrics_csv(rows).as_bytes())?;
    let ck = RunCheckpoint {
        model: model.checkpoint(),
        train_seconds,
    };
    let json = serde_json::to_vec(&ck).context("serialising the checkpoint")?;
    write_atomic(&dir.join(files::CHECKPOINT), &json)
}

/// Loads `checkpoint.json`; a corrupt file is an error naming it.
pub fn load_checkpoint(path: &Path) -> Result<RunCheckpoint> {
    let text = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_slice(&text).with_context(|| {
        format!(
            "checkpoint {} is corrupt or not a dynode checkpoint (delete it to restart this run \
             from scratch)",
            path.display()
        )
    })
}

/// A run spec as a run directory's `config.ron` holds it.
pub trait DirSpec: PartialEq + Serialize + serde::de::DeserializeOwned {
    /// The name of the experiment the run was made for. A label only: two specs that differ in
    /// nothing else are the same run (Table 1's runs are also Figure 2's).
    fn experiment(&self) -> &str;
    /// Relabels the spec.
    fn set_experiment(&mut self, name: &str);
}

impl DirSpec for RunSpec {
    fn experiment(&self) -> &str {
        &self.experiment
    }
    fn set_experiment(&mut self, name: &str) {
        self.experiment = name.to_string();
    }
}

/// Prepares `dir` for `spec`: writes `config.ron`, or checks that the one there is the same run
/// (possibly written by another experiment, whose label it keeps; a directory holding another
/// run, of either kind, is refused, never overwritten).
pub fn claim_dir<T: DirSpec>(spec: &T, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(files::CONFIG);
    if path.exists() {
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let why = match parse_ron::<T>(&text, &path) {
            Ok(mut old) => {
                old.set_experiment(spec.experiment());
                if &old == spec {
                    return Ok(());
                }
                "its config.ron is another run's".to_string()
            }
            Err(e) => format!("its config.ron is not a config of this kind of run ({e})"),
        };
        bail!(
            "{} holds a different run ({why}): refusing to overwrite it; use another --out \
             directory or delete it",
            dir.display(),
        );
    } else {
        write_atomic(&path, to_ron(spec).as_bytes())
    }
}

/// Executes (or resumes, or skips) one run in `dir`.
pub fn execute(spec: &RunSpec, dir: &Path, opts: &RunOptions) -> Result<RunOutcome> {
    let ctx = || format!("run {} in {}", spec.label(), dir.display());
    execute_inner(spec, dir, opts).with_context(ctx)
}

fn execute_inner(spec: &RunSpec, dir: &Path, opts: &RunOptions) -> Result<RunOutcome> {
    claim_dir(spec, dir)?;
    if dir.join(files::SUMMARY).exists() {
        return Ok(RunOutcome::Skipped(Box::new(read_summary(dir)?)));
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

    let ck_path = dir.join(files::CHECKPOINT);
    let (mut model, mut rows, mut train_seconds) = if ck_path.exists() {
        let ck = load_checkpoint(&ck_path)?;
        if ck.model.config != spec.model || ck.model.obs_dim != od || ck.model.act_dim != ad {
            bail!(
                "checkpoint {} belongs to another model (config or sizes differ); delete it",
                ck_path.display()
            );
        }
        let model = load_model(&ck.model)
            .with_context(|| format!("restoring checkpoint {}", ck_path.display()))?;
        let metrics_path = dir.join(files::METRICS);
        let mut rows = if metrics_path.exists() {
            read_metrics(&metrics_path)?
        } else {
            Vec::new()
        };
        rows.retain(|r| r.iteration <= model.iteration());
        (model, rows, ck.train_seconds)
    } else {
        let mut model = build_model(&spec.model, od, ad, env_dt)?;
        model.fit_normalizer(&dataset)?;
        (model, Vec::new(), 0.0)
    };

    let total = spec.model.iterations;
    let (log_every, ck_every) = (spec.output.log_every, spec.output.checkpoint_every);
    let mut session = Instant::now();
    let mut last_loss = rows.last().map(|r| r.loss).unwrap_or(f64::NAN);
    while model.iteration() < total {
        let m = model.train_step(&dataset)?;
        let it = model.iteration();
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
            save_checkpoint(dir, model.as_ref(), &rows, train_seconds)?;
        }
        if stop {
            return Ok(RunOutcome::Stopped(it));
        }
    }
    train_seconds += session.elapsed().as_secs_f64();
    save_checkpoint(dir, model.as_ref(), &rows, train_seconds)?;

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
    };
    if spec.output.recording {
        let pred = model
            .rollout(&set.start, &set.actions, set.sequences)
            .context("predicting the evaluation sequences for the recording")?;
        crate::record::write_run_recording(
            &dir.join(files::RECORDING),
            spec,
            &rows,
            &summary,
            &set,
            &pred,
            &train_trajs,
        )?;
    }
    let json = serde_json::to_vec_pretty(&summary).context("serialising the summary")?;
    write_atomic(&dir.join(files::SUMMARY), &json)?;
    Ok(RunOutcome::Finished(Box::new(summary)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigFile;

    #[test]
    fn a_run_dir_is_shared_across_experiments_but_not_across_specs() {
        let dir = std::env::temp_dir().join(format!("dynode-claim-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let table1 = crate::config::ModelAccuracyConfig::from_ron(
            include_str!("../../../configs/quick/table1.ron"),
            Path::new("configs/quick/table1.ron"),
        )
        .unwrap()
        .runs()
        .remove(0);
        claim_dir(&table1, &dir).unwrap();
        let mut fig2 = table1.clone();
        fig2.experiment = "fig2".into();
        claim_dir(&fig2, &dir).unwrap();
        let kept = std::fs::read_to_string(dir.join(files::CONFIG)).unwrap();
        assert_eq!(kept, to_ron(&table1), "the first experiment's label stays");
        let mut other = fig2.clone();
        other.samples += 1;
        let err = claim_dir(&other, &dir).unwrap_err().to_string();
        assert!(err.contains("holds a different run"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
