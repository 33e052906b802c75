//! Sweeps: many independent runs, executed by a local worker pool over the cores (each run
//! single-threaded) with a progress bar, or emitted as a Slurm job-array script.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};

use crate::agent::AgentOutcome;
use crate::config::RunSpec;
use crate::config::agent::AgentRunSpec;
use crate::outln;
use crate::output::{Output, note};
use crate::run::{RunOptions, RunOutcome, execute};
use crate::rundir::{lock_dir, replace_own_output, write_atomic};

/// One run a sweep can execute: a model run ([`RunSpec`]) or an agent run ([`AgentRunSpec`]).
pub trait Job: Clone + Sync {
    /// How it ends.
    type Outcome: Send;
    /// Its (canonical) task.
    fn task(&self) -> &str;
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
    fn task(&self) -> &str {
        &self.task
    }
    fn rel_dir(&self) -> PathBuf {
        RunSpec::rel_dir(self)
    }
    fn label(&self) -> String {
        RunSpec::label(self)
    }
    fn cost(&self) -> f64 {
        self.model.iterations as f64 * (self.model.window() as f64 + 1.0)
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
    fn task(&self) -> &str {
        &self.task
    }
    fn rel_dir(&self) -> PathBuf {
        AgentRunSpec::rel_dir(self)
    }
    fn label(&self) -> String {
        AgentRunSpec::label(self)
    }
    fn cost(&self) -> f64 {
        // Per env step, relative to SAC's: measured in the Figure 8 profile (results.md:
        // cartpole-swingup, 25k steps), a run of mve-sac ~940 s, of dynode-sac ~1970-2400 s,
        // of sac ~100-160 s.
        let per_step = match self.rl.algorithm {
            dynode_rl::Algorithm::Sac => 1.0,
            dynode_rl::Algorithm::MveSac => 10.0,
            dynode_rl::Algorithm::DynodeSac => 20.0,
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

/// Executes `spec` in `dir`, a panic included: a panicking run (a bug) becomes its error,
/// naming the run, the panic's message and where in the source it happened, so the sweep's
/// other runs go on and are reported (once: the panic hook does not also print it).
/// (Unwind safety: a run shares only `spec` and `opts`, read-only, with the others; its run
/// directory's lock is released as the panic unwinds.)
fn execute_caught<J: Job>(spec: &J, dir: &Path, opts: &RunOptions) -> Result<J::Outcome> {
    let result = caught_panics::catch(|| spec.execute(dir, opts));
    result.unwrap_or_else(|panic| {
        Err(anyhow::anyhow!(
            "run {} in {} panicked (a bug in dynode; the sweep's other runs are not \
             affected): {panic}",
            spec.label(),
            dir.display()
        ))
    })
}

/// Panics caught as a run's error: the message and location are taken by a panic hook on the
/// run's thread instead of being printed by the default hook (which stays in charge of every
/// other panic of the process).
mod caught_panics {
    use std::cell::{Cell, RefCell};

    thread_local! {
        /// Whether this thread is inside [`catch`].
        static CATCHING: Cell<bool> = const { Cell::new(false) };
        /// The last panic caught on this thread: "message (at file:line:col)".
        static CAUGHT: RefCell<Option<String>> = const { RefCell::new(None) };
    }

    fn install_hook() {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            let previous = std::panic::take_hook();
            std::panic::set_hook(Box::new(move |info| {
                if !CATCHING.with(Cell::get) {
                    return previous(info);
                }
                let p = info.payload();
                let msg = p
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "(no message)".into());
                let at = info
                    .location()
                    .map(|l| format!(" (at {}:{}:{})", l.file(), l.line(), l.column()))
                    .unwrap_or_default();
                CAUGHT.with(|c| *c.borrow_mut() = Some(format!("{msg}{at}")));
            }));
        });
    }

    /// Runs `f`, returning its panic's message and location as `Err` (nothing printed).
    pub fn catch<R>(f: impl FnOnce() -> R) -> Result<R, String> {
        install_hook();
        let outer = CATCHING.with(|c| c.replace(true));
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
        CATCHING.with(|c| c.set(outer));
        result.map_err(|_| {
            CAUGHT
                .with(|c| c.borrow_mut().take())
                .unwrap_or_else(|| "(no message)".into())
        })
    }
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
                    let outcome = execute_caught(&specs[i], &dir, opts);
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
                // The error itself is printed once, when the sweep ends (`finish_sweep`).
                Err(_) => format!(
                    "FAILED  {} (its error follows when the sweep ends)",
                    specs[i].label()
                ),
            };
            if progress && !bar.is_hidden() {
                bar.println(line);
            } else if progress {
                crate::output::note(format_args!(
                    "[{:7.1} s] {line}",
                    start.elapsed().as_secs_f64()
                ));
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

/// Runs `specs` under `out` on the local worker pool (`jobs`, default one per core) and fails
/// if any run failed, after every run has had its turn. With `whole` (every run of the config,
/// not one `--index`), `out` is locked for the command: another such command on it is refused.
/// `--index` tasks of a Slurm array share `out` and lock only their run's directory.
pub fn run_locally<J: Job>(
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
    let jobs = jobs.unwrap_or_else(default_jobs);
    finish_sweep(&run_sweep(specs, out, jobs, &opts, !quiet))
}

/// Fails if any run failed, printing each error once: a single failure is the command's error;
/// several are listed on stderr, then counted. (The live progress line only says which run
/// failed.)
pub fn finish_sweep<J: Job>(results: &[SweepResult<J>]) -> Result<()> {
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

/// Which runs of a config a command runs here: `--slurm FILE` (none: a job-array script),
/// `--pending` (none: their indices are printed) or `--index I` (only run `I`), else all.
#[derive(Clone, Copy, Debug)]
pub struct Selection<'a> {
    /// The subcommand the Slurm script's array tasks run.
    pub command: SlurmCommand,
    /// `--slurm FILE`.
    pub slurm: Option<&'a Path>,
    /// `--index I`.
    pub index: Option<usize>,
    /// `--pending`: print the indices of the runs still to run (what the Slurm script submits).
    pub pending: bool,
}

impl Selection<'_> {
    /// With `--slurm FILE`: writes the job-array script for `specs` (of the config `config`
    /// named `name`, runs under `out`) and returns `None`; with `--pending`: prints
    /// [`pending_indices`] and returns `None`; with `--index I`: only run `I`.
    pub fn select<J: Job>(
        &self,
        name: &str,
        config: &Path,
        out: &Path,
        mut specs: Vec<J>,
        stdout: &mut Output,
    ) -> Result<Option<Vec<J>>> {
        // A run directory is not a sweep's root: its runs/ and lock would be mixed into the run.
        crate::rundir::refuse_run_dir_as_out("--out", out)?;
        if let Some(file) = self.slurm {
            let job = SlurmJob {
                command: self.command,
                aggregate: Aggregate::Report,
                name,
                config,
                out,
                runs: specs.len(),
            };
            write_slurm(&job, file, stdout)?;
            return Ok(None);
        }
        if self.pending {
            outln!(stdout, "{}", pending_indices(&specs, out));
            return Ok(None);
        }
        if let Some(i) = self.index {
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
}

/// The indices of `specs` still to run under `out`, comma-separated (Slurm's `--array` list;
/// empty when none is): the runs whose directory holds no `summary.json` yet, of the tasks
/// that can run here (the others are noted on stderr and left out, as `reproduce` leaves them
/// out). An array task checks its summary again: a finished run is skipped there.
pub fn pending_indices<J: Job>(specs: &[J], out: &Path) -> String {
    let mut left_out = std::collections::BTreeSet::new();
    let pending: Vec<String> = specs
        .iter()
        .enumerate()
        .filter(|(_, s)| {
            let available = crate::tasks::check_available(s.task()).is_ok();
            if !available {
                left_out.insert(s.task().to_string());
            }
            available
        })
        .filter(|(_, s)| {
            !out.join(s.rel_dir())
                .join(crate::rundir::files::SUMMARY)
                .exists()
        })
        .map(|(i, _)| i.to_string())
        .collect();
    for t in left_out {
        note(format_args!(
            "note: {t} cannot run here: its runs are not submitted"
        ));
    }
    pending.join(",")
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

/// What the aggregation job (run `afterok` the array) does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Aggregate {
    /// `dynode report OUT/runs --out OUT/report`.
    Report,
    /// `dynode reproduce TARGET --config CONFIG --out OUT --jobs 1`: every run is finished, so
    /// each is skipped, and the reproduction's report is written as a local `reproduce`
    /// writes it.
    Reproduce(&'static str),
}

/// A Slurm submission: every run of a config as one array task, then an aggregation job.
#[derive(Clone, Copy, Debug)]
pub struct SlurmJob<'a> {
    /// What the array tasks run.
    pub command: SlurmCommand,
    /// What the aggregation job runs.
    pub aggregate: Aggregate,
    /// The config's name (the job name).
    pub name: &'a str,
    /// The config file the array tasks read.
    pub config: &'a Path,
    /// The output directory.
    pub out: &'a Path,
    /// The number of runs.
    pub runs: usize,
}

/// Writes `job`'s script to `file` and its aggregation script to `OUT/slurm/aggregate.sh`
/// (creating `OUT/slurm/` for the logs), and says how to submit.
pub fn write_slurm(job: &SlurmJob, file: &Path, stdout: &mut Output) -> Result<()> {
    let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("dynode"));
    let script = slurm_script(job, &exe)?;
    let aggregate = aggregate_script(job, &exe)?;
    // Checked first: nothing is written when FILE is refused.
    check_slurm_file(file)?;
    // Slurm opens the log files before the script runs: their directory must exist.
    let logs = job.out.join("slurm");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    write_atomic(&logs.join("aggregate.sh"), aggregate.as_bytes())?;
    // Regenerating the script in place is the workflow (after changing the config, or to
    // submit again: `reproduce --slurm FILE` then `bash FILE`), so an earlier dynode script at
    // FILE is replaced; any other file there (a user's, a run's) is refused.
    replace_own_output(file, script.as_bytes(), is_slurm_script)?;
    outln!(
        stdout,
        "wrote {} ({} array tasks) and {}; submit with `bash {}` (the missing runs as a job \
         array, then the aggregation afterok; run it again after a failure)",
        file.display(),
        job.runs,
        logs.join("aggregate.sh").display(),
        file.display()
    );
    Ok(())
}

/// The first lines of every job-array script [`slurm_script`] writes.
const SLURM_SCRIPT_START: &str = "#!/bin/bash\n# Slurm job array for the dynode sweep ";

/// Whether `bytes` are a job-array script of [`slurm_script`] (of any config): one that
/// `--slurm FILE` may replace.
pub fn is_slurm_script(bytes: &[u8]) -> bool {
    bytes.starts_with(SLURM_SCRIPT_START.as_bytes())
}

/// Checks that `--slurm FILE` may be written: missing, or an earlier job-array script of
/// dynode (which is replaced); any other file, or a directory, link or device, is refused.
pub fn check_slurm_file(file: &Path) -> Result<()> {
    crate::rundir::check_own_output(file, is_slurm_script).map(|_| ())
}

/// `job`'s paths as UTF-8 absolute paths (config, out, dynode), refusing an output directory
/// that Slurm's `#SBATCH --output` cannot hold (whitespace, quotes, backslashes, `%`, control
/// characters), and its name reduced to `[A-Za-z0-9._-]` for `--job-name`.
fn slurm_paths(job: &SlurmJob, dynode: &Path) -> Result<[String; 4]> {
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let utf8 = |flag: &str, p: &Path| {
        p.to_str()
            .map(str::to_string)
            .with_context(|| format!("{flag} {}: not valid UTF-8", p.display()))
    };
    let (config, out, dynode) = (
        utf8("the config path", &abs(job.config))?,
        utf8("--out", &abs(job.out))?,
        utf8("the dynode binary's path", &abs(dynode))?,
    );
    if let Some(c) = out
        .chars()
        .find(|c| c.is_whitespace() || c.is_control() || "\"'\\%".contains(*c))
    {
        anyhow::bail!(
            "--out {}: the Slurm script's `#SBATCH --output` cannot hold {c:?} (Slurm parses \
             that line itself and expands `%`); use an output directory without whitespace, \
             quotes, backslashes, `%` or control characters",
            shell_quote(&out)
        );
    }
    let name: String = job
        .name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .take(64)
        .collect();
    Ok([config, out, dynode, name])
}

/// The aggregation job's command line, shell-quoted.
fn aggregate_command(job: &SlurmJob, config: &str, out: &str, dynode: &str) -> String {
    let q = |s: &str| shell_quote(s);
    let words: Vec<String> = match job.aggregate {
        Aggregate::Report => vec![
            q(dynode),
            "report".into(),
            q(&format!("{out}/runs")),
            "--out".into(),
            q(&format!("{out}/report")),
        ],
        Aggregate::Reproduce(target) => vec![
            q(dynode),
            "reproduce".into(),
            q(target),
            "--config".into(),
            q(config),
            "--out".into(),
            q(out),
            "--jobs".into(),
            "1".into(),
            "--quiet".into(),
        ],
    };
    words.join(" ")
}

/// The Slurm script of `job`, in two roles. Under Slurm, as an array task (`sbatch FILE` runs
/// every run, `SLURM_ARRAY_TASK_ID` set), it runs that run. Run with `bash FILE` (the submit
/// step), it asks `dynode ... --pending` which runs have no summary yet, submits itself as a
/// job array of those (`sbatch --array=LIST`), then `OUT/slurm/aggregate.sh` with
/// `--dependency=afterok:<array job>` (alone when nothing is pending). `dynode` is the path of
/// the binary to call.
///
/// Everything in the shell part is shell-quoted ([`shell_quote`]). The `#SBATCH` lines are
/// parsed by Slurm, not the shell, so what goes there is made safe instead: the job name is
/// the config's name reduced to `[A-Za-z0-9._-]`, and an output directory that Slurm's
/// `--output` cannot hold is an error.
pub fn slurm_script(job: &SlurmJob, dynode: &Path) -> Result<String> {
    if job.runs == 0 {
        anyhow::bail!("the config has no runs: nothing to submit");
    }
    // Agent runs: a 100k-step DyNODE-SAC run takes ~3.4 h on one core (docs/results.md).
    let (invocation, time) = match job.command {
        SlurmCommand::Sweep => (&["sweep"][..], "02:00:00"),
        SlurmCommand::TrainAgent => (&["train-agent", "--config"][..], "08:00:00"),
    };
    let [config, out, dynode, name] = slurm_paths(job, dynode)?;
    let q = |s: &str| shell_quote(s);
    let slurm_dir = format!("{out}/slurm");
    let mut run: Vec<String> = vec![q(&dynode)];
    run.extend(invocation.iter().map(|s| s.to_string()));
    run.extend([q(&config), "--out".into(), q(&out)]);
    let run = run.join(" ");
    Ok(format!(
        "{SLURM_SCRIPT_START}{quoted}: one array task per run ({runs} runs).\n\
         # Submit with `bash THIS_FILE`: it submits the runs that have no summary yet as a job\n\
         # array of this file, then the aggregation job {aggregate_sh}\n\
         # (--dependency=afterok), which runs\n\
         #   {aggregate}\n\
         # Run it again after a failure: only the missing runs are submitted.\n\
         #SBATCH --job-name=dynode-{name}\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --mem=2G\n\
         #SBATCH --time={time}\n\
         #SBATCH --output={out}/slurm/%A_%a.log\n\
         set -euo pipefail\n\
         if [ -n \"${{SLURM_ARRAY_TASK_ID:-}}\" ]; then\n\
         \x20 mkdir -p {slurm_dir}\n\
         \x20 exec {run} --index \"$SLURM_ARRAY_TASK_ID\" --jobs 1\n\
         \x20 exit\n\
         fi\n\
         # The submit step (`bash THIS_FILE`).\n\
         pending=\"$({run} --pending)\"\n\
         dependency=()\n\
         if [ -n \"$pending\" ]; then\n\
         \x20 array=\"$(sbatch --parsable --array=\"$pending\" {this})\"\n\
         \x20 array=\"${{array%%;*}}\"\n\
         \x20 echo \"submitted job array $array: runs $pending\"\n\
         \x20 dependency=(--dependency=\"afterok:$array\")\n\
         else\n\
         \x20 echo \"every run has a summary: submitting only the aggregation\"\n\
         fi\n\
         report=\"$(sbatch --parsable \"${{dependency[@]}}\" {aggregate_sh})\"\n\
         echo \"submitted aggregation job ${{report%%;*}}\"\n",
        // In a comment: a quoted, escaped one-line form (no newline can end the comment).
        quoted = q(job.name),
        runs = job.runs,
        aggregate_sh = q(&format!("{slurm_dir}/aggregate.sh")),
        aggregate = aggregate_command(job, &config, &out, &dynode),
        last = job.runs - 1,
        slurm_dir = q(&slurm_dir),
        this = "\"${BASH_SOURCE[0]}\"",
    ))
}

/// The aggregation job's script (`OUT/slurm/aggregate.sh`): [`Aggregate`]'s command, one core,
/// its log in `OUT/slurm/<job id>-aggregate.log`.
pub fn aggregate_script(job: &SlurmJob, dynode: &Path) -> Result<String> {
    let [config, out, dynode, name] = slurm_paths(job, dynode)?;
    Ok(format!(
        "#!/bin/bash\n\
         # The aggregation job of the dynode sweep {quoted}, submitted afterok its job array.\n\
         #SBATCH --job-name=dynode-{name}-aggregate\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --mem=2G\n\
         #SBATCH --time=01:00:00\n\
         #SBATCH --output={out}/slurm/%j-aggregate.log\n\
         set -euo pipefail\n\
         exec {aggregate}\n",
        quoted = shell_quote(job.name),
        aggregate = aggregate_command(job, &config, &out, &dynode),
    ))
}

/// `s` as one bash word on one line: as it is when it only holds safe characters, in single
/// quotes otherwise, and in ANSI-C quotes (`$'...'`, escaping) when it holds control
/// characters such as a newline.
pub fn shell_quote(s: &str) -> String {
    let safe = |c: char| c.is_ascii_alphanumeric() || "_./:=@+,-".contains(c);
    if !s.is_empty() && s.chars().all(safe) {
        return s.to_string();
    }
    if !s.chars().any(char::is_control) {
        return format!("'{}'", s.replace('\'', r"'\''"));
    }
    let mut q = String::from("$'");
    for c in s.chars() {
        match c {
            '\\' => q.push_str(r"\\"),
            '\'' => q.push_str(r"\'"),
            '\n' => q.push_str(r"\n"),
            '\t' => q.push_str(r"\t"),
            '\r' => q.push_str(r"\r"),
            c if c.is_control() => {
                let mut buf = [0u8; 4];
                for b in c.encode_utf8(&mut buf).bytes() {
                    q.push_str(&format!("\\x{b:02x}"));
                }
            }
            c => q.push(c),
        }
    }
    q.push('\'');
    q
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::scratch;

    /// A job that panics (index out of bounds, like the corrupt checkpoints of old) or not.
    #[derive(Clone)]
    struct Fake(usize, bool);

    impl Job for Fake {
        type Outcome = usize;
        fn task(&self) -> &str {
            "fake"
        }
        fn rel_dir(&self) -> PathBuf {
            PathBuf::from(format!("run{}", self.0))
        }
        fn label(&self) -> String {
            format!("fake #{}", self.0)
        }
        fn cost(&self) -> f64 {
            1.0
        }
        fn execute(&self, _dir: &Path, _opts: &RunOptions) -> Result<usize> {
            let v = [0usize; 1];
            if self.1 {
                let i = self.0; // out of bounds
                return Ok(v[i]);
            }
            Ok(self.0)
        }
        fn describe(o: &usize) -> String {
            o.to_string()
        }
    }

    #[test]
    fn a_panicking_run_is_its_error_and_the_others_go_on() {
        let specs: Vec<Fake> = (0..5).map(|i| Fake(i, i == 2)).collect();
        let out = Path::new("OUT");
        let results = run_sweep(&specs, out, 2, &RunOptions::default(), false);
        for (i, r) in results.iter().enumerate() {
            match (&r.outcome, i) {
                (Err(e), 2) => {
                    let e = format!("{e:#}");
                    assert!(
                        e.starts_with("run fake #2 in OUT/run2 panicked (a bug in dynode")
                            && e.contains("index out of bounds")
                            && e.contains(concat!("(at ", file!(), ":")),
                        "{e}"
                    );
                }
                (Ok(n), _) => assert_eq!(*n, i),
                (Err(e), _) => panic!("run {i}: {e:#}"),
            }
        }
        let e = finish_sweep(&results).unwrap_err().to_string();
        assert!(e.starts_with("1 of 5 runs failed"), "{e}");
    }

    /// Runs `script` with bash in `dir` and returns the argv its `exec` line passes to the
    /// fake binary `dynode` (which prints each argument on its own line).
    fn argv_of(script: &str, dir: &Path) -> Vec<String> {
        let path = dir.join("job.sh");
        std::fs::write(&path, script).unwrap();
        let check = std::process::Command::new("bash")
            .arg("-n")
            .arg(&path)
            .output()
            .unwrap();
        assert!(check.status.success(), "bash -n: {check:?}\n{script}");
        let run = std::process::Command::new("bash")
            .arg(&path)
            .current_dir(dir)
            .env("SLURM_ARRAY_TASK_ID", "3")
            .output()
            .unwrap();
        assert!(run.status.success(), "{run:?}\n{script}");
        let text = String::from_utf8(run.stdout).unwrap();
        text.lines().map(str::to_string).collect()
    }

    /// Writes an executable bash script `body` to `path`.
    fn fake_exe(path: &Path, body: &str) {
        std::fs::write(path, format!("#!/bin/bash\n{body}\n")).unwrap();
        let chmod = std::process::Command::new("chmod")
            .arg("+x")
            .arg(path)
            .status()
            .unwrap();
        assert!(chmod.success());
    }

    /// The `#SBATCH` lines of the block Slurm reads (comments from the top until the first
    /// other line).
    fn sbatch_block(script: &str) -> Vec<&str> {
        script
            .lines()
            .skip(1)
            .take_while(|l| l.starts_with('#'))
            .filter(|l| l.starts_with("#SBATCH"))
            .collect()
    }

    #[test]
    fn hostile_names_and_paths_neither_inject_nor_end_the_sbatch_block() {
        let root = scratch("slurm");
        let root = root.path();
        // A directory name with spaces, `$(...)`, backquotes and quotes, for the binary and
        // the config.
        let odd = root.join("a b $(touch pwned1) `touch pwned2` 'q' \"d\"");
        std::fs::create_dir_all(&odd).unwrap();
        let fake = odd.join("dynode");
        fake_exe(&fake, "printf '%s\\n' \"$@\"");
        let config = odd.join("my\nconfig $(touch pwned3).ron");
        let out = root.join("out$(touch_pwned4)");
        let name = "x\n$(touch pwned5)\n#SBATCH --wrap=evil\necho injected";
        for (command, invocation) in [
            (SlurmCommand::Sweep, &["sweep"][..]),
            (SlurmCommand::TrainAgent, &["train-agent", "--config"][..]),
        ] {
            let job = SlurmJob {
                command,
                aggregate: Aggregate::Report,
                name,
                config: &config,
                out: &out,
                runs: 7,
            };
            let script = slurm_script(&job, &fake).unwrap();
            assert_eq!(
                sbatch_block(&script),
                [
                    "#SBATCH --job-name=dynode-x___touch_pwned5___SBATCH_--wrap_evil_echo_injected",
                    "#SBATCH --array=0-6",
                    "#SBATCH --cpus-per-task=1",
                    "#SBATCH --mem=2G",
                    &format!(
                        "#SBATCH --time={}",
                        if invocation.len() == 1 {
                            "02:00:00"
                        } else {
                            "08:00:00"
                        }
                    ),
                    &format!("#SBATCH --output={}/slurm/%A_%a.log", out.display()),
                ],
                "{script}"
            );
            let mut expected: Vec<String> = invocation.iter().map(|s| s.to_string()).collect();
            expected.extend(
                [s(&config), "--out", s(&out), "--index", "3", "--jobs", "1"].map(String::from),
            );
            // The config path has a newline: compare the argv, not the printed lines.
            let printed = argv_of(&script, root).join("\n");
            assert_eq!(printed, expected.join("\n"), "{script}");
            assert!(out.join("slurm").is_dir());
        }
        let mut names: Vec<_> = std::fs::read_dir(root)
            .unwrap()
            .chain(std::fs::read_dir(&odd).unwrap())
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert!(
            names
                .iter()
                .all(|n| !n.contains("pwned") || n.contains("$(")),
            "{names:?}"
        );
        // Paths Slurm's `#SBATCH --output` cannot hold are refused, naming --out.
        for bad in ["with space", "new\nline", "per%cent", "quo\"te"] {
            let out = root.join(bad);
            let job = SlurmJob {
                command: SlurmCommand::Sweep,
                aggregate: Aggregate::Report,
                name: "n",
                config: &config,
                out: &out,
                runs: 1,
            };
            let e = slurm_script(&job, &fake).unwrap_err().to_string();
            assert!(
                e.starts_with("--out ") && e.contains("#SBATCH --output"),
                "{e}"
            );
        }
    }

    /// `bash FILE` (no `SLURM_ARRAY_TASK_ID`) is the submit step: it submits the pending runs
    /// (what `--pending` prints) as a job array of the script itself, then the aggregation
    /// afterok that array; with nothing pending, only the aggregation.
    #[test]
    fn the_submit_step_submits_pending_runs_then_the_aggregation_afterok() {
        let root = scratch("submit");
        let root = root.path();
        let bin = root.join("bin dir");
        std::fs::create_dir_all(&bin).unwrap();
        let log = root.join("sbatch.log");
        let fake = |name: &str, body: &str| {
            let p = bin.join(name);
            fake_exe(&p, body);
            p
        };
        let sbatch_body = format!(
            "printf '%s|' \"$@\" >> {}; echo >> {0}; echo \"4$(wc -l < {0});cluster\"",
            shell_quote(s(&log))
        );
        fake("sbatch", &sbatch_body);
        let out = root.join("out");
        for (pending, expected) in [
            (
                "1,3",
                "--parsable|--array=1,3|./job.sh|\n--parsable|--dependency=afterok:41|",
            ),
            ("", "--parsable|"),
        ] {
            let _ = std::fs::remove_file(&log);
            let dynode = fake("dynode", &format!("echo '{pending}'"));
            let job = SlurmJob {
                command: SlurmCommand::TrainAgent,
                aggregate: Aggregate::Reproduce("fig8"),
                name: "n",
                config: &root.join("c.ron"),
                out: &out,
                runs: 4,
            };
            std::fs::write(root.join("job.sh"), slurm_script(&job, &dynode).unwrap()).unwrap();
            let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap());
            let run = std::process::Command::new("bash")
                .arg("./job.sh")
                .current_dir(root)
                .env("PATH", path)
                .env_remove("SLURM_ARRAY_TASK_ID")
                .output()
                .unwrap();
            assert!(run.status.success(), "{run:?}");
            let calls = std::fs::read_to_string(&log).unwrap();
            let aggregate = format!("{}/slurm/aggregate.sh|\n", out.display());
            assert_eq!(calls, format!("{expected}{aggregate}"));
            let stdout = String::from_utf8(run.stdout).unwrap();
            assert!(stdout.contains("submitted aggregation job 4"), "{stdout}");
            let agg = aggregate_script(&job, &dynode).unwrap();
            // Only the job-array script is one that `--slurm FILE` regenerates in place.
            let script = std::fs::read(root.join("job.sh")).unwrap();
            assert!(is_slurm_script(&script) && !is_slurm_script(agg.as_bytes()));
            assert!(agg.contains("reproduce fig8 --config "), "{agg}");
            assert!(agg.contains(" --jobs 1 --quiet\n"), "{agg}");
        }
    }

    fn s(p: &Path) -> &str {
        p.to_str().unwrap()
    }

    #[test]
    fn shell_quote_is_one_word_on_one_line() {
        assert_eq!(shell_quote("/a/b-c_d.ron"), "/a/b-c_d.ron");
        assert_eq!(shell_quote(""), "''");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote("a\nb'\\"), r"$'a\nb\'\\'");
        for s in ["$(rm -rf /)", "a b", "x\n`y`\r\x07", "'\"'"] {
            let out = std::process::Command::new("bash")
                .arg("-c")
                .arg(format!("printf '%s' {}", shell_quote(s)))
                .output()
                .unwrap();
            assert_eq!(String::from_utf8(out.stdout).unwrap(), s);
            assert!(!shell_quote(s).contains('\n'));
        }
    }
}
