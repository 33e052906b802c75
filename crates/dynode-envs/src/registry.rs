//! The task registry: names usable from configs and the CLI, and their specs.

use crate::cartpole::{Cartpole, CartpoleTask};
use crate::env::{BoxSpec, Env, EnvError};
use crate::mountaincar::MountainCar;
use crate::reacher::Reacher;

/// The task names, in a stable order.
pub const TASKS: &[&str] = &[
    "cartpole-swingup",
    "cartpole-balance",
    "reacher-easy",
    "reacher-hard",
    "mountaincar-continuous",
];

/// What the registry knows about one task.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TaskInfo {
    /// The task name.
    pub name: &'static str,
    /// The environment it reproduces.
    pub peer: &'static str,
    /// The observation space.
    pub observation_spec: BoxSpec,
    /// The action space.
    pub action_spec: BoxSpec,
    /// Names of the physics-state components.
    pub state_names: Vec<&'static str>,
    /// Seconds per control step.
    pub control_timestep: f64,
    /// The time limit (a truncation), in control steps.
    pub max_episode_steps: usize,
}

/// The canonical task name for `name` (also accepts `_` for `-` and gymnasium's
/// `MountainCarContinuous-v0`).
fn canonical(name: &str) -> Option<&'static str> {
    let n = name.trim().to_ascii_lowercase().replace('_', "-");
    let n = if n == "mountaincarcontinuous-v0" {
        "mountaincar-continuous".to_string()
    } else {
        n
    };
    TASKS.iter().copied().find(|t| *t == n)
}

/// Creates the env of a task, in its initial state for seed 0.
///
/// ```
/// let env = dynode_envs::make("reacher-easy").unwrap();
/// assert_eq!(env.action_spec().dim(), 2);
/// assert!(dynode_envs::make("pendulum").is_err());
/// ```
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    let task = canonical(name).ok_or_else(|| EnvError::UnknownTask {
        name: name.to_string(),
        known: TASKS.join(", "),
    })?;
    Ok(match task {
        "cartpole-swingup" => Box::new(Cartpole::new(CartpoleTask::Swingup)),
        "cartpole-balance" => Box::new(Cartpole::new(CartpoleTask::Balance)),
        "reacher-easy" => Box::new(Reacher::easy()),
        "reacher-hard" => Box::new(Reacher::hard()),
        _ => Box::new(MountainCar::new()),
    })
}

/// The description of one task.
pub fn task_info(name: &str) -> Result<TaskInfo, EnvError> {
    let env = make(name)?;
    let name = canonical(name).expect("make succeeded");
    let (peer, state_names): (&str, Vec<&str>) = match name {
        "cartpole-swingup" => ("dm_control cartpole swingup", vec!["x", "th", "xd", "thd"]),
        "cartpole-balance" => ("dm_control cartpole balance", vec!["x", "th", "xd", "thd"]),
        "reacher-easy" | "reacher-hard" => (
            if name == "reacher-easy" {
                "dm_control reacher easy"
            } else {
                "dm_control reacher hard"
            },
            vec!["q1", "q2", "qd1", "qd2", "target_x", "target_y"],
        ),
        _ => (
            "gymnasium MountainCarContinuous-v0",
            vec!["position", "velocity"],
        ),
    };
    Ok(TaskInfo {
        name,
        peer,
        observation_spec: env.observation_spec().clone(),
        action_spec: env.action_spec().clone(),
        state_names,
        control_timestep: env.control_timestep(),
        max_episode_steps: env.max_episode_steps(),
    })
}

/// All tasks with their specs, in [`TASKS`] order.
pub fn list() -> Vec<TaskInfo> {
    TASKS
        .iter()
        .map(|t| task_info(t).expect("registered task"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_task_is_made_and_consistent() {
        for info in list() {
            let env = make(info.name).unwrap();
            assert_eq!(env.name(), info.name);
            assert_eq!(env.state().len(), env.state_dim());
            assert_eq!(env.state_dim(), info.state_names.len());
            assert_eq!(env.observation().len(), info.observation_spec.dim());
        }
        assert_eq!(
            make("MountainCarContinuous-v0").unwrap().name(),
            "mountaincar-continuous"
        );
        assert_eq!(make("cartpole_swingup").unwrap().name(), "cartpole-swingup");
        match make("walker-walk") {
            Err(EnvError::UnknownTask { known, .. }) => assert!(known.contains("reacher-hard")),
            _ => panic!("walker-walk is not a dynode-envs task"),
        }
    }

    /// Every task declares the range of its rewards, and random episodes inside the action
    /// spec stay in it (mountain car's goal is checked with the env's own tests).
    #[test]
    fn rewards_lie_in_the_declared_range() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for name in TASKS {
            let mut env = make(name).unwrap();
            let (lo, hi) = env
                .reward_range()
                .expect("every built-in task declares one");
            assert!(lo < hi, "{name}");
            let spec = env.action_spec().clone();
            env.reset(Some(1));
            for _ in 0..300 {
                let a: Vec<f64> = (0..spec.dim())
                    .map(|i| rng.random_range(spec.low[i]..=spec.high[i]))
                    .collect();
                let out = env.step(&a).unwrap();
                let (r, done) = (out.reward, out.terminated || out.truncated);
                assert!(
                    (lo..=hi).contains(&r),
                    "{name}: reward {r} outside {lo}..{hi}"
                );
                if done {
                    env.reset(None);
                }
            }
        }
        let mc = make("mountaincar-continuous").unwrap();
        assert_eq!(mc.reward_range(), Some((-0.1, 100.0)));
    }

    #[test]
    fn seeding_drawing_and_initial_states() {
        for name in TASKS {
            let mut env = make(name).unwrap();
            let a = env.reset(Some(5)).to_vec();
            let b = env.reset(None).to_vec();
            assert_ne!(a, b, "{name}: reset(None) continues the stream");
            assert_eq!(env.reset(Some(5)), &a[..], "{name}: reseeding repeats");
            assert!(!env.draw().shapes.is_empty());
            // A clone continues identically, also after a state round trip.
            let mut c = env.box_clone();
            let s = env.state().to_vec();
            c.set_state(&s).unwrap();
            let act = vec![0.3; env.action_spec().dim()];
            let r1 = env.step(&act).unwrap().reward;
            let r2 = c.step(&act).unwrap().reward;
            assert_eq!((env.state(), r1), (c.state(), r2), "{name}");
        }
        for seed in 0..200 {
            let mut r = make("reacher-easy").unwrap();
            r.reset(Some(seed));
            let s = r.state();
            assert!(s[1].abs() <= crate::reacher::WRIST_RANGE && s[2] == 0.0 && s[3] == 0.0);
            let rad = (s[4] * s[4] + s[5] * s[5]).sqrt();
            assert!((0.05..=0.2 + 1e-12).contains(&rad));
            let mut c = make("cartpole-balance").unwrap();
            c.reset(Some(seed));
            assert!(c.state()[0].abs() <= 0.1 && c.state()[1].abs() <= 0.034);
            let mut m = make("mountaincar-continuous").unwrap();
            m.reset(Some(seed));
            assert!((-0.6..-0.4).contains(&m.state()[0]) && m.state()[1] == 0.0);
        }
    }
}
