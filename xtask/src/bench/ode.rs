//! Workloads of dynode-ode on a small f64 system (a damped, driven pendulum, 2 states): one
//! "step" is one solver step. `ode_rk4_f64`: fixed-step RK4 through a kept stepper with `[f64; 2]`
//! states (no allocation); `ode_dopri5_f64`: adaptive Dopri5 (rtol 1e-8, atol 1e-10) over 10 s.

use std::hint::black_box;

use dynode_ode::{AdaptiveOptions, DOPRI5, ExplicitRk, RK4};

use super::{Measurement, Workload, steps_per_second};

pub fn workloads() -> Vec<Workload> {
    vec![
        Workload {
            name: "ode_rk4_f64",
            run: rk4,
        },
        Workload {
            name: "ode_dopri5_f64",
            run: dopri5,
        },
    ]
}

fn pendulum(_t: f64, y: &[f64; 2], u: &f64) -> [f64; 2] {
    [y[1], -9.81 * y[0].sin() - 0.1 * y[1] + u]
}

/// Solver steps in one call of the RK4 workload.
const RK4_STEPS: usize = 1000;

fn rk4(secs: f64) -> Measurement {
    let mut rk = ExplicitRk::new(&RK4);
    let mut y = [1.0, 0.0];
    let calls = steps_per_second(secs, || {
        y = [1.0, 0.0];
        rk.integrate_fixed(&pendulum, 0.0, 10.0, RK4_STEPS, &mut y, &0.5)
            .expect("pendulum is well posed");
        black_box(&y);
    });
    Measurement {
        steps_per_s: calls * RK4_STEPS as f64,
        details: vec![format!(
            "{:.3e} field evaluations/s; one call = {RK4_STEPS} steps of 0.01 s",
            calls * RK4_STEPS as f64 * 4.0
        )],
    }
}

fn dopri5(secs: f64) -> Measurement {
    let mut rk = ExplicitRk::new(&DOPRI5);
    let opts = AdaptiveOptions::with_tolerances(1e-8, 1e-10);
    let mut stats = dynode_ode::Stats::default();
    let calls = steps_per_second(secs, || {
        let mut y = [1.0, 0.0];
        let (_, s) = rk
            .solve_adaptive(&pendulum, 0.0, 10.0, &mut y, &0.5, &[], &opts)
            .expect("pendulum is well posed");
        stats = s;
        black_box(&y);
    });
    let attempted = stats.attempted_steps() as f64;
    Measurement {
        steps_per_s: calls * attempted,
        details: vec![format!(
            "{:.0} solves/s; one solve = {} accepted + {} rejected steps, {} field evaluations",
            calls, stats.steps, stats.rejected_steps, stats.function_evaluations
        )],
    }
}
