//! Sweeps: many independent runs, executed by a local worker pool over the cores (each run
//! single-threaded) with a progress bar, or emitted as a Slurm job-array script.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};

use crate::agent::{AgentOutcome, AgentRunSpec};
use crate::run::{RunOptions, RunOutcome, RunSpec, execute};

/// One run a sweep can execute: a model run ([`RunSpec`]) or an agent run ([`AgentRunSpec`]).
pub trait Job: Clone + Sync {
    /// How it ends.
    type Outcome: Send;
    /// Its directory relative to the sweep's output.
    fn rel_dir(&self) -> PathBuf;
    /// A one-line label.
    fn label(&self) -> String;
    /// A rough relative cost (the most expensive runs start first).
    fn cost(&self) -> f64;
    /// Executes (or resumes, or skips) it in `dir`.
    fn execute(&self, dir: &Path, opts: &RunOptions) -> Result<Self::Outcome>;
    /// A log line for its outcome (after the label).
    fn describe(outcome: &Self::Outcome) -> String;
}

impl Job for RunSpec {
    type Outcome = RunOutcome;
    fn rel_dir(&self) -> PathBuf {
        RunSpec::rel_dir(self)
    }
    fn label(&self) -> String {
        RunSpec::label(self)
    }
    fn cost(&self) -> f64 {
        self.model.iterations as f64 * (self.model.horizon() as f64 + 1.0)
    }
    fn execute(&self, dir: &Path, opts: &RunOptions) -> Result<RunOutcome> {
        execute(self, dir, opts)
    }
    fn describe(outcome: &RunOutcome) -> String {
        match outcome {
            RunOutcome::Finished(s) => format!(
                "MPE {:.4} ({:.1} s)",
                s.eval.mpe,
                s.timing.train_seconds + s.timing.eval_seconds
            ),
            RunOutcome::Skipped(s) => format!("skipped (finished earlier, MPE {:.4})", s.eval.mpe),
            RunOutcome::Stopped(it) => format!("stopped at iteration {it}"),
        }
    }
}

impl Job for AgentRunSpec {
    type Outcome = AgentOutcome;
    fn rel_dir(&self) -> PathBuf {
        AgentRunSpec::rel_dir(self)
    }
    fn label(&self) -> String {
        AgentRunSpec::label(self)
    }
    fn cost(&self) -> f64 {
        // Value expansion costs about 10x per step (docs/rl.md).
        let per_step = if self.rl.algorithm.uses_model() {
            10.0
        } else {
            1.0
        };
        self.rl.total_steps as f64 * per_step
    }
    fn execute(&self, dir: &Path, opts: &RunOptions) -> Result<AgentOutcome> {
        crate::agent::execute(self, dir, opts)
    }
    fn describe(outcome: &AgentOutcome) -> String {
        let ret = |r: Option<f64>| r.map_or("—".to_string(), |r| format!("{r:.1}"));
        match outcome {
            AgentOutcome::Finished(s) => format!(
                "final eval return {} ({:.1} s)",
                ret(s.final_eval_return),
                s.timing.train_seconds
            ),
            AgentOutcome::Skipped(s) => format!(
                "skipped (finished earlier, final eval return {})",
                ret(s.final_eval_return)
            ),
            AgentOutcome::Stopped(step) => format!("stopped at env step {step}"),
        }
    }
}

/// The result of one run of a sweep.
#[derive(Debug)]
pub struct SweepResult<J: Job> {
    /// The run.
    pub spec: J,
    /// Its directory.
    pub dir: PathBuf,
    /// How it ended (errors are kept, not propagated: other runs go on).
    pub outcome: Result<J::Outcome>,
}

