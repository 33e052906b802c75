//! `cargo xtask`: the workspace's developer tasks.
//!
//! - `check-deps`: the crate dependency invariants of docs/architecture.md, from `cargo metadata`.
//! - `tidy`: every `.rs` file opens with a `//!` doc comment.
//! - `bench [NAME...]`: the benchmark workloads, one line `<name> <steps_per_s>` each, in the
//!   format of the PyTorch reference (`xtask/bench-peers/torch_reference.py`), then details.
//! - `test [ARGS...]`: the README's test command: installs what the MuJoCo tests need
//!   (`crates/dynode-mujoco/install-mujoco.sh`, idempotent), then
//!   `cargo test --workspace --features dynode-experiments/mujoco --no-fail-fast ARGS` (the
//!   experiments' MuJoCo tasks are tested too; one failing test binary does not hide the others),
//!   then `cargo test -p dynode-ode --no-fail-fast ARGS`: dynode-ode without its `autodiff`
//!   feature, which the workspace run always enables (feature unification: dynode-dynamics
//!   needs it).
//! - `check-rerun PATH...`: a released Rerun viewer (rerun-sdk from PyPI, in its own venv)
//!   verifies and reads every `.rrd` under PATH.
//! - `faults [--kills N] [--seed S]`: the fault-injection test of run directories
//!   (`crates/dynode-experiments/tests/processes.rs`) with N SIGKILLs per run kind instead of
//!   CI's 5: real `dynode train-model` / `train-agent` processes killed at random points and
//!   resumed must end byte-identical to uninterrupted runs.
//! - `slurm-test`: Figure 8 through a real single-node Slurm on localhost
//!   (`xtask/slurm/slurm-test.sh`; installs slurm-wlm and munge, or says SKIPPED loudly where
//!   it cannot): the tiny profile's report from `reproduce fig8 --slurm` must equal a local
//!   run's byte for byte, and a resubmission must rerun only a deleted run.
//! - `reproduce ARGS...`: `cargo run --release -p dynode-experiments --features mujoco --
//!   reproduce ARGS...` (e.g. `cargo xtask reproduce table1 --quick --out results/quick`).

mod bench;
mod check_deps;
mod check_rerun;
mod tidy;

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "cargo xtask",
    about = "Developer tasks for the dynode workspace"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fail when a crate depends on a workspace crate it must not (docs/architecture.md).
    CheckDeps,
    /// Fail when a `.rs` file does not start with a `//!` module doc.
    Tidy,
    /// Check that a released Rerun viewer (rerun-sdk from PyPI) reads our `.rrd` recordings.
    CheckRerun(check_rerun::CheckRerunArgs),
    /// Run benchmark workloads (all, or those named) in release mode.
    Bench(bench::BenchArgs),
    /// Install the MuJoCo wheels the tests need (idempotent), then `cargo test --workspace
    /// --features dynode-experiments/mujoco --no-fail-fast`, then dynode-ode's tests without
    /// features.
    Test {
        /// Extra arguments for `cargo test` (e.g. `--locked`, or `-- --nocapture`).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Kill real `dynode` runs N times at random points (SIGKILL), resume them, and check that
    /// they end byte-identical to uninterrupted runs (docs/reliability.md).
    Faults {
        /// Kills per run kind (model, agent).
        #[arg(long, default_value_t = 200)]
        kills: usize,
        /// Seed of the random kill delays.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Figure 8 through a real single-node Slurm on localhost (xtask/slurm/slurm-test.sh).
    SlurmTest,
    /// Reproduce a table or figure: `dynode reproduce ARGS...` built in release mode, with the
    /// MuJoCo tasks.
    Reproduce {
        /// Arguments of `dynode reproduce` (see `dynode reproduce --help`).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::CheckDeps => check_deps::run(&workspace_root()),
        Command::Tidy => tidy::run(&workspace_root()),
        Command::CheckRerun(args) => check_rerun::run(&workspace_root(), args),
        Command::Bench(args) => bench::run(args),
        Command::Test { args } => test(&args),
        Command::Faults { kills, seed } => faults(kills, seed),
        Command::Reproduce { args } => reproduce(&args),
        Command::SlurmTest => slurm_test(),
    }
}

/// Runs the fault-injection test with `kills` kills per run kind and kill delays from `seed`.
fn faults(kills: usize, seed: u64) -> Result<()> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = std::process::Command::new(cargo)
        .current_dir(workspace_root())
        .env("DYNODE_FAULT_KILLS", kills.to_string())
        .env("DYNODE_FAULT_SEED", seed.to_string())
        .args([
            "test",
            "-p",
            "dynode-experiments",
            "--test",
            "processes",
            "killed_runs_resume_to_identical_results",
            "--",
            "--nocapture",
        ])
        .status()?;
    anyhow::ensure!(
        status.success(),
        "the fault-injection test failed ({status})"
    );
    Ok(())
}

