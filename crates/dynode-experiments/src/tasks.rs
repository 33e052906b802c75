//! The task registry of the experiments: the pure-Rust tasks of dynode-envs and the MuJoCo
//! tasks of dynode-mujoco (cheetah-run, walker-walk) behind one [`make`].
//!
//! Every place that creates an env (runs, data collection, recordings, agents, `dynode tasks`)
//! and config validation go through this module, so the six tasks of the paper are known
//! everywhere. The MuJoCo tasks need the `mujoco` cargo feature and, at run time, the MuJoCo
//! library; without either, [`make`] returns a [`TaskError`] that says what to do, and names
//! still validate ([`canonical`] needs no MuJoCo), so a reproduction can report those rows as
//! not available instead of failing.

use dynode_envs::{Env, TaskInfo};

/// The MuJoCo tasks (dynode-mujoco's registry; listed here too so that names validate in
/// builds without the `mujoco` feature).
pub const MUJOCO_TASKS: &[&str] = &["cheetah-run", "walker-walk"];

/// Why a task cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// Not a task of either registry.
    #[error("unknown task {name:?}; known: {known}")]
    Unknown {
        /// The name given.
        name: String,
        /// Every task name.
        known: String,
    },
    /// A MuJoCo task in a build without the `mujoco` feature.
    #[error(
        "task {name} needs MuJoCo, and this dynode was built without the `mujoco` feature: \
         rebuild with it (`cargo run -p dynode-experiments --features mujoco -- ...`, see \
         docs/mujoco.md)"
    )]
    FeatureOff {
        /// The task.
        name: &'static str,
    },
    /// A MuJoCo task whose library or task files are missing at run time (the message of
    /// dynode-mujoco says what is missing and the `pip install` that fixes it).
    #[error("task {name} is not available: {reason}")]
    Unavailable {
        /// The task.
        name: &'static str,
        /// dynode-mujoco's error.
        reason: String,
    },
    /// Any other env error.
    #[error(transparent)]
    Env(#[from] dynode_envs::EnvError),
}

impl TaskError {
    /// Whether the task exists but cannot run in this build or on this machine (a
    /// reproduction then reports it as not available rather than failing).
    pub fn is_unavailable(&self) -> bool {
        matches!(
            self,
            TaskError::FeatureOff { .. } | TaskError::Unavailable { .. }
        )
    }
}

/// Whether this build includes the MuJoCo tasks (the `mujoco` feature).
pub const fn mujoco_compiled() -> bool {
    cfg!(feature = "mujoco")
}

/// Every task name: the pure-Rust ones, then the MuJoCo ones.
pub fn all() -> Vec<&'static str> {
    dynode_envs::TASKS
        .iter()
        .chain(MUJOCO_TASKS)
        .copied()
        .collect()
}

/// The canonical name of a task (accepts `_` for `-` and gymnasium's
/// `MountainCarContinuous-v0`), without creating it: needs no MuJoCo.
pub fn canonical(name: &str) -> Result<&'static str, TaskError> {
    if let Ok(info) = dynode_envs::task_info(name) {
        return Ok(info.name);
    }
    let n = name.trim().to_ascii_lowercase().replace('_', "-");
    MUJOCO_TASKS
        .iter()
        .copied()
        .find(|t| *t == n)
        .ok_or_else(|| TaskError::Unknown {
            name: name.to_string(),
            known: all().join(", "),
        })
}

/// Whether `name` is one of the MuJoCo tasks.
pub fn is_mujoco(name: &str) -> bool {
    canonical(name).is_ok_and(|t| MUJOCO_TASKS.contains(&t))
}

/// Creates the env of a task, in its initial state for seed 0.
pub fn make(name: &str) -> Result<Box<dyn Env>, TaskError> {
    let task = canonical(name)?;
    if !MUJOCO_TASKS.contains(&task) {
        return Ok(dynode_envs::make(task)?);
    }
    make_mujoco(task)
}

