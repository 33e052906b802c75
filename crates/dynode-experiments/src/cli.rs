//! The `dynode` command-line interface (clap). [`main_with_args`] runs it in-process (the
//! binary and the end-to-end tests both call it); [`main_with_output`] sends its lines to any
//! writer.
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
use dynode_dynamics::{ModelConfig, evaluate, load_model};

use crate::agent::AgentConfig;
use crate::config::{
    ConfigError, ConfigFile, DataConfig, EvalConfig, ModelAccuracyConfig, OutputConfig, parse_ron,
    to_ron,
};
use crate::fig3::Fig3Config;
use crate::outln;
use crate::output::{Output, note};
use crate::run::{self, RunOptions, RunOutcome, RunSpec};
use crate::rundir::{files, lock_dir, write_atomic};
use crate::sweep::SlurmCommand;
use crate::{data, report, sweep};

#[derive(Parser, Debug)]
#[command(
    name = "dynode",
    version,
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
    /// List the available tasks.
    Tasks,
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
    /// Output JSON file.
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
    /// A run config (RON, e.g. a run directory's config.ron); other flags are then ignored.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Task name.
    #[arg(long, default_value = "cartpole-swingup")]
    task: String,
    /// Model preset.
    #[arg(long, value_enum, default_value = "dynode-rk4")]
    model: ModelPreset,
    /// A model config file (RON `ModelConfig`), instead of a preset.
    #[arg(long)]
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
    /// Hidden widths, comma-separated (overrides the model config).
    #[arg(long, value_delimiter = ',')]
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
    /// Sequence length (default: the run's protocol).
    #[arg(long)]
    horizon: Option<usize>,
    /// Evaluation seed (default: the run's protocol).
    #[arg(long)]
    eval_seed: Option<u64>,
    /// Write the evaluation report here as JSON.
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
    /// Parallel runs (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Write a Slurm job-array script to this file instead of running.
    #[arg(long)]
    slurm: Option<PathBuf>,
    /// Run only the run with this index (0-based; used by the Slurm script).
    #[arg(long)]
    index: Option<usize>,
    /// Stop every run at the first multiple of output.log_every env steps at or after this
    /// many (with a checkpoint), as if interrupted.
    #[arg(long)]
    stop_after: Option<u64>,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct SweepArgs {
    /// Experiment config (RON), e.g. configs/table1.ron.
    config: PathBuf,
    /// Output directory (runs go to DIR/runs/<task>/<model>/n<samples>/seed<seed>).
    #[arg(long)]
    out: PathBuf,
    /// Parallel runs (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Write a Slurm job-array script to this file instead of running.
    #[arg(long)]
    slurm: Option<PathBuf>,
    /// Run only the run with this index (0-based; used by the Slurm script).
    #[arg(long)]
    index: Option<usize>,
    /// Stop every run after this many iterations (with a checkpoint), as if interrupted.
    #[arg(long)]
    stop_after: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct ReportArgs {
    /// Run directories, or directories containing them (searched recursively).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Output directory for table1.md, runs.csv and the PNGs.
    #[arg(long)]
    out: PathBuf,
    /// Training-set size of Figure 4 (the closest present is used).
    #[arg(long, default_value_t = 1000)]
    fig4_samples: usize,
}

/// What `reproduce` can reproduce.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Target {
    /// Table 1: MPE of the NN baseline, DyNODE-Euler and DyNODE-RK4 at 200, 500 and 3000
    /// samples on the paper's tasks (configs/table1.ron).
    Table1,
    /// Figure 2: MPE vs training samples.
    Fig2,
    /// Figure 3: MountainCar phase space of a SAC policy's data, true and reconstructed.
    Fig3,
    /// Figure 4: prediction error vs horizon, 1000 samples.
    Fig4,
    /// Figure 8: SAC vs MVE-SAC vs DyNODE-SAC learning curves.
    Fig8,
}

impl Target {
    fn name(self) -> &'static str {
        match self {
            Target::Table1 => "table1",
            Target::Fig2 => "fig2",
            Target::Fig3 => "fig3",
            Target::Fig4 => "fig4",
            Target::Fig8 => "fig8",
        }
    }
}

