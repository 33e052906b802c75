//! One run: (task, model, samples, seed) trained and evaluated in its own directory.
//!
//! A run directory (see [`crate::rundir`] for its lock, atomic writes and cross-checks) holds
//! - `config.ron`: the [`RunSpec`] actually used (written first; a directory holding a
//!   different spec is refused, never overwritten),
//! - `metrics.csv`: `iteration,loss,grad_norm` every `log_every` iterations,
//! - `checkpoint.json`: the model's config, normaliser and RNG state, the last loss and the
//!   run's [`Stamp`] (spec hash, metrics rows covered and their digest), with the parameters
//!   and Adam's moments in `checkpoint.<sha>.safetensors` (recorded with its size and SHA-256),
//!   written every `checkpoint_every` iterations and at the end, atomically, after the metrics,
//! - `recording.rrd`: the Rerun recording (see [`crate::record`]),
//! - `summary.json`: the evaluation ([`RunSummary`], `"kind": "model"`, with the spec hash),
//!   written last: its presence marks a finished run, which re-running skips (after checking
//!   it is this run's).
//!
//! The data come from the task's env (random-policy rollouts from seeds) or, for `dynode fit`,
//! from logged files ([`RunSpec::logs`], [`crate::logdata`]: read again and checked against
//! their digest on resume).
//!
//! An interrupted run (even killed) resumes from its checkpoint and ends bit for bit where an
//! uninterrupted run would: the data are regenerated from their seeds and the checkpoint
//! restores the parameters, the optimiser, the model's RNG and the last loss; metrics.csv must
//! hold exactly the rows the checkpoint covers (and may hold later ones, which are dropped).

use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dynode_dynamics::{
    Dataset, DynamicsModel, EvalReport, EvalSet, ModelCheckpoint, build_model, constant_prediction,
    evaluate, load_model, null_as_nan, predict, score, train,
};
use dynode_envs::{Env, Trajectory};
use serde::{Deserialize, Serialize};

use dynode_autodiff::Arrays;

use crate::arrayfile::{ArrayFile, ArrayFormat};
use crate::config::{EvalConfig, RunSpec};
use crate::data;
use crate::provenance::{self, Stretch};
use crate::results::{MetricsRow, RunSummary, Timing};
use crate::rundir::{
    CheckpointFile, DirSpec, RunDir, Stamp, claim_dir, files, label_mismatch, load_checkpoint,
    mismatches, stored_spec_hash,
};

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
    /// The array files holding the model's parameters and Adam's moments (none in checkpoints
    /// of older versions, which hold them inline).
    #[serde(default)]
    pub files: Vec<ArrayFile>,
    /// The machines and versions that computed its iterations ([`crate::provenance`]; empty
    /// in checkpoints of older versions).
    #[serde(default)]
    pub computed_on: Vec<Stretch>,
}

/// Prefix of the model's arrays in `checkpoint.<sha>.safetensors`.
const MODEL_ARRAYS: &str = "model";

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

impl CheckpointFile for RunCheckpoint {
    const WHAT: &'static str = "a dynode model-run checkpoint";
    fn take_arrays(&mut self) -> Result<Vec<(&'static str, ArrayFormat, Arrays)>> {
        let mut arrays = Arrays::new();
        self.model.take_arrays(MODEL_ARRAYS, &mut arrays)?;
        Ok(vec![(
            files::WEIGHTS_STEM,
            ArrayFormat::Safetensors,
            arrays,
        )])
    }
    fn put_arrays(&mut self, mut arrays: Arrays) -> Result<()> {
        self.model.put_arrays(MODEL_ARRAYS, &mut arrays)?;
        Ok(arrays.finish()?)
    }
    fn array_files(&self) -> &[ArrayFile] {
        &self.files
    }
    fn set_array_files(&mut self, files: Vec<ArrayFile>) {
        self.files = files;
    }
    /// The model's values, and its iteration within the run's (a run trains exactly
    /// `model.iterations`: beyond them it would be taken as finished, its summary claiming
    /// iterations it never did).
    fn validate(&self) -> Result<()> {
        self.model.validate()?;
        let (it, total) = (self.model.iteration, self.model.config.iterations);
        if it > total {
            bail!("its iteration is {it}, beyond the run's {total} iterations (model.iterations)");
        }
        Ok(())
    }
}

