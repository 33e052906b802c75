//! The Figure 8 full profile's cost per env step, measured as docs/results.md does: one
//! cartpole-swingup run per algorithm with the profile's settings (`configs/fig8.ron`: the
//! defaults) except value expansion from step 1000, timed over steps 0-1000 (random steps;
//! at 1000 the model's normaliser fit and 1000-step warm-up) and 1000-1500 (updates,
//! expansion, two 125-step model rounds).
//!
//! Prints wall and CPU seconds (user + system, from `/proc/self/stat`): CPU-hours are what a
//! cluster bills, and CPU time is not inflated by other processes sharing the cores.
//!
//!     cargo run --release -p dynode-rl --example cost [-- THREADS]

use std::time::Instant;

use dynode_rl::{Algorithm, NullSink, RlConfig, Trainer};

/// CPU seconds this process has used (0 where `/proc/self/stat` cannot be read).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = stat.rfind(')').map_or("", |i| &stat[i + 2..]);
    let f: Vec<f64> = rest
        .split_whitespace()
        .skip(11)
        .take(2)
        .filter_map(|v| v.parse().ok())
        .collect();
    f.iter().sum::<f64>() / 100.0 // utime + stime, in USER_HZ = 100 ticks
}

fn main() -> dynode_rl::Result<()> {
    let threads: usize = match std::env::args().nth(1) {
        None => 1,
        Some(s) => s
            .parse()
            .map_err(|_| dynode_rl::RlError::Input(format!("threads: `{s}` is not a count")))?,
    };
    println!(
        "algorithm | steps 0-1000 wall / CPU | steps 1000-1500 wall / CPU | per env step after \
         warm-up, CPU"
    );
    for name in ["sac", "mve-sac", "dynode-sac"] {
        let mut c = RlConfig::new(Algorithm::parse(name)?);
        c.total_steps = 1500;
        c.mve.start_step = 1000;
        c.eval.every = 0;
        c.matmul_threads = threads;
        let mut t = Trainer::new(c, dynode_envs::make("cartpole-swingup")?)?;
        let (start, cpu0) = (Instant::now(), cpu_seconds());
        t.run_until(1000, &mut NullSink)?;
        let (warm, cpu1) = (start.elapsed().as_secs_f64(), cpu_seconds());
        t.run_until(1500, &mut NullSink)?;
        let (run, cpu2) = (start.elapsed().as_secs_f64() - warm, cpu_seconds());
        println!(
            "{name} | {warm:.1} / {:.1} s | {run:.1} / {:.1} s | {:.4} s ({:.1} steps/s)",
            cpu1 - cpu0,
            cpu2 - cpu1,
            (cpu2 - cpu1) / 500.0,
            500.0 / (cpu2 - cpu1)
        );
    }
    Ok(())
}
