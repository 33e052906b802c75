//! Reports: a [`Collection`] of finished runs ([`crate::results::collect`]) aggregated (mean ±
//! std over seeds, [`crate::stats`]) into, for model runs, Table 1 (markdown, next to the
//! paper's values, [`crate::paper`]), a CSV of every run and the Figure 2 / Figure 4 plots; for
//! agent runs, a table and CSV of evaluation returns and Figure 8 ([`crate::plot`] draws them).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::outln;
use crate::output::Output;
use crate::paper::{PAPER_MODELS, PAPER_TABLE1, PaperRow};
use crate::results::Collection;
use crate::rundir::write_atomic;
use crate::stats::mean_std;

/// A Table 1 row being built: label, our task (if available), the paper's values (if any).
type TableRow = (String, Option<String>, Option<[(f64, f64); 3]>);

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

impl ReportFiles {
    /// The files written: tables, CSVs, then plots.
    pub fn written(&self) -> Vec<PathBuf> {
        [&self.table, &self.csv, &self.agent_table, &self.agent_csv]
            .into_iter()
            .flatten()
            .chain(&self.plots)
            .cloned()
            .collect()
    }

    /// Prints a `wrote:` line per file written (saying which replaced a different earlier one)
    /// and a `removed:` line per stale file removed.
    pub fn print(&self, out: &mut Output) {
        for p in self.written() {
            let note = if self.replaced.contains(&p) {
                " (replaced an earlier, different one)"
            } else {
                ""
            };
            outln!(out, "wrote:  {}{note}", p.display());
        }
        for p in &self.removed {
            outln!(
                out,
                "removed: {} (stale: from an earlier report, not produced now)",
                p.display()
            );
        }
    }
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
    let written = files.written();
    for name in REPORT_FILES {
        let p = out.join(name);
        if !written.contains(&p) && p.is_file() {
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
