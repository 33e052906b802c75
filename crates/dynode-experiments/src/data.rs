//! Data for the model-accuracy experiments: random-policy training sets and the held-out
//! evaluation sequences, with every seed derived deterministically from (task, seed).

use anyhow::{Context, Result};
use dynode_dynamics::{Dataset, EvalSet, Rollout};
use dynode_envs::{Budget, Env, Trajectory, random_rollouts};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{EvalConfig, EvalWindows};

/// The dynamics crate's view of an env trajectory (observations, actions, rewards). This is the
/// one place the conversion lives.
pub fn to_rollout(t: &Trajectory) -> Rollout {
    Rollout {
        observations: t.observations.clone(),
        actions: t.actions.clone(),
        rewards: t.rewards.clone(),
    }
}

/// A stable 64-bit hash of a task name (FNV-1a), so that seeds do not depend on the order or
/// the number of tasks in a config.
pub fn task_hash(task: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in task.as_bytes() {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// SplitMix64 finaliser: decorrelates nearby seeds.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Seed of the training-data collection of `(task, seed)`. It does not depend on the model or
/// the sample size: smaller training sets are prefixes of larger ones.
pub fn data_seed(task: &str, seed: u64) -> u64 {
    mix(task_hash(task) ^ mix(seed))
}

/// Seed of the held-out evaluation sequences of a task (the same for every model and seed).
pub fn eval_seed(task: &str, eval_seed: u64) -> u64 {
    mix(task_hash(task).rotate_left(17) ^ mix(eval_seed ^ 0x5eed_e7a1))
}

/// Collects `samples` transitions of a uniform random policy in rollouts of at most `max_len`.
pub fn collect_trajectories(
    env: &mut dyn Env,
    samples: usize,
    max_len: usize,
    seed: u64,
) -> Result<Vec<Trajectory>> {
    random_rollouts(env, Budget::Transitions(samples), max_len, seed)
        .with_context(|| format!("collecting {samples} random-policy transitions"))
}

/// A dataset of trajectories.
pub fn to_dataset(trajs: &[Trajectory]) -> Result<Dataset> {
    let first = trajs.first().context("no trajectories")?;
    let mut data = Dataset::new(first.obs_dim, first.action_dim);
    for t in trajs {
        data.push(to_rollout(t)).context("building the dataset")?;
    }
    Ok(data)
}

/// The training trajectories of a run: `samples` transitions for `(task, seed)`.
pub fn training_data(
    env: &mut dyn Env,
    task: &str,
    samples: usize,
    max_len: usize,
    seed: u64,
) -> Result<Vec<Trajectory>> {
    collect_trajectories(env, samples, max_len, data_seed(task, seed))
}

/// The held-out evaluation trajectories of a task: `sequences` episodes of `steps` steps
/// from fresh resets. Episodes that end early (termination) are skipped, so each has all
/// `steps` steps.
pub fn eval_trajectories(
    env: &mut dyn Env,
    task: &str,
    sequences: usize,
    steps: usize,
    seed: u64,
) -> Result<Vec<Trajectory>> {
    let base = eval_seed(task, seed);
    let mut out = Vec::with_capacity(sequences);
    let mut attempt = 0u64;
    while out.len() < sequences {
        if attempt > 100 * sequences as u64 + 100 {
            anyhow::bail!(
                "{task}: could not collect {sequences} evaluation episodes of {steps} steps \
                 (episodes end earlier)"
            );
        }
        let t = random_rollouts(env, Budget::Episodes(1), steps, base.wrapping_add(attempt))
            .context("collecting evaluation sequences")?;
        attempt += 1;
        if let Some(t) = t.into_iter().next()
            && t.len() == steps
        {
            out.push(t);
        }
    }
    Ok(out)
}

/// The held-out set of a task under an evaluation protocol: `sequences` sequences of `steps`
/// steps, each from a fresh reset ([`EvalWindows::FreshResets`]) or a window at a seeded
/// random offset of a longer held-out episode ([`EvalWindows::Offsets`]).
pub fn held_out_set(env: &mut dyn Env, task: &str, eval: &EvalConfig) -> Result<EvalSet> {
    // An episode cannot outlast the env's time limit (mountain car: 999 steps).
    let episode_steps = eval
        .windows
        .episode_steps(eval.steps)
        .min(env.max_episode_steps().max(eval.steps));
    let episodes = eval_trajectories(env, task, eval.sequences, episode_steps, eval.seed)?;
    let windows = match eval.windows {
        EvalWindows::FreshResets => episodes,
        EvalWindows::Offsets { .. } => {
            let mut rng = ChaCha8Rng::seed_from_u64(eval_seed(task, eval.seed) ^ 0x000f_f5e7);
            episodes
                .iter()
                .map(|t| window(t, rng.random_range(0..=t.len() - eval.steps), eval.steps))
                .collect()
        }
    };
    eval_set(&windows, eval.steps)
}

/// Steps `offset..offset + steps` of a trajectory, as a trajectory of its own.
fn window(t: &Trajectory, offset: usize, steps: usize) -> Trajectory {
    let (o, a, p) = (t.obs_dim, t.action_dim, t.state_dim);
    Trajectory {
        observations: t.observations[offset * o..(offset + steps + 1) * o].to_vec(),
        actions: t.actions[offset * a..(offset + steps) * a].to_vec(),
        rewards: t.rewards[offset..offset + steps].to_vec(),
        states: t.states[offset * p..(offset + steps + 1) * p].to_vec(),
        truncated: true,
        terminated: false,
        ..t.clone()
    }
}

/// The [`EvalSet`] of evaluation trajectories.
pub fn eval_set(trajs: &[Trajectory], steps: usize) -> Result<EvalSet> {
    let first = trajs.first().context("no evaluation trajectories")?;
    let rollouts: Vec<Rollout> = trajs.iter().map(to_rollout).collect();
    EvalSet::from_rollouts(&rollouts, first.obs_dim, first.action_dim, steps)
        .context("building the evaluation set")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_stable_and_distinct() {
        assert_eq!(task_hash("cartpole-swingup"), task_hash("cartpole-swingup"));
        assert_ne!(
            data_seed("cartpole-swingup", 0),
            data_seed("cartpole-swingup", 1)
        );
        assert_ne!(
            data_seed("cartpole-swingup", 0),
            data_seed("cartpole-balance", 0)
        );
        assert_ne!(
            data_seed("cartpole-swingup", 0),
            eval_seed("cartpole-swingup", 0)
        );
    }

    /// Offset windows are windows of the held-out episodes: each starts at a true state of
    /// its episode, mostly not the reset one, and the same config gives the same windows.
    #[test]
    fn offset_windows_cut_held_out_episodes() {
        let mut env = crate::tasks::make("cartpole-swingup").unwrap();
        let task = "cartpole-swingup";
        let eval = EvalConfig {
            sequences: 4,
            steps: 20,
            seed: 9,
            windows: EvalWindows::Offsets { episode_steps: 100 },
        };
        let set = held_out_set(env.as_mut(), task, &eval).unwrap();
        assert_eq!((set.sequences, set.steps), (4, 20));
        assert_eq!(set, held_out_set(env.as_mut(), task, &eval).unwrap());
        let episodes = eval_trajectories(env.as_mut(), task, 4, 100, 9).unwrap();
        let o = set.obs_dim;
        let mut at_reset = 0;
        for (i, ep) in episodes.iter().enumerate() {
            let start = &set.start[i * o..(i + 1) * o];
            let row = (0..=80)
                .find(|&t| &ep.observations[t * o..(t + 1) * o] == start)
                .expect("each window starts at a state of its episode");
            at_reset += usize::from(row == 0);
        }
        assert!(at_reset < 4, "offsets are random, not all 0");
        let fresh = EvalConfig {
            windows: EvalWindows::FreshResets,
            ..eval
        };
        let fresh = held_out_set(env.as_mut(), task, &fresh).unwrap();
        assert_eq!(&fresh.start[..o], &episodes[0].observations[..o]);
    }

    #[test]
    fn smaller_training_sets_are_prefixes() {
        let mut env = crate::tasks::make("mountaincar-continuous").unwrap();
        let small = training_data(env.as_mut(), "mountaincar-continuous", 150, 100, 3).unwrap();
        let big = training_data(env.as_mut(), "mountaincar-continuous", 300, 100, 3).unwrap();
        assert_eq!(small[0], big[0]);
        let eval = eval_trajectories(env.as_mut(), "mountaincar-continuous", 3, 50, 9).unwrap();
        assert_eq!(eval.len(), 3);
        assert!(eval.iter().all(|t| t.len() == 50));
        assert_ne!(eval[0].observations, big[0].observations);
    }
}
