//! Bad input and failing solves return errors (never panic), each carrying the statistics so far.

use dynode_ode::{
    AdaptiveOptions, DOPRI5, ExplicitRk, OdeError, RK4, solve_adaptive, solve_fixed,
    solve_fixed_saveat,
};

fn decay(_t: f64, y: &[f64; 1], _: &()) -> [f64; 1] {
    [-y[0]]
}

#[test]
fn bad_arguments() {
    let y0 = [1.0];
    let opts = AdaptiveOptions::default();
    assert!(matches!(
        solve_fixed(&decay, &RK4, 1.0, 0.0, &y0, &(), 4),
        Err(OdeError::InvalidInterval { .. })
    ));
    assert!(matches!(
        solve_fixed(&decay, &RK4, 0.0, f64::NAN, &y0, &(), 4),
        Err(OdeError::InvalidInterval { .. })
    ));
    assert!(matches!(
        solve_fixed(&decay, &RK4, 0.0, 1.0, &y0, &(), 0),
        Err(OdeError::InvalidOptions { .. })
    ));
    for bad in [&[0.5, 0.2][..], &[1.5], &[-0.1], &[f64::NAN]] {
        assert!(matches!(
            solve_adaptive(&decay, &DOPRI5, 0.0, 1.0, &y0, &(), bad, &opts),
            Err(OdeError::InvalidOutputTimes { .. })
        ));
        assert!(matches!(
            solve_fixed_saveat(&decay, &RK4, 0.0, 1.0, &y0, &(), bad, 2),
            Err(OdeError::InvalidOutputTimes { .. })
        ));
    }
    assert!(matches!(
        solve_adaptive(&decay, &RK4, 0.0, 1.0, &y0, &(), &[], &opts),
        Err(OdeError::NoErrorEstimate { .. })
    ));
    let neg_tol = AdaptiveOptions::with_tolerances(-1.0, 1e-6);
    assert!(matches!(
        solve_adaptive(&decay, &DOPRI5, 0.0, 1.0, &y0, &(), &[], &neg_tol),
        Err(OdeError::InvalidOptions { .. })
    ));
    // t0 == t1 is fine: nothing to do.
    let sol = solve_adaptive(&decay, &DOPRI5, 1.0, 1.0, &y0, &(), &[1.0], &opts).unwrap();
    assert_eq!((sol.y1, sol.ys, sol.stats.steps), (y0, vec![y0], 0));
}

