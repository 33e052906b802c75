//! What runs produce, of either kind: their summaries ([`RunSummary`] of a model run,
//! [`AgentSummary`] of an agent run) and `metrics.csv` rows ([`MetricsRow`], [`AgentMetric`]),
//! and the [`Collection`] of finished runs that reports and plots are made of.
//!
//! A `summary.json` says which kind it is: `"kind": "model"` or `"kind": "agent"` (written
//! first, by [`crate::rundir::save_summary`]). Summaries written before the field existed have
//! no `"kind"`; they are told apart as before: an agent summary has an `"algorithm"` field, a
//! model summary does not ([`Summary::read`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use dynode_dynamics::{EvalReport, null_as_nan};
use dynode_rl::EvalRecord;
use serde::{Deserialize, Serialize};

use crate::config::RunSpec;
use crate::config::agent::AgentRunSpec;
use crate::paper::{PAPER_MODELS, PAPER_TABLE1};
use crate::provenance::Stretch;
use crate::rundir::{
    DirSpec, MetricsCsv, RunKind, SUMMARY_REMEDY, SummaryFile, check_summary_in,
    check_summary_values, files, read_spec, summary_kind,
};
use crate::stats::{SeedStats, diverged};

/// Wall-clock timings of a model run (not part of its reproducible results).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Seconds of training, over all sessions of a resumed run.
    pub train_seconds: f64,
    /// Seconds of evaluation.
    pub eval_seconds: f64,
}

/// What a finished model run reports (`summary.json`, `"kind": "model"`).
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
    /// [`crate::rundir::RunDir::spec_hash`] of the run (empty in summaries of older versions).
    #[serde(default)]
    pub spec_hash: String,
    /// The machines and versions that computed its training iterations
    /// ([`crate::provenance`]; empty in summaries of older versions).
    #[serde(default)]
    pub computed_on: Vec<Stretch>,
}

impl RunSummary {
    /// Whether the model diverged open loop: its MPE is not finite or more than
    /// [`crate::stats::DIVERGED_RATIO`] times the "no change" MPE ([`crate::stats::diverged`]).
    pub fn diverged(&self) -> bool {
        diverged(self.eval.mpe, self.no_change_mpe)
    }

    /// The MPE relative to the "no change" prediction's: below 1 the model beats predicting
    /// that nothing moves.
    pub fn mpe_over_no_change(&self) -> f64 {
        self.eval.mpe / self.no_change_mpe
    }

    /// The MPE for ranking: +∞ when the run [`diverged`](RunSummary::diverged).
    pub fn ranked_mpe(&self) -> f64 {
        if self.diverged() {
            f64::INFINITY
        } else {
            self.eval.mpe
        }
    }

    /// The cumulative MPE up to horizon `i + 1` (Figure 4's curve) for ranking: +∞ when it
    /// diverged there by the same rule.
    pub fn ranked_mpe_up_to(&self, i: usize) -> f64 {
        let v = self.eval.mpe_up_to[i];
        if diverged(v, self.no_change_mpe) {
            f64::INFINITY
        } else {
            v
        }
    }
}

impl SummaryFile for RunSummary {
    const KIND: RunKind = RunKind::Model;
    fn spec_hash(&self) -> &str {
        &self.spec_hash
    }
}

/// One row of a model run's `metrics.csv`: `iteration,loss,grad_norm`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricsRow {
    /// Iterations done.
    pub iteration: u64,
    /// Training loss.
    pub loss: f64,
    /// Gradient norm.
    pub grad_norm: f64,
}

impl MetricsCsv for MetricsRow {
    const HEADER: &'static str = "iteration,loss,grad_norm";
    fn parse(f: &[&str]) -> Result<Self> {
        Ok(MetricsRow {
            iteration: f[0].parse()?,
            loss: f[1].parse()?,
            grad_norm: f[2].parse()?,
        })
    }
    fn csv(&self) -> String {
        format!("{},{},{}", self.iteration, self.loss, self.grad_norm)
    }
}

/// Wall-clock timings of an agent run (not part of its reproducible results).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentTiming {
    /// Seconds of training, over all sessions of a resumed run.
    pub train_seconds: f64,
    /// Environment steps per second over the run.
    pub steps_per_second: f64,
}

