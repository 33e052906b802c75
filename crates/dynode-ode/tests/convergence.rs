//! Convergence orders: the log-log slope of the global error against the step size, on problems
//! with exact solutions, must be within ±0.3 of each method's order. Also the order of Dopri5's
//! dense output and the exactness of the Kepler reference used elsewhere.

mod common;

use common::*;
use dynode_ode::{
    AdaptiveOptions, ButcherTableau, DOPRI5, EULER, MIDPOINT, Method, PidController, RK4,
    solve_adaptive, solve_fixed,
};

/// Step counts `n0 · 2^i`, one list per method: each range is in the method's asymptotic regime
/// for the problem (every successive error ratio near 2^order) with errors far above rounding.
///
/// Dopri5 needs smaller steps than its order suggests: its fifth-order error coefficients were
/// minimised by design, so sixth-order terms dominate at moderate steps and the observed slope
/// approaches 5 from above (e.g. 5.6, 5.3, 5.2 for successive halvings on the oscillator at
/// h = 0.75 → 0.1).
fn counts(n0: usize, k: usize) -> Vec<usize> {
    (0..k).map(|i| n0 << i).collect()
}

fn check_slope(name: &str, m: Method, hs: &[f64], errs: &[f64]) -> f64 {
    let slope = loglog_slope(hs, errs);
    let order = m.tableau().order() as f64;
    eprintln!(
        "slope {name} {m:?}: {slope:.3} (order {order}); errors {}",
        fmt_errs(errs)
    );
    assert!(
        (slope - order).abs() <= 0.3,
        "{name} {m:?}: slope {slope:.3}, order {order}, errors {errs:?}"
    );
    assert!(
        errs.iter().all(|&e| e > 1e-13),
        "{name} {m:?}: errors hit rounding: {errs:?}"
    );
    slope
}

/// Fits the slope for method `m` on the step counts `ns` over `[0, t1]`, `err(n)` the global
/// error with `n` steps.
fn slope_of(name: &str, m: Method, t1: f64, ns: &[usize], err: impl Fn(usize) -> f64) -> f64 {
    let hs: Vec<f64> = ns.iter().map(|&n| t1 / n as f64).collect();
    let errs: Vec<f64> = ns.iter().map(|&n| err(n)).collect();
    check_slope(name, m, &hs, &errs)
}

#[test]
fn linear_system_matrix_exponential() {
    let y0 = vec![1.0, -0.5, 0.25];
    let t1 = 2.0;
    let exact = linear_exact(t1, &y0);
    for (m, ns) in [
        (Method::Euler, counts(64, 5)),
        (Method::Midpoint, counts(32, 5)),
        (Method::Rk4, counts(8, 5)),
        (Method::Dopri5, counts(16, 4)),
    ] {
        slope_of("linear", m, t1, &ns, |n| {
            let sol = solve_fixed(&linear_field, m.tableau(), 0.0, t1, &y0, &(), n).unwrap();
            max_diff(&sol.y1, &exact)
        });
    }
}

#[test]
fn harmonic_oscillator() {
    let t1 = 3.0;
    let exact = oscillator_exact(t1);
    for (m, ns) in [
        (Method::Euler, counts(64, 5)),
        (Method::Midpoint, counts(32, 5)),
        (Method::Rk4, counts(16, 5)),
        (Method::Dopri5, counts(32, 4)),
    ] {
        slope_of("oscillator", m, t1, &ns, |n| {
            let sol = solve_fixed(&oscillator, m.tableau(), 0.0, t1, &[1.0, 0.0], &(), n).unwrap();
            max_diff(&sol.y1, &exact)
        });
    }
}

/// Nonlinear and non-autonomous (exercises the nodes `c`). Dopri5 is left out here: on this
/// problem its error reaches rounding (1e-14) before the slope settles below 5.3 (measured:
/// 5.6, 5.3, 5.2 for the last halvings); it is checked on the nonlinear Kepler problem below.
#[test]
fn nonlinear_nonautonomous() {
    let t1 = 4.0;
    let exact = tcube_exact(t1);
    for (m, ns) in [
        (Method::Euler, counts(64, 5)),
        (Method::Midpoint, counts(32, 5)),
        (Method::Rk4, counts(16, 5)),
    ] {
        slope_of("t*y^3", m, t1, &ns, |n| {
            let sol = solve_fixed(&tcube, m.tableau(), 0.0, t1, &1.0, &(), n).unwrap();
            (sol.y1 - exact).abs()
        });
    }
}

