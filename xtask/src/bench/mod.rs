//! `cargo xtask bench`: the one benchmark entry point of the workspace.
//!
//! Prints one line per workload, `<name> <steps_per_s>`, in the format (and with the names) of
//! `shared/bench/torch_reference.py`, so the two outputs compare line by line. Extra detail
//! (FLOPs per step, roofline fraction against faer's rate on the same products, fraction of the
//! core's FMA peak, and the machine: CPU model, SIMD level, peak measured in the same run)
//! follows, each line starting with `#`.
//! Each crate's workloads live in the module named after it.

mod autodiff;
mod dynamics;
mod envs;
mod mujoco;
mod ode;
mod peak;
mod rl;

use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Args;

/// Arguments of `cargo xtask bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// Workloads to run (exact names or prefixes); all when empty.
    names: Vec<String>,
    /// List the workloads and exit.
    #[arg(long)]
    list: bool,
    /// Seconds of timed steps per workload (after a warm-up), as in the reference scripts.
    #[arg(long, default_value_t = 4.0)]
    secs: f64,
    /// Threads for the large matrix products of the training workloads
    /// (`Tape::set_matmul_threads`); 1 is the single-core figure.
    #[arg(long, default_value_t = 1)]
    threads: usize,
}

static THREADS: AtomicUsize = AtomicUsize::new(1);

/// The `--threads` of this run: workloads pass it to their tapes and to the roofline products.
pub fn threads() -> usize {
    THREADS.load(Ordering::Relaxed)
}

/// One benchmark workload.
pub struct Workload {
    /// The name printed, shared with the reference scripts.
    pub name: &'static str,
    /// Runs the workload for about `secs` seconds.
    pub run: fn(secs: f64) -> Measurement,
}

/// What a workload measured.
pub struct Measurement {
    /// Steps (or updates, or env steps) per second.
    pub steps_per_s: f64,
    /// Extra lines printed after the summary (FLOPs, roofline, ...).
    pub details: Vec<String>,
}

/// All workloads, in the order they are printed.
fn workloads() -> Vec<Workload> {
    let mut all = Vec::new();
    all.extend(autodiff::workloads());
    all.extend(dynamics::workloads());
    all.extend(envs::workloads());
    all.extend(mujoco::workloads());
    all.extend(ode::workloads());
    all.extend(rl::workloads());
    all
}

pub fn run(args: BenchArgs) -> Result<()> {
    if cfg!(debug_assertions) && !args.list {
        // Benchmarks only mean something in release: run this same command in release mode.
        let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
        cmd.args([
            "run",
            "--quiet",
            "--release",
            "--package",
            "xtask",
            "--",
            "bench",
        ]);
        cmd.arg("--secs").arg(args.secs.to_string());
        cmd.arg("--threads").arg(args.threads.to_string());
        cmd.args(&args.names);
        let status = cmd.status()?;
        if !status.success() {
            bail!("release benchmark run failed: {status}");
        }
        return Ok(());
    }
    if args.threads == 0 {
        bail!("--threads must be at least 1");
    }
    THREADS.store(args.threads, Ordering::Relaxed);
    let all = workloads();
    if args.list {
        for w in &all {
            println!("{}", w.name);
        }
        return Ok(());
    }
    let selected: Vec<&Workload> = all
        .iter()
        .filter(|w| args.names.is_empty() || args.names.iter().any(|n| w.name.starts_with(n)))
        .collect();
    if selected.is_empty() {
        bail!(
            "no workload matches {:?}; `cargo xtask bench --list` lists them",
            args.names
        );
    }
    // Measured before the workloads: their details report the fraction of it they reach.
    let machine = peak::machine();
    let mut details = Vec::new();
    for w in selected {
        let m = (w.run)(args.secs);
        println!("{} {:.1}", w.name, m.steps_per_s);
        details.extend(m.details.into_iter().map(|d| format!("# {}: {d}", w.name)));
    }
    if args.threads > 1 {
        // The plan the workloads ran with (measured on this machine when first asked for).
        let plan = dynode_autodiff::ParallelPlan::for_threads(args.threads);
        println!("# {}", plan.summary());
    }
    for d in details {
        println!("{d}");
    }
    let peak = machine
        .peak_gflops
        .map_or("not measured (no vector FMA)".into(), |p| {
            format!("{p:.1} GFLOP/s per core (measured in this run)")
        });
    println!(
        "# machine: {}; SIMD {}; f32 FMA peak {peak}",
        machine.cpu, machine.simd
    );
    Ok(())
}

/// The core's measured f32 FMA peak, GFLOP/s (see [`peak`]).
pub fn fma_peak_gflops() -> Option<f64> {
    peak::machine().peak_gflops
}

/// Calls `step` 5 times to warm up, then as often as fits in `secs`; returns calls per second.
/// Same protocol as `bench()` in the reference scripts.
pub fn steps_per_second(secs: f64, mut step: impl FnMut()) -> f64 {
    for _ in 0..5 {
        step();
    }
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed().as_secs_f64() < secs {
        step();
        n += 1;
    }
    n as f64 / start.elapsed().as_secs_f64()
}