/// What a finished agent run reports (`summary.json`, `"kind": "agent"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentSummary {
    /// Task.
    pub task: String,
    /// `sac`, `mve-sac` or `dynode-sac`.
    pub algorithm: String,
    /// Seed.
    pub seed: u64,
    /// Environment steps done.
    pub steps: u64,
    /// Finished training episodes.
    pub episodes: u64,
    /// Mean return of the last evaluation.
    pub final_eval_return: Option<f64>,
    /// Best mean evaluation return.
    pub best_eval_return: Option<f64>,
    /// Every evaluation (step and the episodes' returns).
    pub evals: Vec<EvalRecord>,
    /// Timings (differ between identical runs).
    pub timing: AgentTiming,
    /// [`crate::rundir::RunDir::spec_hash`] of the run (empty in summaries of older versions).
    #[serde(default)]
    pub spec_hash: String,
    /// The machines and versions that computed its env steps ([`crate::provenance`]; empty in
    /// summaries of older versions).
    #[serde(default)]
    pub computed_on: Vec<Stretch>,
}

impl SummaryFile for AgentSummary {
    const KIND: RunKind = RunKind::Agent;
    fn spec_hash(&self) -> &str {
        &self.spec_hash
    }
    /// An evaluation without returns (every evaluation has `eval.episodes >= 1`): its mean
    /// would be reported as a return of -0.
    fn corruption(&self) -> Option<String> {
        let (i, e) = self
            .evals
            .iter()
            .enumerate()
            .find(|(_, e)| e.returns.is_empty())?;
        Some(format!("evals[{i}] (env step {}) has no returns", e.step))
    }
}

/// One row of an agent run's `metrics.csv`: `step,metric,value`.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentMetric {
    /// Environment step.
    pub step: u64,
    /// Metric name (`eval/return`, `train/critic_loss`, ...; see [`dynode_rl::MetricsSink`]).
    pub name: String,
    /// Value.
    pub value: f64,
}

impl MetricsCsv for AgentMetric {
    const HEADER: &'static str = "step,metric,value";
    fn parse(f: &[&str]) -> Result<Self> {
        Ok(AgentMetric {
            step: f[0].parse()?,
            name: f[1].to_string(),
            value: f[2].parse()?,
        })
    }
    fn csv(&self) -> String {
        format!("{},{},{}", self.step, self.name, self.value)
    }
}

/// A run's `summary.json`, of either kind.
#[derive(Clone, Debug, PartialEq)]
pub enum Summary {
    /// A model run's.
    Model(Box<RunSummary>),
    /// An agent run's.
    Agent(Box<AgentSummary>),
}

impl Summary {
    /// The kind of run it summarises.
    pub fn kind(&self) -> RunKind {
        match self {
            Summary::Model(_) => RunKind::Model,
            Summary::Agent(_) => RunKind::Agent,
        }
    }

    /// Reads the `summary.json` of the run directory `dir`, of either kind, and checks that it
    /// belongs to the directory's `config.ron`. The kind is the summary's `"kind"`; a summary
    /// of an older version, without one, is an agent run's if it has an `"algorithm"` field
    /// and a model run's otherwise.
    pub fn read(dir: &Path) -> Result<Summary> {
        let path = dir.join(files::SUMMARY);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let corrupt = || format!("{} is corrupt ({SUMMARY_REMEDY})", path.display());
        let value: serde_json::Value = serde_json::from_str(&text).with_context(corrupt)?;
        let kind = match summary_kind(&value, &path)? {
            Some(kind) => kind,
            None if value.get("algorithm").is_some() => RunKind::Agent,
            None => RunKind::Model,
        };
        Ok(match kind {
            RunKind::Agent => {
                let s: AgentSummary = serde_json::from_value(value).with_context(corrupt)?;
                check_summary_values(&path, &s)?;
                check_summary_in::<AgentRunSpec>(dir, &s, &path)?;
                Summary::Agent(Box::new(s))
            }
            RunKind::Model => {
                let s: RunSummary = serde_json::from_value(value).with_context(corrupt)?;
                check_summary_values(&path, &s)?;
                check_summary_in::<RunSpec>(dir, &s, &path)?;
                Summary::Model(Box::new(s))
            }
        })
    }
}