/// The nonlinear two-body problem over one orbit (eccentricity 0.3), against Kepler's equation.
/// Euler is left out: its error stays O(1) until thousands of steps per orbit.
#[test]
fn nonlinear_kepler_orbit() {
    let e = 0.3;
    let t1 = 2.0 * std::f64::consts::PI;
    let exact = kepler_exact(t1, e);
    for (m, ns) in [
        (Method::Midpoint, counts(256, 4)),
        (Method::Rk4, counts(128, 4)),
        (Method::Dopri5, counts(128, 4)),
    ] {
        slope_of("kepler", m, t1, &ns, |n| {
            let sol =
                solve_fixed(&two_body, m.tableau(), 0.0, t1, &kepler_initial(e), &(), n).unwrap();
            max_diff(&sol.y1, &exact)
        });
    }
}

/// A user tableau (Heun) runs through the same stepper with its order.
#[test]
fn user_tableau_heun_is_second_order() {
    let heun = ButcherTableau::new(
        "heun",
        vec![0.0, 1.0],
        vec![vec![], vec![1.0]],
        vec![0.5, 0.5],
        2,
    )
    .unwrap();
    let t1 = 3.0;
    let exact = oscillator_exact(t1);
    let ns = [32usize, 64, 128, 256, 512];
    let hs: Vec<f64> = ns.iter().map(|&n| t1 / n as f64).collect();
    let errs: Vec<f64> = ns
        .iter()
        .map(|&n| {
            max_diff(
                &solve_fixed(&oscillator, &heun, 0.0, t1, &[1.0, 0.0], &(), n)
                    .unwrap()
                    .y1,
                &exact,
            )
        })
        .collect();
    let slope = loglog_slope(&hs, &errs);
    assert!((slope - 2.0).abs() <= 0.3, "heun slope {slope}");
}

/// Dopri5's continuous extension has order 4: its error inside the first step of size h (a
/// local error) scales as h^5.
#[test]
fn dopri5_dense_output_local_order() {
    // From periapsis of an e = 0.5 Kepler orbit (large derivatives: errors well above rounding).
    let hs = [0.1, 0.05, 0.025, 0.0125];
    // Huge tolerance: the single step of size dt0 is accepted whatever its error.
    let opts = AdaptiveOptions {
        rtol: 1e6,
        atol: 1e6,
        controller: PidController::integral(),
        ..AdaptiveOptions::default()
    };
    for (theta, expected) in [(0.3, 5.0), (0.5, 5.0)] {
        let errs: Vec<f64> = hs
            .iter()
            .map(|&h| {
                let o = AdaptiveOptions {
                    dt0: Some(h),
                    ..opts
                };
                let y0 = kepler_initial(0.5);
                let sol =
                    solve_adaptive(&two_body, &DOPRI5, 0.0, h, &y0, &(), &[theta * h], &o).unwrap();
                assert_eq!(sol.stats.steps, 1);
                max_diff(&sol.ys[0], &kepler_exact(theta * h, 0.5))
            })
            .collect();
        let slope = loglog_slope(&hs, &errs);
        eprintln!(
            "slope dopri5 dense output at theta = {theta} (local): {slope:.3} (expected {expected}); errors {}",
            fmt_errs(&errs)
        );
        assert!(
            (slope - expected).abs() <= 0.3,
            "theta {theta}: slope {slope}, errors {errs:?}"
        );
    }
}

/// The slopes also hold through the generic stepper for every built-in (sanity of EULER etc.
/// being the statics the enum names).
#[test]
fn method_enum_names_the_statics() {
    assert_eq!(Method::Euler.tableau(), &EULER);
    assert_eq!(Method::Midpoint.tableau(), &MIDPOINT);
    assert_eq!(Method::Rk4.tableau(), &RK4);
    assert_eq!(Method::Dopri5.tableau(), &DOPRI5);
}

/// The Kepler reference satisfies the equations of motion (checked against the field by a
/// centred difference) and conserves energy: it is a valid reference for `adaptive.rs`.
#[test]
fn kepler_reference_is_exact() {
    let e = 0.5;
    let energy = |s: [f64; 4]| 0.5 * (s[2] * s[2] + s[3] * s[3]) - 1.0 / (s[0].hypot(s[1]));
    let e0 = energy(kepler_initial(e));
    for i in 0..50 {
        let t = 0.37 * i as f64;
        let s = kepler_exact(t, e);
        assert!((energy(s) - e0).abs() < 1e-13);
        let d = 1e-5;
        let (a, b) = (kepler_exact(t + d, e), kepler_exact(t - d, e));
        let f = two_body(t, &s, &());
        for j in 0..4 {
            let fd = (a[j] - b[j]) / (2.0 * d);
            assert!((fd - f[j]).abs() < 1e-8, "t {t} comp {j}: {fd} vs {}", f[j]);
        }
    }
}
