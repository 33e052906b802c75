//! Reports: a [`Collection`] of finished runs ([`crate::results::collect`]) aggregated over seeds
//! ([`crate::stats`]: median and quartiles with diverged seeds shown as such, mean ± std of the
//! others, paired comparisons of each model with the NN) into, for model runs, Table 1
//! (markdown, next to the paper's values, [`crate::paper`]), a CSV of every run and the
//! Figure 2 / Figure 4 plots; for agent runs, a table and CSV of evaluation returns and
//! Figure 8 ([`crate::plot`] draws them).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::agreement::{better, paired};
use crate::outln;
use crate::output::Output;
use crate::paper::{PAPER_MODELS, PAPER_TABLE1, PaperRow};
use crate::results::Collection;
use crate::rundir::{RunKind, write_atomic};
use crate::stats::{DIVERGED_RATIO, SeedStats, mean_std};

/// A Table 1 row: label, our task (if we have one), the paper's values (if any).
type TableRow = (String, Option<String>, Option<[(f64, f64); 3]>);

/// The model every other one is compared with, seed by seed.
const BASELINE: &str = "nn";

/// An error for a table: `div.` for a diverged (+∞) value, 3 decimals like the paper's, 3
/// significant digits below 0.01 (mountain car's errors), exponent notation from 1e4 on.
pub fn fmt_mpe(v: f64) -> String {
    if v == f64::INFINITY {
        "div.".into()
    } else if v.is_nan() {
        "—".into()
    } else if v.abs() >= 1e4 {
        format!("{v:.2e}")
    } else if v == 0.0 || v.abs() >= 0.01 {
        format!("{v:.3}")
    } else {
        let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
        format!("{v:.digits$}")
    }
}

/// A ratio for a table: 2 decimals, 2 significant digits below 0.1, `∞` and `0` where one
/// side diverged.
fn fmt_ratio(v: f64) -> String {
    if v == f64::INFINITY {
        "∞".into()
    } else if v.is_nan() {
        "—".into()
    } else if v == 0.0 {
        "0".into()
    } else if v >= 1e4 {
        format!("{v:.1e}")
    } else if v < 0.1 {
        let digits = (1 - v.log10().floor() as i32).max(0) as usize;
        format!("{v:.digits$}")
    } else {
        format!("{v:.2}")
    }
}

