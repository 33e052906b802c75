//! Shared helpers for the workspace-level integration tests in `tests/tests/`.

use std::path::PathBuf;

/// Path of a file under `tests/fixtures/`.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

/// The dynamics crate's view of an env trajectory (observations, actions, rewards).
pub fn to_rollout(t: &dynode_envs::Trajectory) -> dynode_dynamics::Rollout {
    dynode_dynamics::Rollout {
        observations: t.observations.clone(),
        actions: t.actions.clone(),
        rewards: t.rewards.clone(),
    }
}
