//! Replays reference trajectory files (the format of `tests/fixtures/*.json`) on the matching
//! dynode-envs task and prints, per trajectory, the max abs deviation of state, observation and
//! reward; exits non-zero when any exceeds the acceptance tolerance.
//!
//!     cargo run --release -p dynode-envs --example replay -- tests/fixtures/dmc_reacher_easy.json

use std::process::ExitCode;

fn main() -> ExitCode {
    let files: Vec<String> = std::env::args().skip(1).collect();
    if files.is_empty() {
        eprintln!("usage: replay FILE...   (reference trajectory JSON files)");
        return ExitCode::from(2);
    }
    let ok = dynode_envs::reference::replay_files_cli(&files, |json| {
        dynode_envs::reference::replay_json(json).map_err(|e| e.to_string())
    });
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
