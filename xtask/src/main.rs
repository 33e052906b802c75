//! `cargo xtask`: the workspace's developer tasks.
//!
//! - `check-deps`: the crate dependency invariants of docs/architecture.md, from `cargo metadata`.
//! - `tidy`: every `.rs` file opens with a `//!` doc comment.
//! - `bench [NAME...]`: the benchmark workloads, one line `<name> <steps_per_s>` each, in the
//!   format of the PyTorch reference (`shared/bench/torch_reference.py`), then details.

mod bench;
mod check_deps;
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
    /// Run benchmark workloads (all, or those named) in release mode.
    Bench(bench::BenchArgs),
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::CheckDeps => check_deps::run(&workspace_root()),
        Command::Tidy => tidy::run(&workspace_root()),
        Command::Bench(args) => bench::run(args),
    }
}

/// The workspace root: the parent of this crate's manifest directory.
fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives one level below the workspace root")
        .to_path_buf()
}
