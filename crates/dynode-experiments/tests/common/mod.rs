//! Shared by this crate's test files: the `dynode` binary, scratch directories, a small agent
//! config.
#![allow(dead_code)] // each test file uses part of it

/// The binary under test (only this crate's own tests get its path from cargo).
pub const DYNODE: &str = env!("CARGO_BIN_EXE_dynode");

/// A fresh, empty directory under the system temp dir (`dynode-proc-NAME-...`), removed when
/// the returned value is dropped, so when the test ends, passed or failed. Keep it for the
/// test's scope: `let root = scratch("x"); let root = root.path();`.
pub fn scratch(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("dynode-proc-{name}-"))
        .tempdir()
        .expect("a scratch directory under the system temp dir")
}

/// Agent runs on mountaincar-continuous of `algorithms` with frequent checkpoints (every 100
/// env steps) and small networks.
pub fn agent_config(steps: u64, algorithms: &[&str], recording: bool) -> String {
    let algorithms: Vec<String> = algorithms.iter().map(|a| format!("{a:?}")).collect();
    format!(
        r#"(
    name: "processes",
    tasks: ["mountaincar-continuous"],
    algorithms: [{}],
    seeds: [0],
    rl: (
        total_steps: {steps},
        initial_random_steps: 200,
        learning_starts: 200,
        sac: (hidden: [16, 16], batch_size: 16),
        mve: (horizon: 3, start_step: 300),
        model: Some((kind: DyNode(solver: Rk4, window: 3, substeps: 1), hidden: [16, 16], batch_size: 16)),
        model_training: (every: 50, steps: 5, warmup_steps: 20),
        eval: (every: 200, episodes: 1),
    ),
    output: (checkpoint_every: 100, log_every: 50, recording: {recording}),
)
"#,
        algorithms.join(", ")
    )
}
