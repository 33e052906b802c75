//! Random-policy rollouts: the trajectories the dynamics experiments train on.
//!
//! Actions are uniform over the action spec; everything is drawn from ChaCha8 streams derived from
//! one seed, so the same call returns bitwise the same trajectories.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::env::{BoxSpec, Env, EnvError};

/// One episode, stored as flat row-major buffers.
///
/// With `T = len()` transitions: `observations` and `states` hold `T + 1` rows (the initial row
/// first), `actions` `T` rows, `rewards` `T` values. Row `t` of `actions` takes row `t` of
/// `observations` / `states` to row `t + 1`; `rewards[t]` is that transition's reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// The task name.
    pub task: String,
    /// The seed the episode was reset with (the action stream is derived from it too).
    pub seed: u64,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub action_dim: usize,
    /// Physics-state length.
    pub state_dim: usize,
    /// `(T + 1) x obs_dim` observations.
    pub observations: Vec<f64>,
    /// `T x action_dim` actions (as applied, before the env's clipping; uniform ones are in range).
    pub actions: Vec<f64>,
    /// `T` rewards.
    pub rewards: Vec<f64>,
    /// `(T + 1) x state_dim` physics states (to restore the env at any step).
    pub states: Vec<f64>,
    /// The episode ended in a terminal state.
    pub terminated: bool,
    /// The episode was cut by the env's time limit or the rollout's `max_len` / budget.
    pub truncated: bool,
}

impl Trajectory {
    /// Number of transitions `T`.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }
    /// Whether there are no transitions.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
    /// Observation `t` (`0..=T`).
    ///
    /// # Panics
    /// When `t > T` (or `observations` is shorter than `(T + 1) x obs_dim`).
    #[track_caller]
    pub fn obs(&self, t: usize) -> &[f64] {
        row("obs", &self.observations, t, self.obs_dim, self.len() + 1)
    }
    /// Action `t` (`0..T`).
    ///
    /// # Panics
    /// When `t >= T` (or `actions` is shorter than `T x action_dim`).
    #[track_caller]
    pub fn action(&self, t: usize) -> &[f64] {
        row("action", &self.actions, t, self.action_dim, self.len())
    }
    /// Physics state `t` (`0..=T`).
    ///
    /// # Panics
    /// When `t > T` (or `states` is shorter than `(T + 1) x state_dim`).
    #[track_caller]
    pub fn state(&self, t: usize) -> &[f64] {
        row("state", &self.states, t, self.state_dim, self.len() + 1)
    }
}

/// Row `t` of width `width` of `values`, which should hold `rows` rows.
#[track_caller]
fn row<'a>(what: &str, values: &'a [f64], t: usize, width: usize, rows: usize) -> &'a [f64] {
    assert!(
        t < rows && values.len() >= (t + 1) * width,
        "Trajectory::{what}({t}): the trajectory has {rows} rows ({} values of width {width})",
        values.len()
    );
    &values[t * width..(t + 1) * width]
}

/// How much data [`random_rollouts`] collects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Budget {
    /// This many episodes.
    Episodes(usize),
    /// Episodes until this many transitions in total (the last one cut short if needed).
    Transitions(usize),
}

/// Fills `out` with an action uniform over `spec`: `low + (high - low) u`, `u ~ U[0, 1)`.
pub fn uniform_action(spec: &BoxSpec, rng: &mut impl Rng, out: &mut [f64]) -> Result<(), EnvError> {
    crate::check::action_len(out, spec.dim())?;
    for (i, o) in out.iter_mut().enumerate() {
        let (lo, hi) = (spec.low[i], spec.high[i]);
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(EnvError::ActionSpec {
                index: i,
                low: lo,
                high: hi,
            });
        }
        *o = lo + (hi - lo) * rng.random::<f64>();
    }
    Ok(())
}