/// Installs MuJoCo for dynode-mujoco's tests, then runs every test of the workspace, with the
/// experiments' `mujoco` feature, then dynode-ode's tests without its default-off `autodiff`
/// feature (in the workspace run dynode-dynamics turns it on). Both runs happen; either failing
/// fails the command.
fn test(args: &[String]) -> Result<()> {
    let root = workspace_root();
    let status = std::process::Command::new("bash")
        .arg(root.join("crates/dynode-mujoco/install-mujoco.sh"))
        .current_dir(&root)
        .status()?;
    anyhow::ensure!(
        status.success(),
        "installing MuJoCo failed ({status}); see crates/dynode-mujoco/install-mujoco.sh"
    );
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let workspace = std::process::Command::new(&cargo)
        .current_dir(&root)
        .args([
            "test",
            "--workspace",
            "--features",
            "dynode-experiments/mujoco",
            "--no-fail-fast",
        ])
        .args(args)
        .status()?;
    let ode_alone = std::process::Command::new(&cargo)
        .current_dir(&root)
        .args(["test", "-p", "dynode-ode", "--no-fail-fast"])
        .args(args)
        .status()?;
    anyhow::ensure!(workspace.success(), "cargo test failed ({workspace})");
    anyhow::ensure!(
        ode_alone.success(),
        "cargo test -p dynode-ode (no features) failed ({ode_alone})"
    );
    Ok(())
}

/// Builds `dynode` (the profile and features the tests build) and runs
/// `xtask/slurm/slurm-test.sh` with it.
fn slurm_test() -> Result<()> {
    let root = workspace_root();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut build = std::process::Command::new(cargo);
    // Without the package variables `cargo run` set for this process: build scripts (ring's,
    // rerun's) rerun when they change, which would rebuild them here and again in the next
    // plain build.
    for (key, _) in std::env::vars_os() {
        let cargo_set = key.to_str().is_some_and(|k| {
            ["CARGO_PKG_", "CARGO_BIN_", "CARGO_MANIFEST_"]
                .iter()
                .any(|p| k.starts_with(p))
                || ["CARGO_CRATE_NAME", "CARGO_PRIMARY_PACKAGE"].contains(&k)
        });
        if cargo_set {
            build.env_remove(key);
        }
    }
    let build = build
        .current_dir(&root)
        .args([
            "build",
            "-p",
            "dynode-experiments",
            "--features",
            "mujoco",
            "--bin",
            "dynode",
        ])
        .status()?;
    anyhow::ensure!(build.success(), "building dynode failed ({build})");
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
    let status = std::process::Command::new("bash")
        .arg(root.join("xtask/slurm/slurm-test.sh"))
        .arg(target.join("debug/dynode"))
        .current_dir(&root)
        .status()?;
    anyhow::ensure!(status.success(), "the Slurm test failed ({status})");
    Ok(())
}

/// Runs `dynode reproduce ARGS...` through `cargo run --release`.
fn reproduce(args: &[String]) -> Result<()> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = std::process::Command::new(cargo)
        .current_dir(workspace_root())
        .args([
            "run",
            "--release",
            "-p",
            "dynode-experiments",
            "--features",
            "mujoco",
            "--",
            "reproduce",
        ])
        .args(args)
        .status()?;
    anyhow::ensure!(status.success(), "dynode reproduce failed ({status})");
    Ok(())
}

/// The workspace root: the parent of this crate's manifest directory.
fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives one level below the workspace root")
        .to_path_buf()
}
