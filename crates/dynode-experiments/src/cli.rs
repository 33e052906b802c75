//! The `dynode` command-line interface (clap): parses the arguments, turns flags into specs
//! and settings, and dispatches to the modules that do the work ([`crate::run`],
//! [`crate::sweep`], [`crate::report`], [`crate::reproduce`], ...). [`main_with_args`] runs it
//! in-process (the binary and the end-to-end tests both call it); [`main_with_output`] sends
//! its lines to any writer.
//!
//! Every line goes through [`Output`]: a closed stdout (`dynode tasks | head -1`) silences the
//! rest and is not an error, another write error is reported once the command has written its
//! files. Errors of clap itself (usage, unknown flags) are returned as [`clap::Error`] so that
//! the binary prints them as clap formats them, with clap's exit code (2).

use std::ffi::OsString;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use dynode_dynamics::ModelConfig;

use crate::config::agent::AgentConfig;
use crate::config::fit::FitConfig;
use crate::config::{
    ConfigError, ConfigFile, DataConfig, EvalConfig, ModelAccuracyConfig, OutputConfig, RunSpec,
    parse_ron,
};
use crate::logdata::LogSource;
use crate::outln;
use crate::output::Output;
use crate::reproduce::{Settings, Target};
use crate::run::{self, RunOptions, RunOutcome};
use crate::rundir::{check_new_output, read_spec, write_new_output};
use crate::sweep::{Job, Selection, SlurmCommand};
use crate::{data, report, sweep};

#[derive(Parser, Debug)]
#[command(
    name = "dynode",
    version = env!("DYNODE_VERSION"),
    about = "Neural-ODE dynamics models for continuous control: reproduce the DyNODE paper",
    long_about = "Collect data, train and evaluate dynamics models, run sweeps, build reports \
                  and reproduce the DyNODE paper's tables and figures. Every run writes its own \
                  directory (config.ron, metrics.csv, checkpoint.json, recording.rrd, \
                  summary.json); open recordings with the Rerun viewer (see docs/guide.md)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Collect random-policy rollouts of a task and write them as JSON.
    Collect(CollectArgs),
    /// Train one dynamics model (one run: task, model, samples, seed) into its own directory.
    TrainModel(TrainModelArgs),
    /// Evaluate a run's checkpoint on held-out random-policy sequences (MPE).
    Evaluate(EvaluateArgs),
    /// Train RL agents (SAC, MVE-SAC, DyNODE-SAC): every run of an agent config, each in its own directory.
    TrainAgent(TrainAgentArgs),
    /// Run every run of an experiment config (worker pool), or write a Slurm job-array script.
    Sweep(SweepArgs),
    /// Aggregate run directories into Table 1 (markdown), runs.csv and the figure PNGs.
    Report(ReportArgs),
    /// Reproduce a table or figure of the paper: sweep + report under --out.
    Reproduce(ReproduceArgs),
    /// Fit a dynamics model to logged trajectories (CSV, .npy, .npz), evaluate it on held-out
    /// episodes: one run directory, as for the built-in tasks.
    Fit(FitArgs),
    /// Open-loop predictions of a fitted model for the initial states and actions of a data
    /// file, written as CSV or .npy.
    Predict(PredictArgs),
    /// Export a run's model: weights and normalisation (safetensors) and its architecture
    /// (JSON), for other tools and `dynode_dynamics::export::ExportedModel::load`.
    Export(ExportArgs),
    /// List the available tasks.
    Tasks,
}

