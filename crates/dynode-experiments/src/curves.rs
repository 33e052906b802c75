//! Learning-curve summaries of agent runs (Figure 8): the return at fixed fractions of the run,
//! the area under the curve, the environment steps to reach a threshold, and a paired comparison
//! of each algorithm with SAC on the same seeds.
//!
//! A curve is one seed's evaluation returns (the mean over the evaluation episodes) at the
//! evaluation steps. The seeds of one (task, algorithm) group are compared at the steps they all
//! share (a run stopped early contributes its prefix), so every number is over the same steps.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::results::{AgentSummary, Collection};
use crate::stats::{mean_std, median, sign_test_p, standard_error};

/// The fractions of the shared run length at which the return is stated.
pub const RETURN_AT: [f64; 3] = [0.25, 0.5, 1.0];

/// The threshold of "steps to reach a threshold", as a fraction of the best final return on the
/// task: `THRESHOLD_FRACTION x` the highest mean-over-seeds final return among the task's
/// algorithms. Relative, so one rule serves tasks whose returns have different scales.
pub const THRESHOLD_FRACTION: f64 = 0.8;

/// The algorithm every other is compared with.
pub const BASELINE: &str = "sac";

/// The seeds of one (task, algorithm) group on the evaluation steps they share.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupCurves {
    /// The shared evaluation steps, increasing.
    pub steps: Vec<u64>,
    /// Per seed (in the group's seed order): the seed and its return at each shared step.
    pub seeds: Vec<(u64, Vec<f64>)>,
}

impl GroupCurves {
    /// The longest prefix of evaluation steps every run of the group has, in the same order.
    pub fn of(runs: &[AgentSummary]) -> GroupCurves {
        let steps: Vec<u64> = match runs.first() {
            None => Vec::new(),
            Some(first) => first
                .evals
                .iter()
                .enumerate()
                .take_while(|(i, e)| {
                    runs.iter()
                        .all(|r| r.evals.get(*i).map(|x| x.step) == Some(e.step))
                })
                .map(|(_, e)| e.step)
                .collect(),
        };
        let seeds = runs
            .iter()
            .map(|r| {
                (
                    r.seed,
                    r.evals[..steps.len()].iter().map(|e| e.mean()).collect(),
                )
            })
            .collect();
        GroupCurves { steps, seeds }
    }

    /// The index of the last shared step at or before `fraction` of the last shared step.
    fn index_at(&self, fraction: f64) -> Option<usize> {
        let last = *self.steps.last()? as f64;
        self.steps
            .iter()
            .rposition(|&s| s as f64 <= fraction * last)
    }

    /// Per seed: the return at the last shared step at or before `fraction` of the run, and
    /// that step.
    pub fn return_at(&self, fraction: f64) -> Option<(u64, Vec<f64>)> {
        let i = self.index_at(fraction)?;
        Some((
            self.steps[i],
            self.seeds.iter().map(|(_, r)| r[i]).collect(),
        ))
    }

    /// Per seed: the area under the curve divided by the steps it spans (trapezoids between the
    /// shared evaluation steps), i.e. the mean return over the run; the one return when only
    /// one step is shared.
    pub fn auc(&self) -> Vec<f64> {
        self.seeds
            .iter()
            .map(|(_, r)| mean_over_steps(&self.steps, r))
            .collect()
    }

    /// Per seed: the first shared step whose return reaches `threshold`, `None` if never.
    pub fn steps_to(&self, threshold: f64) -> Vec<Option<u64>> {
        self.seeds
            .iter()
            .map(|(_, r)| {
                r.iter()
                    .position(|&x| x >= threshold)
                    .map(|i| self.steps[i])
            })
            .collect()
    }
}

/// The trapezoidal mean of `values` over `steps` (the area divided by the span).
fn mean_over_steps(steps: &[u64], values: &[f64]) -> f64 {
    match steps.len() {
        0 => f64::NAN,
        1 => values[0],
        _ => {
            let area: f64 = steps
                .windows(2)
                .zip(values.windows(2))
                .map(|(s, v)| (s[1] - s[0]) as f64 * (v[0] + v[1]) / 2.0)
                .sum();
            area / (steps[steps.len() - 1] - steps[0]) as f64
        }
    }
}

/// One algorithm's AUC against [`BASELINE`]'s on the seeds both ran.
#[derive(Clone, Debug, PartialEq)]
pub struct VersusBaseline {
    /// Seeds both ran.
    pub n: usize,
    /// Seeds where the algorithm's AUC is higher.
    pub wins: usize,
    /// Seeds where the baseline's AUC is higher.
    pub losses: usize,
    /// The exact two-sided sign test of wins against losses.
    pub p: f64,
    /// Mean over seeds of (algorithm's AUC - baseline's AUC).
    pub mean_difference: f64,
}

