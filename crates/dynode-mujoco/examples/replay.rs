//! Replays dm_control reference trajectory files of cheetah-run / walker-walk on the MuJoCo
//! tasks of this crate, with dynode-envs' replay logic and output: per trajectory the max abs
//! deviation of state, observation and reward; exits non-zero when any exceeds 1e-9.
//!
//!     cargo run --release -p dynode-mujoco --example replay -- tests/fixtures/dmc_cheetah_run.json

use std::process::ExitCode;

fn main() -> ExitCode {
    let files: Vec<String> = std::env::args().skip(1).collect();
    if files.is_empty() {
        eprintln!("usage: replay FILE...   (reference trajectory JSON files)");
        return ExitCode::from(2);
    }
    let ok = dynode_envs::reference::replay_files_cli(&files, |json| {
        dynode_mujoco::reference::replay_json(json).map_err(|e| e.to_string())
    });
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