/// A p-value: up to 4 decimals, trailing zeros dropped (0.0625, 0.375, 1).
fn fmt_p(p: f64) -> String {
    let s = format!("{p:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// ` (2 tied)` after a paired comparison's wins, or nothing when no seed tied.
fn ties_note(p: &crate::stats::Paired) -> String {
    match p.ties {
        0 => String::new(),
        t => format!(" ({t} tied)"),
    }
}

/// `(n=5)`, or `(n=5; 2 diverged)`.
fn seeds_note(s: &SeedStats) -> String {
    match s.diverged {
        0 => format!("(n={})", s.n),
        d => format!("(n={}; {d} diverged)", s.n),
    }
}

/// Table 1's main cell: median [25%, 75%] over seeds (the value alone for one seed, `div.`
/// alone when the lower quartile diverged too).
fn median_cell(s: &SeedStats) -> String {
    if s.n == 1 || s.q25 == f64::INFINITY {
        return format!("{} {}", fmt_mpe(s.median), seeds_note(s));
    }
    format!(
        "{} [{}, {}] {}",
        fmt_mpe(s.median),
        fmt_mpe(s.q25),
        fmt_mpe(s.q75),
        seeds_note(s)
    )
}

/// The detailed cell: mean ± std of the seeds that did not diverge, [min, max] of all (the
/// value alone for one seed).
fn mean_cell(s: &SeedStats) -> String {
    let range = format!("[{}, {}]", fmt_mpe(s.min), fmt_mpe(s.max));
    match s.diverged {
        0 if s.n == 1 => format!("{} (n=1)", fmt_mpe(s.mean)),
        0 => format!(
            "{} ± {} {range} (n={})",
            fmt_mpe(s.mean),
            fmt_mpe(s.std),
            s.n
        ),
        d if d == s.n => format!("all {d} diverged"),
        d if d + 1 == s.n => format!("{} {range} (n=1 of {}; {d} diverged)", fmt_mpe(s.mean), s.n),
        d => format!(
            "{} ± {} {range} (n={} of {}; {d} diverged)",
            fmt_mpe(s.mean),
            fmt_mpe(s.std),
            s.n - d,
            s.n
        ),
    }
}

/// The evaluation protocol the runs actually used, read off their summaries: "over 200 steps,
/// 10 held-out sequences", or each distinct protocol with its number of runs when they differ.
pub fn eval_protocol(c: &Collection) -> String {
    let mut seen: BTreeMap<(usize, usize), usize> = BTreeMap::new();
    // Runs read from a runs.csv have no curves: their protocol is not known.
    let mut unrecorded = 0;
    for r in c.groups.values().flatten() {
        match (r.eval.per_step.len(), r.eval.per_sequence.len()) {
            (0, 0) => unrecorded += 1,
            k => *seen.entry(k).or_default() += 1,
        }
    }
    let one =
        |(steps, seqs): (usize, usize)| format!("over {steps} steps, {seqs} held-out sequences");
    let known = match seen.len() {
        0 if unrecorded > 0 => {
            return "over steps and held-out sequences that runs.csv does not record".into();
        }
        0 => "(no finished runs)".into(),
        1 => one(*seen.keys().next().expect("one")),
        _ => {
            let parts: Vec<String> = seen
                .iter()
                .map(|(&k, n)| format!("{} in {n} runs", one(k)))
                .collect();
            format!("— runs differ: {}", parts.join("; "))
        }
    };
    match unrecorded {
        0 => known,
        n => format!("{known}; not recorded for the {n} runs read from runs.csv"),
    }
}

/// Whether the runs include one of the paper's tasks (then the table is laid out as the
/// paper's Table 1, with its values beside ours); runs on a user's own data only are not
/// compared with the paper.
fn compares_with_paper(c: &Collection) -> bool {
    c.tasks()
        .iter()
        .chain(c.unavailable.keys())
        .any(|t| PAPER_TABLE1.iter().any(|r| r.2 == Some(t.as_str())))
}

/// The rows of Table 1 at one sample size: the paper's (of tasks we may not have), then our
/// other tasks; only ours when the runs include none of the paper's tasks.
fn table_rows(c: &Collection, samples: usize) -> Vec<TableRow> {
    let paper_rows: Vec<&PaperRow> = if compares_with_paper(c) {
        PAPER_TABLE1.iter().filter(|r| r.0 == samples).collect()
    } else {
        Vec::new()
    };
    let mut rows: Vec<TableRow> = paper_rows
        .iter()
        .map(|r| (r.1.to_string(), r.2.map(String::from), Some(r.3)))
        .collect();
    for t in c.tasks() {
        if !paper_rows.iter().any(|r| r.2 == Some(t.as_str())) {
            rows.push((t.clone(), Some(t), None));
        }
    }
    rows
}

/// A row of Table 1 with runs of ours.
struct OurRow {
    samples: usize,
    /// The paper's name of the task, or ours.
    label: String,
    task: String,
    /// The paper's values, if it has the row.
    paper: Option<[(f64, f64); 3]>,
}

/// The rows of Table 1 with runs of ours, in its order.
fn our_rows(c: &Collection) -> Vec<OurRow> {
    let mut out = Vec::new();
    for samples in c.samples() {
        for (label, task, paper) in table_rows(c, samples) {
            if let Some(task) = task
                && c.models()
                    .iter()
                    .any(|m| c.group(&task, m, samples).is_some())
            {
                out.push(OurRow {
                    samples,
                    label,
                    task,
                    paper,
                });
            }
        }
    }
    out
}

/// A table with a line per row of ours ([`our_rows`]): samples, task, then `columns`, whose
/// cells `cells` gives.
fn rows_table(
    c: &Collection,
    columns: Vec<String>,
    cells: impl Fn(&OurRow) -> Vec<String>,
) -> String {
    let mut all = vec!["samples".to_string(), "task".to_string()];
    all.extend(columns);
    let mut md = header(&all);
    for r in our_rows(c) {
        let _ = writeln!(
            md,
            "| {} | {} | {} |",
            r.samples,
            r.label,
            cells(&r).join(" | ")
        );
    }
    md
}

/// A markdown table's header and rule lines.
fn header(columns: &[String]) -> String {
    format!(
        "| {} |\n|{}\n",
        columns.join(" | "),
        "---|".repeat(columns.len())
    )
}

/// Table 1 as markdown: our MPE (median [25%, 75%] over seeds, diverged seeds counted) next to
/// the paper's mean ± std for every sample size present (the paper's rows of tasks we cannot
/// run are shown as not available), then the details: mean ± std of the seeds that did not
/// diverge ([`table1_details`]), the paired comparison with the NN ([`paired_markdown`]) and
/// the MPE relative to "no change" with the normalised MPE ([`relative_markdown`]).
pub fn table1_markdown(c: &Collection) -> String {
    let models = c.models();
    let with_paper = compares_with_paper(c);
    let mut md = String::new();
    let _ = write!(
        md,
        "MPE (mean absolute open-loop prediction error {}). Ours: median [25%, 75% quantiles] \
         over seeds (n = seeds; a diverged seed, MPE not finite or above {DIVERGED_RATIO} x the \
         \"no change\" MPE, ranks above every other and reads `div.`).",
        eval_protocol(c)
    );
    if with_paper {
        md.push_str(
            " Paper: mean ± std over 5 seeds, Martinez Alvarez et al., Table 1 (200 steps, 10 \
             sequences).",
        );
    }
    md.push_str("\n\n");
    let mut columns = vec!["samples".to_string(), "task".to_string()];
    for m in &models {
        columns.push(format!("{m} (ours)"));
        if with_paper && PAPER_MODELS.contains(&m.as_str()) {
            columns.push(format!("{m} (paper)"));
        }
    }
    md.push_str(&header(&columns));
    for samples in c.samples() {
        for (label, ours, paper) in table_rows(c, samples) {
            let mut row = format!("| {samples} | {label} |");
            for m in &models {
                let ours_cell = match &ours {
                    None => "—".to_string(),
                    Some(t) if c.unavailable.contains_key(t) => "n/a".to_string(),
                    Some(t) => c
                        .mpe(t, m, samples)
                        .map_or_else(|| "—".into(), |s| median_cell(&s)),
                };
                let _ = write!(row, " {ours_cell} |");
                if let Some(k) = PAPER_MODELS
                    .iter()
                    .position(|p| p == m)
                    .filter(|_| with_paper)
                {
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
    if !c.groups.is_empty() {
        md.push_str(&table1_details(c));
        md.push_str(&paired_markdown(c));
        md.push_str(&relative_markdown(c));
    }
    md
}

/// Table 1 in detail: per cell the mean ± std of the seeds that did not diverge and [min, max]
/// over all seeds, with the number that diverged.
pub fn table1_details(c: &Collection) -> String {
    let models = c.models();
    let mut md = String::from(
        "\n## MPE: mean ± std of the seeds that did not diverge, [min, max] of all seeds\n\n",
    );
    md.push_str(&rows_table(c, models.clone(), |r| {
        models
            .iter()
            .map(|m| {
                c.mpe(&r.task, m, r.samples)
                    .map_or_else(|| "—".into(), |s| mean_cell(&s))
            })
            .collect()
    }));
    md
}

/// The paired comparison of every other model with the NN per (task, samples) cell: wins out
/// of the seeds, the exact sign test, the median MPE ratio with its bootstrap interval, the
/// paper's ratio of means and whether the directions agree; then a count per sample size.
pub fn paired_markdown(c: &Collection) -> String {
    let models: Vec<String> = c.models().into_iter().filter(|m| m != BASELINE).collect();
    if models.is_empty() || !c.models().iter().any(|m| m == BASELINE) {
        return String::new();
    }
    let rows = our_rows(c);
    // A user's own systems have no paper values: no paper columns then.
    let with_paper = rows.iter().any(|r| r.paper.is_some());
    let mut md = format!(
        "\n## Each model against the NN, paired by seed (same data per seed)\n\n\
         wins: seeds where the model's MPE is lower than the NN's (a seed where only the NN \
         diverged is a win; both diverged: a tie, left out of the test). p: exact two-sided \
         sign test (n seeds give at best p = 2/2^n: 0.0625 for 5). ratio: median over seeds of model MPE \
         / NN MPE, [95% percentile bootstrap interval, {} resamples, fixed seed]; below 1 the \
         model is better.{}\n\n",
        crate::stats::BOOTSTRAP_RESAMPLES,
        if with_paper {
            " paper: the paper's ratio of means."
        } else {
            ""
        }
    );
    let mut columns = vec![
        "samples",
        "task",
        "model",
        "wins",
        "sign test p",
        "MPE ratio vs nn",
    ];
    if with_paper {
        columns.extend(["paper ratio", "same direction as the paper"]);
    }
    let columns: Vec<String> = columns.into_iter().map(String::from).collect();
    md.push_str(&header(&columns));
    // Per sample size: (cells with a paper value, the paper's model better, ours, agree).
    let mut tally: BTreeMap<usize, [usize; 4]> = BTreeMap::new();
    for OurRow {
        samples,
        label,
        task,
        paper,
    } in rows
    {
        for m in &models {
            let Some(p) = paired(c, &task, m, samples) else {
                continue;
            };
            let paper_ratio = PAPER_MODELS
                .iter()
                .position(|pm| pm == m)
                .zip(paper)
                .map(|(k, v)| v[k].0 / v[0].0);
            let agree = paper_ratio.map(|r| {
                let (theirs, ours) = (better(r), better(p.ratio));
                if let (Some(t), Some(o)) = (theirs, ours) {
                    let e = tally.entry(samples).or_default();
                    e[0] += 1;
                    e[1] += usize::from(t);
                    e[2] += usize::from(o);
                    e[3] += usize::from(t == o);
                }
                match (theirs, ours) {
                    (Some(t), Some(o)) if t == o => "yes",
                    (Some(_), Some(_)) => "no",
                    _ => "—",
                }
            });
            let interval = if p.n > 1 {
                format!(
                    " [{}, {}]",
                    fmt_ratio(p.ratio_ci.0),
                    fmt_ratio(p.ratio_ci.1)
                )
            } else {
                String::new()
            };
            let _ = write!(
                md,
                "| {samples} | {label} | {m} | {}/{}{} | {} | {}{interval} |",
                p.wins,
                p.n,
                ties_note(&p),
                fmt_p(p.p),
                fmt_ratio(p.ratio),
            );
            if with_paper {
                let _ = write!(
                    md,
                    " {} | {} |",
                    paper_ratio.map_or_else(|| "—".into(), fmt_ratio),
                    agree.unwrap_or("—"),
                );
            }
            let _ = writeln!(md);
        }
    }
    if !tally.is_empty() {
        let _ = writeln!(md);
    }
    for (samples, [n, paper, ours, agree]) in tally {
        let _ = writeln!(
            md,
            "- {samples} samples: the paper has the model ahead of the NN in {paper} of {n} \
             cells, we (median ratio) in {ours}; the directions agree in {agree} of {n}."
        );
    }
    md
}

/// The MPE relative to the "no change" prediction's and the normalised MPE (each dimension's
/// error over its std), medians over seeds.
pub fn relative_markdown(c: &Collection) -> String {
    let models = c.models();
    let mut md = String::from(
        "\n## MPE relative to \"no change\", and normalised MPE (medians over seeds)\n\n\
         no change: the MPE of predicting that the first observation stays (the same \
         sequences). / no change: the model's MPE over it (below 1: better than predicting \
         nothing moves). normalised: each dimension's error divided by its std over the \
         evaluation set, averaged over dimensions. A diverged seed ranks last (`div.`).\n\n",
    );
    let mut columns = vec!["no-change MPE".to_string()];
    for m in &models {
        columns.push(format!("{m} / no change"));
        columns.push(format!("{m} normalised"));
    }
    md.push_str(&rows_table(c, columns, |r| {
        let no_change: Vec<f64> = models
            .iter()
            .filter_map(|m| c.group(&r.task, m, r.samples))
            .flatten()
            .map(|r| r.no_change_mpe)
            .collect();
        let mut cells = vec![fmt_mpe(crate::stats::median(&no_change))];
        for m in &models {
            let med = |f: fn(&crate::results::RunSummary) -> f64| {
                c.stats(&r.task, m, r.samples, f)
                    .map_or_else(|| "—".into(), |s| fmt_mpe(s.median))
            };
            cells.push(med(|r| r.mpe_over_no_change()));
            cells.push(med(|r| r.eval.normalized_mpe));
        }
        cells
    }));
    md
}

/// The horizons [`fig4_markdown`] tabulates: the paper's axis marks 1, 10, 50, 100, 200 that
/// the runs reach, and the runs' last horizon.
fn fig4_horizons(len: usize) -> Vec<usize> {
    let mut hs: Vec<usize> = [1, 10, 50, 100, 200]
        .into_iter()
        .filter(|&h| h <= len)
        .collect();
    if len > 0 && hs.last() != Some(&len) {
        hs.push(len);
    }
    hs
}

/// Figure 4 in numbers, for the runs trained on `samples` transitions: per task and model the
/// cumulative MPE up to horizon h (the error over the first h predicted steps, the figure's
/// curve) as median [25%, 75%] over seeds at a few horizons, with a run counted as diverged
/// at h by Table 1's rule; then each model against the NN, paired by seed, over the whole
/// horizon: at how many horizons its paired median ratio is below 1, and the wins, sign
/// test and ratio at the last horizon. Empty when no runs have `samples`.
pub fn fig4_markdown(c: &Collection, samples: usize) -> String {
    let models = c.models();
    let tasks: Vec<String> = c
        .tasks()
        .into_iter()
        .filter(|t| models.iter().any(|m| c.group(t, m, samples).is_some()))
        .collect();
    let len = tasks
        .iter()
        .flat_map(|t| models.iter().filter_map(|m| c.group(t, m, samples)))
        .flatten()
        .map(|r| r.eval.mpe_up_to.len())
        .min()
        .unwrap_or(0);
    if len == 0 {
        return String::new();
    }
    let hs = fig4_horizons(len);
    let mut md = format!(
        "# Figure 4 in numbers: cumulative MPE vs horizon, {samples} training samples\n\n\
         Cumulative MPE up to h: the error over the first h predicted steps (evaluation {}), \
         median [25%, 75%] over seeds; a run counts as diverged at h when its error there is \
         not finite or over {DIVERGED_RATIO} x its no-change MPE (`div.`).\n\n",
        eval_protocol(c)
    );
    let mut columns = vec!["task".to_string(), "model".to_string()];
    columns.extend(hs.iter().map(|h| format!("h={h}")));
    md.push_str(&header(&columns));
    for t in &tasks {
        for m in &models {
            let Some(g) = c.group(t, m, samples) else {
                continue;
            };
            let cells: Vec<String> = hs
                .iter()
                .map(|&h| {
                    median_cell(&SeedStats::new(
                        g.iter().map(|r| (r.ranked_mpe_up_to(h - 1), false)),
                    ))
                })
                .collect();
            let _ = writeln!(md, "| {t} | {m} | {} |", cells.join(" | "));
        }
    }
    let others: Vec<&String> = models.iter().filter(|m| *m != BASELINE).collect();
    if others.is_empty() || !models.iter().any(|m| m == BASELINE) {
        return md;
    }
    let _ = write!(
        md,
        "\n## Each model against the NN over the horizon, paired by seed\n\n\
         ahead at: horizons h = 1..{len} where the median over seeds of model / NN \
         (cumulative MPE up to h, same seed) is below 1. At h = {len}: wins out of the seeds, \
         exact two-sided sign test, median ratio [95% bootstrap interval].\n\n"
    );
    md.push_str(&header(
        &["task", "model", "ahead at", "wins", "sign test p", "ratio"].map(String::from),
    ));
    for t in &tasks {
        let Some(nn) = c.group(t, BASELINE, samples) else {
            continue;
        };
        for m in &others {
            let Some(g) = c.group(t, m, samples) else {
                continue;
            };
            let pairs: Vec<_> = g
                .iter()
                .filter_map(|r| Some((r, nn.iter().find(|n| n.seed == r.seed)?)))
                .collect();
            if pairs.is_empty() {
                continue;
            }
            let at = |i: usize| {
                let (a, b): (Vec<f64>, Vec<f64>) = pairs
                    .iter()
                    .map(|(r, n)| (r.ranked_mpe_up_to(i), n.ranked_mpe_up_to(i)))
                    .unzip();
                crate::stats::Paired::new(&a, &b)
            };
            let ahead = (0..len).filter(|&i| at(i).ratio < 1.0).count();
            let last = at(len - 1);
            let _ = writeln!(
                md,
                "| {t} | {m} | {ahead} of {len} | {}/{}{} | {} | {} [{}, {}] |",
                last.wins,
                last.n,
                ties_note(&last),
                fmt_p(last.p),
                fmt_ratio(last.ratio),
                fmt_ratio(last.ratio_ci.0),
                fmt_ratio(last.ratio_ci.1),
            );
        }
    }
    md
}

/// Every finished run as CSV, the columns of `results::RUNS_CSV_COLUMNS` in their order:
/// task, model, samples, seed, mpe, normalized_mpe, no_change_mpe, mpe_over_no_change (mpe /
/// no_change_mpe), diverged ([`crate::stats::diverged`]: `true` or `false`), iterations,
/// final_loss, train_seconds. The row's format string below follows that order.
pub fn runs_csv(c: &Collection) -> String {
    let mut s = crate::results::RUNS_CSV_COLUMNS.join(",") + "\n";
    for g in c.groups.values() {
        for r in g {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{},{},{:.3}",
                r.task,
                r.model,
                r.samples,
                r.seed,
                r.eval.mpe,
                r.eval.normalized_mpe,
                r.no_change_mpe,
                r.mpe_over_no_change(),
                r.diverged(),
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
        let (lo, hi) = (
            g.iter().map(|s| s.steps).min().unwrap_or(0),
            g.iter().map(|s| s.steps).max().unwrap_or(0),
        );
        let steps = if lo == hi {
            hi.to_string()
        } else {
            format!("{lo}-{hi}")
        };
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
    /// `fig4.md`, Figure 4 in numbers (when there are model runs).
    pub fig4_table: Option<PathBuf>,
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
        [
            &self.table,
            &self.csv,
            &self.fig4_table,
            &self.agent_table,
            &self.agent_csv,
        ]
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
const REPORT_FILES: [&str; 8] = [
    "table1.md",
    "runs.csv",
    "fig4.md",
    "fig2.png",
    "fig4.png",
    "agents.md",
    "agents.csv",
    "fig8.png",
];

/// Whether `bytes`, the content of the file `name` of [`REPORT_FILES`] in `dir`, is one an
/// earlier report wrote: its Markdown heading or CSV header (of this version or an earlier
/// one); a plot is a PNG marked as dynode's ([`crate::plot::is_dynode_png`]), or one of a
/// version before the mark ([`crate::plot::is_unmarked_dynode_png`]: 8-bit RGB of a size
/// dynode draws, without text chunks) beside an earlier report's Markdown table.
fn is_report_file(dir: &Path, name: &str, bytes: &[u8]) -> bool {
    let starts = |prefixes: &[&str]| prefixes.iter().any(|p| bytes.starts_with(p.as_bytes()));
    match name {
        "table1.md" => starts(&["# Table 1", "# Model accuracy"]),
        "fig4.md" => starts(&["# Figure 4"]),
        "agents.md" => starts(&["# Agents"]),
        "runs.csv" => starts(&["task,model,samples,seed,"]),
        "agents.csv" => starts(&["task,algorithm,seed,"]),
        _ => {
            crate::plot::is_dynode_png(bytes)
                || (crate::plot::is_unmarked_dynode_png(bytes)
                    && ["table1.md", "agents.md"].iter().any(|md| {
                        std::fs::read(dir.join(md)).is_ok_and(|b| is_report_file(dir, md, &b))
                    }))
        }
    }
}

/// Refuses `out` if a file a report would replace or remove there ([`REPORT_FILES`]) is not
/// an earlier report's ([`is_report_file`]): a user's `runs.csv` or `fig2.png` in a folder
/// named as `--out` is kept, and nothing is written.
fn check_report_dir(out: &Path) -> Result<()> {
    for name in REPORT_FILES {
        let p = out.join(name);
        let m = match std::fs::symlink_metadata(&p) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e).with_context(|| format!("inspecting {}", p.display())),
            Ok(m) => m,
        };
        let ours = m.is_file()
            && std::fs::read(&p)
                .with_context(|| format!("reading {}", p.display()))
                .map(|b| is_report_file(out, name, &b))?;
        if !ours {
            anyhow::bail!(
                "--out {}: {} exists and is not a file of an earlier dynode report (a report \
                 writes {} there, replacing or removing its own earlier ones); choose another \
                 --out directory, or move that file away",
                out.display(),
                p.display(),
                REPORT_FILES.join(", ")
            );
        }
    }
    Ok(())
}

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

/// Whether every model run trained on `samples` transitions has its curves (runs read from a
/// runs.csv have none).
fn has_curves(c: &Collection, samples: usize) -> bool {
    c.groups
        .iter()
        .filter(|(k, _)| k.2 == samples)
        .flat_map(|(_, g)| g)
        .all(|r| !r.eval.mpe_up_to.is_empty())
}

/// Table 1's note on runs read from earlier reports' runs.csv files: which files, and that
/// Figure 4 and the evaluation protocol need run directories.
/// The reported runs of `kind` made under another revision of the training rules than this
/// build's ([`Collection::other_rules`]), so that an older build's results are not read as
/// this one's; empty if none.
fn other_rules_markdown(c: &Collection, kind: RunKind) -> String {
    let runs: Vec<_> = c.other_rules.iter().filter(|r| r.kind == kind).collect();
    if runs.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "\nMade under another revision of the training rules than this build's (included: \
         their results are the build's that made them, which this build would not reproduce; \
         docs/dynamics.md, \"Training rules\"):\n",
    );
    for r in runs {
        let _ = writeln!(
            md,
            "- {}: revision {} (this build: {})",
            r.dir.display(),
            r.recorded,
            r.current
        );
    }
    md
}

fn from_csv(c: &Collection) -> String {
    let mut md = String::new();
    if c.csv_files.is_empty() {
        return md;
    }
    let _ = writeln!(
        md,
        "
Runs read from earlier reports' runs.csv (numbers only: a run directory of the same \
         task, model, samples and seed is preferred; Figure 4 is drawn only at a size where \
         every run has a directory):"
    );
    for f in &c.csv_files {
        let _ = writeln!(md, "- {}", f.display());
    }
    md
}

/// Writes into `out`, for model runs: `table1.md`, `runs.csv`, `fig2.png` (when there are
/// several sample sizes), `fig4.png` and `fig4.md` (its numbers, [`fig4_markdown`]); for
/// agent runs: `agents.md`, `agents.csv` and `fig8.png`; it replaces or removes only an earlier
/// report's files there (anything else of those names is refused before writing). `fig4_samples` picks the training-set size of Figure 4 (the paper: 1000; the
/// closest size present is used).
pub fn write_report(c: &Collection, out: &Path, fig4_samples: usize) -> Result<ReportFiles> {
    check_report_dir(out)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if c.groups.is_empty() && c.agents.is_empty() && c.unavailable.is_empty() {
        anyhow::bail!(
            "no finished runs found ({} run directories, {} unfinished, {} runs.csv files)",
            c.dirs.len(),
            c.unfinished.len(),
            c.csv_files.len()
        );
    }
    let unfinished = |kind: RunKind| {
        let mut md = String::new();
        if !c.unfinished.is_empty() {
            let _ = writeln!(md, "\nUnfinished or failed runs (not included):");
            for d in &c.unfinished {
                let _ = writeln!(md, "- {}", d.display());
            }
        }
        md.push_str(&other_rules_markdown(c, kind));
        md
    };
    let mut files = ReportFiles::default();
    if !c.groups.is_empty() || (c.agents.is_empty() && !c.unavailable.is_empty()) {
        let mut md = String::from(if compares_with_paper(c) {
            "# Table 1: model accuracy (MPE)\n\n"
        } else {
            "# Model accuracy (MPE)\n\n"
        });
        md.push_str(&table1_markdown(c));
        let agreement = crate::agreement::Agreement::of(c);
        if !agreement.ratios.is_empty() {
            md.push('\n');
            md.push_str(&agreement.markdown());
        }
        md.push_str(&unfinished(RunKind::Model));
        md.push_str(&crate::provenance::markdown(
            c.groups.values().flatten().map(|r| {
                (
                    format!(
                        "{} {} {} samples seed {}",
                        r.task, r.model, r.samples, r.seed
                    ),
                    r.computed_on.as_slice(),
                )
            }),
        ));
        md.push_str(&from_csv(c));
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
        // Figure 4 draws every run's curve: not when some run at its size was read from a
        // runs.csv, which keeps no curves (table1.md says so, `from_csv`).
        if has_curves(c, n4) {
            plot_noted(&mut files, out.join("fig4.png"), |p| {
                crate::plot::fig4(c, n4, p)
            })?;
            let fig4 = fig4_markdown(c, n4);
            if !fig4.is_empty() {
                let path = out.join("fig4.md");
                write_noted(&mut files, &path, fig4.as_bytes())?;
                files.fig4_table = Some(path);
            }
        }
    }
    if !c.agents.is_empty() {
        let mut md = String::from("# Agents: SAC, MVE-SAC, DyNODE-SAC\n\n");
        md.push_str(&agents_markdown(c));
        md.push_str(&crate::curves::CurveSummary::of(c).markdown());
        if !c.unavailable.is_empty() {
            let _ = writeln!(md, "\nNot available in this build or on this machine:");
            for (t, why) in &c.unavailable {
                let _ = writeln!(md, "- {t}: {why}");
            }
        }
        if !c.partial.is_empty() {
            let _ = writeln!(
                md,
                "\nPartial report (`--partial`): {} unfinished runs are reported at their last \
                 checkpoint, so their curves end there. The first table's final return is each \
                 run's last evaluation, at its own step; the learning curves' numbers are over \
                 the evaluation steps all runs of a group share (a comparison, over those both \
                 groups share), \"at 100%\" meaning at the last of those:",
                c.partial.len()
            );
            for (d, step, total) in &c.partial {
                let _ = writeln!(md, "- {}: env step {step} of {total}", d.display());
            }
        }
        md.push_str(&unfinished(RunKind::Agent));
        md.push_str(&crate::provenance::markdown(
            c.agents.values().flatten().map(|r| {
                (
                    format!("{} {} seed {}", r.task, r.algorithm, r.seed),
                    r.computed_on.as_slice(),
                )
            }),
        ));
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
    use crate::results::{RunSummary, Timing};
    use crate::test_support::scratch;
    use dynode_dynamics::EvalReport;

    /// A finished run's summary with MPE `mpe` (its curves constant at it) and a no-change MPE
    /// of 0.9.
    fn run(model: &str, samples: usize, seed: u64, mpe: f64) -> RunSummary {
        RunSummary {
            task: "reacher-easy".into(),
            model: model.into(),
            samples,
            seed,
            iterations: 10,
            final_loss: 0.1,
            num_parameters: 4,
            no_change_mpe: 0.9,
            eval: EvalReport {
                mpe,
                normalized_mpe: mpe * 2.0,
                per_step: vec![mpe; 3],
                mpe_up_to: vec![mpe; 3],
                per_dim: vec![mpe],
                per_sequence: vec![mpe],
            },
            timing: Timing {
                train_seconds: 1.0,
                eval_seconds: 1.0,
            },
            spec_hash: String::new(),
            computed_on: Vec::new(),
        }
    }

    /// Five seeds of the NN, one with a NaN MPE (a summary's `null`) and one at 7e8 (more than
    /// 1000 x no change): both read as diverged, the medians and means of the others finite.
    fn diverging() -> Collection {
        let mut c = Collection::default();
        let nn = [0.30, 0.35, f64::NAN, 7e8, 0.40];
        let euler = [0.20, 0.25, 0.30, 0.22, 0.50];
        for samples in [200, 500] {
            for (model, mpes) in [("nn", nn), ("dynode-euler", euler)] {
                let g = (0..5).map(|s| run(model, samples, s, mpes[s as usize]));
                c.groups
                    .insert(("reacher-easy".into(), model.into(), samples), g.collect());
            }
        }
        c
    }

    #[test]
    fn numbers_are_formatted_for_reading() {
        assert_eq!(fmt_mpe(0.0833), "0.083");
        assert_eq!(fmt_mpe(0.00412), "0.00412");
        assert_eq!(fmt_mpe(0.000456), "0.000456");
        assert_eq!(fmt_mpe(5666.0121), "5666.012");
        assert_eq!(fmt_mpe(7.68e8), "7.68e8");
        assert_eq!(fmt_mpe(f64::INFINITY), "div.");
        assert_eq!(fmt_ratio(0.6667), "0.67");
        assert_eq!(fmt_ratio(f64::INFINITY), "∞");
        assert_eq!(fmt_ratio(0.0029), "0.0029");
        assert_eq!(fmt_ratio(0.012), "0.012");
        assert_eq!(fmt_ratio(0.0), "0");
        assert_eq!(
            [0.0625, 0.375, 1.0, 0.25].map(fmt_p),
            ["0.0625", "0.375", "1", "0.25"]
        );
        // A cell whose median and lower quartile diverged is `div.`; one seed left: no std.
        let s = SeedStats::new([(f64::NAN, true), (0.35, false), (1e12, true)]);
        assert_eq!(median_cell(&s), "div. (n=3; 2 diverged)");
        assert_eq!(mean_cell(&s), "0.350 [0.350, div.] (n=1 of 3; 2 diverged)");
    }

    fn lines_starting<'a>(text: &'a str, prefix: &str) -> Vec<&'a str> {
        text.lines().filter(|l| l.starts_with(prefix)).collect()
    }

    #[test]
    fn a_diverged_seed_is_shown_as_diverged_and_the_rest_stays_finite() {
        let c = diverging();
        let md = table1_markdown(&c);
        let rows = lines_starting(&md, "| 200 | Reacher-Easy |");
        // Main table: NN median of 0.30, 0.35, 0.40, div., div.; the paper's value next to it.
        assert!(
            rows[0].starts_with(
                "| 200 | Reacher-Easy | 0.400 [0.350, div.] (n=5; 2 diverged) | 0.301 ± 0.014 \
                 | 0.250 [0.220, 0.300] (n=5) | 0.236 ± 0.014 |"
            ),
            "{md}"
        );
        // Details: mean ± std of the three that did not diverge.
        assert_eq!(
            rows[1],
            "| 200 | Reacher-Easy | 0.350 ± 0.050 [0.300, div.] (n=3 of 5; 2 diverged) \
             | 0.294 ± 0.121 [0.200, 0.500] (n=5) |",
            "{md}"
        );
        // Paired: DyNODE wins on seeds 0, 1 and both diverged NN seeds, loses on seed 4.
        assert_eq!(
            rows[2],
            "| 200 | Reacher-Easy | dynode-euler | 4/5 | 0.375 | 0.67 [0, 1.25] | 0.78 | yes |",
            "{md}"
        );
        assert!(
            md.contains("- 200 samples: the paper has the model ahead of the NN in 1 of 1 cells"),
            "{md}"
        );
        // Relative to no change (0.9) and normalised (2 x MPE), medians.
        assert_eq!(
            rows[3], "| 200 | Reacher-Easy | 0.900 | 0.444 | 0.800 | 0.278 | 0.500 |",
            "{md}"
        );
        for bad in ["NaN", "inf", "e8"] {
            assert!(!md.contains(bad), "{bad} in:\n{md}");
        }
        let csv = runs_csv(&c);
        let nn = lines_starting(&csv, "reacher-easy,nn,200,");
        assert!(
            nn[0].starts_with("reacher-easy,nn,200,0,0.3,0.6,0.9,0.3333333333333333,false,10,")
        );
        assert!(nn[2].contains(",NaN,0.9,NaN,true,"), "{csv}");
        assert!(nn[3].contains(",true,"), "{csv}");
        // The figures draw with the diverged seeds (log axes, +inf quantiles at the top).
        let dir = scratch("report-div");
        let dir = dir.path();
        let files = write_report(&c, dir, 1000).unwrap();
        assert_eq!(files.plots.len(), 2);
    }

    /// Runs on a system the paper does not have (a user's own data): the paired comparison
    /// has no paper columns, instead of columns that read "—" in every row.
    #[test]
    fn own_systems_get_no_paper_columns_in_the_paired_comparison() {
        let mut c = Collection::default();
        for (model, mpe) in [("nn", 0.3), ("dynode-euler", 0.2)] {
            let g = (0..3).map(|s| RunSummary {
                task: "pendulum".into(),
                ..run(model, 500, s, mpe + 0.01 * s as f64)
            });
            c.groups
                .insert(("pendulum".into(), model.into(), 500), g.collect());
        }
        let md = paired_markdown(&c);
        assert!(
            md.contains("| 500 | pendulum | dynode-euler | 3/3 | 0.25 |"),
            "{md}"
        );
        assert!(!md.contains("paper"), "{md}");
        let row = lines_starting(&md, "| 500 | pendulum |")[0];
        assert_eq!(row.matches('|').count(), 7, "six columns: {row}");
        // The paper's tasks keep them.
        assert!(paired_markdown(&diverging()).contains("| paper ratio |"));
    }

    #[test]
    fn reports_are_bit_identical_run_to_run() {
        assert_eq!(table1_markdown(&diverging()), table1_markdown(&diverging()));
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
        let dir = scratch("report-na");
        let dir = dir.path();
        let files = write_report(&c, dir, 1000).unwrap();
        assert!(files.table.is_some() && files.agent_table.is_none());
        let md = std::fs::read_to_string(dir.join("table1.md")).unwrap();
        assert!(
            md.contains("- cheetah-run: needs the `mujoco` feature"),
            "{md}"
        );
    }

    #[test]
    fn figure_4_in_numbers_tabulates_the_curves_and_counts_the_horizons_ahead() {
        assert_eq!(fig4_horizons(200), [1, 10, 50, 100, 200]);
        assert_eq!(fig4_horizons(60), [1, 10, 50, 60]);
        assert_eq!(fig4_horizons(3), [1, 3]);
        // The NN's cumulative error grows (0.01 h; seed 4 diverges from h = 151 on), DyNODE's
        // stays at 0.5: the NN is ahead up to h = 49, level at 50, behind from 51 on.
        let mut c = Collection::default();
        let curve = |model: &str, seed: u64, f: &dyn Fn(usize) -> f64| {
            let mut r = run(model, 1000, seed, f(199));
            r.eval.mpe_up_to = (0..200).map(f).collect();
            r
        };
        let nn: Vec<RunSummary> = (0..5)
            .map(|s| {
                curve("nn", s, &|i| {
                    if s == 4 && i >= 150 {
                        1e6
                    } else {
                        0.01 * (i + 1) as f64
                    }
                })
            })
            .collect();
        let dynode: Vec<RunSummary> = (0..5).map(|s| curve("dynode-euler", s, &|_| 0.5)).collect();
        c.groups
            .insert(("reacher-easy".into(), "nn".into(), 1000), nn);
        c.groups
            .insert(("reacher-easy".into(), "dynode-euler".into(), 1000), dynode);
        let md = fig4_markdown(&c, 1000);
        assert!(
            md.contains("| task | model | h=1 | h=10 | h=50 | h=100 | h=200 |"),
            "{md}"
        );
        assert!(
            md.contains("| reacher-easy | nn | 0.010 [0.010, 0.010] (n=5) |"),
            "{md}"
        );
        // At h = 200 the diverged seed is shown, not averaged in.
        assert!(
            md.contains("| 2.000 [2.000, 2.000] (n=5; 1 diverged) |"),
            "{md}"
        );
        assert!(
            md.contains(
                "| reacher-easy | dynode-euler | 150 of 200 | 5/5 | 0.0625 | 0.25 [0, 0.25] |"
            ),
            "{md}"
        );
        assert_eq!(fig4_markdown(&c, 200), "", "no runs at 200 samples");
        // write_report writes it beside fig4.png and removes it when there is nothing to show.
        let dir = scratch("report-fig4");
        let dir = dir.path();
        let files = write_report(&c, dir, 1000).unwrap();
        assert_eq!(files.fig4_table, Some(dir.join("fig4.md")));
        assert_eq!(std::fs::read_to_string(dir.join("fig4.md")).unwrap(), md);
    }

    /// `--out` a folder holding someone else's file of a report's name: refused, the file and
    /// the folder untouched; an earlier report's files are replaced (and its stale plots
    /// removed) as before.
    #[test]
    fn a_report_replaces_only_its_own_files() {
        let root = scratch("report-foreign");
        let root = root.path();
        for (name, body) in [
            ("runs.csv", &b"a,b\n1,2\n"[..]),
            ("table1.md", b"# My notes\n"),
            ("fig2.png", b"\x89PNG\r\n\x1a\nmine"),
            ("fig8.png", b"\x89PNG\r\n\x1a\nmine"),
        ] {
            let dir = root.join(name.replace('.', "-"));
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join(name), body).unwrap();
            let e = format!("{:#}", write_report(&diverging(), &dir, 1000).unwrap_err());
            assert!(
                e.contains(&format!(
                    "{} exists and is not a file of an earlier dynode report",
                    dir.join(name).display()
                )),
                "{e}"
            );
            let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
            assert_eq!(left.len(), 1, "{name}: nothing written");
            assert_eq!(std::fs::read(dir.join(name)).unwrap(), body);
        }
        // A directory of that name is not replaced either.
        let dir = root.join("with-dir");
        std::fs::create_dir_all(dir.join("fig4.md")).unwrap();
        assert!(write_report(&diverging(), &dir, 1000).is_err());
        // An earlier report's own files: replaced, its plots too.
        let dir = root.join("again");
        write_report(&diverging(), &dir, 1000).unwrap();
        assert!(dir.join("fig2.png").is_file());
        let files = write_report(&diverging(), &dir, 1000).unwrap();
        assert!(files.table.is_some() && files.plots.contains(&dir.join("fig2.png")));
        assert!(crate::plot::is_dynode_png(
            &std::fs::read(dir.join("fig2.png")).unwrap()
        ));
        // A plot of a version before the mark (the same bytes without the text chunk):
        // still the report's own, replaced.
        let old = strip_text_chunks(&std::fs::read(dir.join("fig2.png")).unwrap());
        assert!(!crate::plot::is_dynode_png(&old) && crate::plot::is_unmarked_dynode_png(&old));
        std::fs::write(dir.join("fig2.png"), &old).unwrap();
        write_report(&diverging(), &dir, 1000).unwrap();
        assert!(crate::plot::is_dynode_png(
            &std::fs::read(dir.join("fig2.png")).unwrap()
        ));
        // A user's real PNG (another program's: its own size) put beside that report's own
        // table1.md: refused, not taken for the report's plot (was: replaced).
        let mut theirs = Vec::new();
        let mut enc = png::Encoder::new(&mut theirs, 3, 2);
        enc.set_color(png::ColorType::Rgb);
        let mut w = enc.write_header().unwrap();
        w.write_image_data(&[200; 18]).unwrap();
        w.finish().unwrap();
        std::fs::write(dir.join("fig2.png"), &theirs).unwrap();
        let e = format!("{:#}", write_report(&diverging(), &dir, 1000).unwrap_err());
        assert!(
            e.contains("is not a file of an earlier dynode report"),
            "{e}"
        );
        assert_eq!(std::fs::read(dir.join("fig2.png")).unwrap(), theirs);
    }

    /// A PNG without its `tEXt` chunks (chunks: length, type, data, CRC).
    fn strip_text_chunks(png: &[u8]) -> Vec<u8> {
        let mut out = png[..8].to_vec();
        let mut at = 8;
        while at < png.len() {
            let len = u32::from_be_bytes(png[at..at + 4].try_into().unwrap()) as usize;
            let chunk = &png[at..at + 12 + len];
            if &chunk[4..8] != b"tEXt" {
                out.extend_from_slice(chunk);
            }
            at += 12 + len;
        }
        out
    }

    /// A report made again from its own runs.csv ([`crate::results::read_runs_csv`]) has the
    /// same numbers, bit for bit (NaN and a diverged 7e8 included): the same runs.csv and
    /// Figure 2, Table 1 the same but for the protocol it cannot know and the note naming the
    /// CSV; no Figure 4 where a run has no curves. A CSV that is not one, or was edited so
    /// that `diverged` no longer follows from the numbers, is refused with the line and column.
    #[test]
    fn a_report_is_made_again_from_its_runs_csv() {
        let root = scratch("report-csv");
        let root = root.path();
        let (first, again) = (root.join("first"), root.join("again"));
        write_report(&diverging(), &first, 1000).unwrap();
        let csv = first.join("runs.csv");
        let c = crate::results::collect(std::slice::from_ref(&csv)).unwrap();
        assert_eq!(c.csv_files, vec![csv.clone()]);
        let files = write_report(&c, &again, 1000).unwrap();
        let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
        assert_eq!(read(&again, "runs.csv"), read(&first, "runs.csv"));
        assert_eq!(read(&again, "fig2.png"), read(&first, "fig2.png"));
        assert!(files.fig4_table.is_none() && !again.join("fig4.png").exists());
        let table = |d: &Path| String::from_utf8(read(d, "table1.md")).unwrap();
        let (t1, t2) = (table(&first), table(&again));
        assert!(t1.contains("over 3 steps, 1 held-out sequences"), "{t1}");
        let note = format!(
            "\nRuns read from earlier reports' runs.csv (numbers only: a run directory of the \
             same task, model, samples and seed is preferred; Figure 4 is drawn only at a size \
             where every run has a directory):\n- {}\n",
            csv.display()
        );
        assert_eq!(
            t2,
            t1.replace(
                "over 3 steps, 1 held-out sequences",
                "over steps and held-out sequences that runs.csv does not record"
            ) + &note
        );
        // With a size whose runs all have curves, Figure 4 is drawn at it.
        let mut c = c;
        for model in ["nn", "dynode-euler"] {
            let g = (0..5).map(|s| run(model, 1000, s, 0.3)).collect();
            c.groups
                .insert(("reacher-easy".into(), model.into(), 1000), g);
        }
        let files = write_report(&c, &again, 1000).unwrap();
        assert!(files.fig4_table.is_some() && again.join("fig4.png").is_file());
        let mixed = table(&again);
        assert!(
            mixed.contains(
                "over 3 steps, 1 held-out sequences; not recorded for the 20 runs read from \
                 runs.csv"
            ),
            "{mixed}"
        );

        let text = String::from_utf8(read(&first, "runs.csv")).unwrap();
        let refused = |name: &str, body: String| {
            let p = root.join(name);
            std::fs::write(&p, body).unwrap();
            crate::results::collect(&[p]).unwrap_err().to_string()
        };
        // The first diverged run (the NN's NaN seed) said not to be.
        let edited = text.replacen(",true,", ",false,", 1);
        let e = refused("edited.csv", edited);
        assert!(
            e.contains("line ") && e.contains("`diverged` says false"),
            "{e}"
        );
        let e = refused("number.csv", text.replacen(",10,", ",ten,", 1));
        assert!(
            e.contains("column `iterations`: \"ten\" is not a whole number"),
            "{e}"
        );
        let e = refused("short.csv", text.replacen(",0.1,", ",", 1));
        assert!(e.contains("fields, the header has 12"), "{e}");
        let e = refused("other.csv", "step,loss\n1,0.5\n".into());
        assert!(e.contains("no column `task`"), "{e}");
        let e = refused("notes.txt", String::new());
        assert!(e.contains("neither a run directory nor"), "{e}");
        // A row without a model name is refused, not reported as a model named "".
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        let mut cells: Vec<&str> = lines[1].split(',').collect();
        cells[1] = "";
        lines[1] = cells.join(",");
        let e = refused("nameless.csv", lines.join("\n") + "\n");
        assert!(e.contains("line 2, column `model`: empty"), "{e}");
        // The same runs read twice are one set; a run read twice with different results is
        // an error, not one of them dropped.
        let twice = crate::results::collect(&[csv.clone(), csv.clone()]).unwrap();
        let once = crate::results::collect(std::slice::from_ref(&csv)).unwrap();
        assert_eq!(runs_csv(&twice), runs_csv(&once));
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        let finite = (1..lines.len())
            .find(|&i| lines[i].split(',').nth(4).is_some_and(|m| m == "0.3"))
            .expect("a run with MPE 0.3");
        lines[finite] = lines[finite].replacen(",0.3,", ",0.31,", 1);
        let other = root.join("other-version.csv");
        std::fs::write(&other, lines.join("\n") + "\n").unwrap();
        let e = crate::results::collect(&[csv.clone(), other])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("read twice with different MPEs (0.3 and 0.31)"),
            "{e}"
        );
    }
}