#[derive(Args, Debug)]
struct FitArgs {
    /// A fit config (RON: name, data, model, seed, eval, output); the data and model flags are
    /// then not allowed.
    #[arg(long, conflicts_with_all = ["data", "state", "action", "time", "episode", "dt", "max_gap", "held_out", "model", "model_config", "name"])]
    config: Option<PathBuf>,
    /// A .csv, .npy or .npz file, or a directory of them.
    #[arg(long, required_unless_present = "config")]
    data: Option<PathBuf>,
    /// State columns, comma-separated, by name.
    #[arg(long, value_delimiter = ',', required_unless_present = "config")]
    state: Vec<String>,
    /// Action columns, comma-separated.
    #[arg(long, value_delimiter = ',', required_unless_present = "config")]
    action: Vec<String>,
    /// Time column (seconds): irregular steps, gaps split episodes.
    #[arg(long)]
    time: Option<String>,
    /// Episode column (rows of one episode consecutive).
    #[arg(long)]
    episode: Option<String>,
    /// Sampling interval in seconds, without a time column.
    #[arg(long)]
    dt: Option<f64>,
    /// A step longer than this (seconds) is a gap that ends an episode (default: 3 x the
    /// median step).
    #[arg(long)]
    max_gap: Option<f64>,
    /// Fraction of the episodes held out for evaluation.
    #[arg(long, default_value_t = 0.2, allow_negative_numbers = true)]
    held_out: f64,
    /// Model preset.
    #[arg(long, value_enum, default_value = "dynode-rk4")]
    model: ModelPreset,
    /// A model config file (RON `ModelConfig`), instead of a preset.
    #[arg(long, conflicts_with = "model")]
    model_config: Option<PathBuf>,
    /// The data set's name in the summary and reports (default: the file's stem).
    #[arg(long)]
    name: Option<String>,
    /// Training iterations (overrides the model config).
    #[arg(long)]
    iterations: Option<u64>,
    /// Hidden widths, comma-separated (overrides the model config); given once.
    #[arg(long, value_delimiter = ',', action = clap::ArgAction::Set)]
    hidden: Option<Vec<usize>>,
    /// Seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Steps of each held-out sequence (default 50).
    #[arg(long)]
    eval_steps: Option<usize>,
    /// Held-out sequences at most (default 10).
    #[arg(long)]
    eval_sequences: Option<usize>,
    /// Run directory.
    #[arg(long)]
    out: PathBuf,
    /// Stop after this many iterations (with a checkpoint), as if interrupted.
    #[arg(long)]
    stop_after: Option<u64>,
}

#[derive(Args, Debug)]
struct PredictArgs {
    /// A `dynode fit` run directory.
    #[arg(long)]
    model: PathBuf,
    /// A data file (or directory) with the run's state, action (and time, episode) columns;
    /// only each episode's first state is read.
    #[arg(long)]
    data: PathBuf,
    /// Output file: `.csv` (file, row, episode, time, states) or `.npy` (`float64 [rows,
    /// states]`). Refused if it exists (never replaced); missing directories are created.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct ExportArgs {
    /// A finished run directory (`dynode fit` or `train-model`).
    #[arg(long)]
    model: PathBuf,
    /// Output directory for model.safetensors and model.json.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct CollectArgs {
    /// Task name (see `dynode tasks`).
    #[arg(long)]
    task: String,
    /// Number of transitions to collect.
    #[arg(long, default_value_t = 1000)]
    samples: usize,
    /// Longest rollout.
    #[arg(long, default_value_t = 200)]
    max_len: usize,
    /// Seed (combined with the task name, as for training data).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output JSON file: refused if it exists (never replaced); missing directories are
    /// created.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ModelPreset {
    /// The NN baseline (one-step MLP).
    Nn,
    /// DyNODE with Euler, H = 20.
    DynodeEuler,
    /// DyNODE with RK4, H = 7.
    DynodeRk4,
}

#[derive(Args, Debug)]
struct TrainModelArgs {
    /// A run config (RON, e.g. a run directory's config.ron); the task, model, samples, seed,
    /// iterations and hidden flags are then not allowed (the config says them).
    #[arg(long, conflicts_with_all = ["task", "model", "model_config", "samples", "seed", "iterations", "hidden"])]
    config: Option<PathBuf>,
    /// Task name.
    #[arg(long, default_value = "cartpole-swingup")]
    task: String,
    /// Model preset.
    #[arg(long, value_enum, default_value = "dynode-rk4")]
    model: ModelPreset,
    /// A model config file (RON `ModelConfig`), instead of a preset.
    #[arg(long, conflicts_with = "model")]
    model_config: Option<PathBuf>,
    /// Training transitions.
    #[arg(long, default_value_t = 1000)]
    samples: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Training iterations (overrides the model config).
    #[arg(long)]
    iterations: Option<u64>,
    /// Hidden widths, comma-separated (overrides the model config); given once.
    #[arg(long, value_delimiter = ',', action = clap::ArgAction::Set)]
    hidden: Option<Vec<usize>>,
    /// Run directory.
    #[arg(long)]
    out: PathBuf,
    /// Stop after this many iterations (with a checkpoint), as if interrupted.
    #[arg(long)]
    stop_after: Option<u64>,
}