#[test]
fn non_finite_state_reports_time_and_stats() {
    // Finite until t = 0.5, then NaN.
    let f = |t: f64, _y: &[f64; 1], _: &()| [if t >= 0.5 { f64::NAN } else { 1.0 }];
    match solve_fixed(&f, &RK4, 0.0, 1.0, &[0.0], &(), 10) {
        Err(OdeError::NonFiniteState { t, stats }) => {
            // The step from 0.4 to 0.5 evaluates at 0.5 (its last stage): the state at 0.5.
            assert!((t - 0.5).abs() < 1e-12, "t = {t}");
            assert_eq!(stats.steps, 5);
            assert_eq!(stats.function_evaluations, 20);
        }
        other => panic!("{other:?}"),
    }
    match solve_adaptive(
        &f,
        &DOPRI5,
        0.0,
        1.0,
        &[0.0],
        &(),
        &[],
        &AdaptiveOptions::default(),
    ) {
        Err(OdeError::NonFiniteState { t, stats }) => {
            assert!((0.5..0.51).contains(&t), "t = {t}");
            assert!(stats.steps > 0 && stats.rejected_steps > 0, "{stats:?}");
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        solve_fixed(&decay, &RK4, 0.0, 1.0, &[f64::INFINITY], &(), 2),
        Err(OdeError::NonFiniteState { t: 0.0, .. })
    ));
    // A field that is NaN at the initial state: no step size helps, so the adaptive solve
    // fails at t0 after one step's evaluations (it shrank ~455 times down to t = 5e-324).
    let nan = |_t: f64, _y: &[f64; 1], _: &()| [f64::NAN];
    match solve_adaptive(
        &nan,
        &DOPRI5,
        0.0,
        1.0,
        &[0.0],
        &(),
        &[],
        &AdaptiveOptions::default(),
    ) {
        Err(OdeError::NonFiniteState { t, stats }) => {
            assert_eq!(t, 0.0);
            assert!(stats.function_evaluations <= 10, "{stats:?}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn finite_time_blow_up_underflows_the_step() {
    // y' = y², y(0) = 1: y = 1 / (1 - t) blows up at t = 1.
    let f = |_t: f64, y: &f64, _: &()| y * y;
    let opts = AdaptiveOptions {
        dt_min: 1e-10,
        ..AdaptiveOptions::with_tolerances(1e-8, 1e-8)
    };
    match solve_adaptive(&f, &DOPRI5, 0.0, 2.0, &1.0, &(), &[], &opts) {
        Err(OdeError::StepSizeUnderflow { t, dt, stats }) => {
            assert!(t > 0.999 && t < 1.0, "t = {t}");
            assert!(dt < 1e-10);
            assert!(stats.steps > 10);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn max_steps_exceeded() {
    let opts = AdaptiveOptions {
        max_steps: 10,
        ..AdaptiveOptions::with_tolerances(1e-12, 1e-12)
    };
    match solve_adaptive(&decay, &DOPRI5, 0.0, 100.0, &[1.0], &(), &[], &opts) {
        Err(OdeError::MaxStepsExceeded {
            t,
            max_steps,
            stats,
        }) => {
            assert_eq!(max_steps, 10);
            assert_eq!(stats.attempted_steps(), 10);
            assert!(t > 0.0 && t < 100.0);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn shape_mismatch_is_an_error() {
    let f = |_t: f64, y: &Vec<f64>, _: &()| vec![0.0; y.len() + 1];
    let mut rk = ExplicitRk::new(&RK4);
    let mut y = vec![1.0, 2.0];
    assert!(matches!(
        rk.integrate_fixed(&f, 0.0, 1.0, 3, &mut y, &()),
        Err(OdeError::ShapeMismatch {
            expected: (1, 2),
            got: (1, 3),
            ..
        })
    ));
}

#[test]
fn zero_atol_on_an_exactly_zero_component_says_so() {
    // The second component is 0 and stays 0: with atol = 0 its error scale is 0.
    let f = |_t: f64, y: &[f64; 2], _: &()| [-y[0], 0.0];
    let rel = AdaptiveOptions::with_tolerances(1e-6, 0.0);
    match solve_adaptive(&f, &DOPRI5, 0.0, 1.0, &[1.0, 0.0], &(), &[], &rel) {
        Err(e @ OdeError::ZeroErrorScale { t, stats }) => {
            assert_eq!(t, 0.0);
            assert_eq!((stats.steps, stats.rejected_steps), (0, 1), "{stats:?}");
            assert!(e.to_string().contains("use atol > 0"), "{e}");
        }
        other => panic!("{other:?}"),
    }
    // Fine with atol > 0.
    let mixed = AdaptiveOptions::with_tolerances(1e-6, 1e-9);
    assert!(solve_adaptive(&f, &DOPRI5, 0.0, 1.0, &[1.0, 0.0], &(), &[], &mixed).is_ok());
    // A vector state too.
    let v = |_t: f64, y: &Vec<f64>, _: &()| vec![-y[0], 0.0];
    assert!(matches!(
        solve_adaptive(&v, &DOPRI5, 0.0, 1.0, &vec![1.0, 0.0], &(), &[], &rel),
        Err(OdeError::ZeroErrorScale { .. })
    ));
}

#[test]
fn zero_atol_with_a_component_leaving_zero_gets_a_first_step() {
    // y2 starts at exactly 0 with slope 1: relative to atol + rtol |y2| = 0 the field is
    // infinite, which made the starting-step estimate 0 (a solve that could not advance).
    let g = |_t: f64, y: &[f64; 2], _: &()| [-y[0], 1.0];
    let rel = AdaptiveOptions::with_tolerances(1e-8, 0.0);
    let sol = solve_adaptive(&g, &DOPRI5, 0.0, 1.0, &[1.0, 0.0], &(), &[], &rel).unwrap();
    assert!((sol.y1[0] - (-1.0f64).exp()).abs() < 1e-7, "{:?}", sol.y1);
    assert!((sol.y1[1] - 1.0).abs() < 1e-12, "{:?}", sol.y1);
}
