//! Agreement of a model-accuracy reproduction with the paper's Table 1, the yardstick of the
//! protocol study (docs/reproduction.md): each model against the NN paired by seed
//! ([`paired`], also the report's paired table), whether "DyNODE beats the NN" has the paper's
//! answer in each (task, samples) cell, and the ratio of our MPE to the paper's for every
//! model, summarised as the share of agreeing cells and the geometric mean and spread of the
//! ratios.
//!
//! Ours is the median over seeds, a diverged seed ([`RunSummary::ranked_mpe`]) ranked as
//! infinitely bad, so it cannot drag a mean; the paper's is its mean over seeds.

use std::fmt::Write as _;

use crate::paper::{PAPER_MODELS, PAPER_TABLE1};
use crate::results::{Collection, RunSummary};
use crate::stats::{Paired, median};

/// One model against the NN (`nn`) on the seeds both ran (their data is the same per seed).
pub fn paired(c: &Collection, task: &str, model: &str, samples: usize) -> Option<Paired> {
    let ours = c.group(task, model, samples)?;
    let nn = c.group(task, PAPER_MODELS[0], samples)?;
    let (a, b): (Vec<f64>, Vec<f64>) = ours
        .iter()
        .filter_map(|r| {
            let n = nn.iter().find(|n| n.seed == r.seed)?;
            Some((r.ranked_mpe(), n.ranked_mpe()))
        })
        .unzip();
    (!a.is_empty()).then(|| Paired::new(&a, &b))
}

/// Whether a ratio (model / NN) says the model is better (`Some(true)`), worse, or neither.
pub fn better(ratio: f64) -> Option<bool> {
    if ratio < 1.0 {
        Some(true)
    } else if ratio > 1.0 {
        Some(false)
    } else {
        None
    }
}

/// One (task, samples, DyNODE variant) comparison with the NN.
#[derive(Clone, Debug, PartialEq)]
pub struct Ordering {
    /// Our task name.
    pub task: String,
    /// Training transitions.
    pub samples: usize,
    /// `dynode-euler` or `dynode-rk4`.
    pub model: &'static str,
    /// The paper has this DyNODE variant's MPE below the NN's.
    pub paper_dynode_better: bool,
    /// Our paired comparison ([`paired`]: the median over seeds of variant / NN) says the
    /// variant is better.
    pub ours_dynode_better: bool,
}

impl Ordering {
    /// Our answer is the paper's.
    pub fn agrees(&self) -> bool {
        self.paper_dynode_better == self.ours_dynode_better
    }
}

/// Our median MPE over the paper's mean, for one model in one cell.
#[derive(Clone, Debug, PartialEq)]
pub struct Ratio {
    /// Our task name.
    pub task: String,
    /// Training transitions.
    pub samples: usize,
    /// The model.
    pub model: &'static str,
    /// Ours / paper's (infinite or NaN when our median diverged).
    pub ratio: f64,
}

/// How a collection of runs agrees with the paper's Table 1.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Agreement {
    /// Every cell with both models run, in the paper's order.
    pub orderings: Vec<Ordering>,
    /// Every (cell, model) with runs.
    pub ratios: Vec<Ratio>,
}

/// The geometric mean, the smallest and the largest of the finite positive values, and how
/// many were left out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RatioSummary {
    /// `exp(mean(ln r))`.
    pub geometric_mean: f64,
    /// Smallest ratio.
    pub min: f64,
    /// Largest ratio.
    pub max: f64,
    /// Ratios used.
    pub n: usize,
    /// Ratios left out (not finite: a diverged median).
    pub left_out: usize,
}

impl Agreement {
    /// The agreement of the model runs in `c` (model names `nn`, `dynode-euler`, `dynode-rk4`).
    /// A cell whose paired ratio is exactly 1 (ties) has no ordering.
    pub fn of(c: &Collection) -> Agreement {
        let mut a = Agreement::default();
        for (samples, _, task, paper) in PAPER_TABLE1 {
            let Some(task) = task else { continue };
            for (m, model) in PAPER_MODELS.iter().enumerate() {
                let Some(runs) = c.group(task, model, *samples).filter(|r| !r.is_empty()) else {
                    continue;
                };
                let mpes: Vec<f64> = runs.iter().map(RunSummary::ranked_mpe).collect();
                a.ratios.push(Ratio {
                    task: task.to_string(),
                    samples: *samples,
                    model,
                    ratio: median(&mpes) / paper[m].0,
                });
                if m == 0 {
                    continue;
                }
                let ours = paired(c, task, model, *samples).and_then(|p| better(p.ratio));
                if let (Some(ours), Some(theirs)) = (ours, better(paper[m].0 / paper[0].0)) {
                    a.orderings.push(Ordering {
                        task: task.to_string(),
                        samples: *samples,
                        model,
                        paper_dynode_better: theirs,
                        ours_dynode_better: ours,
                    });
                }
            }
        }
        a
    }