#[derive(Args, Debug)]
struct ReproduceArgs {
    /// Which table or figure.
    #[arg(value_enum)]
    target: Target,
    /// The quick profile (fewer tasks, seeds and iterations; minutes instead of an hour).
    #[arg(long)]
    quick: bool,
    /// Output directory: everything the command writes goes under it.
    #[arg(long)]
    out: PathBuf,
    /// Parallel runs (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Use this experiment config instead of the shipped one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// The shipped config of a target: (its path for messages, its text), embedded at build time.
pub fn shipped_config(target: Target, quick: bool) -> (&'static str, &'static str) {
    match (target, quick) {
        (Target::Table1, false) => (
            "configs/table1.ron",
            include_str!("../../../configs/table1.ron"),
        ),
        (Target::Table1, true) => (
            "configs/quick/table1.ron",
            include_str!("../../../configs/quick/table1.ron"),
        ),
        (Target::Fig2, false) => (
            "configs/fig2.ron",
            include_str!("../../../configs/fig2.ron"),
        ),
        (Target::Fig2, true) => (
            "configs/quick/fig2.ron",
            include_str!("../../../configs/quick/fig2.ron"),
        ),
        (Target::Fig4, false) => (
            "configs/fig4.ron",
            include_str!("../../../configs/fig4.ron"),
        ),
        (Target::Fig4, true) => (
            "configs/quick/fig4.ron",
            include_str!("../../../configs/quick/fig4.ron"),
        ),
        (Target::Fig3, false) => (
            "configs/fig3.ron",
            include_str!("../../../configs/fig3.ron"),
        ),
        (Target::Fig3, true) => (
            "configs/quick/fig3.ron",
            include_str!("../../../configs/quick/fig3.ron"),
        ),
        (Target::Fig8, false) => (
            "configs/fig8.ron",
            include_str!("../../../configs/fig8.ron"),
        ),
        (Target::Fig8, true) => (
            "configs/quick/fig8.ron",
            include_str!("../../../configs/quick/fig8.ron"),
        ),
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
        Command::Reproduce(a) => reproduce(a, out).map(|_| ()),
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
    let mut env = crate::tasks::make(name)?;
    let trajs = data::training_data(env.as_mut(), name, a.samples, a.max_len, a.seed)?;
    if let Some(p) = a.out.parent()
        && !p.as_os_str().is_empty()
    {
        std::fs::create_dir_all(p).with_context(|| format!("creating {}", p.display()))?;
    }
    let json = serde_json::to_vec(&trajs).context("serialising trajectories")?;
    write_atomic(&a.out, &json)?;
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
        // Validate through the experiment-config rules (names the file and field).
        experiment_of(&spec).validate(path)?;
        spec
    } else {
        let mut model = match &a.model_config {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                parse_ron::<ModelConfig>(&text, path)?
            }
            None => match a.model {
                ModelPreset::Nn => ModelConfig::nn(),
                ModelPreset::DynodeEuler => ModelConfig::dynode_euler(),
                ModelPreset::DynodeRk4 => ModelConfig::dynode_rk4(),
            },
        };
        if let Some(it) = a.iterations {
            model.iterations = it;
        }
        if let Some(h) = a.hidden.clone() {
            model.hidden = h;
        }
        model.seed = a.seed;
        let exp = ModelAccuracyConfig {
            name: "train-model".into(),
            tasks: vec![a.task.clone()],
            models: vec![model],
            samples: vec![a.samples],
            seeds: vec![a.seed],
            data: DataConfig::default(),
            eval: EvalConfig::default(),
            output: OutputConfig::default(),
        };
        exp.validate(Path::new("<command line>"))
            .map_err(|e| flag_error(e, &a))?;
        exp.runs().remove(0)
    };
    let t = Instant::now();
    let opts = RunOptions {
        stop_after: a.stop_after,
    };
    match run::execute(&spec, &a.out, &opts)? {
        RunOutcome::Finished(s) | RunOutcome::Skipped(s) => {
            outln!(
                out,
                "{}: MPE {:.4} (normalized {:.4}, no-change {:.4}), {:.1} s -> {}",
                spec.label(),
                s.eval.mpe,
                s.eval.normalized_mpe,
                s.no_change_mpe,
                t.elapsed().as_secs_f64(),
                a.out.display()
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
        "tasks[0]" => format!("--task {}", a.task),
        "samples[0]" => format!("--samples {}", a.samples),
        "eval.seed" => {
            let why = "is the seed of the held-out evaluation data: use another";
            return anyhow::anyhow!("--seed {}: {why}", a.seed);
        }
        "models[0].iterations" if a.iterations.is_some() => {
            format!("--iterations {}", a.iterations.unwrap_or_default())
        }
        f if f.starts_with("models[0].hidden") && a.hidden.is_some() => {
            format!("--hidden {}: {}", hidden(), &f["models[0].".len()..])
        }
        f if f.starts_with("models[0].") => match &a.model_config {
            Some(p) => format!("{}: field `{}`", p.display(), &f["models[0].".len()..]),
            None => {
                let preset = a
                    .model
                    .to_possible_value()
                    .map(|v| v.get_name().to_string());
                format!(
                    "--model {}: field `{}`",
                    preset.unwrap_or_default(),
                    &f["models[0].".len()..]
                )
            }
        },
        _ => return e.into(),
    };
    anyhow::anyhow!("{flag}: {reason}")
}

/// A one-run experiment config equivalent to `spec` (for validation).
fn experiment_of(spec: &RunSpec) -> ModelAccuracyConfig {
    ModelAccuracyConfig {
        name: spec.experiment.clone(),
        tasks: vec![spec.task.clone()],
        models: vec![spec.model.clone()],
        samples: vec![spec.samples],
        seeds: vec![spec.seed],
        data: spec.data.clone(),
        eval: spec.eval.clone(),
        output: spec.output.clone(),
    }
}

fn evaluate_cmd(a: EvaluateArgs, out: &mut Output) -> Result<()> {
    let spec = run::read_spec(&a.run)?;
    let mut eval = spec.eval.clone();
    if let Some(s) = a.sequences {
        eval.sequences = s;
    }
    if let Some(h) = a.horizon {
        eval.horizon = h;
    }
    if let Some(s) = a.eval_seed {
        eval.seed = s;
    }
    if eval.sequences == 0 || eval.horizon == 0 {
        bail!(
            "--sequences {} --horizon {}: both must be at least 1",
            eval.sequences,
            eval.horizon
        );
    }
    eval.check_sizes().map_err(|(field, why)| {
        let v = if field == "sequences" {
            eval.sequences
        } else {
            eval.horizon
        };
        anyhow::anyhow!("--{field} {v}: {why}")
    })?;
    let ck_path = a.run.join(files::CHECKPOINT);
    let ck = run::load_checkpoint(&ck_path, "")?;
    let task = crate::tasks::task_info(&spec.task)?;
    let (od, ad) = (task.observation_spec.dim(), task.action_spec.dim());
    let hash = crate::rundir::stored_spec_hash(&a.run)?;
    run::check_checkpoint(&spec, &hash, &ck, &ck_path, od, ad)?;
    let model = load_model(&ck.model)
        .with_context(|| format!("restoring checkpoint {}", ck_path.display()))?;
    let mut env = crate::tasks::make(&spec.task)?;
    let trajs = data::eval_trajectories(
        env.as_mut(),
        &spec.task,
        eval.sequences,
        eval.horizon,
        eval.seed,
    )?;
    let set = data::eval_set(&trajs, eval.horizon)?;
    let rep = evaluate(model.as_ref(), &set)
        .with_context(|| format!("evaluating {}", ck_path.display()))?;
    outln!(
        out,
        "{} (iteration {}): MPE {:.4}, normalized MPE {:.4} over {} x {} steps",
        spec.label(),
        model.iteration(),
        rep.mpe,
        rep.normalized_mpe,
        eval.sequences,
        eval.horizon
    );
    if let Some(out) = a.out {
        write_atomic(&out, &serde_json::to_vec_pretty(&rep)?)?;
    }
    Ok(())
}

fn load_experiment(path: &Path) -> Result<ModelAccuracyConfig> {
    Ok(ModelAccuracyConfig::load(path)?)
}

fn sweep_cmd(a: SweepArgs, out: &mut Output) -> Result<()> {
    let config = load_experiment(&a.config)?;
    let slurm = (SlurmCommand::Sweep, a.slurm.as_deref(), a.index);
    let Some(specs) = slurm_or_select(slurm, &config.name, &a.config, &a.out, config.runs(), out)?
    else {
        return Ok(());
    };
    let whole = a.index.is_none();
    run_locally(&specs, &a.out, whole, a.jobs, a.stop_after, a.quiet)
}

/// Runs `specs` under `out` on the local worker pool (`jobs`, default one per core) and fails
/// if any run failed, after every run has had its turn. With `whole` (every run of the config,
/// not one `--index`), `out` is locked for the command: another such command on it is refused.
/// `--index` tasks of a Slurm array share `out` and lock only their run's directory.
fn run_locally<J: sweep::Job>(
    specs: &[J],
    out: &Path,
    whole: bool,
    jobs: Option<usize>,
    stop_after: Option<u64>,
    quiet: bool,
) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let _lock = whole.then(|| lock_dir(out)).transpose()?;
    let opts = RunOptions { stop_after };
    let jobs = jobs.unwrap_or_else(sweep::default_jobs);
    finish_sweep(&sweep::run_sweep(specs, out, jobs, &opts, !quiet))
}

/// `--slurm FILE`: writes the job-array script and returns `None`; `--index I`: only run `I`.
fn slurm_or_select<J>(
    (command, slurm, index): (SlurmCommand, Option<&Path>, Option<usize>),
    name: &str,
    config: &Path,
    out: &Path,
    mut specs: Vec<J>,
    stdout: &mut Output,
) -> Result<Option<Vec<J>>> {
    if let Some(file) = slurm {
        let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("dynode"));
        let script = sweep::slurm_script(command, name, config, out, specs.len(), &exe)?;
        // Slurm opens the log files before the script runs: their directory must exist.
        let logs = out.join("slurm");
        std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
        write_atomic(file, script.as_bytes())?;
        outln!(
            stdout,
            "wrote {} ({} array tasks); submit with `sbatch {}`",
            file.display(),
            specs.len(),
            file.display()
        );
        return Ok(None);
    }
    if let Some(i) = index {
        if i >= specs.len() {
            bail!(
                "--index {i}: the config has {} runs (0..{})",
                specs.len(),
                specs.len()
            );
        }
        specs = vec![specs.swap_remove(i)];
    }
    Ok(Some(specs))
}

