//! Replays reference trajectory files (the format of this crate's `tests/fixtures/*.json`) on the
//! matching dynode-envs task and prints, per trajectory, the max abs deviation of state,
//! observation and reward; exits non-zero when any exceeds the acceptance tolerance.
//!
//!     cargo run --release -p dynode-envs --example replay -- \
//!         crates/dynode-envs/tests/fixtures/dmc_reacher_easy.json

fn main() -> std::process::ExitCode {
    dynode_envs::reference::replay_cli(dynode_envs::reference::replay_json)
}
