//! The statistics of reports and plots, over seeds: mean and sample standard deviation, the
//! standard error of the mean (Figure 8's band), quantiles (median, IQR), what counts as a
//! diverged run, and the paired comparison of two models on the same seeds (wins, an exact
//! sign test, a seeded bootstrap interval of the median ratio). [`crate::report`] and
//! [`crate::plot`] both use these; neither computes its own.
//!
//! Definitions (docs/guide.md repeats them for readers of the reports):
//! - **Quantile**: [`quantile`] is the linear interpolation between order statistics of
//!   Hyndman and Fan's type 7 (R's default, numpy's `linear`): for `n` sorted values `x[0..n]`
//!   the `p`-quantile is `x[⌊h⌋] + (h - ⌊h⌋)(x[⌊h⌋+1] - x[⌊h⌋])` with `h = (n - 1) p`. For five
//!   seeds the median is the 3rd value and the quartiles are exactly the 2nd and 4th.
//! - **Diverged**: [`diverged`]: an error that is not finite, or more than [`DIVERGED_RATIO`]
//!   times the error of predicting "no change". A diverged value ranks above every other one
//!   (+∞) in medians and quantiles, and is left out of means.
//! - **Paired comparison**: [`Paired`]: on the seeds both models ran (the same data per seed),
//!   a win is a lower error; ties (equal, or both diverged) are left out of the exact two-sided
//!   sign test ([`sign_test_p`]); the ratio is `ours / theirs`, summarised by the median of the
//!   per-seed log ratios and a percentile bootstrap interval of it ([`BOOTSTRAP_RESAMPLES`]
//!   resamples from a fixed seed, so a report is bit-identical run to run).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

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

/// How many times the "no change" prediction's error a model's error may be before the model
/// counts as diverged.
///
/// Why 1000: a model that predicts within the states the system visits errs by at most a few
/// times the no-change error (which is of the order of how far the state moves over the
/// horizon); an open-loop rollout that leaves that region grows geometrically, so between
/// "bad" (the one-step NN on cartpole-swingup with 200 samples: 25x) and "blown up" (1e3x to
/// 1e9x, and infinity) there is a wide empty gap. Three orders of magnitude is safely inside
/// it: a bad but bounded model keeps its number; only a blow-up is called diverged.
pub const DIVERGED_RATIO: f64 = 1e3;

/// Whether an error `value` diverged: it is not finite, or it exceeds [`DIVERGED_RATIO`] times
/// the `reference` error (the "no change" prediction's; a reference that is not a positive
/// finite number, as in summaries without one, leaves only the finiteness test).
pub fn diverged(value: f64, reference: f64) -> bool {
    !value.is_finite()
        || (reference.is_finite() && reference > 0.0 && value > DIVERGED_RATIO * reference)
}

/// `xs` sorted ascending, NaN read as +∞ (a value one cannot use ranks last).
pub fn sorted(xs: &[f64]) -> Vec<f64> {
    let mut v: Vec<f64> = xs
        .iter()
        .map(|&x| if x.is_nan() { f64::INFINITY } else { x })
        .collect();
    v.sort_by(f64::total_cmp);
    v
}

/// The `p`-quantile (`0 <= p <= 1`) of ascending `sorted` values, type 7 (see the module
/// doc); NaN for no values. Interpolating towards +∞ gives +∞, and between -∞ and +∞ NaN.
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let h = (n - 1) as f64 * p.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let frac = h - lo as f64;
    let a = sorted[lo];
    if frac == 0.0 || lo + 1 >= n {
        return a;
    }
    let b = sorted[lo + 1];
    if a == b {
        a
    } else if a.is_finite() && b.is_finite() {
        a + frac * (b - a)
    } else if a == f64::NEG_INFINITY && b == f64::INFINITY {
        f64::NAN
    } else if a.is_infinite() {
        a
    } else {
        b
    }
}

