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
use crate::rundir::{lock_dir, write_atomic};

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

/// Which runs of a config a command runs here: `--slurm FILE` (none: a job-array script) or
/// `--index I` (only run `I`), else all.
#[derive(Clone, Copy, Debug)]
pub struct Selection<'a> {
    /// The subcommand the Slurm script's array tasks run.
    pub command: SlurmCommand,
    /// `--slurm FILE`.
    pub slurm: Option<&'a Path>,
    /// `--index I`.
    pub index: Option<usize>,
}

impl Selection<'_> {
    /// With `--slurm FILE`: writes the job-array script for `specs` (of the config `config`
    /// named `name`, runs under `out`) and returns `None`; with `--index I`: only run `I`.
    pub fn select<J>(
        &self,
        name: &str,
        config: &Path,
        out: &Path,
        mut specs: Vec<J>,
        stdout: &mut Output,
    ) -> Result<Option<Vec<J>>> {
        if let Some(file) = self.slurm {
            let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("dynode"));
            let script = slurm_script(self.command, name, config, out, specs.len(), &exe)?;
            // Slurm opens the log files before the script runs: their directory must exist.
            let logs = out.join("slurm");
            std::fs::create_dir_all(&logs)
                .with_context(|| format!("creating {}", logs.display()))?;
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
///
/// Everything in the shell part is shell-quoted ([`shell_quote`]). The `#SBATCH` lines are
/// parsed by Slurm, not the shell, so what goes there is made safe instead: the job name is
/// `name` reduced to `[A-Za-z0-9._-]`, and an output directory that Slurm's `--output` cannot
/// hold (whitespace, quotes, backslashes, `%`, control characters) is an error.
pub fn slurm_script(
    command: SlurmCommand,
    name: &str,
    config: &Path,
    out: &Path,
    runs: usize,
    dynode: &Path,
) -> Result<String> {
    if runs == 0 {
        anyhow::bail!("the config has no runs: nothing to submit");
    }
    // Agent runs: a 100k-step DyNODE-SAC run takes ~3.4 h on one core (docs/results.md).
    let (invocation, time) = match command {
        SlurmCommand::Sweep => (&["sweep"][..], "02:00:00"),
        SlurmCommand::TrainAgent => (&["train-agent", "--config"][..], "08:00:00"),
    };
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let utf8 = |flag: &str, p: &Path| {
        p.to_str()
            .map(str::to_string)
            .with_context(|| format!("{flag} {}: not valid UTF-8", p.display()))
    };
    let (config, out, dynode) = (
        utf8("the config path", &abs(config))?,
        utf8("--out", &abs(out))?,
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
    let job: String = name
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
    let q = |s: &str| shell_quote(s);
    let slurm_dir = format!("{out}/slurm");
    let mut exec: Vec<String> = vec![q(&dynode)];
    exec.extend(invocation.iter().map(|s| s.to_string()));
    exec.extend([q(&config), "--out".into(), q(&out)]);
    Ok(format!(
        "#!/bin/bash\n\
         # Slurm job array for the dynode sweep {name}: one array task per run ({runs} runs).\n\
         # Submit with `sbatch THIS_FILE`; when all tasks are done, aggregate with\n\
         #   {report}\n\
         #SBATCH --job-name=dynode-{job}\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --mem=2G\n\
         #SBATCH --time={time}\n\
         #SBATCH --output={out}/slurm/%A_%a.log\n\
         set -euo pipefail\n\
         mkdir -p {slurm_dir}\n\
         exec {exec} --index \"$SLURM_ARRAY_TASK_ID\" --jobs 1\n",
        // In a comment: a quoted, escaped one-line form (no newline can end the comment).
        name = q(name),
        report = [
            q(&dynode),
            "report".into(),
            q(&format!("{out}/runs")),
            "--out".into(),
            q(&format!("{out}/report")),
        ]
        .join(" "),
        last = runs - 1,
        slurm_dir = q(&slurm_dir),
        exec = exec.join(" "),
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
        let root = std::env::temp_dir().join(format!("dynode-slurm-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        // A directory name with spaces, `$(...)`, backquotes and quotes, for the binary and
        // the config.
        let odd = root.join("a b $(touch pwned1) `touch pwned2` 'q' \"d\"");
        std::fs::create_dir_all(&odd).unwrap();
        let fake = odd.join("dynode");
        std::fs::write(&fake, "#!/bin/sh\nprintf '%s\\n' \"$@\"\n").unwrap();
        let chmod = std::process::Command::new("chmod")
            .arg("+x")
            .arg(&fake)
            .status()
            .unwrap();
        assert!(chmod.success());
        let config = odd.join("my\nconfig $(touch pwned3).ron");
        let out = root.join("out$(touch_pwned4)");
        let name = "x\n$(touch pwned5)\n#SBATCH --wrap=evil\necho injected";
        for (command, invocation) in [
            (SlurmCommand::Sweep, &["sweep"][..]),
            (SlurmCommand::TrainAgent, &["train-agent", "--config"][..]),
        ] {
            let script = slurm_script(command, name, &config, &out, 7, &fake).unwrap();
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
            let printed = argv_of(&script, &root).join("\n");
            assert_eq!(printed, expected.join("\n"), "{script}");
            assert!(out.join("slurm").is_dir());
        }
        let mut names: Vec<_> = std::fs::read_dir(&root)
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
            let e = slurm_script(SlurmCommand::Sweep, "n", &config, &root.join(bad), 1, &fake)
                .unwrap_err()
                .to_string();
            assert!(
                e.starts_with("--out ") && e.contains("#SBATCH --output"),
                "{e}"
            );
        }
        let _ = std::fs::remove_dir_all(&root);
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