#[derive(Args, Debug)]
struct EvaluateArgs {
    /// A run directory (holding config.ron and checkpoint.json).
    run: PathBuf,
    /// Held-out sequences (default: the run's protocol).
    #[arg(long)]
    sequences: Option<usize>,
    /// Steps of each sequence (default: the run's protocol; `--horizon` is the old name).
    #[arg(long, alias = "horizon")]
    steps: Option<usize>,
    /// Evaluation seed (default: the run's protocol).
    #[arg(long)]
    eval_seed: Option<u64>,
    /// Write the evaluation report here as JSON: refused if the file exists (never replaced);
    /// missing directories are created.
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct TrainAgentArgs {
    /// Agent config (RON: tasks, algorithms, seeds, rl, output), e.g. configs/quick/fig8.ron.
    #[arg(long)]
    config: PathBuf,
    /// Output directory (runs go to DIR/runs/<task>/<algorithm>/seed<seed>).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    runs: RunsArgs,
    /// Stop every run at the first multiple of output.log_every env steps at or after this
    /// many (with a checkpoint), as if interrupted.
    #[arg(long)]
    stop_after: Option<u64>,
}

#[derive(Args, Debug)]
struct SweepArgs {
    /// Experiment config (RON), e.g. configs/table1.ron.
    config: PathBuf,
    /// Output directory (runs go to DIR/runs/<task>/<model>/n<samples>/seed<seed>).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    runs: RunsArgs,
    /// Stop every run after this many iterations (with a checkpoint), as if interrupted.
    #[arg(long)]
    stop_after: Option<u64>,
}

/// The options `sweep` and `train-agent` share: which of the config's runs run here (all, one
/// or none) and how.
#[derive(Args, Debug)]
struct RunsArgs {
    /// Parallel runs (default: the number of cores).
    #[arg(long, value_parser = at_least_one)]
    jobs: Option<usize>,
    /// Write a Slurm job-array script to this file instead of running (an earlier dynode
    /// script there is replaced, any other file refused).
    #[arg(long)]
    slurm: Option<PathBuf>,
    /// Run only the run with this index (0-based; used by the Slurm script).
    #[arg(long)]
    index: Option<usize>,
    /// Print the indices of the runs without a summary yet, comma-separated, and run nothing
    /// (what the Slurm script's submit step submits).
    #[arg(long, conflicts_with_all = ["slurm", "index"])]
    pending: bool,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
}

impl RunsArgs {
    /// The runs `--slurm`, `--pending` and `--index` select, for the Slurm script's `command`.
    fn selection(&self, command: SlurmCommand) -> Selection<'_> {
        Selection {
            command,
            slurm: self.slurm.as_deref(),
            index: self.index,
            pending: self.pending,
        }
    }

    /// Runs `specs` (the selected runs) here, under `out`.
    fn run_locally<J: Job>(&self, specs: &[J], out: &Path, stop_after: Option<u64>) -> Result<()> {
        let whole = self.index.is_none();
        sweep::run_locally(specs, out, whole, self.jobs, stop_after, self.quiet)
    }
}

#[derive(Args, Debug)]
struct ReportArgs {
    /// Run directories, directories containing them (searched recursively), or earlier
    /// reports' runs.csv files (their numbers only: no Figure 4 from them).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Output directory for table1.md, runs.csv and the PNGs (not a run directory, nor the
    /// data directory of a `dynode fit` run reported).
    #[arg(long)]
    out: PathBuf,
    /// Training-set size of Figure 4 (the closest present is used).
    #[arg(long, default_value_t = 1000)]
    fig4_samples: usize,
    /// Also report unfinished agent runs, at their last checkpoint (their evaluations so far):
    /// to look at a long experiment while it runs, or between its parts.
    #[arg(long)]
    partial: bool,
}