/// The learning-curve summary of every (task, algorithm) group of a collection.
#[derive(Clone, Debug, PartialEq)]
pub struct CurveSummary {
    /// Per (task, algorithm), the group's shared curves.
    pub groups: BTreeMap<(String, String), GroupCurves>,
    /// Per task, the threshold of [`THRESHOLD_FRACTION`] (`None` when the best final return is
    /// not positive, where a fraction of it is no target).
    pub thresholds: BTreeMap<String, Option<f64>>,
}

impl CurveSummary {
    /// Summarises the agent runs of `c`.
    pub fn of(c: &Collection) -> CurveSummary {
        let groups: BTreeMap<(String, String), GroupCurves> = c
            .agents
            .iter()
            .map(|(k, runs)| (k.clone(), GroupCurves::of(runs)))
            .collect();
        let mut best: BTreeMap<String, f64> = BTreeMap::new();
        for ((task, _), g) in &groups {
            if let Some((_, finals)) = g.return_at(1.0) {
                let m = mean_std(&finals).0;
                let b = best.entry(task.clone()).or_insert(f64::NEG_INFINITY);
                *b = b.max(m);
            }
        }
        let thresholds = groups
            .keys()
            .map(|(task, _)| {
                let t = best
                    .get(task)
                    .filter(|b| b.is_finite() && **b > 0.0)
                    .map(|b| THRESHOLD_FRACTION * b);
                (task.clone(), t)
            })
            .collect();
        CurveSummary { groups, thresholds }
    }

    /// `algorithm` against [`BASELINE`] on `task`, paired by seed over the steps both groups
    /// share; `None` without both groups or a shared step.
    pub fn versus_baseline(&self, task: &str, algorithm: &str) -> Option<VersusBaseline> {
        let key = |a: &str| (task.to_string(), a.to_string());
        let (a, b) = (
            self.groups.get(&key(algorithm))?,
            self.groups.get(&key(BASELINE))?,
        );
        let n_steps = a
            .steps
            .iter()
            .zip(&b.steps)
            .take_while(|(x, y)| x == y)
            .count();
        if n_steps == 0 {
            return None;
        }
        let steps = &a.steps[..n_steps];
        let diffs: Vec<f64> = a
            .seeds
            .iter()
            .filter_map(|(seed, ra)| {
                let (_, rb) = b.seeds.iter().find(|(s, _)| s == seed)?;
                Some(
                    mean_over_steps(steps, &ra[..n_steps]) - mean_over_steps(steps, &rb[..n_steps]),
                )
            })
            .collect();
        if diffs.is_empty() {
            return None;
        }
        let wins = diffs.iter().filter(|&&d| d > 0.0).count();
        let losses = diffs.iter().filter(|&&d| d < 0.0).count();
        Some(VersusBaseline {
            n: diffs.len(),
            wins,
            losses,
            p: sign_test_p(wins, losses),
            mean_difference: mean_std(&diffs).0,
        })
    }