impl DirSpec for RunSpec {
    type Summary = RunSummary;
    type Checkpoint = RunCheckpoint;
    type Metric = MetricsRow;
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
        self.model.training_rules()
    }
    fn summary_mismatch(&self, s: &RunSummary) -> Option<String> {
        mismatches([
            label_mismatch("task", s.task.as_str(), "task", &self.task),
            label_mismatch("model", s.model.as_str(), "model", self.model.name()),
            label_mismatch("samples", s.samples, "samples", self.samples),
            label_mismatch("seed", s.seed, "seed", self.seed),
            // A finished run has trained every iteration (a diverged one too, with a NaN loss).
            label_mismatch(
                "iterations",
                s.iterations,
                "model.iterations",
                self.model.iterations,
            ),
        ])
    }
}

/// Writes the metrics, then the checkpoint of `model`.
fn save_checkpoint(
    dir: &RunDir<RunSpec>,
    model: &dyn DynamicsModel,
    rows: &[MetricsRow],
    last_loss: f64,
    train_seconds: f64,
    computed_on: Vec<Stretch>,
) -> Result<()> {
    dir.save_checkpoint(rows, |stamp| RunCheckpoint {
        model: model.checkpoint(),
        train_seconds,
        last_loss,
        stamp,
        files: Vec::new(),
        computed_on,
    })
}

/// Checks that the checkpoint at `path` belongs to `spec` (run-directory identity `spec_hash`),
/// on a task of `obs_dim` and `act_dim`: the same model config and sizes, and (if stamped) the
/// same run.
fn check_checkpoint(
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
            if same_name && m.config != spec.model {
                format!(
                    " with other settings ({}: the checkpoint's vs config.ron's)",
                    crate::rundir::differing_settings(&m.config, &spec.model)
                )
            } else {
                String::new()
            },
            m.obs_dim,
            m.act_dim,
            spec.model.name(),
        );
    }
    ck.stamp.check_owner(path, spec_hash)
}

/// Executes (or resumes, or skips) one run in `dir`.
pub fn execute(spec: &RunSpec, dir: &Path, opts: &RunOptions) -> Result<RunOutcome> {
    let ctx = || format!("run {} in {}", spec.label(), dir.display());
    execute_inner(spec, dir, opts).with_context(ctx)
}

fn execute_inner(spec: &RunSpec, dir: &Path, opts: &RunOptions) -> Result<RunOutcome> {
    let dir = claim_dir(spec, dir)?;
    let hash = dir.spec_hash().to_string();
    if let Some(s) = dir.finished(spec)? {
        return Ok(RunOutcome::Skipped(Box::new(s)));
    }
    let RunData {
        dataset,
        env_dt,
        mut source,
    } = run_data(spec)?;
    let (od, ad) = (dataset.obs_dim(), dataset.act_dim());

    let ck_path = dir.file(files::CHECKPOINT);
    let checkpoint = dir.checkpoint(|ck| check_checkpoint(spec, &hash, ck, &ck_path, od, ad))?;
    let (mut model, mut rows, mut last_loss, mut train_seconds, earlier) =
        if let Some(ck) = checkpoint {
            let model = load_model(&ck.model)
                .with_context(|| format!("restoring checkpoint {}", ck_path.display()))?;
            let it = model.iteration();
            let rows = dir.resume_metrics(&ck.stamp, |r| r.iteration <= it)?;
            let last_loss = if ck.stamp.is_legacy() {
                rows.last().map_or(f64::NAN, |r| r.loss)
            } else {
                ck.last_loss
            };
            (model, rows, last_loss, ck.train_seconds, ck.computed_on)
        } else {
            let mut model = build_model(&spec.model, od, ad, env_dt)?;
            model.fit_normalizer(&dataset)?;
            (model, Vec::new(), f64::NAN, 0.0, Vec::new())
        };
    // Where this process took the run up, and who it is ([`crate::provenance`]).
    let session_part = provenance::Session::start(earlier, model.iteration());
    let computed_on = |to: u64| session_part.history(to);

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
            if let Err(e) = save_checkpoint(
                &dir,
                model,
                &rows,
                last_loss,
                train_seconds,
                computed_on(it),
            ) {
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
    let computed_on = computed_on(model.iteration());
    save_checkpoint(
        &dir,
        model.as_ref(),
        &rows,
        last_loss,
        train_seconds,
        computed_on.clone(),
    )?;

    let t_eval = Instant::now();
    let set = source.held_out(spec, &spec.eval)?;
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
        computed_on,
    };
    if spec.output.recording {
        let pred = predict(model.as_ref(), &set)
            .context("predicting the evaluation sequences for the recording")?;
        crate::record::write_run_recording(
            &dir.file(files::RECORDING),
            spec,
            &rows,
            &summary,
            &set,
            &pred,
            source.trajectories(),
        )?;
    }
    dir.save_summary(&summary)?;
    Ok(RunOutcome::Finished(Box::new(summary)))
}