/// Number of worker threads to use by default: the available cores.
pub fn default_jobs() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Runs every spec in its directory `out/<spec.rel_dir()>` on `jobs` worker threads. Longest
/// runs are started first; results come back in the order of `specs`.
pub fn run_sweep<J: Job>(
    specs: &[J],
    out: &Path,
    jobs: usize,
    opts: &RunOptions,
    progress: bool,
) -> Vec<SweepResult<J>> {
    let jobs = jobs.clamp(1, specs.len().max(1));
    // Schedule the most expensive runs first (a rough cost model) to keep the cores busy.
    let mut order: Vec<usize> = (0..specs.len()).collect();
    order.sort_by(|&a, &b| specs[b].cost().total_cmp(&specs[a].cost()).then(a.cmp(&b)));
    let next = AtomicUsize::new(0);
    let bar = if progress {
        ProgressBar::new(specs.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} runs, ETA {eta} {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let start = Instant::now();
    let (tx, rx) = mpsc::channel::<(usize, Result<J::Outcome>)>();
    let mut results: Vec<Option<Result<J::Outcome>>> = (0..specs.len()).map(|_| None).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            let tx = tx.clone();
            let (next, order) = (&next, &order);
            scope.spawn(move || {
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&i) = order.get(k) else { break };
                    let dir = out.join(specs[i].rel_dir());
                    let outcome = specs[i].execute(&dir, opts);
                    if tx.send((i, outcome)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for (i, outcome) in rx {
            let line = match &outcome {
                Ok(o) => format!("done    {} {}", specs[i].label(), J::describe(o)),
                Err(e) => format!("FAILED  {}: {e:#}", specs[i].label()),
            };
            if progress && !bar.is_hidden() {
                bar.println(line);
            } else if progress {
                eprintln!("[{:7.1} s] {line}", start.elapsed().as_secs_f64());
            }
            bar.inc(1);
            results[i] = Some(outcome);
        }
    });
    bar.finish_and_clear();
    specs
        .iter()
        .zip(results)
        .map(|(spec, outcome)| SweepResult {
            spec: spec.clone(),
            dir: out.join(spec.rel_dir()),
            outcome: outcome.unwrap_or_else(|| Err(anyhow::anyhow!("run did not report"))),
        })
        .collect()
}

/// The `dynode` subcommand a Slurm array task runs: model-accuracy runs (`dynode sweep`) or
/// agent runs (`dynode train-agent`, much longer).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SlurmCommand {
    /// `dynode sweep CONFIG`.
    Sweep,
    /// `dynode train-agent --config CONFIG`.
    TrainAgent,
}

/// A Slurm job-array script running each run of `config` as one array task, then a note on
/// how to build the report. `dynode` is the path of the binary to call.
pub fn slurm_script(
    command: SlurmCommand,
    name: &str,
    config: &Path,
    out: &Path,
    runs: usize,
    dynode: &Path,
) -> String {
    // Agent runs: a 100k-step DyNODE-SAC run takes ~3.4 h on one core (docs/results.md).
    let (invocation, time) = match command {
        SlurmCommand::Sweep => ("sweep", "02:00:00"),
        SlurmCommand::TrainAgent => ("train-agent --config", "08:00:00"),
    };
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (config, out, dynode) = (abs(config), abs(out), abs(dynode));
    format!(
        "#!/bin/bash\n\
         # Slurm job array for the dynode sweep `{name}`: one array task per run ({runs} runs).\n\
         # Submit with `sbatch THIS_FILE`; when all tasks are done, aggregate with\n\
         #   {dynode} report {out}/runs --out {out}/report\n\
         #SBATCH --job-name=dynode-{name}\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --mem=2G\n\
         #SBATCH --time={time}\n\
         #SBATCH --output={out}/slurm/%A_%a.log\n\
         set -euo pipefail\n\
         mkdir -p {out}/slurm\n\
         exec {dynode} {invocation} {config} --out {out} --index \"$SLURM_ARRAY_TASK_ID\" --jobs 1\n",
        name = name,
        runs = runs,
        last = runs.saturating_sub(1),
        config = config.display(),
        out = out.display(),
        dynode = dynode.display(),
        invocation = invocation,
        time = time,
    )
}
