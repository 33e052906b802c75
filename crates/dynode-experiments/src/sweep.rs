//! Sweeps: many independent runs, executed by a local worker pool over the cores (each run
//! single-threaded) with a progress bar, or emitted as a Slurm job-array script.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};

use crate::run::{RunOptions, RunOutcome, RunSpec, execute};

/// The result of one run of a sweep.
#[derive(Debug)]
pub struct SweepResult {
    /// The run.
    pub spec: RunSpec,
    /// Its directory.
    pub dir: PathBuf,
    /// How it ended (errors are kept, not propagated: other runs go on).
    pub outcome: Result<RunOutcome>,
}

/// Number of worker threads to use by default: the available cores.
pub fn default_jobs() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Runs every spec in its directory `out/<spec.rel_dir()>` on `jobs` worker threads. Longest
/// runs are started first; results come back in the order of `specs`.
pub fn run_sweep(
    specs: &[RunSpec],
    out: &Path,
    jobs: usize,
    opts: &RunOptions,
    progress: bool,
) -> Vec<SweepResult> {
    let jobs = jobs.clamp(1, specs.len().max(1));
    // Schedule the most expensive runs first (a rough cost model) to keep the cores busy.
    let mut order: Vec<usize> = (0..specs.len()).collect();
    let cost = |s: &RunSpec| s.model.iterations as f64 * (s.model.horizon() as f64 + 1.0);
    order.sort_by(|&a, &b| cost(&specs[b]).total_cmp(&cost(&specs[a])).then(a.cmp(&b)));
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
    let (tx, rx) = mpsc::channel::<(usize, Result<RunOutcome>)>();
    let mut results: Vec<Option<Result<RunOutcome>>> = (0..specs.len()).map(|_| None).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            let tx = tx.clone();
            let (next, order) = (&next, &order);
            scope.spawn(move || {
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&i) = order.get(k) else { break };
                    let dir = out.join(specs[i].rel_dir());
                    let outcome = execute(&specs[i], &dir, opts);
                    if tx.send((i, outcome)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for (i, outcome) in rx {
            let line = match &outcome {
                Ok(RunOutcome::Finished(s)) => format!(
                    "done    {} MPE {:.4} ({:.1} s)",
                    specs[i].label(),
                    s.eval.mpe,
                    s.timing.train_seconds + s.timing.eval_seconds
                ),
                Ok(RunOutcome::Skipped(s)) => {
                    format!(
                        "skipped {} (finished earlier, MPE {:.4})",
                        specs[i].label(),
                        s.eval.mpe
                    )
                }
                Ok(RunOutcome::Stopped(it)) => {
                    format!("stopped {} at iteration {it}", specs[i].label())
                }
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

/// A Slurm job-array script running each run of `config` as one array task, then a note on
/// how to build the report. `dynode` is the path of the binary to call.
pub fn slurm_script(name: &str, config: &Path, out: &Path, runs: usize, dynode: &Path) -> String {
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
         #SBATCH --time=02:00:00\n\
         #SBATCH --output={out}/slurm/%A_%a.log\n\
         set -euo pipefail\n\
         mkdir -p {out}/slurm\n\
         exec {dynode} sweep {config} --out {out} --index \"$SLURM_ARRAY_TASK_ID\" --jobs 1\n",
        name = name,
        runs = runs,
        last = runs.saturating_sub(1),
        config = config.display(),
        out = out.display(),
        dynode = dynode.display(),
    )
}