#[cfg(feature = "mujoco")]
fn make_mujoco(task: &'static str) -> Result<Box<dyn Env>, TaskError> {
    dynode_mujoco::make(task).map_err(|e| match e {
        dynode_mujoco::MujocoError::Env(e) => TaskError::Env(e),
        other => TaskError::Unavailable {
            name: task,
            reason: other.to_string(),
        },
    })
}

#[cfg(not(feature = "mujoco"))]
fn make_mujoco(task: &'static str) -> Result<Box<dyn Env>, TaskError> {
    Err(TaskError::FeatureOff { name: task })
}

/// The description of a task (a MuJoCo task needs MuJoCo: its specs come from the model).
pub fn task_info(name: &str) -> Result<TaskInfo, TaskError> {
    let task = canonical(name)?;
    if !MUJOCO_TASKS.contains(&task) {
        return Ok(dynode_envs::task_info(task)?);
    }
    mujoco_info(task)
}

#[cfg(feature = "mujoco")]
fn mujoco_info(task: &'static str) -> Result<TaskInfo, TaskError> {
    dynode_mujoco::task_info(task).map_err(|e| TaskError::Unavailable {
        name: task,
        reason: e.to_string(),
    })
}

#[cfg(not(feature = "mujoco"))]
fn mujoco_info(task: &'static str) -> Result<TaskInfo, TaskError> {
    Err(TaskError::FeatureOff { name: task })
}

/// The range of a task's rewards ([`Env::reward_range`]) without MuJoCo: the pure-Rust
/// tasks' own, and dm_control's `[0, 1]` for the MuJoCo tasks (checked against their envs by
/// the tests when MuJoCo is there). `None` for an unknown name.
pub fn reward_range(name: &str) -> Option<(f64, f64)> {
    let task = canonical(name).ok()?;
    if MUJOCO_TASKS.contains(&task) {
        return Some(MUJOCO_REWARD_RANGE);
    }
    dynode_envs::make(task).ok()?.reward_range()
}

/// The rewards of dm_control's cheetah-run and walker-walk: products of tolerances.
const MUJOCO_REWARD_RANGE: (f64, f64) = (0.0, 1.0);

/// Checks that a task can run here (creates it once); `Ok` for every pure-Rust task.
pub fn check_available(name: &str) -> Result<(), TaskError> {
    make(name).map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_validate_without_mujoco() {
        assert_eq!(canonical("Cheetah_Run").unwrap(), "cheetah-run");
        assert_eq!(
            canonical("MountainCarContinuous-v0").unwrap(),
            "mountaincar-continuous"
        );
        let e = canonical("pendulum").unwrap_err().to_string();
        assert!(
            e.contains("walker-walk") && e.contains("reacher-easy"),
            "{e}"
        );
        assert!(is_mujoco("walker-walk") && !is_mujoco("cartpole-swingup"));
        assert_eq!(all().len(), dynode_envs::TASKS.len() + 2);
        assert!(make("cartpole-balance").is_ok());
    }

    #[test]
    fn every_task_has_its_envs_reward_range() {
        for task in all() {
            let range = reward_range(task);
            assert!(range.is_some(), "{task}");
            // Where the env can be made (MuJoCo's only with the library), it agrees.
            if let Ok(env) = make(task) {
                assert_eq!(env.reward_range(), range, "{task}");
            }
        }
        assert_eq!(reward_range("mountaincar-continuous"), Some((-0.1, 100.0)));
        assert_eq!(reward_range("pendulum"), None);
    }

    #[test]
    fn mujoco_tasks_say_what_is_missing() {
        match make("cheetah-run") {
            Ok(env) => assert_eq!(env.observation_spec().dim(), 17),
            Err(e) => {
                assert!(e.is_unavailable(), "{e}");
                let msg = e.to_string();
                if mujoco_compiled() {
                    assert!(msg.contains("pip install"), "{msg}");
                } else {
                    assert!(msg.contains("--features mujoco"), "{msg}");
                }
            }
        }
    }
}
