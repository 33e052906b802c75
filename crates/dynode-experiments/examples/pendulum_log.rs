//! Writes the worked example's data set (docs/guide.md, "Your own system"): a torque-driven
//! pendulum `θ'' = -9.81 sin θ - 0.5 θ' + u` logged the way a real data logger logs it: at
//! jittery times (steps uniform in 20-80 ms), with measurement noise (σ = 0.01 on θ and θ'),
//! and with dropouts (about one 0.5 s gap per episode, which `dynode fit` turns into a new
//! episode). The action in a row is the torque applied from that row until the next.
//!
//! `cargo run -p dynode-experiments --example pendulum_log -- docs/data/pendulum.csv`
//! regenerates the shipped file bit for bit (seeded).

use std::fmt::Write as _;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// `(θ, θ')' = (θ', -9.81 sin θ - 0.5 θ' + u)`.
fn field(s: [f64; 2], u: f64) -> [f64; 2] {
    [s[1], -9.81 * s[0].sin() - 0.5 * s[1] + u]
}

/// The flow over `dt` with `u` held: RK4 in steps of at most 1 ms.
fn flow(mut y: [f64; 2], u: f64, dt: f64) -> [f64; 2] {
    let n = (dt / 1e-3).ceil() as usize;
    let h = dt / n as f64;
    let at = |y: [f64; 2], k: [f64; 2], c: f64| [y[0] + c * k[0], y[1] + c * k[1]];
    for _ in 0..n {
        let k1 = field(y, u);
        let k2 = field(at(y, k1, h / 2.0), u);
        let k3 = field(at(y, k2, h / 2.0), u);
        let k4 = field(at(y, k3, h), u);
        for j in 0..2 {
            y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }
    y
}

fn main() -> anyhow::Result<()> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "pendulum.csv".into());
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let noise = Normal::new(0.0, 0.01)?;
    let mut csv = String::from("episode,t,theta,omega,torque\n");
    for episode in 0..10 {
        let mut s = [rng.random_range(-2.5..2.5), rng.random_range(-1.0..1.0)];
        let mut t = 0.0;
        for _ in 0..150 {
            let u: f64 = rng.random_range(-3.0..3.0);
            let (theta, omega) = (s[0] + noise.sample(&mut rng), s[1] + noise.sample(&mut rng));
            writeln!(csv, "{episode},{t:.4},{theta:.5},{omega:.5},{u:.4}")?;
            // A jittery step, now and then a dropout of half a second.
            let mut dt = rng.random_range(0.02..0.08);
            if rng.random_bool(1.0 / 150.0) {
                dt += 0.5;
            }
            // The logged time has the logger's 0.1 ms resolution: integrate exactly that long.
            let next_t = ((t + dt) * 1e4_f64).round() / 1e4;
            s = flow(s, u, next_t - t);
            t = next_t;
        }
    }
    std::fs::write(&out, csv)?;
    println!("wrote {out}");
    Ok(())
}