/// Collects episodes of a uniform random policy. Episode `i` is reset with the `i`-th number of a
/// ChaCha8 stream seeded with `seed`; its actions come from ChaCha8 seeded with that reset seed
/// (stream 1), so any episode can be regenerated on its own. An episode ends when the env
/// terminates or truncates, or after `max_len` steps.
///
/// ```
/// use dynode_envs::{Budget, random_rollouts};
/// let mut env = dynode_envs::make("mountaincar-continuous").unwrap();
/// let trajs = random_rollouts(env.as_mut(), Budget::Transitions(250), 100, 7).unwrap();
/// assert_eq!(trajs.iter().map(|t| t.len()).sum::<usize>(), 250);
/// assert_eq!(trajs[0].observations.len(), (trajs[0].len() + 1) * 2);
/// ```
pub fn random_rollouts(
    env: &mut dyn Env,
    budget: Budget,
    max_len: usize,
    seed: u64,
) -> Result<Vec<Trajectory>, EnvError> {
    let mut master = ChaCha8Rng::seed_from_u64(seed);
    let spec = env.action_spec().clone();
    let (od, ad, sd) = (env.observation_spec().dim(), spec.dim(), env.state_dim());
    let mut action = vec![0.0; ad];
    let mut out = Vec::new();
    let mut total = 0usize;
    loop {
        let remaining = match budget {
            Budget::Episodes(n) if out.len() >= n => break,
            Budget::Episodes(_) => usize::MAX,
            Budget::Transitions(n) if total >= n => break,
            Budget::Transitions(n) => n - total,
        };
        if max_len == 0 {
            break;
        }
        let ep_seed = master.next_u64();
        let mut rng = ChaCha8Rng::seed_from_u64(ep_seed);
        rng.set_stream(1);
        let mut t = Trajectory {
            task: env.name().to_string(),
            seed: ep_seed,
            obs_dim: od,
            action_dim: ad,
            state_dim: sd,
            observations: env.reset(Some(ep_seed)).to_vec(),
            actions: Vec::new(),
            rewards: Vec::new(),
            states: env.state().to_vec(),
            terminated: false,
            truncated: false,
        };
        let len = max_len.min(remaining);
        for step in 0..len {
            uniform_action(&spec, &mut rng, &mut action)?;
            let o = env.step(&action)?;
            t.observations.extend_from_slice(o.obs);
            t.rewards.push(o.reward);
            let (term, trunc) = (o.terminated, o.truncated);
            t.actions.extend_from_slice(&action);
            t.states.extend_from_slice(env.state());
            if term || trunc || step + 1 == len {
                t.terminated = term;
                t.truncated = !term;
                break;
            }
        }
        total += t.len();
        out.push(t);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_that_cannot_be_sampled_are_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut out = [0.0];
        for (low, high) in [(1.0, -1.0), (f64::NEG_INFINITY, 1.0)] {
            let spec = BoxSpec {
                low: vec![low],
                high: vec![high],
                names: vec!["u".into()],
            };
            assert!(matches!(
                uniform_action(&spec, &mut rng, &mut out),
                Err(EnvError::ActionSpec { index: 0, .. })
            ));
        }
    }

    #[test]
    fn same_seed_same_bits_and_states_restore() {
        let mut env = crate::make("cartpole-swingup").unwrap();
        let a = random_rollouts(env.as_mut(), Budget::Episodes(3), 50, 11).unwrap();
        let b = random_rollouts(env.as_mut(), Budget::Episodes(3), 50, 11).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.len(), 3);
        assert_ne!(a[0].observations, a[1].observations);
        let t = &a[1];
        assert_eq!(t.len(), 50);
        assert!(t.truncated && !t.terminated);
        // Restoring state 10 and replaying action 10 gives observation 11 and reward 10.
        env.set_state(t.state(10)).unwrap();
        let o = env.step(t.action(10)).unwrap();
        assert_eq!(o.obs, t.obs(11));
        assert_eq!(o.reward, t.rewards[10]);
        // The reward is a function of observations and the action.
        assert_eq!(
            env.reward(t.obs(10), t.action(10), t.obs(11)).unwrap(),
            t.rewards[10]
        );
        let json = serde_json::to_string(t).unwrap();
        assert_eq!(&serde_json::from_str::<Trajectory>(&json).unwrap(), t);
    }
}