#[derive(Args, Debug)]
struct ReproduceArgs {
    /// Which table or figure.
    #[arg(value_enum)]
    target: Target,
    /// The quick profile (fewer tasks, seeds and iterations): minutes, where a full profile takes
    /// hours (Table 1 ~4 h on two cores; README.md lists each).
    #[arg(long)]
    quick: bool,
    /// Output directory: everything the command writes goes under it.
    #[arg(long)]
    out: PathBuf,
    /// Parallel runs (default: the number of cores).
    #[arg(long, value_parser = at_least_one)]
    jobs: Option<usize>,
    /// Use this experiment config instead of the shipped one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Write a Slurm script to this file instead of running: `bash FILE` submits the runs
    /// without a summary yet as a job array (one run per task) and an aggregation job
    /// (afterok) that writes the report; run it again after a failure. An earlier dynode
    /// script there is replaced, any other file refused.
    #[arg(long)]
    slurm: Option<PathBuf>,
}

impl From<ReproduceArgs> for Settings {
    fn from(a: ReproduceArgs) -> Settings {
        Settings {
            target: a.target,
            quick: a.quick,
            out: a.out,
            jobs: a.jobs,
            config: a.config,
            quiet: a.quiet,
            slurm: a.slurm,
        }
    }
}

/// Runs the CLI on `args` (the first one is the program name), printing to stdout. Returns the
/// process's result; a usage error is a [`clap::Error`] (print it with its own `print`).
pub fn main_with_args<I, T>(args: I) -> Result<()>
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    main_with_output(args, &mut std::io::stdout().lock())
}

/// [`main_with_args`] with the lines going to `w`.
pub fn main_with_output<I, T>(args: I, w: &mut dyn Write) -> Result<()>
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let mut out = Output::new(w);
    let result = run_cli(args, &mut out);
    let printed = out.finish();
    result?;
    Ok(printed?)
}

fn run_cli<I, T>(args: I, out: &mut Output) -> Result<()>
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(c) => c,
        Err(e) => {
            if matches!(
                e.kind(),
                clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion
            ) {
                out.write(format_args!("{}", e.render()));
                return Ok(());
            }
            return Err(e.into());
        }
    };
    match cli.command {
        Command::Collect(a) => collect(a, out),
        Command::TrainModel(a) => train_model(a, out),
        Command::Evaluate(a) => evaluate_cmd(a, out),
        Command::TrainAgent(a) => train_agent(a, out),
        Command::Sweep(a) => sweep_cmd(a, out),
        Command::Report(a) => report_cmd(a, out),
        Command::Reproduce(a) => crate::reproduce::reproduce(&a.into(), out),
        Command::Fit(a) => fit_cmd(a, out),
        Command::Predict(a) => predict_cmd(a, out),
        Command::Export(a) => export_cmd(a, out),
        Command::Tasks => {
            for name in crate::tasks::all() {
                match crate::tasks::task_info(name) {
                    Ok(t) => outln!(
                        out,
                        "{:24} obs {} act {} dt {} s, {} steps  ({})",
                        t.name,
                        t.observation_spec.dim(),
                        t.action_spec.dim(),
                        t.control_timestep,
                        t.max_episode_steps,
                        t.peer
                    ),
                    Err(e) => outln!(out, "{name:24} not available: {e}"),
                }
            }
            Ok(())
        }
    }
}

/// The fit config of `dynode fit`'s flags (or its `--config` file with the flags that override
/// it), and the path that names it in messages.
fn fit_config(a: &FitArgs) -> Result<(FitConfig, PathBuf)> {
    let (mut config, path) = match &a.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            match parse_ron::<FitConfig>(&text, path) {
                Ok(config) => (config, path.clone()),
                // A run directory's config.ron is the run itself, which train-model runs.
                Err(e) if parse_ron::<RunSpec>(&text, path).is_ok() => bail!(
                    "{}: a run's config.ron (one run of a fit), not a fit config: run it with \
                     `dynode train-model --config {} --out DIR` ({e:#})",
                    path.display(),
                    path.display()
                ),
                Err(e) => return Err(e.into()),
            }
        }
        None => {
            let data = a.data.clone().context("--data is required")?;
            let model = match &a.model_config {
                Some(path) => {
                    let text = std::fs::read_to_string(path)
                        .with_context(|| format!("reading {}", path.display()))?;
                    parse_ron::<ModelConfig>(&text, path)?
                }
                None => preset(a.model),
            };
            let name = a.name.clone().unwrap_or_else(|| {
                data.file_stem()
                    .map_or_else(|| "data".into(), |s| s.to_string_lossy().into_owned())
            });
            let config = FitConfig {
                name,
                data: LogSource {
                    path: data,
                    state: a.state.clone(),
                    action: a.action.clone(),
                    time: a.time.clone(),
                    episode: a.episode.clone(),
                    dt: a.dt,
                    max_gap: a.max_gap,
                    held_out: a.held_out,
                },
                model,
                seed: 0,
                eval: crate::config::fit::default_eval(),
                output: OutputConfig::default(),
            };
            (config, PathBuf::from("<command line>"))
        }
    };
    if let Some(it) = a.iterations {
        config.model.iterations = it;
    }
    if let Some(h) = a.hidden.clone() {
        config.model.hidden = h;
    }
    if let Some(s) = a.seed {
        config.seed = s;
    }
    if let Some(s) = a.eval_steps {
        config.eval.steps = s;
    }
    if let Some(s) = a.eval_sequences {
        config.eval.sequences = s;
    }
    Ok((config, path))
}

