//! Reports: aggregate any set of run directories (mean +- std over seeds) into Table 1
//! (markdown, next to the paper's values), a CSV of every run, and the Figure 2 / Figure 4
//! plots.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::agent::AgentSummary;
use crate::run::RunSummary;
use crate::rundir::{SUMMARY_REMEDY, files, read_spec, stored_spec_hash, write_atomic};

/// The paper's Table 1 rows: (samples, paper task label, our task name (`None`: a task we do not
/// have), [NN, DyNODE-Euler, DyNODE-RK4] as (mean, std)).
pub type PaperRow = (usize, &'static str, Option<&'static str>, [(f64, f64); 3]);

/// The paper's Table 1 (mean +- std over 5 seeds), from `shared/docs/method.md`.
pub const PAPER_TABLE1: &[PaperRow] = &[
    (
        200,
        "CartPole-Swingup",
        Some("cartpole-swingup"),
        [(0.371, 0.065), (0.309, 0.003), (0.293, 0.026)],
    ),
    (
        200,
        "MountainCar",
        Some("mountaincar-continuous"),
        [(0.074, 0.011), (0.028, 0.007), (0.015, 0.001)],
    ),
    (
        200,
        "CartPole-Balance",
        Some("cartpole-balance"),
        [(0.261, 0.036), (0.249, 0.038), (0.326, 0.061)],
    ),
    (
        200,
        "Cheetah-Run",
        Some("cheetah-run"),
        [(0.109, 0.015), (0.096, 0.003), (0.094, 0.003)],
    ),
    (
        200,
        "Reacher-Easy",
        Some("reacher-easy"),
        [(0.301, 0.014), (0.236, 0.014), (0.232, 0.012)],
    ),
    (
        200,
        "Walker-Walk",
        Some("walker-walk"),
        [(0.208, 0.005), (0.170, 0.003), (0.172, 0.002)],
    ),
    (
        500,
        "CartPole-Swingup",
        Some("cartpole-swingup"),
        [(0.370, 0.043), (0.275, 0.014), (0.278, 0.009)],
    ),
    (
        500,
        "MountainCar",
        Some("mountaincar-continuous"),
        [(0.047, 0.010), (0.010, 0.004), (0.012, 0.001)],
    ),
    (
        500,
        "CartPole-Balance",
        Some("cartpole-balance"),
        [(0.123, 0.041), (0.143, 0.029), (0.154, 0.028)],
    ),
    (
        500,
        "Cheetah-Run",
        Some("cheetah-run"),
        [(0.116, 0.027), (0.102, 0.014), (0.089, 0.006)],
    ),
    (
        500,
        "Reacher-Easy",
        Some("reacher-easy"),
        [(0.239, 0.013), (0.225, 0.013), (0.218, 0.011)],
    ),
    (
        500,
        "Walker-Walk",
        Some("walker-walk"),
        [(0.204, 0.002), (0.167, 0.003), (0.168, 0.002)],
    ),
    (
        3000,
        "CartPole-Swingup",
        Some("cartpole-swingup"),
        [(0.246, 0.013), (0.253, 0.015), (0.272, 0.006)],
    ),
    (
        3000,
        "MountainCar",
        Some("mountaincar-continuous"),
        [(0.021, 0.001), (0.005, 0.001), (0.014, 0.001)],
    ),
    (
        3000,
        "CartPole-Balance",
        Some("cartpole-balance"),
        [(0.060, 0.003), (0.059, 0.005), (0.094, 0.005)],
    ),
    (
        3000,
        "Cheetah-Run",
        Some("cheetah-run"),
        [(0.085, 0.002), (0.085, 0.001), (0.084, 0.003)],
    ),
    (
        3000,
        "Reacher-Easy",
        Some("reacher-easy"),
        [(0.218, 0.006), (0.168, 0.005), (0.182, 0.006)],
    ),
    (
        3000,
        "Walker-Walk",
        Some("walker-walk"),
        [(0.180, 0.002), (0.152, 0.003), (0.163, 0.003)],
    ),
];

/// A Table 1 row being built: label, our task (if available), the paper's values (if any).
type TableRow = (String, Option<String>, Option<[(f64, f64); 3]>);

/// The paper's three models, in its column order.
pub const PAPER_MODELS: [&str; 3] = ["nn", "dynode-euler", "dynode-rk4"];

