//! Replays dm_control reference trajectory files of cheetah-run / walker-walk on the MuJoCo
//! tasks of this crate, with dynode-envs' replay logic and output: per trajectory the max abs
//! deviation of state, observation and reward; exits non-zero when any exceeds 1e-9.
//!
//!     cargo run --release -p dynode-mujoco --example mujoco_replay -- \
//!         crates/dynode-mujoco/tests/fixtures/dmc_cheetah_run.json

fn main() -> std::process::ExitCode {
    dynode_envs::reference::replay_cli(dynode_mujoco::reference::replay_json)
}