fn preset(p: ModelPreset) -> ModelConfig {
    match p {
        ModelPreset::Nn => ModelConfig::nn(),
        ModelPreset::DynodeEuler => ModelConfig::dynode_euler(),
        ModelPreset::DynodeRk4 => ModelConfig::dynode_rk4(),
    }
}

fn fit_cmd(a: FitArgs, out: &mut Output) -> Result<()> {
    let (config, path) = fit_config(&a)?;
    check_fit_paths(&config.data.path, &a.out)?;
    // Everything is read and validated here, before any directory is touched.
    let (spec, data) = config.spec(&path)?;
    // The same fit on files that changed since: say so (the run directory refuses the new spec
    // in any case, and is never overwritten).
    if let Ok(old) = read_spec::<RunSpec>(&a.out)
        && let (Some(was), Some(now)) = (&old.logs, &spec.logs)
        && was.source == now.source
        && was.digest != now.digest
    {
        bail!(
            "{}: the data changed since the run in {} was set up from them (SHA-256 {} then, {} \
             now): fit them into another --out directory, or delete {} to start over",
            now.source.path.display(),
            a.out.display(),
            was.digest,
            now.digest,
            a.out.display()
        );
    }
    let steps = if data.train.is_timed() {
        format!("at irregular steps (median {:.4} s)", data.dt)
    } else {
        format!("of {} s", data.dt)
    };
    let about = format!(
        "{} training transitions {steps}, {} held-out sequence{} of {} steps: ",
        data.train.transitions(),
        data.held_out.sequences,
        if data.held_out.sequences == 1 {
            ""
        } else {
            "s"
        },
        data.held_out.steps,
    );
    execute_run(&spec, &a.out, a.stop_after, &about, out)
}

/// Refuses a fit whose run directory `out` would be mixed with its `data`: `out` equal to or
/// inside a data directory (the run's metrics.csv would be read as data by the next fit of that
/// directory), or the data inside `out` (the run directory would hold files that are not the
/// run's).
fn check_fit_paths(data: &Path, out: &Path) -> Result<()> {
    let (d, o) = (data.display(), out.display());
    if data.is_dir() && crate::rundir::is_within(out, data) {
        bail!(
            "--out {o}: is the data directory {d} or inside it: the run's files (metrics.csv, \
             ...) would be read as data by the next fit of {d}; choose an --out directory \
             outside it"
        );
    }
    if crate::rundir::is_within(data, out) {
        bail!(
            "--out {o}: holds the data {d}: a run directory holds only its run's files; choose \
             an --out directory that does not contain the data, or move the data out of it"
        );
    }
    Ok(())
}

/// Executes (or resumes, or skips) the model run of `spec` in `dir` and prints its result
/// line, `about` before its MPE.
fn execute_run(
    spec: &RunSpec,
    dir: &Path,
    stop_after: Option<u64>,
    about: &str,
    out: &mut Output,
) -> Result<()> {
    let t = Instant::now();
    match run::execute(spec, dir, &RunOptions { stop_after })? {
        RunOutcome::Finished(s) | RunOutcome::Skipped(s) => {
            outln!(
                out,
                "{}: {about}MPE {:.4} (normalized {:.4}, no-change {:.4}), {:.1} s -> {}",
                spec.label(),
                s.eval.mpe,
                s.eval.normalized_mpe,
                s.no_change_mpe,
                t.elapsed().as_secs_f64(),
                dir.display()
            );
        }
        RunOutcome::Stopped(it) => outln!(
            out,
            "{}: stopped at iteration {it}; run the same command again to resume",
            spec.label()
        ),
    }
    Ok(())
}