/// Mean and sample standard deviation (0 for one value).
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// The standard error of the mean of `n` values whose sample std is `std` (from [`mean_std`]):
/// `std / sqrt(n)`, the band of the paper's Figure 8.
pub fn standard_error(std: f64, n: usize) -> f64 {
    if n == 0 { 0.0 } else { std / (n as f64).sqrt() }
}

/// Runs grouped by (task, model, samples), each group's summaries sorted by seed.
#[derive(Debug, Default)]
pub struct Collection {
    /// The groups.
    pub groups: BTreeMap<(String, String, usize), Vec<RunSummary>>,
    /// Run directories found.
    pub dirs: Vec<PathBuf>,
    /// Directories with a `config.ron` but no `summary.json` (unfinished or failed runs).
    pub unfinished: Vec<PathBuf>,
    /// Tasks that could not run here, with the reason (filled by `reproduce`; their Table 1
    /// rows read "n/a").
    pub unavailable: BTreeMap<String, String>,
    /// Agent runs grouped by (task, algorithm), each group sorted by seed.
    pub agents: BTreeMap<(String, String), Vec<AgentSummary>>,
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

    /// MPE mean and std over seeds of a group, with the number of seeds.
    pub fn mpe(&self, task: &str, model: &str, samples: usize) -> Option<(f64, f64, usize)> {
        let g = self
            .groups
            .get(&(task.to_string(), model.to_string(), samples))?;
        let xs: Vec<f64> = g.iter().map(|s| s.eval.mpe).collect();
        let (m, s) = mean_std(&xs);
        Some((m, s, xs.len()))
    }
}