/// Evaluates the model of the run directory `dir` (the run of `spec`, its `config.ron`) again,
/// on the held-out sequences of `eval` (the run's protocol or another): `dynode evaluate`.
/// Returns the iteration the model was trained to and the evaluation.
pub fn reevaluate(dir: &Path, spec: &RunSpec, eval: &EvalConfig) -> Result<(u64, EvalReport)> {
    let model = load_run_model(dir, spec)?;
    let set = match &spec.logs {
        Some(logs) => {
            logs.load(spec.model.window(), eval.steps, eval.sequences)?
                .held_out
        }
        None => {
            let mut env = crate::tasks::make(&spec.task)?;
            data::held_out_set(env.as_mut(), &spec.task, eval)?
        }
    };
    let rep = evaluate(model.as_ref(), &set)
        .with_context(|| format!("evaluating {}", dir.join(files::CHECKPOINT).display()))?;
    Ok((model.iteration(), rep))
}

/// The trained model of the run directory `dir` (the run of `spec`, its `config.ron`): the
/// checkpoint is checked to be the run's on its data's sizes; a corrupt one is an error naming
/// it (without a remedy: deleting it would not bring the model back).
pub fn load_run_model(dir: &Path, spec: &RunSpec) -> Result<Box<dyn DynamicsModel>> {
    let ck_path = dir.join(files::CHECKPOINT);
    let (od, ad) = match &spec.logs {
        Some(l) => (l.source.state.len(), l.source.action.len()),
        None => {
            let task = crate::tasks::task_info(&spec.task)?;
            (task.observation_spec.dim(), task.action_spec.dim())
        }
    };
    let hash = stored_spec_hash(dir)?;
    let ck: RunCheckpoint = load_checkpoint(&ck_path, "", |ck| {
        check_checkpoint(spec, &hash, ck, &ck_path, od, ad)
    })?;
    load_model(&ck.model).with_context(|| format!("restoring checkpoint {}", ck_path.display()))
}

/// A run's training data, its control step, and where its held-out data come from.
struct RunData {
    dataset: Dataset,
    env_dt: f64,
    source: Source,
}

/// Where a run's data come from.
enum Source {
    /// The task's env: random-policy rollouts from seeds (the training ones kept for the
    /// recording); the held-out sequences are collected after training.
    Env {
        env: Box<dyn Env>,
        train: Vec<Trajectory>,
    },
    /// Logged data: the held-out sequences were read with the training ones.
    Logs { held_out: EvalSet },
}

/// The training data of `spec`: collected from its task's env, or read from its logs (checked
/// against their digest).
fn run_data(spec: &RunSpec) -> Result<RunData> {
    if let Some(logs) = &spec.logs {
        let d = logs.load(spec.model.window(), spec.eval.steps, spec.eval.sequences)?;
        return Ok(RunData {
            dataset: d.train,
            env_dt: d.dt,
            source: Source::Logs {
                held_out: d.held_out,
            },
        });
    }
    let mut env = crate::tasks::make(&spec.task)?;
    let env_dt = env.control_timestep();
    let train = data::training_data(
        env.as_mut(),
        &spec.task,
        spec.samples,
        spec.data.max_len,
        spec.seed,
    )?;
    Ok(RunData {
        dataset: data::to_dataset(&train)?,
        env_dt,
        source: Source::Env { env, train },
    })
}

impl Source {
    /// The held-out sequences under `eval`.
    fn held_out(&mut self, spec: &RunSpec, eval: &EvalConfig) -> Result<EvalSet> {
        match self {
            Source::Env { env, .. } => data::held_out_set(env.as_mut(), &spec.task, eval),
            Source::Logs { held_out } => Ok(held_out.clone()),
        }
    }

    /// The env's training trajectories (none for logged data).
    fn trajectories(&self) -> &[Trajectory] {
        match self {
            Source::Env { train, .. } => train,
            Source::Logs { .. } => &[],
        }
    }
}