/// The median (the 0.5-quantile, [`quantile`]) of unsorted values, NaN ranked as +∞.
pub fn median(xs: &[f64]) -> f64 {
    quantile(&sorted(xs), 0.5)
}

/// A sample over seeds: robust statistics over all of them (diverged values ranked as +∞) and
/// mean ± std over those that did not diverge.
#[derive(Clone, Debug, PartialEq)]
pub struct SeedStats {
    /// Values (seeds).
    pub n: usize,
    /// How many diverged.
    pub diverged: usize,
    /// Median over all values.
    pub median: f64,
    /// 25% quantile over all values.
    pub q25: f64,
    /// 75% quantile over all values.
    pub q75: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value (+∞ when one diverged).
    pub max: f64,
    /// Mean of the values that did not diverge (NaN if none).
    pub mean: f64,
    /// Sample std of the values that did not diverge (0 for one, NaN for none).
    pub std: f64,
}

impl SeedStats {
    /// The statistics of `(value, diverged)` pairs, one per seed.
    pub fn new(values: impl IntoIterator<Item = (f64, bool)>) -> SeedStats {
        let (mut ranked, mut kept) = (Vec::new(), Vec::new());
        for (v, d) in values {
            let d = d || !v.is_finite();
            ranked.push(if d { f64::INFINITY } else { v });
            if !d {
                kept.push(v);
            }
        }
        let s = sorted(&ranked);
        let (mean, std) = if kept.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            mean_std(&kept)
        };
        SeedStats {
            n: s.len(),
            diverged: s.len() - kept.len(),
            median: quantile(&s, 0.5),
            q25: quantile(&s, 0.25),
            q75: quantile(&s, 0.75),
            min: s.first().copied().unwrap_or(f64::NAN),
            max: s.last().copied().unwrap_or(f64::NAN),
            mean,
            std,
        }
    }
}

/// The exact two-sided sign test of `wins` against `losses` (ties left out beforehand): the
/// probability under "either is equally likely" (Binomial(n, 1/2), `n = wins + losses`) of a
/// split at least as uneven, `min(1, 2 P(X <= min(wins, losses)))`; 1 for `n = 0`.
/// Five wins out of five: 2/32 = 0.0625, the smallest p-value five seeds can give.
pub fn sign_test_p(wins: usize, losses: usize) -> f64 {
    let n = wins + losses;
    let k = wins.min(losses);
    // P(X = i) for i = 0..=k, by the ratio of successive binomial terms.
    let mut pmf = 0.5f64.powi(n as i32);
    let mut tail = 0.0;
    for i in 0..=k {
        tail += pmf;
        pmf *= (n - i) as f64 / (i + 1) as f64;
    }
    (2.0 * tail).min(1.0)
}

/// Bootstrap resamples of [`Paired::ratio_ci`]: 2001, so that its 2.5% and 97.5% points are
/// order statistics (index 50 and 1950: `(2001 - 1) x 0.025 = 50`), never interpolated.
pub const BOOTSTRAP_RESAMPLES: usize = 2001;

/// The seed of the bootstrap's RNG (ChaCha8): fixed, so reports are bit-identical.
pub const BOOTSTRAP_SEED: u64 = 0x5eed_b007;

/// A paired comparison of model A ("ours") against model B on the same seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct Paired {
    /// Seeds both ran.
    pub n: usize,
    /// Seeds where A's error is lower (B diverged and A did not counts).
    pub wins: usize,
    /// Seeds where B's error is lower.
    pub losses: usize,
    /// Seeds with equal errors, or where both diverged.
    pub ties: usize,
    /// [`sign_test_p`] of the wins and losses.
    pub p: f64,
    /// The median over seeds of A's error / B's error (0 or +∞ where one side diverged).
    pub ratio: f64,
    /// The 95% percentile bootstrap interval of [`Paired::ratio`].
    pub ratio_ci: (f64, f64),
}