/// The finished run in `dir` and its model.
fn finished_run(dir: &Path) -> Result<(RunSpec, Box<dyn dynode_dynamics::DynamicsModel>)> {
    if !dir.join(crate::rundir::files::CONFIG).is_file() {
        bail!(
            "{}: not a run directory (no {}): name the --out directory of a finished `dynode \
             fit` or `dynode train-model` run",
            dir.display(),
            crate::rundir::files::CONFIG
        );
    }
    let spec: RunSpec = read_spec(dir)?;
    if !dir.join(crate::rundir::files::SUMMARY).is_file() {
        bail!(
            "{}: the run has not finished (no summary.json): run its command again to resume it",
            dir.display()
        );
    }
    let model = run::load_run_model(dir, &spec)?;
    Ok((spec, model))
}

fn predict_cmd(a: PredictArgs, out: &mut Output) -> Result<()> {
    let (spec, model) = finished_run(&a.model)?;
    let Some(logs) = &spec.logs else {
        bail!(
            "{}: a run of the task {}, not of logged data: `dynode predict` reads files with \
                 the columns of a `dynode fit` run",
            a.model.display(),
            spec.task
        );
    };
    let ext = a
        .out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("csv" | "npy")) {
        bail!("--out {}: name a .csv or .npy file", a.out.display());
    }
    check_new_output(&a.out)?;
    // `fit --data DIR` reads every .csv/.npy file directly in DIR: a prediction written there
    // would be read as data by the next fit (of the data predicted from, or the run's own).
    let out_dir = match a.out.parent() {
        Some(p) if !p.as_os_str().is_empty() => crate::rundir::resolved_path(p),
        _ => crate::rundir::resolved_path(Path::new(".")),
    };
    for data in [&a.data, &logs.source.path] {
        if data.is_dir() && out_dir == crate::rundir::resolved_path(data) {
            bail!(
                "--out {}: is in the data directory {}, whose .csv and .npy files `dynode fit \
                 --data` reads as data: the next fit would read the prediction; write it \
                 elsewhere",
                a.out.display(),
                data.display()
            );
        }
    }
    let source = crate::logdata::LogSource {
        path: a.data.clone(),
        ..logs.source.clone()
    };
    let pred = crate::logdata::predict_episodes(model.as_ref(), &source)?;
    let bytes = if ext.as_deref() == Some("csv") {
        pred.to_csv()?
    } else {
        pred.to_npy()?
    };
    write_new_output(&a.out, &bytes)?;
    let episodes = pred.rows.last().map_or(0, |r| r.episode + 1);
    outln!(
        out,
        "{}: {} rows of {episodes} episodes predicted open loop -> {}",
        spec.model.name(),
        pred.rows.len(),
        a.out.display()
    );
    Ok(())
}

fn export_cmd(a: ExportArgs, out: &mut Output) -> Result<()> {
    let (spec, model) = finished_run(&a.model)?;
    let names = match &spec.logs {
        Some(l) => crate::export::Names {
            state: l.source.state.clone(),
            action: l.source.action.clone(),
            time: l.source.time.clone(),
        },
        None => {
            let t = crate::tasks::task_info(&spec.task)?;
            crate::export::Names {
                state: t.observation_spec.names.clone(),
                action: t.action_spec.names.clone(),
                time: None,
            }
        }
    };
    for p in crate::export::export(model.as_ref(), &names, &a.out)? {
        outln!(out, "wrote:  {}", p.display());
    }
    Ok(())
}

/// A count that must be at least 1 (`--jobs`): 0 is refused, not quietly read as 1.
fn at_least_one(s: &str) -> std::result::Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

/// The canonical name of a `--task` flag's value; the error names the flag.
fn task_flag(task: &str) -> Result<&'static str> {
    crate::tasks::canonical(task).with_context(|| format!("--task {task}"))
}

