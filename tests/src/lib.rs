//! Shared helpers for the workspace-level integration tests in `tests/tests/`.

/// The dynamics crate's view of an env trajectory: the one conversion, in the experiments crate.
pub use dynode_experiments::data::to_rollout;

/// A fresh, empty directory under the system temp dir (`dynode-tests-NAME-...`), removed when
/// the returned value is dropped, so when the test ends, passed or failed. Keep it for the
/// test's scope: `let root = tmp("x"); let root = root.path();`.
pub fn tmp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("dynode-tests-{name}-"))
        .tempdir()
        .expect("a scratch directory under the system temp dir")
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