    /// The summary as a markdown section (empty without agent runs).
    pub fn markdown(&self) -> String {
        if self.groups.is_empty() {
            return String::new();
        }
        let at: Vec<String> = RETURN_AT
            .iter()
            .map(|f| format!("return at {:.0}%", f * 100.0))
            .collect();
        let mut md = format!(
            "\n## Learning curves\n\n\
             Over the evaluation steps all seeds of a group share; mean ± standard error over seeds. \
             Return at x%: at the last evaluation at or before x% of the run. AUC: the area under \
             the evaluation-return curve divided by the steps it spans (the mean return over the \
             run). Steps to threshold: the first evaluation reaching {:.0}% of the task's best \
             final return (median over the seeds that reach it; reached k/n). Versus {BASELINE}: \
             AUC paired by seed (wins-losses, exact sign test p, mean difference).\n\n\
             | task | algorithm | n | {} | AUC | threshold | steps to threshold | AUC vs {BASELINE} |\n\
             |---|---|---|{}---|---|---|---|\n",
            THRESHOLD_FRACTION * 100.0,
            at.join(" | "),
            "---|".repeat(at.len()),
        );
        let fmt = |xs: &[f64]| {
            let (m, s) = mean_std(xs);
            format!("{m:.1} ± {:.1}", standard_error(s, xs.len()))
        };
        for ((task, algo), g) in &self.groups {
            let cells: Vec<String> = RETURN_AT
                .iter()
                .map(|&f| match g.return_at(f) {
                    Some((step, r)) => format!("{} (step {step})", fmt(&r)),
                    None => "—".into(),
                })
                .collect();
            let auc = if g.steps.is_empty() {
                "—".into()
            } else {
                fmt(&g.auc())
            };
            let threshold = self.thresholds.get(task).copied().flatten();
            let (t, reach) = match threshold {
                None => ("—".to_string(), "—".to_string()),
                Some(t) => {
                    let reached: Vec<f64> = g
                        .steps_to(t)
                        .into_iter()
                        .flatten()
                        .map(|s| s as f64)
                        .collect();
                    let k = reached.len();
                    let steps = if k == 0 {
                        "never".to_string()
                    } else {
                        format!("{:.0}", median(&reached))
                    };
                    (
                        format!("{t:.1}"),
                        format!("{steps} ({k}/{})", g.seeds.len()),
                    )
                }
            };
            let vs = match (algo.as_str() != BASELINE)
                .then(|| self.versus_baseline(task, algo))
                .flatten()
            {
                Some(v) => format!(
                    "{}-{} of {} (p = {:.3}), {:+.1}",
                    v.wins, v.losses, v.n, v.p, v.mean_difference
                ),
                None => "—".into(),
            };
            let _ = writeln!(
                md,
                "| {task} | {algo} | {} | {} | {auc} | {t} | {reach} | {vs} |",
                g.seeds.len(),
                cells.join(" | ")
            );
        }
        md
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::AgentTiming;
    use dynode_rl::EvalRecord;

    fn run(task: &str, algo: &str, seed: u64, curve: &[(u64, f64)]) -> AgentSummary {
        AgentSummary {
            task: task.into(),
            algorithm: algo.into(),
            seed,
            steps: curve.last().map_or(0, |c| c.0),
            episodes: 0,
            final_eval_return: curve.last().map(|c| c.1),
            best_eval_return: None,
            evals: curve
                .iter()
                .map(|&(step, r)| EvalRecord {
                    step,
                    returns: vec![r - 1.0, r + 1.0],
                })
                .collect(),
            timing: AgentTiming {
                train_seconds: 0.0,
                steps_per_second: 0.0,
            },
            spec_hash: String::new(),
            computed_on: Vec::new(),
        }
    }

    #[test]
    fn shared_prefix_return_at_auc_and_threshold() {
        let a = run(
            "t",
            "sac",
            0,
            &[(0, 0.0), (100, 10.0), (200, 20.0), (300, 40.0)],
        );
        let b = run("t", "sac", 1, &[(0, 0.0), (100, 30.0), (200, 30.0)]);
        let g = GroupCurves::of(&[a, b]);
        // Seed 1 stopped at step 200: both are compared on 0..=200.
        assert_eq!(g.steps, vec![0, 100, 200]);
        assert_eq!(g.return_at(1.0), Some((200, vec![20.0, 30.0])));
        assert_eq!(g.return_at(0.5), Some((100, vec![10.0, 30.0])));
        assert_eq!(g.return_at(0.25), Some((0, vec![0.0, 0.0])));
        // Trapezoids: seed 0 (0+10)/2*100 + (10+20)/2*100 = 2000 over 200 steps = 10.
        assert_eq!(g.auc(), vec![10.0, 22.5]);
        assert_eq!(g.steps_to(25.0), vec![None, Some(100)]);
    }

    #[test]
    fn thresholds_and_pairing_with_sac() {
        let mut c = Collection::default();
        let curve = |top: f64| [(0, 0.0), (100, top / 2.0), (200, top)];
        c.agents.insert(
            ("t".into(), "sac".into()),
            (0..3).map(|s| run("t", "sac", s, &curve(50.0))).collect(),
        );
        c.agents.insert(
            ("t".into(), "dynode-sac".into()),
            (0..3)
                .map(|s| {
                    run(
                        "t",
                        "dynode-sac",
                        s,
                        &curve(if s == 2 { 40.0 } else { 100.0 }),
                    )
                })
                .collect(),
        );
        let sum = CurveSummary::of(&c);
        // The best final mean is dynode-sac's (100 + 100 + 40) / 3 = 80.
        assert_eq!(sum.thresholds["t"], Some(0.8 * 80.0));
        let v = sum.versus_baseline("t", "dynode-sac").unwrap();
        assert_eq!((v.n, v.wins, v.losses), (3, 2, 1));
        assert_eq!(v.p, 1.0);
        assert!(sum.versus_baseline("t", "mve-sac").is_none());
        let md = sum.markdown();
        assert!(md.contains("| t | dynode-sac | 3 |"), "{md}");
        assert!(md.contains("2-1 of 3 (p = 1.000)"), "{md}");
    }

    #[test]
    fn a_task_without_positive_returns_has_no_threshold() {
        let mut c = Collection::default();
        c.agents.insert(
            ("t".into(), "sac".into()),
            vec![run("t", "sac", 0, &[(0, -5.0), (100, -1.0)])],
        );
        let sum = CurveSummary::of(&c);
        assert_eq!(sum.thresholds["t"], None);
        assert!(sum.markdown().contains("| — | — |"));
    }
}
