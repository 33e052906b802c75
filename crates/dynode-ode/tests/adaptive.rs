//! Adaptive Dopri5 meets its tolerance on the Van der Pol oscillator (against a fine fixed-step
//! RK4 reference) and on the two-body problem (against Kepler's equation), and its error
//! shrinks with the tolerance.

mod common;

use common::*;
use dynode_ode::{AdaptiveOptions, DOPRI5, RK4, Stats, solve_adaptive, solve_fixed_saveat};

/// Worst error over the output times in units of the requested tolerance:
/// `max_t max_j |y_j - ref_j| / (atol + rtol |ref_j|)`.
fn tolerance_units<const N: usize>(
    ys: &[[f64; N]],
    refs: &[[f64; N]],
    rtol: f64,
    atol: f64,
) -> f64 {
    let mut worst = 0.0f64;
    for (y, r) in ys.iter().zip(refs) {
        for j in 0..N {
            worst = worst.max((y[j] - r[j]).abs() / (atol + rtol * r[j].abs()));
        }
    }
    worst
}

/// Global error is not bounded by the local tolerance, but for a well-behaved non-stiff
/// problem a tolerance-proportional code stays within a small multiple of it. We require the
/// worst error over all output times to be within this many tolerance units (measured values
/// are recorded in docs/results.md; they are between about 0.1 and 12).
const TOLERANCE_UNITS: f64 = 25.0;

/// A field on `[f64; N]` with a scalar parameter.
type ArrayField<const N: usize> = dyn Fn(f64, &[f64; N], &f64) -> [f64; N];

fn run_tolerances<const N: usize>(
    name: &str,
    field: &ArrayField<N>,
    y0: [f64; N],
    arg: f64,
    t1: f64,
    ts: &[f64],
    refs: &[[f64; N]],
) {
    let mut previous: Option<f64> = None;
    for tol in [1e-4, 1e-6, 1e-8, 1e-10] {
        let opts = AdaptiveOptions::with_tolerances(tol, tol);
        let sol = solve_adaptive(field, &DOPRI5, 0.0, t1, &y0, &arg, ts, &opts).unwrap();
        let units = tolerance_units(&sol.ys, refs, tol, tol);
        let abs_err = sol
            .ys
            .iter()
            .zip(refs)
            .map(|(y, r)| max_diff(y, r))
            .fold(0.0, f64::max);
        let Stats {
            steps,
            rejected_steps,
            function_evaluations,
        } = sol.stats;
        eprintln!(
            "{name} tol {tol:.0e}: max error {abs_err:.2e} = {units:.2} tolerance units; {steps} steps, {rejected_steps} rejected, {function_evaluations} evaluations"
        );
        assert!(
            units <= TOLERANCE_UNITS,
            "{name} tol {tol}: {units} tolerance units"
        );
        // Tolerance proportionality: 100x tighter tolerance, at least 10x smaller error.
        if let Some(prev) = previous {
            assert!(
                abs_err < prev / 10.0,
                "{name} tol {tol}: error {abs_err} vs {prev}"
            );
        }
        previous = Some(abs_err);
        assert_eq!(
            function_evaluations,
            2 + 6 * (steps + rejected_steps),
            "FSAL: f(t0), the starting-step estimate, then 6 per attempted step"
        );
    }
}

#[test]
fn van_der_pol_meets_tolerance() {
    let mu = 2.0;
    let t1 = 12.0;
    let ts: Vec<f64> = (1..=24).map(|i| 0.5 * i as f64).collect();
    let y0 = [2.0, 0.0];
    // Reference: RK4 with h = 1e-4 (error ~ 1e-14 here), independent of the adaptive code path.
    let reference = solve_fixed_saveat(&van_der_pol, &RK4, 0.0, t1, &y0, &mu, &ts, 5_000).unwrap();
    // Self-consistency of the reference: halving the step changes it by < 1e-11.
    let coarse = solve_fixed_saveat(&van_der_pol, &RK4, 0.0, t1, &y0, &mu, &ts, 2_500).unwrap();
    let drift = reference
        .ys
        .iter()
        .zip(&coarse.ys)
        .map(|(a, b)| max_diff(a, b))
        .fold(0.0, f64::max);
    assert!(drift < 1e-11, "reference not converged: {drift}");
    run_tolerances(
        "van der pol (mu = 2)",
        &van_der_pol,
        y0,
        mu,
        t1,
        &ts,
        &reference.ys,
    );
}