/// Reads a model run's `summary.json` (in `dir`).
pub fn read_summary(dir: &Path) -> Result<RunSummary> {
    crate::rundir::load_summary(&dir.join(files::SUMMARY))
}

/// Reads an agent run's `summary.json` (in `dir`).
pub fn read_agent_summary(dir: &Path) -> Result<AgentSummary> {
    crate::rundir::load_summary(&dir.join(files::SUMMARY))
}

/// Reads a model run's `metrics.csv`.
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsRow>> {
    crate::rundir::read_metrics(path)
}

/// Reads an agent run's `metrics.csv`.
pub fn read_agent_metrics(path: &Path) -> Result<Vec<AgentMetric>> {
    crate::rundir::read_metrics(path)
}

/// Runs grouped by (task, model, samples), each group's summaries sorted by seed.
#[derive(Debug, Default)]
pub struct Collection {
    /// The groups.
    pub groups: BTreeMap<(String, String, usize), Vec<RunSummary>>,
    /// Run directories found.
    pub dirs: Vec<PathBuf>,
    /// Directories with a `config.ron` but no `summary.json` (unfinished or failed runs; with
    /// [`collect_with`], those not reported so far).
    pub unfinished: Vec<PathBuf>,
    /// Unfinished agent runs reported so far ([`collect_with`],
    /// [`crate::agent::collect_partial`]): the directory, the env step reached and the run's
    /// total.
    pub partial: Vec<(PathBuf, u64, u64)>,
    /// Tasks that could not run here, with the reason (filled by `reproduce`; their Table 1
    /// rows read "n/a").
    pub unavailable: BTreeMap<String, String>,
    /// Agent runs grouped by (task, algorithm), each group sorted by seed.
    pub agents: BTreeMap<(String, String), Vec<AgentSummary>>,
    /// Earlier reports' `runs.csv` files whose runs were read ([`read_runs_csv`]): their runs
    /// have numbers but no curves.
    pub csv_files: Vec<PathBuf>,
    /// Reported runs made under another revision of the training rules than this build gives
    /// them ([`crate::config::TrainingRules`]): the directory, its kind, the revision its
    /// config.ron records and this build's. Their results are the older build's.
    pub other_rules: Vec<OtherRules>,
}

/// A reported run of another revision of the training rules ([`Collection::other_rules`]).
#[derive(Clone, Debug, PartialEq)]
pub struct OtherRules {
    /// The run directory.
    pub dir: PathBuf,
    /// Its kind.
    pub kind: RunKind,
    /// The revision its config.ron records.
    pub recorded: u32,
    /// The revision this build makes the run under.
    pub current: u32,
}

impl OtherRules {
    /// The run in `dir` of `kind` if its config.ron records another revision than this
    /// build's; `None` also when config.ron does not read (the summary checks report that).
    fn of(dir: &Path, kind: RunKind) -> Option<OtherRules> {
        fn revisions<T: DirSpec>(dir: &Path) -> Option<(u32, u32)> {
            let s: T = read_spec(dir).ok()?;
            Some((s.training_rules(), s.current_training_rules()))
        }
        let (recorded, current) = match kind {
            RunKind::Agent => revisions::<AgentRunSpec>(dir)?,
            RunKind::Model => revisions::<RunSpec>(dir)?,
        };
        (recorded != current).then(|| OtherRules {
            dir: dir.to_path_buf(),
            kind,
            recorded,
            current,
        })
    }
}

impl Collection {
    /// Task names present, in first-seen order of the paper's table, then others.
    pub fn tasks(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for (_, _, t, _) in PAPER_TABLE1 {
            if let Some(t) = t
                && self.groups.keys().any(|k| k.0 == *t)
                && !out.iter().any(|o| o == t)
            {
                out.push(t.to_string());
            }
        }
        for k in self.groups.keys() {
            if !out.contains(&k.0) {
                out.push(k.0.clone());
            }
        }
        out
    }

    /// Model names present: the paper's three first, then others.
    pub fn models(&self) -> Vec<String> {
        let mut out: Vec<String> = PAPER_MODELS
            .iter()
            .filter(|m| self.groups.keys().any(|k| k.1 == **m))
            .map(|m| m.to_string())
            .collect();
        for k in self.groups.keys() {
            if !out.contains(&k.1) {
                out.push(k.1.clone());
            }
        }
        out
    }