fn collect(a: CollectArgs, out: &mut Output) -> Result<()> {
    let name = task_flag(&a.task)?;
    if a.samples == 0 {
        bail!("--samples 0: must be at least 1");
    }
    crate::config::check_samples(a.samples)
        .map_err(|why| anyhow::anyhow!("--samples {}: {why}", a.samples))?;
    if a.max_len == 0 {
        bail!("--max-len 0: must be at least 1 (0 collects nothing)");
    }
    // Before collecting, which may take a while.
    check_new_output(&a.out)?;
    let mut env = crate::tasks::make(name)?;
    let trajs = data::training_data(env.as_mut(), name, a.samples, a.max_len, a.seed)?;
    let json = serde_json::to_vec(&trajs).context("serialising trajectories")?;
    write_new_output(&a.out, &json)?;
    outln!(
        out,
        "{} rollouts, {} transitions of {name} -> {}",
        trajs.len(),
        trajs.iter().map(|t| t.len()).sum::<usize>(),
        a.out.display()
    );
    Ok(())
}

fn train_model(a: TrainModelArgs, out: &mut Output) -> Result<()> {
    let spec: RunSpec = if let Some(path) = &a.config {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let spec: RunSpec = parse_ron(&text, path)?;
        // The experiment-config rules (the error names the file and field).
        spec.validate(path)?;
        spec
    } else {
        let mut model = match &a.model_config {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                parse_ron::<ModelConfig>(&text, path)?
            }
            None => preset(a.model),
        };
        if let Some(it) = a.iterations {
            model.iterations = it;
        }
        if let Some(h) = a.hidden.clone() {
            model.hidden = h;
        }
        model.seed = a.seed;
        let spec = RunSpec {
            training_rules: model.training_rules(),
            experiment: "train-model".into(),
            task: crate::tasks::canonical(&a.task).map_or_else(|_| a.task.clone(), str::to_string),
            model,
            samples: a.samples,
            seed: a.seed,
            data: DataConfig::default(),
            eval: EvalConfig::default(),
            output: OutputConfig::default(),
            logs: None,
        };
        spec.validate(Path::new("<command line>"))
            .map_err(|e| flag_error(e, &a))?;
        spec
    };
    execute_run(&spec, &a.out, a.stop_after, "", out)
}

/// A validation error of `train-model`'s flags, naming the flag (or the `--model-config` file)
/// instead of the equivalent config's field.
fn flag_error(e: ConfigError, a: &TrainModelArgs) -> anyhow::Error {
    let ConfigError::Invalid { field, reason, .. } = &e else {
        return e.into();
    };
    let hidden = || {
        let h = a.hidden.as_deref().unwrap_or_default();
        h.iter().map(usize::to_string).collect::<Vec<_>>().join(",")
    };
    let flag = match field.as_str() {
        "task" => format!("--task {}", a.task),
        "samples" => format!("--samples {}", a.samples),
        "eval.seed" => {
            let why = "is the seed of the held-out evaluation data: use another";
            return anyhow::anyhow!("--seed {}: {why}", a.seed);
        }
        "model.iterations" if a.iterations.is_some() => {
            format!("--iterations {}", a.iterations.unwrap_or_default())
        }
        f if f.starts_with("model.hidden") && a.hidden.is_some() => {
            format!("--hidden {}: {}", hidden(), &f["model.".len()..])
        }
        f if f.starts_with("model.") => match &a.model_config {
            Some(p) => format!("{}: field `{}`", p.display(), &f["model.".len()..]),
            None => {
                let preset = a
                    .model
                    .to_possible_value()
                    .map(|v| v.get_name().to_string());
                format!(
                    "--model {}: field `{}`",
                    preset.unwrap_or_default(),
                    &f["model.".len()..]
                )
            }
        },
        _ => return e.into(),
    };
    anyhow::anyhow!("{flag}: {reason}")
}

