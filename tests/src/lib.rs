//! Shared helpers for the workspace-level integration tests in `tests/tests/`.

use std::path::PathBuf;

/// The dynamics crate's view of an env trajectory: the one conversion, in the experiments crate.
pub use dynode_experiments::data::to_rollout;

/// A fresh, empty directory under the system temp dir, unique to this process and `name`.
pub fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dynode-tests-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs the `dynode` CLI in-process with `args` (without the program name); its stdout is
/// dropped.
pub fn dynode(args: &[&str]) -> anyhow::Result<()> {
    dynode_stdout(args).0
}

/// Runs the `dynode` CLI in-process with `args`; the result and what it printed to stdout.
pub fn dynode_stdout(args: &[&str]) -> (anyhow::Result<()>, String) {
    let mut all = vec!["dynode"];
    all.extend_from_slice(args);
    let mut stdout = Vec::new();
    let r = dynode_experiments::cli::main_with_output(all, &mut stdout);
    (r, String::from_utf8_lossy(&stdout).into_owned())
}

/// A path as `&str`, for CLI arguments.
pub fn s(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
}