    /// Sample sizes present, ascending.
    pub fn samples(&self) -> Vec<usize> {
        let mut s: Vec<usize> = self.groups.keys().map(|k| k.2).collect();
        s.sort_unstable();
        s.dedup();
        s
    }

    /// The runs of one (task, model, samples) cell, sorted by seed.
    pub fn group(&self, task: &str, model: &str, samples: usize) -> Option<&[RunSummary]> {
        self.groups
            .get(&(task.to_string(), model.to_string(), samples))
            .map(Vec::as_slice)
    }

    /// The MPE over the seeds of a cell ([`SeedStats`]: median, quartiles, diverged seeds,
    /// mean ± std of the others).
    pub fn mpe(&self, task: &str, model: &str, samples: usize) -> Option<SeedStats> {
        self.stats(task, model, samples, |r| r.eval.mpe)
    }

    /// The statistics over the seeds of a cell of one of each run's numbers (`value`); a
    /// diverged run ([`RunSummary::diverged`]) counts as diverged whatever the number.
    pub fn stats(
        &self,
        task: &str,
        model: &str,
        samples: usize,
        value: impl Fn(&RunSummary) -> f64,
    ) -> Option<SeedStats> {
        let g = self.group(task, model, samples)?;
        Some(SeedStats::new(g.iter().map(|r| (value(r), r.diverged()))))
    }
}

/// Finds every run directory (one holding `config.ron`) under the given paths, recursively, and
/// reads the summaries of the finished ones, of both kinds.
pub fn collect(paths: &[PathBuf]) -> Result<Collection> {
    collect_with(paths, None)
}

/// Reads an unfinished run's summary so far and its total env steps (`None`: not reported),
/// e.g. [`crate::agent::partial_summary`].
pub type PartialReader = fn(&Path) -> Result<Option<(AgentSummary, u64)>>;

/// [`collect`], with every unfinished run that `partial` reads reported at what it read (and
/// listed in [`Collection::partial`]); the others stay in [`Collection::unfinished`].
pub fn collect_with(paths: &[PathBuf], partial: Option<PartialReader>) -> Result<Collection> {
    let mut dirs = Vec::new();
    let mut csv_files = Vec::new();
    for p in paths {
        if !p.exists() {
            bail!("{}: no such run directory", p.display());
        }
        if p.is_file() {
            if p.extension().is_some_and(|e| e == "csv") {
                csv_files.push(p.clone());
                continue;
            }
            bail!(
                "{}: neither a run directory nor an earlier report's runs.csv",
                p.display()
            );
        }
        find_runs(p, &mut dirs)?;
    }
    dirs.sort();
    dirs.dedup();
    let mut c = Collection::default();
    for d in &dirs {
        if !d.join(files::SUMMARY).exists() {
            match partial.map(|read| read(d)).transpose()?.flatten() {
                Some((s, total)) => {
                    c.partial.push((d.clone(), s.steps, total));
                    c.other_rules.extend(OtherRules::of(d, RunKind::Agent));
                    c.agents
                        .entry((s.task.clone(), s.algorithm.clone()))
                        .or_default()
                        .push(s);
                }
                None => c.unfinished.push(d.clone()),
            }
            continue;
        }
        let summary = Summary::read(d)?;
        c.other_rules.extend(OtherRules::of(d, summary.kind()));
        match summary {
            Summary::Model(s) => c
                .groups
                .entry((s.task.clone(), s.model.clone(), s.samples))
                .or_default()
                .push(*s),
            Summary::Agent(s) => c
                .agents
                .entry((s.task.clone(), s.algorithm.clone()))
                .or_default()
                .push(*s),
        }
    }
    // After the directories: a seed that is both in a directory and in a CSV is the
    // directory's (the sort is stable, the dedup keeps the first), which has the curves.
    for f in &csv_files {
        for s in read_runs_csv(f)? {
            c.groups
                .entry((s.task.clone(), s.model.clone(), s.samples))
                .or_default()
                .push(s);
        }
    }
    c.csv_files = csv_files;
    let same = |x: f64, y: f64| x == y || (x.is_nan() && y.is_nan());
    for ((task, model, samples), g) in c.groups.iter_mut() {
        g.sort_by_key(|s| s.seed);
        // The same run read twice must be the same result: two inputs that disagree on a seed
        // (another protocol's CSV, an edited file) would otherwise lose one silently.
        for w in g.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            if a.seed == b.seed && !same(a.eval.mpe, b.eval.mpe) {
                bail!(
                    "{task} {model} at {samples} samples, seed {}: read twice with different \
                     MPEs ({} and {}); the inputs hold different runs of it (another protocol \
                     or version?): report them apart",
                    a.seed,
                    a.eval.mpe,
                    b.eval.mpe
                );
            }
        }
        g.dedup_by_key(|s| s.seed);
    }
    for g in c.agents.values_mut() {
        g.sort_by_key(|s| s.seed);
        g.dedup_by_key(|s| s.seed);
    }
    c.dirs = dirs;
    Ok(c)
}