/// Kepler orbits amplify errors: an energy error changes the period, so the phase error grows
/// with every orbit and the global error after a few orbits is many tolerance units (measured:
/// 5.9e-1 at 1e-4, 1.2e-7 at 1e-10 over 3 orbits at e = 0.6). So the tolerance is checked where
/// it applies, on the error the solver commits over short spans: 30 spans of one orbit, each
/// integrated from the exact state, periapsis passage (the fastest part) included. The global
/// error over 3 orbits is checked for tolerance proportionality.
#[test]
fn two_body_meets_tolerance() {
    let e = 0.6;
    let period = 2.0 * std::f64::consts::PI;
    let spans = 30;
    let field = |t: f64, s: &[f64; 4], _: &()| two_body(t, s, &());
    let mut previous: Option<f64> = None;
    for tol in [1e-4, 1e-6, 1e-8, 1e-10] {
        let opts = AdaptiveOptions::with_tolerances(tol, tol);
        let mut worst = 0.0f64;
        let mut stats = Stats::default();
        for i in 0..spans {
            let (ta, tb) = (
                period * i as f64 / spans as f64,
                period * (i + 1) as f64 / spans as f64,
            );
            let sol = solve_adaptive(
                &field,
                &DOPRI5,
                ta,
                tb,
                &kepler_exact(ta, e),
                &(),
                &[],
                &opts,
            )
            .unwrap();
            worst = worst.max(tolerance_units(&[sol.y1], &[kepler_exact(tb, e)], tol, tol));
            stats.steps += sol.stats.steps;
            stats.rejected_steps += sol.stats.rejected_steps;
        }
        eprintln!(
            "two-body (e = {e}) spans of 1/{spans} orbit, tol {tol:.0e}: worst {worst:.2} tolerance units; {} steps, {} rejected",
            stats.steps, stats.rejected_steps
        );
        // Measured: 1.10, 0.85, 0.66, 0.52 tolerance units.
        assert!(worst <= 2.0, "two-body tol {tol}: {worst} tolerance units");

        let t1 = 3.0 * period;
        let sol = solve_adaptive(
            &field,
            &DOPRI5,
            0.0,
            t1,
            &kepler_initial(e),
            &(),
            &[],
            &opts,
        )
        .unwrap();
        let global = max_diff(&sol.y1, &kepler_exact(t1, e));
        eprintln!(
            "two-body (e = {e}) 3 orbits, tol {tol:.0e}: global error {global:.2e}; {:?}",
            sol.stats
        );
        // Measured ratios per 100x tolerance: 221, 2944, 7.5 (the last: the 3-orbit phase
        // amplification with ~600 steps starts to show rounding and error accumulation).
        if let Some(prev) = previous {
            assert!(
                global < prev / 5.0,
                "two-body tol {tol}: error {global} vs {prev}"
            );
        }
        previous = Some(global);
    }
}

/// Landing on output times (no dense output) gives the same accuracy, and the extra steps.
#[test]
fn step_to_output_times_without_dense_output() {
    let e = 0.6;
    let t1 = 2.0 * std::f64::consts::PI;
    let ts: Vec<f64> = (1..=10).map(|i| t1 * i as f64 / 10.0).collect();
    let refs: Vec<[f64; 4]> = ts.iter().map(|&t| kepler_exact(t, e)).collect();
    let field = |t: f64, s: &[f64; 4], _: &()| two_body(t, s, &());
    let tol = 1e-8;
    // One orbit amplifies the local errors (see `two_body_meets_tolerance`): compare the two
    // output modes with each other and with the exact orbit at a global bound.
    let dense = AdaptiveOptions::with_tolerances(tol, tol);
    let step_to = AdaptiveOptions {
        dense_output: false,
        ..dense
    };
    let a = solve_adaptive(
        &field,
        &DOPRI5,
        0.0,
        t1,
        &kepler_initial(e),
        &(),
        &ts,
        &dense,
    )
    .unwrap();
    let b = solve_adaptive(
        &field,
        &DOPRI5,
        0.0,
        t1,
        &kepler_initial(e),
        &(),
        &ts,
        &step_to,
    )
    .unwrap();
    let (ua, ub) = (
        tolerance_units(&a.ys, &refs, tol, tol),
        tolerance_units(&b.ys, &refs, tol, tol),
    );
    eprintln!("one orbit e = 0.6 at tol 1e-8: dense {ua:.1}, step-to {ub:.1} tolerance units");
    assert!(ua <= 1000.0 && ub <= 1000.0, "{ua} {ub}");
    assert!(b.stats.steps >= a.stats.steps);
    // The last output time is t1 in both: exactly the final state.
    assert_eq!(a.ys.last(), Some(&a.y1));
    assert_eq!(b.ys.last(), Some(&b.y1));
}

/// Vec<f64> and [f64; N] states take bit-identical paths.
#[test]
fn vec_and_array_states_agree_bitwise() {
    let opts = AdaptiveOptions::with_tolerances(1e-7, 1e-9);
    let a = solve_adaptive(
        &van_der_pol,
        &DOPRI5,
        0.0,
        5.0,
        &[2.0, 0.0],
        &1.0,
        &[2.5],
        &opts,
    )
    .unwrap();
    let vf = |t: f64, y: &Vec<f64>, mu: &f64| van_der_pol(t, &[y[0], y[1]], mu).to_vec();
    let b = solve_adaptive(&vf, &DOPRI5, 0.0, 5.0, &vec![2.0, 0.0], &1.0, &[2.5], &opts).unwrap();
    assert_eq!(a.y1.to_vec(), b.y1);
    assert_eq!(a.ys[0].to_vec(), b.ys[0]);
    assert_eq!(a.stats, b.stats);
}
