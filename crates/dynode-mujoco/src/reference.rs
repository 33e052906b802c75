//! Replaying dm_control's recorded cheetah-run / walker-walk trajectories with dynode-envs'
//! replay logic ([`dynode_envs::reference`]): this module only says which env, state layout and
//! tolerance a file needs.

use dynode_envs::reference::{
    FileReport, ReferenceError, ReferenceFile, StateLayout, Tolerance, replay_file,
};

use crate::error::MujocoError;

/// Errors of [`replay_json`].
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file does not parse, or the replay failed (see dynode-envs).
    #[error(transparent)]
    Reference(#[from] ReferenceError),
    /// MuJoCo is missing or failed.
    #[error(transparent)]
    Mujoco(#[from] MujocoError),
    /// The file's `source` names no task of this crate.
    #[error("no dynode-mujoco task for reference source {0:?}")]
    UnknownSource(String),
}

/// The acceptance tolerance of issue 8: the real engine with dm_control's own XML must agree
/// with dm_control to 1e-9 in state, observation and reward.
pub const TOLERANCE: Tolerance = Tolerance {
    state: 1e-9,
    obs: 1e-9,
    reward: 1e-9,
};

/// The task a reference `source` (e.g. `"dm_control suite cheetah-run"`) was recorded from.
pub fn task_of_source(source: &str) -> Option<&'static str> {
    let s = source.to_ascii_lowercase();
    crate::TASKS.iter().copied().find(|t| s.contains(t))
}

/// The state layout of the tasks of this crate: `qpos ++ qvel`.
pub fn layout() -> StateLayout {
    StateLayout::QposQvel { extra: vec![] }
}

/// Parses a reference file of one of this crate's tasks and replays it (dynode-envs'
/// [`replay_file`]) with the task's env and [`TOLERANCE`].
pub fn replay_json(json: &str) -> Result<FileReport, ReplayError> {
    let file: ReferenceFile = serde_json::from_str(json).map_err(ReferenceError::from)?;
    let task = task_of_source(&file.source)
        .ok_or_else(|| ReplayError::UnknownSource(file.source.clone()))?;
    let mut env = crate::make(task)?;
    Ok(replay_file(env.as_mut(), &layout(), &file, TOLERANCE)?)
}