fn evaluate_cmd(a: EvaluateArgs, out: &mut Output) -> Result<()> {
    let spec: RunSpec = read_spec(&a.run)?;
    let mut eval = spec.eval.clone();
    if let Some(s) = a.sequences {
        eval.sequences = s;
    }
    if let Some(h) = a.steps {
        eval.steps = h;
    }
    if let Some(s) = a.eval_seed {
        eval.seed = s;
    }
    if eval.sequences == 0 || eval.steps == 0 {
        bail!(
            "--sequences {} --steps {}: both must be at least 1",
            eval.sequences,
            eval.steps
        );
    }
    eval.check_sizes().map_err(|(field, why)| {
        let v = if field == "sequences" {
            eval.sequences
        } else {
            eval.steps
        };
        anyhow::anyhow!("--{field} {v}: {why}")
    })?;
    // Checked before the evaluation, which may take a while: the report never replaces a file
    // (`--out RUN/summary.json` would corrupt the run).
    if let Some(out) = &a.out {
        check_new_output(out)?;
    }
    let (iteration, rep) = run::reevaluate(&a.run, &spec, &eval)?;
    // The sequences evaluated: logged data may hold fewer than asked for.
    let evaluated = rep.per_sequence.len();
    let fewer = if evaluated < eval.sequences {
        format!(
            " (the held-out data hold {evaluated} of the {} asked for)",
            eval.sequences
        )
    } else {
        String::new()
    };
    outln!(
        out,
        "{} (iteration {}): MPE {:.4}, normalized MPE {:.4} over {evaluated} x {} steps{fewer}",
        spec.label(),
        iteration,
        rep.mpe,
        rep.normalized_mpe,
        eval.steps
    );
    if let Some(out) = a.out {
        write_new_output(&out, &serde_json::to_vec_pretty(&rep)?)?;
    }
    Ok(())
}

fn sweep_cmd(a: SweepArgs, out: &mut Output) -> Result<()> {
    let config = ModelAccuracyConfig::load(&a.config)?;
    let selection = a.runs.selection(SlurmCommand::Sweep);
    let Some(specs) = selection.select(&config.name, &a.config, &a.out, config.runs(), out)? else {
        return Ok(());
    };
    a.runs.run_locally(&specs, &a.out, a.stop_after)
}

fn train_agent(a: TrainAgentArgs, out: &mut Output) -> Result<()> {
    let config = AgentConfig::load(&a.config)?;
    // The name rules of every experiment config (agent configs too).
    crate::config::validate_name(&config.name, &a.config)?;
    let selection = a.runs.selection(SlurmCommand::TrainAgent);
    let Some(specs) = selection.select(&config.name, &a.config, &a.out, config.runs(), out)? else {
        return Ok(());
    };
    // Only the tasks of the runs selected: a Slurm array task runs one run.
    let tasks: std::collections::BTreeSet<&str> = specs.iter().map(|s| s.task.as_str()).collect();
    for t in tasks {
        crate::tasks::check_available(t)?;
    }
    a.runs.run_locally(&specs, &a.out, a.stop_after)?;
    if !a.runs.quiet {
        outln!(
            out,
            "{} agent runs in {}/runs/<task>/<algorithm>/seed<seed>; aggregate with `dynode \
             report {} --out DIR`",
            specs.len(),
            a.out.display(),
            a.out.display()
        );
    }
    Ok(())
}

fn report_cmd(a: ReportArgs, out: &mut Output) -> Result<()> {
    crate::rundir::refuse_run_dir_as_out("--out", &a.out)?;
    let c = if a.partial {
        crate::agent::collect_partial(&a.runs)?
    } else {
        crate::results::collect(&a.runs)?
    };
    // Nothing at all to report is a wrong path, not an empty table (unfinished runs alone are
    // reported: the report lists them).
    if c.dirs.is_empty() && c.csv_files.is_empty() {
        let paths: Vec<String> = a.runs.iter().map(|p| p.display().to_string()).collect();
        bail!(
            "{}: no run directory (one holding config.ron) and no runs.csv found; name the \
             directories a sweep wrote its runs into",
            paths.join(", ")
        );
    }
    // Not into the data directory of a fit reported either: its next fit would read runs.csv
    // as data.
    for d in &c.dirs {
        if let Ok(spec) = read_spec::<RunSpec>(d)
            && let Some(logs) = &spec.logs
            && logs.source.path.is_dir()
            && crate::rundir::is_within(&a.out, &logs.source.path)
        {
            bail!(
                "--out {}: is the data directory {} of the run {} or inside it: its next fit \
                 would read the report's files (runs.csv) as data; choose another --out",
                a.out.display(),
                logs.source.path.display(),
                d.display()
            );
        }
    }
    report::write_report(&c, &a.out, a.fig4_samples)?.print(out);
    Ok(())
}