impl Paired {
    /// Compares per-seed errors `a[i]` and `b[i]` (same seed `i`; a diverged value given as +∞
    /// or NaN). Both-diverged seeds are ties with ratio 1.
    pub fn new(a: &[f64], b: &[f64]) -> Paired {
        assert_eq!(a.len(), b.len(), "paired samples of different lengths");
        let inf = |x: f64| if x.is_nan() { f64::INFINITY } else { x };
        let logs: Vec<f64> = a
            .iter()
            .zip(b)
            .map(|(&x, &y)| {
                let (x, y) = (inf(x), inf(y));
                if x == y { 0.0 } else { x.ln() - y.ln() }
            })
            .collect();
        let wins = logs.iter().filter(|&&r| r < 0.0).count();
        let losses = logs.iter().filter(|&&r| r > 0.0).count();
        // The median of log ratios; half way between "A diverged" and "B diverged" is even.
        let med = |xs: &[f64]| {
            let m = median(xs);
            if m.is_nan() { 0.0 } else { m }
        };
        let ratio = med(&logs).exp();
        let ratio_ci = if logs.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            let mut rng = ChaCha8Rng::seed_from_u64(BOOTSTRAP_SEED);
            let mut resample = vec![0.0; logs.len()];
            let mut medians: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
                .map(|_| {
                    for r in resample.iter_mut() {
                        *r = logs[rng.random_range(0..logs.len())];
                    }
                    med(&resample)
                })
                .collect();
            medians.sort_by(f64::total_cmp);
            let k = (BOOTSTRAP_RESAMPLES - 1) / 40;
            (medians[k].exp(), medians[BOOTSTRAP_RESAMPLES - 1 - k].exp())
        };
        Paired {
            n: logs.len(),
            wins,
            losses,
            ties: logs.len() - wins - losses,
            p: sign_test_p(wins, losses),
            ratio,
            ratio_ci,
        }
    }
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

    /// Type 7 by hand: n = 4, p = 0.25 -> h = 0.75 -> 1 + 0.75 (2 - 1) = 1.75 (numpy agrees).
    #[test]
    fn quantiles_are_type_7() {
        let x = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&x, 0.25), 1.75);
        assert_eq!(quantile(&x, 0.5), 2.5);
        assert_eq!(quantile(&x, 0.75), 3.25);
        assert_eq!(quantile(&x, 0.0), 1.0);
        assert_eq!(quantile(&x, 1.0), 4.0);
        // Five values: the quartiles are the 2nd and 4th, the median the 3rd.
        let five = [0.1, 0.2, 0.3, 0.4, 0.5];
        assert_eq!(
            [0.25, 0.5, 0.75].map(|p| quantile(&five, p)),
            [0.2, 0.3, 0.4]
        );
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[5.0]), 5.0);
        assert!(median(&[]).is_nan());
        // Towards +inf (a diverged seed) the quantile is +inf, not NaN.
        let inf = f64::INFINITY;
        assert_eq!(quantile(&[1.0, inf], 0.5), inf);
        assert_eq!(quantile(&[1.0, 2.0, inf], 0.5), 2.0);
        assert_eq!(quantile(&[inf, inf], 0.5), inf);
        assert_eq!(quantile(&[-inf, 0.0], 0.5), -inf);
        assert!(quantile(&[-inf, inf], 0.5).is_nan());
        // NaN ranks last.
        assert_eq!(sorted(&[f64::NAN, 2.0, 1.0]), vec![1.0, 2.0, inf]);
        assert_eq!(median(&[f64::NAN, 2.0, 1.0]), 2.0);
    }

    #[test]
    fn divergence_is_non_finite_or_a_thousand_times_no_change() {
        assert!(diverged(f64::NAN, 1.0) && diverged(f64::INFINITY, 1.0));
        assert!(!diverged(1000.0, 1.0) && diverged(1000.1, 1.0));
        assert!(!diverged(6.1, 0.24), "bad but bounded keeps its number");
        assert!(diverged(7.7e8, 0.9));
        // Without a usable reference only finiteness counts.
        assert!(!diverged(1e9, f64::NAN) && !diverged(1e9, 0.0));
    }

    #[test]
    fn seed_stats_rank_diverged_values_last_and_leave_them_out_of_the_mean() {
        let s = SeedStats::new([
            (0.3, false),
            (0.1, false),
            (7e8, true),
            (0.2, false),
            (f64::NAN, false),
        ]);
        assert_eq!((s.n, s.diverged), (5, 2));
        assert_eq!((s.min, s.q25, s.median), (0.1, 0.2, 0.3));
        assert_eq!((s.q75, s.max), (f64::INFINITY, f64::INFINITY));
        assert!((s.mean - 0.2).abs() < 1e-15 && (s.std - 0.1).abs() < 1e-15);
        let all = SeedStats::new([(f64::NAN, true)]);
        assert_eq!((all.n, all.diverged, all.median), (1, 1, f64::INFINITY));
        assert!(all.mean.is_nan() && all.std.is_nan());
        let one = SeedStats::new([(0.5, false)]);
        assert_eq!(
            (one.median, one.q25, one.q75, one.mean, one.std),
            (0.5, 0.5, 0.5, 0.5, 0.0)
        );
    }

    /// By hand: n = 5 all wins: 2 (1/32) = 0.0625; 4 of 5: 2 (1 + 5)/32 = 0.375; 9 of 10:
    /// 2 (1 + 10)/1024; 3 of 6: 2 (1 + 6 + 15 + 20)/64 > 1, so 1.
    #[test]
    fn sign_test_p_values_are_exact() {
        assert_eq!(sign_test_p(5, 0), 0.0625);
        assert_eq!(sign_test_p(0, 5), 0.0625);
        assert_eq!(sign_test_p(4, 1), 0.375);
        assert_eq!(sign_test_p(9, 1), 22.0 / 1024.0);
        assert_eq!(sign_test_p(3, 3), 1.0);
        assert_eq!(sign_test_p(1, 0), 1.0);
        assert_eq!(sign_test_p(0, 0), 1.0);
        assert!((sign_test_p(10, 0) - 2.0 / 1024.0).abs() < 1e-18);
    }

    #[test]
    fn paired_comparison_counts_wins_and_is_reproducible() {
        let inf = f64::INFINITY;
        // A lower on seeds 0, 1, 3; B diverged on seed 2 (a win); both diverged on seed 4.
        let a = [0.1, 0.2, 0.5, 0.1, inf];
        let b = [0.2, 0.4, inf, 0.4, f64::NAN];
        let p = Paired::new(&a, &b);
        assert_eq!((p.n, p.wins, p.losses, p.ties), (5, 4, 0, 1));
        assert_eq!(p.p, 0.125);
        // log ratios: ln 0.5, ln 0.5, -inf, ln 0.25, 0 -> median ln 0.5.
        assert!((p.ratio - 0.5).abs() < 1e-15, "{}", p.ratio);
        let (lo, hi) = p.ratio_ci;
        assert!(lo <= p.ratio && p.ratio <= hi, "{lo} {hi}");
        assert_eq!(Paired::new(&a, &b), p, "same inputs, same bootstrap");
        // Exact halves: A worse on every seed by a factor of 2.
        let q = Paired::new(&[2.0, 4.0, 6.0], &[1.0, 2.0, 3.0]);
        assert_eq!((q.wins, q.losses, q.p), (0, 3, 0.25));
        for r in [q.ratio, q.ratio_ci.0, q.ratio_ci.1] {
            assert!((r - 2.0).abs() < 1e-15, "{r}");
        }
        // One diverged each way, even n: the median log ratio is taken as even.
        let r = Paired::new(&[inf, 1.0], &[1.0, inf]);
        assert_eq!((r.wins, r.losses, r.ratio), (1, 1, 1.0));
        assert!(Paired::new(&[], &[]).ratio_ci.0.is_nan());
    }
}
