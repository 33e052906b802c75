//! A damped, driven pendulum integrated three ways: fixed-step RK4 control steps (as DyNODE
//! steps its model), adaptive Dopri5 with dense output, and an allocation-free stepper.
//!
//! Run with `cargo run -p dynode-ode --example pendulum`.

use dynode_ode::{AdaptiveOptions, DOPRI5, ExplicitRk, InPlace, RK4, solve_adaptive};

/// `θ'' = -(g/l) sin θ - b θ' + u`, state `[θ, θ']`, torque `u` held constant over a step.
fn pendulum(_t: f64, y: &[f64; 2], u: &f64) -> [f64; 2] {
    [y[1], -9.81 * y[0].sin() - 0.1 * y[1] + u]
}

fn main() -> Result<(), dynode_ode::OdeError> {
    // Control loop: 100 steps of 0.05 s, 4 RK4 sub-steps each, torque switching sign every 1 s.
    let mut rk = ExplicitRk::new(&RK4);
    let mut y = [1.0, 0.0];
    let dt = 0.05;
    for k in 0..100 {
        let u = if (k / 20) % 2 == 0 { 0.5 } else { -0.5 };
        let t = k as f64 * dt;
        rk.integrate_fixed(&pendulum, t, t + dt, 4, &mut y, &u)?;
        if (k + 1) % 20 == 0 {
            println!(
                "rk4     t = {:4.2}  theta = {:+.6}  omega = {:+.6}",
                t + dt,
                y[0],
                y[1]
            );
        }
    }

    // Adaptive Dopri5 with constant torque, sampled every second.
    let ts: Vec<f64> = (1..=5).map(f64::from).collect();
    let opts = AdaptiveOptions::with_tolerances(1e-9, 1e-12);
    let sol = solve_adaptive(&pendulum, &DOPRI5, 0.0, 5.0, &[1.0, 0.0], &0.5, &ts, &opts)?;
    for (t, y) in sol.ts.iter().zip(&sol.ys) {
        println!(
            "dopri5  t = {t:4.2}  theta = {:+.6}  omega = {:+.6}",
            y[0], y[1]
        );
    }
    println!("dopri5  {:?}", sol.stats);

    // The same field in place on Vec<f64>: no allocation per step.
    let field = InPlace(|t: f64, y: &[f64], u: &f64, dy: &mut [f64]| {
        let d = pendulum(t, &[y[0], y[1]], u);
        dy.copy_from_slice(&d);
    });
    let mut rk = ExplicitRk::new(&RK4);
    let mut y = vec![1.0, 0.0];
    let stats = rk.integrate_fixed(&field, 0.0, 5.0, 500, &mut y, &0.5)?;
    println!("in-place rk4 at t = 5: theta = {:+.6} ({:?})", y[0], stats);
    Ok(())
}