fn train_agent(a: TrainAgentArgs, out: &mut Output) -> Result<()> {
    let config = AgentConfig::load(&a.config)?;
    // The name rules of every experiment config (agent configs too).
    crate::config::validate_name(&config.name, &a.config)?;
    let slurm = (SlurmCommand::TrainAgent, a.slurm.as_deref(), a.index);
    let Some(specs) = slurm_or_select(slurm, &config.name, &a.config, &a.out, config.runs(), out)?
    else {
        return Ok(());
    };
    for t in &config.tasks {
        crate::tasks::check_available(t)?;
    }
    let whole = a.index.is_none();
    run_locally(&specs, &a.out, whole, a.jobs, a.stop_after, a.quiet)?;
    if !a.quiet {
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

/// Fails if any run failed, printing each error once: a single failure is the command's error;
/// several are listed on stderr, then counted. (The live progress line only says which run
/// failed.)
fn finish_sweep<J: sweep::Job>(results: &[sweep::SweepResult<J>]) -> Result<()> {
    let errors: Vec<&anyhow::Error> = results
        .iter()
        .filter_map(|r| r.outcome.as_ref().err())
        .collect();
    match errors.as_slice() {
        [] => Ok(()),
        [only] => bail!(
            "1 of {} runs failed (the others are kept): {only:#}",
            results.len()
        ),
        many => {
            for e in many {
                note(format_args!("error: {e:#}"));
            }
            bail!(
                "{} of {} runs failed (each shown above); the others are kept",
                many.len(),
                results.len()
            )
        }
    }
}

fn report_cmd(a: ReportArgs, out: &mut Output) -> Result<()> {
    let c = report::collect(&a.runs)?;
    let files = report::write_report(&c, &a.out, a.fig4_samples)?;
    print_report(&files, out);
    Ok(())
}

fn print_report(f: &report::ReportFiles, out: &mut Output) {
    for p in report_files(f) {
        let note = if f.replaced.contains(&p) {
            " (replaced an earlier, different one)"
        } else {
            ""
        };
        outln!(out, "wrote:  {}{note}", p.display());
    }
    for p in &f.removed {
        outln!(
            out,
            "removed: {} (stale: from an earlier report, not produced now)",
            p.display()
        );
    }
}

/// Writes a reproduction's `config.ron` under `out`, saying when it replaces a different one
/// (an earlier reproduction with another config in the same directory).
fn write_reproduction_config(out: &Path, text: &str) -> Result<()> {
    let path = out.join("config.ron");
    if std::fs::read_to_string(&path).is_ok_and(|old| old != text) {
        note(format_args!(
            "note: replacing {} (an earlier reproduction's config; its runs stay under runs/ \
             and are not part of this report)",
            path.display()
        ));
    }
    write_atomic(&path, text.as_bytes())
}

/// What `reproduce` produced.
#[derive(Debug)]
pub struct Reproduction {
    /// The files written at the top of the output directory (tables, CSVs, plots, recordings).
    pub files: Vec<PathBuf>,
    /// Tasks left out because they cannot run here, with the reason.
    pub unavailable: Unavailable,
    /// Wall-clock seconds of the whole command.
    pub seconds: f64,
}

/// The config text of a reproduction: `--config FILE` or the shipped one, with a label for
/// messages.
fn reproduction_config(a: &ReproduceArgs) -> Result<(String, String)> {
    Ok(match &a.config {
        Some(p) => (
            p.display().to_string(),
            std::fs::read_to_string(p).map_err(|source| crate::config::ConfigError::Io {
                path: p.clone(),
                source,
            })?,
        ),
        None => {
            let (path, text) = shipped_config(a.target, a.quick);
            (format!("{path} (built into this binary)"), text.to_string())
        }
    })
}

/// Splits `tasks` into those that can run here and those that cannot (with the reason);
/// any other error (an unknown name) is returned.
/// Tasks that cannot run here, with the reason.
pub type Unavailable = Vec<(String, String)>;

fn available_tasks(tasks: &[String]) -> Result<(Vec<String>, Unavailable)> {
    let (mut ok, mut missing) = (Vec::new(), Vec::new());
    for t in tasks {
        match crate::tasks::check_available(t) {
            Ok(()) => ok.push(crate::tasks::canonical(t)?.to_string()),
            Err(e) if e.is_unavailable() => {
                missing.push((crate::tasks::canonical(t)?.to_string(), e.to_string()))
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok((ok, missing))
}

fn reproduce(a: ReproduceArgs, out: &mut Output) -> Result<Reproduction> {
    let t = Instant::now();
    let (label, text) = reproduction_config(&a)?;
    let path = PathBuf::from(&label);
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let _lock = lock_dir(&a.out)?;
    let jobs = a.jobs.unwrap_or_else(sweep::default_jobs);
    let quick = if a.quick { " (quick)" } else { "" };
    let (files, unavailable, runs) = match a.target {
        Target::Table1 | Target::Fig2 | Target::Fig4 => {
            let config = ModelAccuracyConfig::from_ron(&text, &path)?;
            write_reproduction_config(&a.out, &to_ron(&config))?;
            let (ok, missing) = available_tasks(&config.tasks)?;
            let specs: Vec<RunSpec> = config
                .runs()
                .into_iter()
                .filter(|s| ok.contains(&s.task))
                .collect();
            let layout = "<task>/<model>/n<samples>/seed<seed>";
            sweep_reproduction(&a, quick, &label, jobs, specs, missing, layout, out)?
        }
        Target::Fig8 => {
            let config = AgentConfig::from_ron(&text, &path)?;
            crate::config::validate_name(&config.name, &path)?;
            write_reproduction_config(&a.out, &to_ron(&config))?;
            let (ok, missing) = available_tasks(&config.tasks)?;
            let specs: Vec<_> = config
                .runs()
                .into_iter()
                .filter(|s| ok.contains(&s.task))
                .collect();
            let layout = "<task>/<algorithm>/seed<seed>";
            sweep_reproduction(&a, quick, &label, jobs, specs, missing, layout, out)?
        }
        Target::Fig3 => {
            let config = Fig3Config::from_ron(&text, &path)?;
            write_reproduction_config(&a.out, &to_ron(&config))?;
            announce(&a, quick, 1, &label, &[]);
            let f = crate::fig3::reproduce(&config, &a.out, !a.quiet)?;
            for p in [&f.table, &f.summary, &f.plot, &f.recording] {
                outln!(out, "wrote:  {}", p.display());
            }
            (vec![f.table, f.summary, f.plot, f.recording], Vec::new(), 1)
        }
    };
    let seconds = t.elapsed().as_secs_f64();
    let timing = format!(
        "reproduce {}{}: {} runs in {:.1} s with {} jobs\n",
        a.target.name(),
        if a.quick { " --quick" } else { "" },
        runs,
        seconds,
        jobs
    );
    write_atomic(&a.out.join("timing.txt"), timing.as_bytes())?;
    out.write(format_args!("{timing}"));
    Ok(Reproduction {
        files,
        unavailable,
        seconds,
    })
}

/// Runs a sweep reproduction's specs (tasks not available here already left out, listed in
/// the report), then reports on everything under `out/runs`; `layout` names the recordings'
/// paths in the message.
#[allow(clippy::too_many_arguments)]
fn sweep_reproduction<J: sweep::Job>(
    a: &ReproduceArgs,
    quick: &str,
    label: &str,
    jobs: usize,
    specs: Vec<J>,
    missing: Unavailable,
    layout: &str,
    out: &mut Output,
) -> Result<(Vec<PathBuf>, Unavailable, usize)> {
    announce(a, quick, specs.len(), label, &missing);
    let results = sweep::run_sweep(&specs, &a.out, jobs, &RunOptions::default(), !a.quiet);
    let sweep_result = finish_sweep(&results);
    // Only this config's runs: `runs/` may hold an earlier config's runs with another protocol.
    let dirs: Vec<PathBuf> = specs
        .iter()
        .map(|s| a.out.join(s.rel_dir()))
        .filter(|d| d.exists())
        .collect();
    let mut c = report::collect(&dirs)?;
    c.unavailable = missing.iter().cloned().collect();
    let rep = report::write_report(&c, &a.out, 1000)?;
    sweep_result?;
    print_report(&rep, out);
    outln!(
        out,
        "recordings: {}/runs/{layout}/recording.rrd (open with `rerun FILE`)",
        a.out.display()
    );
    Ok((report_files(&rep), missing, specs.len()))
}

fn report_files(r: &report::ReportFiles) -> Vec<PathBuf> {
    [&r.table, &r.csv, &r.agent_table, &r.agent_csv]
        .into_iter()
        .flatten()
        .chain(&r.plots)
        .cloned()
        .collect()
}

fn announce(
    a: &ReproduceArgs,
    quick: &str,
    runs: usize,
    label: &str,
    missing: &[(String, String)],
) {
    note(format_args!(
        "reproduce {}{quick}: {runs} runs from {label} -> {}",
        a.target.name(),
        a.out.display()
    ));
    for (t, why) in missing {
        note(format_args!("note: {t} left out (shown as n/a): {why}"));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_configs_parse_and_validate() {
        for quick in [false, true] {
            for t in [
                Target::Table1,
                Target::Fig2,
                Target::Fig3,
                Target::Fig4,
                Target::Fig8,
            ] {
                let (path, text) = shipped_config(t, quick);
                let p = Path::new(path);
                match t {
                    Target::Fig3 => Fig3Config::from_ron(text, p).map(|_| ()),
                    Target::Fig8 => AgentConfig::from_ron(text, p).map(|_| ()),
                    _ => ModelAccuracyConfig::from_ron(text, p).map(|_| ()),
                }
                .unwrap_or_else(|e| panic!("{path}: {e}"));
                // Quick profiles stay on pure-Rust tasks (the README's main job needs no MuJoCo).
                if quick {
                    assert!(!text.contains("cheetah-run") && !text.contains("walker-walk"));
                }
            }
        }
    }
}