    /// Cells of `model` whose ordering agrees with the paper's, out of all its cells.
    pub fn ordering_share(&self, model: &str) -> (usize, usize) {
        let cells: Vec<&Ordering> = self.orderings.iter().filter(|o| o.model == model).collect();
        (cells.iter().filter(|o| o.agrees()).count(), cells.len())
    }

    /// The ratios of `model` (all models for `None`), summarised.
    pub fn ratio_summary(&self, model: Option<&str>) -> Option<RatioSummary> {
        let all: Vec<f64> = self
            .ratios
            .iter()
            .filter(|r| model.is_none_or(|m| r.model == m))
            .map(|r| r.ratio)
            .collect();
        let used: Vec<f64> = all
            .iter()
            .copied()
            .filter(|r| r.is_finite() && *r > 0.0)
            .collect();
        if used.is_empty() {
            return None;
        }
        let log_mean = used.iter().map(|r| r.ln()).sum::<f64>() / used.len() as f64;
        Some(RatioSummary {
            geometric_mean: log_mean.exp(),
            min: used.iter().copied().fold(f64::INFINITY, f64::min),
            max: used.iter().copied().fold(0.0, f64::max),
            n: used.len(),
            left_out: all.len() - used.len(),
        })
    }

    /// The agreement as a markdown section (`## Agreement with the paper`).
    pub fn markdown(&self) -> String {
        let mut md = String::from(
            "## Agreement with the paper\n\nOurs: the median MPE over seeds (a diverged seed \
             ranks as infinitely bad); the paper's: its mean. Ordering: does the DyNODE \
             variant beat the NN in the cell (ours: the paired median ratio above), as in the \
             paper? Ratio: our MPE / the paper's.\n\n\
             | model | ordering agrees | ratio ours / paper: geometric mean [min, max] |\n\
             |---|---|---|\n",
        );
        let ratio = |s: Option<RatioSummary>| match s {
            None => "—".to_string(),
            Some(s) => {
                let left = match s.left_out {
                    0 => String::new(),
                    k => format!(", {k} diverged left out"),
                };
                format!(
                    "{:.3} [{:.3}, {:.3}] (n={}{left})",
                    s.geometric_mean, s.min, s.max, s.n
                )
            }
        };
        for model in PAPER_MODELS {
            let order = if model == PAPER_MODELS[0] {
                "—".to_string()
            } else {
                let (k, n) = self.ordering_share(model);
                format!("{k} of {n} cells")
            };
            let _ = writeln!(
                md,
                "| {model} | {order} | {} |",
                ratio(self.ratio_summary(Some(model)))
            );
        }
        let _ = writeln!(md, "| all | | {} |", ratio(self.ratio_summary(None)));
        let disagree: Vec<String> = self
            .orderings
            .iter()
            .filter(|o| !o.agrees())
            .map(|o| format!("{} n={} {}", o.task, o.samples, o.model))
            .collect();
        if !disagree.is_empty() {
            let _ = writeln!(
                md,
                "\nOrdering differs from the paper's: {}.",
                disagree.join("; ")
            );
        }
        md
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratio_summary_is_a_geometric_mean_of_the_finite_ratios() {
        let r = |ratio: f64| Ratio {
            task: "t".into(),
            samples: 1,
            model: "nn",
            ratio,
        };
        let a = Agreement {
            orderings: vec![],
            ratios: vec![r(0.5), r(2.0), r(4.0), r(f64::INFINITY)],
        };
        let s = a.ratio_summary(Some("nn")).unwrap();
        assert!((s.geometric_mean - 4f64.powf(1.0 / 3.0)).abs() < 1e-12);
        assert_eq!((s.min, s.max, s.n, s.left_out), (0.5, 4.0, 3, 1));
        assert!(a.ratio_summary(Some("dynode-rk4")).is_none());
    }
}