/// The columns of a `runs.csv`, in the order [`crate::report::runs_csv`] writes them. The
/// reader, [`read_runs_csv`], finds them by name (their order does not matter to it) and needs
/// all but the derived `mpe_over_no_change` (mpe / no_change_mpe).
pub(crate) const RUNS_CSV_COLUMNS: [&str; 12] = [
    "task",
    "model",
    "samples",
    "seed",
    "mpe",
    "normalized_mpe",
    "no_change_mpe",
    "mpe_over_no_change",
    "diverged",
    "iterations",
    "final_loss",
    "train_seconds",
];

/// The columns of [`RUNS_CSV_COLUMNS`] computed from others, which a runs.csv need not have.
const RUNS_CSV_DERIVED: [&str; 1] = ["mpe_over_no_change"];

/// Reads the model runs of an earlier report's `runs.csv` ([`crate::report::runs_csv`]) back
/// as summaries, so that a report can be made again, or combined with new runs, from the
/// aggregated results a study commits instead of its run directories. A run read so has its
/// MPE, normalised MPE, no-change MPE, iterations, final loss and training time, and no
/// curves (per step, per horizon, per dimension, per sequence are empty: Figure 4 needs the
/// run directories). Its `diverged` column must agree with Table 1's rule applied to its
/// numbers, which catches an edited file or one written under another rule.
pub fn read_runs_csv(path: &Path) -> Result<Vec<RunSummary>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines().enumerate();
    let header: Vec<&str> = lines
        .next()
        .map(|(_, l)| l.split(',').collect())
        .unwrap_or_default();
    let mut at = BTreeMap::new();
    let needed = || {
        RUNS_CSV_COLUMNS
            .into_iter()
            .filter(|c| !RUNS_CSV_DERIVED.contains(c))
    };
    for name in needed() {
        let Some(i) = header.iter().position(|h| *h == name) else {
            bail!(
                "{}: no column `{name}` in the header line: not a runs.csv of `dynode report` \
                 (it needs {})",
                path.display(),
                needed().collect::<Vec<_>>().join(",")
            );
        };
        at.insert(name, i);
    }
    let mut out = Vec::new();
    for (k, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            bail!(
                "{}: line {}: {} fields, the header has {}",
                path.display(),
                k + 1,
                f.len(),
                header.len()
            );
        }
        let field = |name: &str| f[at[name]];
        let bad = |name: &str, what: &str| {
            anyhow::anyhow!(
                "{}: line {}, column `{name}`: {:?} is not {what}",
                path.display(),
                k + 1,
                field(name)
            )
        };
        let float = |name: &str| {
            field(name)
                .parse::<f64>()
                .map_err(|_| bad(name, "a number"))
        };
        let int = |name: &str| {
            field(name)
                .parse::<u64>()
                .map_err(|_| bad(name, "a whole number"))
        };
        for name in ["task", "model"] {
            if field(name).trim().is_empty() {
                bail!("{}: line {}, column `{name}`: empty", path.display(), k + 1);
            }
        }
        let s = RunSummary {
            task: field("task").to_string(),
            model: field("model").to_string(),
            samples: usize::try_from(int("samples")?).map_err(|_| bad("samples", "a size"))?,
            seed: int("seed")?,
            iterations: int("iterations")?,
            final_loss: float("final_loss")?,
            num_parameters: 0,
            no_change_mpe: float("no_change_mpe")?,
            eval: EvalReport {
                mpe: float("mpe")?,
                normalized_mpe: float("normalized_mpe")?,
                per_step: Vec::new(),
                mpe_up_to: Vec::new(),
                per_dim: Vec::new(),
                per_sequence: Vec::new(),
            },
            timing: Timing {
                train_seconds: float("train_seconds")?,
                eval_seconds: f64::NAN,
            },
            spec_hash: String::new(),
            computed_on: Vec::new(),
        };
        let said: bool = field("diverged")
            .parse()
            .map_err(|_| bad("diverged", "true or false"))?;
        if said != s.diverged() {
            bail!(
                "{}: line {}: `diverged` says {said}, but mpe {} and no_change_mpe {} say {} by \
                 Table 1's rule (an edited file, or one written under another rule)",
                path.display(),
                k + 1,
                s.eval.mpe,
                s.no_change_mpe,
                s.diverged()
            );
        }
        out.push(s);
    }
    Ok(out)
}