/// Finds every run directory (one holding `config.ron`) under the given paths, recursively, and
/// reads the summaries of the finished ones.
pub fn collect(paths: &[PathBuf]) -> Result<Collection> {
    let mut dirs = Vec::new();
    for p in paths {
        if !p.exists() {
            anyhow::bail!("{}: no such run directory", p.display());
        }
        find_runs(p, &mut dirs)?;
    }
    dirs.sort();
    dirs.dedup();
    let mut c = Collection::default();
    for d in &dirs {
        if !d.join(files::SUMMARY).exists() {
            c.unfinished.push(d.clone());
            continue;
        }
        match read_any_summary(d)? {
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
    for g in c.groups.values_mut() {
        g.sort_by_key(|s| s.seed);
        g.dedup_by_key(|s| s.seed);
    }
    for g in c.agents.values_mut() {
        g.sort_by_key(|s| s.seed);
        g.dedup_by_key(|s| s.seed);
    }
    c.dirs = dirs;
    Ok(c)
}

/// A run's `summary.json`: a model run or an agent run.
enum Summary {
    Model(Box<RunSummary>),
    Agent(Box<AgentSummary>),
}

/// Reads a `summary.json` of either kind (agent summaries have an `algorithm` field) and checks
/// that it belongs to its directory's `config.ron`.
fn read_any_summary(dir: &Path) -> Result<Summary> {
    let path = dir.join(files::SUMMARY);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let corrupt = || format!("{} is corrupt ({SUMMARY_REMEDY})", path.display());
    let value: serde_json::Value = serde_json::from_str(&text).with_context(corrupt)?;
    Ok(if value.get("algorithm").is_some() {
        let s: AgentSummary = serde_json::from_value(value).with_context(corrupt)?;
        crate::agent::check_agent_summary_of(&read_spec(dir)?, &stored_spec_hash(dir)?, &s, &path)?;
        Summary::Agent(Box::new(s))
    } else {
        let s: RunSummary = serde_json::from_value(value).with_context(corrupt)?;
        crate::run::check_summary_of(&read_spec(dir)?, &stored_spec_hash(dir)?, &s, &path)?;
        Summary::Model(Box::new(s))
    })
}

fn find_runs(p: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    if p.join(files::CONFIG).is_file() {
        out.push(p.to_path_buf());
        return Ok(());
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

fn cell(v: Option<(f64, f64, usize)>) -> String {
    match v {
        Some((m, s, n)) => format!("{m:.3} ± {s:.3} (n={n})"),
        None => "—".into(),
    }
}

/// The evaluation protocol the runs actually used, read off their summaries: "over 200 steps,
/// 10 held-out sequences", or each distinct protocol with its number of runs when they differ.
pub fn eval_protocol(c: &Collection) -> String {
    let mut seen: BTreeMap<(usize, usize), usize> = BTreeMap::new();
    for r in c.groups.values().flatten() {
        *seen
            .entry((r.eval.per_step.len(), r.eval.per_sequence.len()))
            .or_default() += 1;
    }
    let one =
        |(steps, seqs): (usize, usize)| format!("over {steps} steps, {seqs} held-out sequences");
    match seen.len() {
        0 => "(no finished runs)".into(),
        1 => one(*seen.keys().next().expect("one")),
        _ => {
            let parts: Vec<String> = seen
                .iter()
                .map(|(&k, n)| format!("{} in {n} runs", one(k)))
                .collect();
            format!("— runs differ: {}", parts.join("; "))
        }
    }
}

/// Table 1 as markdown: our MPE mean ± std over seeds next to the paper's, for every sample
/// size present (the paper's rows of tasks we cannot run are shown as not available).
pub fn table1_markdown(c: &Collection) -> String {
    let models = c.models();
    let mut md = String::new();
    let _ = writeln!(
        md,
        "MPE (mean absolute open-loop prediction error {}), mean ± std over seeds (n = number \
         of seeds). Paper values from Martinez Alvarez et al., Table 1 (200 steps, 10 \
         sequences).\n",
        eval_protocol(c)
    );
    let mut header = String::from("| samples | task |");
    let mut rule = String::from("|---|---|");
    for m in &models {
        let paper = PAPER_MODELS.contains(&m.as_str());
        let _ = write!(header, " {m} (ours) |");
        rule.push_str("---|");
        if paper {
            let _ = write!(header, " {m} (paper) |");
            rule.push_str("---|");
        }
    }
    let _ = writeln!(md, "{header}\n{rule}");
    for samples in c.samples() {
        let paper_rows: Vec<&PaperRow> = PAPER_TABLE1.iter().filter(|r| r.0 == samples).collect();
        // (row label, our task name if available, the paper's values if any)
        let mut tasks: Vec<TableRow> = Vec::new();
        if paper_rows.is_empty() {
            for t in c.tasks() {
                tasks.push((t.clone(), Some(t), None));
            }
        } else {
            for r in &paper_rows {
                tasks.push((r.1.to_string(), r.2.map(String::from), Some(r.3)));
            }
            for t in c.tasks() {
                if !paper_rows.iter().any(|r| r.2 == Some(t.as_str())) {
                    tasks.push((t.clone(), Some(t), None));
                }
            }
        }
        for (label, ours, paper) in tasks {
            let mut row = format!("| {samples} | {label} |");
            for m in &models {
                let ours_cell = match &ours {
                    None => "—".to_string(),
                    Some(t) if c.unavailable.contains_key(t) => "n/a".to_string(),
                    Some(t) => cell(c.mpe(t, m, samples)),
                };
                let _ = write!(row, " {ours_cell} |");
                if let Some(k) = PAPER_MODELS.iter().position(|p| p == m) {
                    let p = paper
                        .map(|p| format!("{:.3} ± {:.3}", p[k].0, p[k].1))
                        .unwrap_or_else(|| "—".into());
                    let _ = write!(row, " {p} |");
                }
            }
            let _ = writeln!(md, "{row}");
        }
    }
    if !c.unavailable.is_empty() {
        let _ = writeln!(md, "\nn/a: not available in this build or on this machine:");
        for (t, why) in &c.unavailable {
            let _ = writeln!(md, "- {t}: {why}");
        }
    }
    md
}

/// Every finished run as CSV: task, model, samples, seed, mpe, normalized_mpe, no_change_mpe,
/// iterations, final_loss, train_seconds.
pub fn runs_csv(c: &Collection) -> String {
    let mut s = String::from(
        "task,model,samples,seed,mpe,normalized_mpe,no_change_mpe,iterations,final_loss,train_seconds\n",
    );
    for g in c.groups.values() {
        for r in g {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{:.3}",
                r.task,
                r.model,
                r.samples,
                r.seed,
                r.eval.mpe,
                r.eval.normalized_mpe,
                r.no_change_mpe,
                r.iterations,
                r.final_loss,
                r.timing.train_seconds
            );
        }
    }
    s
}

/// Agent runs as markdown: the last and the best evaluation return per (task, algorithm),
/// mean ± std over seeds.
pub fn agents_markdown(c: &Collection) -> String {
    let mut md = String::from(
        "Evaluation return (deterministic policy, mean over the evaluation episodes), mean ± std \
         over seeds (n = number of seeds).\n\n\
         | task | algorithm | env steps | final eval return | best eval return |\n\
         |---|---|---|---|---|\n",
    );
    for ((task, algo), g) in &c.agents {
        let last: Vec<f64> = g.iter().filter_map(|s| s.final_eval_return).collect();
        let best: Vec<f64> = g.iter().filter_map(|s| s.best_eval_return).collect();
        let steps = g.iter().map(|s| s.steps).max().unwrap_or(0);
        let fmt = |xs: &[f64]| {
            if xs.is_empty() {
                "—".to_string()
            } else {
                let (m, s) = mean_std(xs);
                format!("{m:.1} ± {s:.1} (n={})", xs.len())
            }
        };
        let _ = writeln!(
            md,
            "| {task} | {algo} | {steps} | {} | {} |",
            fmt(&last),
            fmt(&best)
        );
    }
    md
}

/// Every evaluation of every agent run as CSV: task, algorithm, seed, step, mean return.
pub fn agents_csv(c: &Collection) -> String {
    let mut s = String::from("task,algorithm,seed,step,eval_return\n");
    for g in c.agents.values() {
        for r in g {
            for e in &r.evals {
                let _ = writeln!(
                    s,
                    "{},{},{},{},{}",
                    r.task,
                    r.algorithm,
                    r.seed,
                    e.step,
                    e.mean()
                );
            }
        }
    }
    s
}

/// What [`write_report`] wrote.
#[derive(Debug, Clone, Default)]
pub struct ReportFiles {
    /// `table1.md` (when there are model runs).
    pub table: Option<PathBuf>,
    /// `runs.csv` (when there are model runs).
    pub csv: Option<PathBuf>,
    /// `agents.md` (when there are agent runs).
    pub agent_table: Option<PathBuf>,
    /// `agents.csv` (when there are agent runs).
    pub agent_csv: Option<PathBuf>,
    /// The PNG plots.
    pub plots: Vec<PathBuf>,
    /// Files that held an earlier, different report and were replaced.
    pub replaced: Vec<PathBuf>,
    /// Report files of an earlier report that this one does not produce (e.g. `fig2.png` when
    /// the runs now have one sample size): removed, so the directory holds one report.
    pub removed: Vec<PathBuf>,
}

/// Every file [`write_report`] may write.
const REPORT_FILES: [&str; 7] = [
    "table1.md",
    "runs.csv",
    "fig2.png",
    "fig4.png",
    "agents.md",
    "agents.csv",
    "fig8.png",
];

/// Writes one report file, noting in `files.replaced` when it replaces different content.
fn write_noted(files: &mut ReportFiles, path: &Path, bytes: &[u8]) -> Result<()> {
    if std::fs::read(path).is_ok_and(|old| old != bytes) {
        files.replaced.push(path.to_path_buf());
    }
    write_atomic(path, bytes)
}

/// Writes a plot through `draw` (which writes `path`), noting a replaced earlier plot.
fn plot_noted(
    files: &mut ReportFiles,
    path: PathBuf,
    draw: impl FnOnce(&Path) -> Result<()>,
) -> Result<()> {
    let old = std::fs::read(&path).ok();
    draw(&path)?;
    if old.is_some_and(|old| std::fs::read(&path).map_or(true, |new| new != old)) {
        files.replaced.push(path.clone());
    }
    files.plots.push(path);
    Ok(())
}

/// Writes into `out`, for model runs: `table1.md`, `runs.csv`, `fig2.png` (when there are
/// several sample sizes) and `fig4.png`; for agent runs: `agents.md`, `agents.csv` and
/// `fig8.png`. `fig4_samples` picks the training-set size of Figure 4 (the paper: 1000; the
/// closest size present is used).
pub fn write_report(c: &Collection, out: &Path, fig4_samples: usize) -> Result<ReportFiles> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if c.groups.is_empty() && c.agents.is_empty() && c.unavailable.is_empty() {
        anyhow::bail!(
            "no finished runs found ({} run directories, {} unfinished)",
            c.dirs.len(),
            c.unfinished.len()
        );
    }
    let unfinished = || {
        let mut md = String::new();
        if !c.unfinished.is_empty() {
            let _ = writeln!(md, "\nUnfinished or failed runs (not included):");
            for d in &c.unfinished {
                let _ = writeln!(md, "- {}", d.display());
            }
        }
        md
    };
    let mut files = ReportFiles::default();
    if !c.groups.is_empty() || (c.agents.is_empty() && !c.unavailable.is_empty()) {
        let mut md = String::from("# Table 1: model accuracy (MPE)\n\n");
        md.push_str(&table1_markdown(c));
        md.push_str(&unfinished());
        let table = out.join("table1.md");
        write_noted(&mut files, &table, md.as_bytes())?;
        let csv = out.join("runs.csv");
        write_noted(&mut files, &csv, runs_csv(c).as_bytes())?;
        files.table = Some(table);
        files.csv = Some(csv);
    }
    if !c.groups.is_empty() {
        let samples = c.samples();
        if samples.len() > 1 {
            plot_noted(&mut files, out.join("fig2.png"), |p| {
                crate::plot::fig2(c, p)
            })?;
        }
        let n4 = *samples
            .iter()
            .min_by_key(|&&s| s.abs_diff(fig4_samples))
            .expect("non-empty");
        plot_noted(&mut files, out.join("fig4.png"), |p| {
            crate::plot::fig4(c, n4, p)
        })?;
    }
    if !c.agents.is_empty() {
        let mut md = String::from("# Agents: SAC, MVE-SAC, DyNODE-SAC\n\n");
        md.push_str(&agents_markdown(c));
        if !c.unavailable.is_empty() {
            let _ = writeln!(md, "\nNot available in this build or on this machine:");
            for (t, why) in &c.unavailable {
                let _ = writeln!(md, "- {t}: {why}");
            }
        }
        md.push_str(&unfinished());
        let table = out.join("agents.md");
        write_noted(&mut files, &table, md.as_bytes())?;
        let csv = out.join("agents.csv");
        write_noted(&mut files, &csv, agents_csv(c).as_bytes())?;
        plot_noted(&mut files, out.join("fig8.png"), |p| {
            crate::plot::fig8(c, p)
        })?;
        files.agent_table = Some(table);
        files.agent_csv = Some(csv);
    }
    let written: Vec<&PathBuf> = [
        &files.table,
        &files.csv,
        &files.agent_table,
        &files.agent_csv,
    ]
    .into_iter()
    .flatten()
    .chain(&files.plots)
    .collect();
    for name in REPORT_FILES {
        let p = out.join(name);
        if !written.contains(&&p) && p.is_file() {
            std::fs::remove_file(&p).with_context(|| format!("removing stale {}", p.display()))?;
            files.removed.push(p);
        }
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_std_is_sample_std() {
        let (m, s) = mean_std(&[1.0, 2.0, 3.0]);
        assert_eq!(m, 2.0);
        assert!((s - 1.0).abs() < 1e-12);
        assert_eq!(mean_std(&[4.0]), (4.0, 0.0));
    }

    #[test]
    fn standard_error_is_std_over_root_n() {
        let (_, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert!((standard_error(s, 4) - s / 2.0).abs() < 1e-15);
        assert_eq!(standard_error(0.0, 1), 0.0);
        assert_eq!(standard_error(1.0, 0), 0.0);
    }

    #[test]
    fn unavailable_tasks_read_na_with_the_reason() {
        let mut c = Collection::default();
        c.unavailable
            .insert("cheetah-run".into(), "needs the `mujoco` feature".into());
        let md = table1_markdown(&c);
        assert!(
            md.is_empty() || !md.contains("Cheetah"),
            "no sample sizes, no rows"
        );
        let dir = std::env::temp_dir().join(format!("dynode-report-na-{}", std::process::id()));
        let files = write_report(&c, &dir, 1000).unwrap();
        assert!(files.table.is_some() && files.agent_table.is_none());
        let md = std::fs::read_to_string(dir.join("table1.md")).unwrap();
        assert!(
            md.contains("- cheetah-run: needs the `mujoco` feature"),
            "{md}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