fn find_runs(p: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    // A sweep's or reproduction's output: its config.ron is the experiment's, its runs are
    // below `runs/`.
    if crate::rundir::is_run_dir(p) {
        out.push(p.to_path_buf());
        return Ok(());
    }
    if p.join(files::CONFIG).is_file() {
        return find_runs(&p.join(files::RUNS), out);
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(p)
        .with_context(|| format!("listing {}", p.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    entries.sort();
    for e in entries {
        find_runs(&e, out)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ConfigFile as _, to_ron};
    use crate::rundir::tests::quick_run;
    use crate::rundir::{save_json, save_summary};
    use crate::test_support::scratch;

    fn model_summary(spec: &RunSpec, spec_hash: &str) -> RunSummary {
        RunSummary {
            task: spec.task.clone(),
            model: spec.model.name().to_string(),
            samples: spec.samples,
            seed: spec.seed,
            iterations: spec.model.iterations,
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
            spec_hash: spec_hash.into(),
            computed_on: Vec::new(),
        }
    }

    /// `collect` on a reproduction's output (its own config.ron beside `runs/`) finds the runs
    /// below `runs/`, not one unfinished run at the top.
    #[test]
    fn an_experiment_output_is_collected_through_its_runs_folder() {
        let out = scratch("experiment-output");
        let out = out.path();
        std::fs::write(out.join(files::CONFIG), "(name: \"the experiment\")").unwrap();
        let spec = quick_run();
        let run = out.join(spec.rel_dir());
        std::fs::create_dir_all(&run).unwrap();
        std::fs::write(run.join(files::CONFIG), to_ron(&spec)).unwrap();
        // No spec hash: the check against config.ron is the other tests' subject.
        save_summary(&run.join(files::SUMMARY), &model_summary(&spec, "")).unwrap();
        let c = collect(&[out.to_path_buf()]).unwrap();
        assert_eq!(c.dirs, vec![run]);
        assert!(c.unfinished.is_empty(), "{:?}", c.unfinished);
        assert_eq!(c.groups.len(), 1);
    }

    /// A diverged model's summary (NaN loss, infinite errors: JSON `null`) reads back, as NaN.
    /// A reported run whose config.ron records an older revision of the training rules than
    /// this build gives it is listed, and its report says so; a run at this build's revision
    /// is not.
    #[test]
    fn runs_of_older_training_rules_are_listed_in_the_report() {
        let out = scratch("older-rules");
        let out = out.path();
        let mut spec = quick_run();
        spec.model.kind = dynode_dynamics::ModelConfig::dynode_rk4().kind;
        spec.model.reward_head = Some(Default::default());
        spec.training_rules = spec.model.training_rules();
        let mut old = spec.clone();
        old.seed += 1;
        old.model.seed = old.seed;
        for (s, text) in [
            (&spec, to_ron(&spec)),
            (&old, to_ron(&old).replace("    training_rules: 2,\n", "")),
        ] {
            let run = out.join(s.rel_dir());
            std::fs::create_dir_all(&run).unwrap();
            std::fs::write(run.join(files::CONFIG), text).unwrap();
            save_summary(&run.join(files::SUMMARY), &model_summary(s, "")).unwrap();
        }
        let c = collect(&[out.to_path_buf()]).unwrap();
        assert_eq!(
            c.other_rules,
            vec![OtherRules {
                dir: out.join(old.rel_dir()),
                kind: RunKind::Model,
                recorded: 1,
                current: 2,
            }]
        );
        let report = scratch("older-rules-report");
        crate::report::write_report(&c, report.path(), 1000).unwrap();
        let md = std::fs::read_to_string(report.path().join("table1.md")).unwrap();
        let line = format!(
            "- {}: revision 1 (this build: 2)",
            out.join(old.rel_dir()).display()
        );
        assert!(
            md.contains("another revision of the training rules") && md.contains(&line),
            "{md}"
        );
        assert!(
            !md.contains(&out.join(spec.rel_dir()).display().to_string()),
            "{md}"
        );
    }

    #[test]
    fn summaries_with_non_finite_values_stay_readable() {
        let dir = scratch("nan");
        let dir = dir.path();
        let spec = quick_run();
        save_summary(&dir.join(files::SUMMARY), &model_summary(&spec, "h")).unwrap();
        let back = read_summary(dir).unwrap();
        assert!(back.final_loss.is_nan() && back.eval.mpe.is_nan());
        assert_eq!(back.eval.per_step[0], 1.0);
        assert!(back.eval.per_step[1].is_nan() && back.eval.per_dim[0].is_nan());
        assert_eq!(back.no_change_mpe, 0.5);
        // The kind is written, first, and an agent reader refuses the file.
        let text = std::fs::read_to_string(dir.join(files::SUMMARY)).unwrap();
        assert!(text.starts_with("{\n  \"kind\": \"model\",\n"), "{text}");
        let e = read_agent_summary(dir).unwrap_err().to_string();
        assert!(e.contains("of another kind (model)"), "{e}");
    }

    /// Summaries of older versions have no `"kind"`: the kind is read off their fields (an
    /// agent summary has `"algorithm"`), and they still pass the directory's checks.
    #[test]
    fn summaries_without_a_kind_are_told_apart_by_their_fields() {
        let model_dir = scratch("old-model");
        let model_dir = model_dir.path();
        let spec = quick_run();
        std::fs::write(model_dir.join(files::CONFIG), to_ron(&spec)).unwrap();
        // The old format: the struct alone, no `kind`, no spec hash.
        save_json(
            &model_dir.join(files::SUMMARY),
            &model_summary(&spec, ""),
            true,
        )
        .unwrap();
        let old = std::fs::read_to_string(model_dir.join(files::SUMMARY)).unwrap();
        assert!(!old.contains("\"kind\""));
        let Summary::Model(s) = Summary::read(model_dir).unwrap() else {
            panic!("an old model summary read as an agent's");
        };
        assert_eq!((s.samples, s.seed), (spec.samples, spec.seed));

        let agent_dir = scratch("old-agent");
        let agent_dir = agent_dir.path();
        let agent = crate::config::agent::AgentConfig::from_ron(
            include_str!("../../../configs/quick/fig8.ron"),
            Path::new("configs/quick/fig8.ron"),
        )
        .unwrap()
        .runs()
        .remove(0);
        std::fs::write(agent_dir.join(files::CONFIG), to_ron(&agent)).unwrap();
        let old_agent = serde_json::json!({
            "task": agent.task,
            "algorithm": agent.rl.algorithm.name(),
            "seed": agent.rl.seed,
            "steps": agent.rl.total_steps,
            "episodes": 1,
            "final_eval_return": 1.5,
            "best_eval_return": 2.5,
            "evals": [],
            "timing": {"train_seconds": 1.0, "steps_per_second": 10.0},
        });
        std::fs::write(agent_dir.join(files::SUMMARY), old_agent.to_string()).unwrap();
        let Summary::Agent(a) = Summary::read(agent_dir).unwrap() else {
            panic!("an old agent summary read as a model's");
        };
        assert_eq!(a.best_eval_return, Some(2.5));
        assert_eq!(read_agent_summary(agent_dir).unwrap(), *a);

        // A kind that is neither is corrupt.
        std::fs::write(
            agent_dir.join(files::SUMMARY),
            r#"{"kind": "robot", "algorithm": "sac"}"#,
        )
        .unwrap();
        let e = Summary::read(agent_dir).unwrap_err().to_string();
        assert!(e.contains("is corrupt") && e.contains("\"kind\""), "{e}");
    }
}
