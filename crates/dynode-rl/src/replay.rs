//! The replay buffer: a ring of transitions with their `terminated` / `truncated` flags and
//! episode boundaries, uniform minibatches for SAC, and the sequence windows (inside one
//! episode) the dynamics models train on, as [`dynode_dynamics::Windows`] or a whole
//! [`dynode_dynamics::Dataset`].
//!
//! Actions are stored in the policy's space `[-1, 1]^A`; windows and datasets for the model
//! carry environment actions (scaled by an [`ActionScale`]).

use dynode_autodiff::Arrays;
use dynode_dynamics::{Dataset, Rollout, Windows};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Result, RlError};

/// The affine map between the policy's actions in `[-1, 1]` and the env's action bounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionScale {
    /// Lower bounds of the env's action spec.
    pub low: Vec<f64>,
    /// Upper bounds.
    pub high: Vec<f64>,
}

impl ActionScale {
    /// From an env's action spec; an error if a bound is infinite or the spec is empty.
    pub fn new(low: &[f64], high: &[f64]) -> Result<Self> {
        if low.is_empty()
            || low.len() != high.len()
            || low
                .iter()
                .zip(high)
                .any(|(l, h)| !(l.is_finite() && h.is_finite() && l < h))
        {
            return Err(RlError::Input(format!(
                "action bounds {low:?} .. {high:?}: need finite low < high per component"
            )));
        }
        Ok(ActionScale {
            low: low.to_vec(),
            high: high.to_vec(),
        })
    }

    /// Action width.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// [`RlError::Input`] of `op` unless the scale is `expected` wide (the width of the actions
    /// it is to convert).
    pub(crate) fn check_dim(&self, op: &str, expected: usize) -> Result<()> {
        if self.dim() != expected {
            return Err(RlError::Input(format!(
                "{op}: action scale of width {}, the actions have {expected}",
                self.dim()
            )));
        }
        Ok(())
    }

    /// [`RlError::Input`] of `op` unless `policy` is whole rows of this scale's width (and the
    /// scale itself is well formed: its fields are public, so it may be built by hand or read
    /// from a file).
    fn check_rows(&self, op: &str, len: usize) -> Result<usize> {
        let d = self.dim();
        if d == 0 || self.high.len() != d || !len.is_multiple_of(d) {
            return Err(RlError::Input(format!(
                "{op}: {len} policy action values for an action scale with {d} lower and {} \
                 upper bounds (need whole rows of one width)",
                self.high.len()
            )));
        }
        Ok(d)
    }

    /// Env actions from policy actions, row by row; an error unless `policy.len()` is a
    /// multiple of the width.
    pub fn to_env(&self, policy: &[f64], out: &mut Vec<f64>) -> Result<()> {
        let d = self.check_rows("to_env", policy.len())?;
        out.clear();
        out.extend(policy.iter().enumerate().map(|(i, &a)| {
            let j = i % d;
            self.low[j] + 0.5 * (a + 1.0) * (self.high[j] - self.low[j])
        }));
        Ok(())
    }

    /// [`to_env`](Self::to_env) for `f32` policy actions.
    pub fn to_env_f32(&self, policy: &[f32], out: &mut Vec<f64>) -> Result<()> {
        let d = self.check_rows("to_env_f32", policy.len())?;
        out.clear();
        out.extend(policy.iter().enumerate().map(|(i, &a)| {
            let j = i % d;
            self.low[j] + 0.5 * (a as f64 + 1.0) * (self.high[j] - self.low[j])
        }));
        Ok(())
    }
}

/// A uniform minibatch of transitions, flat row-major `f64`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    /// Transitions.
    pub size: usize,
    /// `[size, obs_dim]`.
    pub obs: Vec<f64>,
    /// `[size, act_dim]`, policy space.
    pub actions: Vec<f64>,
    /// `[size]`.
    pub rewards: Vec<f64>,
    /// `[size, obs_dim]`.
    pub next_obs: Vec<f64>,
    /// `[size]`: the transition ended in a terminal state (no bootstrap).
    pub terminated: Vec<bool>,
}

/// One environment step as the replay buffer stores it.
#[derive(Clone, Copy, Debug)]
pub struct Transition<'a> {
    /// The observation the action was taken in.
    pub obs: &'a [f64],
    /// The env action.
    pub action: &'a [f64],
    /// The reward received.
    pub reward: f64,
    /// The observation after the step.
    pub next_obs: &'a [f64],
    /// The episode ended in a terminal state (no bootstrap).
    pub terminated: bool,
    /// The episode was cut by its time limit (bootstrap).
    pub truncated: bool,
    /// The episode's id.
    pub episode: u64,
    /// The step's index in its episode, from 0.
    pub step: u64,
}

/// A ring buffer of transitions. Serialisable (checkpoints).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    len: usize,
    /// Next slot to write.
    next: usize,
    // The columns, by physical slot (a checkpoint's metadata omits them while they are held
    // in `Arrays`: see `take_arrays`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    obs: Vec<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    actions: Vec<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    rewards: Vec<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    next_obs: Vec<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    terminated: Vec<bool>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    truncated: Vec<bool>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    episode: Vec<u64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    step_in_episode: Vec<u64>,
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` transitions.
    ///
    /// # Panics
    /// If `capacity` is 0 (a programming error: configs are validated to hold at least one
    /// batch, [`RlConfig::validate`](crate::RlConfig::validate)).
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        assert!(
            capacity > 0,
            "ReplayBuffer::new: capacity must be at least 1"
        );
        ReplayBuffer {
            capacity,
            obs_dim,
            act_dim,
            len: 0,
            next: 0,
            obs: Vec::with_capacity(capacity.min(1 << 20) * obs_dim),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_obs: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
            episode: Vec::new(),
            step_in_episode: Vec::new(),
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum transitions kept (the oldest are overwritten).
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Stores a transition. Sizes and finiteness are checked first.
    pub fn push(&mut self, t: &Transition) -> Result<()> {
        let Transition {
            obs,
            action,
            reward,
            next_obs,
            terminated,
            truncated,
            episode,
            step,
        } = *t;
        if obs.len() != self.obs_dim || next_obs.len() != self.obs_dim {
            return Err(RlError::Input(format!(
                "replay: observations of {} and {} values, obs_dim is {}",
                obs.len(),
                next_obs.len(),
                self.obs_dim
            )));
        }
        if action.len() != self.act_dim {
            return Err(RlError::Input(format!(
                "replay: action of {} values, act_dim is {}",
                action.len(),
                self.act_dim
            )));
        }
        if !(reward.is_finite()
            && obs
                .iter()
                .chain(next_obs)
                .chain(action)
                .all(|v| v.is_finite()))
        {
            return Err(RlError::Input(
                "replay: transition with a non-finite value".into(),
            ));
        }
        let (o, a, i) = (self.obs_dim, self.act_dim, self.next);
        if self.len < self.capacity {
            self.obs.extend_from_slice(obs);
            self.actions.extend_from_slice(action);
            self.rewards.push(reward);
            self.next_obs.extend_from_slice(next_obs);
            self.terminated.push(terminated);
            self.truncated.push(truncated);
            self.episode.push(episode);
            self.step_in_episode.push(step);
            self.len += 1;
        } else {
            self.obs[i * o..(i + 1) * o].copy_from_slice(obs);
            self.actions[i * a..(i + 1) * a].copy_from_slice(action);
            self.rewards[i] = reward;
            self.next_obs[i * o..(i + 1) * o].copy_from_slice(next_obs);
            self.terminated[i] = terminated;
            self.truncated[i] = truncated;
            self.episode[i] = episode;
            self.step_in_episode[i] = step;
        }
        self.next = (i + 1) % self.capacity;
        Ok(())
    }

    /// Physical slot of the `j`-th oldest transition.
    fn slot(&self, j: usize) -> usize {
        if self.len < self.capacity {
            j
        } else {
            (self.next + j) % self.capacity
        }
    }

    /// A uniform minibatch of `size` transitions (with replacement) into `out`, reusing its
    /// buffers.
    pub fn sample(&self, size: usize, rng: &mut impl Rng, out: &mut Batch) -> Result<()> {
        if self.len == 0 {
            return Err(RlError::Input(
                "replay: sampling from an empty buffer".into(),
            ));
        }
        let (o, a) = (self.obs_dim, self.act_dim);
        out.size = size;
        for v in [
            &mut out.obs,
            &mut out.actions,
            &mut out.rewards,
            &mut out.next_obs,
        ] {
            v.clear();
        }
        out.terminated.clear();
        for _ in 0..size {
            let i = rng.random_range(0..self.len);
            out.obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
            out.actions
                .extend_from_slice(&self.actions[i * a..(i + 1) * a]);
            out.rewards.push(self.rewards[i]);
            out.next_obs
                .extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            out.terminated.push(self.terminated[i]);
        }
        Ok(())
    }

    /// Whether the `horizon` transitions from the `j`-th oldest on are consecutive steps of
    /// one episode (no terminal state before the last one).
    fn window_fits(&self, j: usize, horizon: usize) -> bool {
        if j + horizon > self.len {
            return false;
        }
        let (first, last) = (self.slot(j), self.slot(j + horizon - 1));
        let consecutive = self.episode[first] == self.episode[last]
            && self.step_in_episode[last] == self.step_in_episode[first] + horizon as u64 - 1;
        consecutive && (0..horizon - 1).all(|k| !self.terminated[self.slot(j + k)])
    }

    /// `batch` windows of `horizon` consecutive transitions inside one episode, uniform over
    /// the windows that fit, as the dynamics models' training batch (env actions).
    /// An error when (after many tries) no window fits, or `scale` is not as wide as the
    /// buffer's actions.
    pub fn sample_windows(
        &self,
        batch: usize,
        horizon: usize,
        scale: &ActionScale,
        rng: &mut impl Rng,
    ) -> Result<Windows> {
        scale.check_dim("replay", self.act_dim)?;
        if horizon == 0 || self.len < horizon {
            return Err(RlError::Input(format!(
                "replay: {} transitions, cannot sample windows of {horizon}",
                self.len
            )));
        }
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut w = Windows::zeros(batch, horizon, o, a);
        let mut env_a = Vec::with_capacity(a);
        let max_tries = 1000 * batch.max(1);
        let (mut b, mut tries) = (0, 0);
        while b < batch {
            tries += 1;
            if tries > max_tries {
                return Err(RlError::Input(format!(
                    "replay: no window of {horizon} steps found in {} transitions \
                     (episodes too short?)",
                    self.len
                )));
            }
            let j = rng.random_range(0..=self.len - horizon);
            if !self.window_fits(j, horizon) {
                continue;
            }
            let s0 = self.slot(j);
            w.start[b * o..(b + 1) * o].copy_from_slice(&self.obs[s0 * o..(s0 + 1) * o]);
            for k in 0..horizon {
                let s = self.slot(j + k);
                scale.to_env(&self.actions[s * a..(s + 1) * a], &mut env_a)?;
                w.actions[(k * batch + b) * a..(k * batch + b + 1) * a].copy_from_slice(&env_a);
                w.targets[(k * batch + b) * o..(k * batch + b + 1) * o]
                    .copy_from_slice(&self.next_obs[s * o..(s + 1) * o]);
                w.rewards[k * batch + b] = self.rewards[s];
            }
            b += 1;
        }
        Ok(w)
    }

    /// The stored transitions as rollouts (one per run of consecutive steps of an episode),
    /// oldest first, with env actions: e.g. for fitting a model's normaliser.
    ///
    /// An error when `scale` is not as wide as the buffer's actions.
    pub fn to_dataset(&self, scale: &ActionScale) -> Result<Dataset> {
        scale.check_dim("replay", self.act_dim)?;
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut data = Dataset::new(o, a);
        let mut current: Option<Rollout> = None;
        let mut env_a = Vec::with_capacity(a);
        for j in 0..self.len {
            let s = self.slot(j);
            let continues = j > 0 && {
                let p = self.slot(j - 1);
                self.episode[p] == self.episode[s]
                    && self.step_in_episode[s] == self.step_in_episode[p] + 1
                    && !self.terminated[p]
            };
            if !continues && let Some(r) = current.take() {
                data.push(r)?;
            }
            let r = current.get_or_insert_with(|| Rollout {
                observations: self.obs[s * o..(s + 1) * o].to_vec(),
                actions: Vec::new(),
                rewards: Vec::new(),
            });
            scale.to_env(&self.actions[s * a..(s + 1) * a], &mut env_a)?;
            r.actions.extend_from_slice(&env_a);
            r.observations
                .extend_from_slice(&self.next_obs[s * o..(s + 1) * o]);
            r.rewards.push(self.rewards[s]);
        }
        if let Some(r) = current {
            data.push(r)?;
        }
        Ok(data)
    }

    /// Moves the stored transitions into `arrays`, leaving the sizes and the ring position:
    /// `{prefix}.obs` and `{prefix}.next_obs` `[len, obs_dim]`, `{prefix}.actions`
    /// `[len, act_dim]` (policy space), `{prefix}.rewards`, `{prefix}.terminated`,
    /// `{prefix}.truncated` (bool), `{prefix}.episode` and `{prefix}.step` (u64), all `[len]`.
    /// Rows are in slot order: while the ring is full the oldest transition is at slot `next`.
    pub fn take_arrays(&mut self, prefix: &str, arrays: &mut Arrays) -> Result<()> {
        let (n, o, a) = (self.len, self.obs_dim, self.act_dim);
        let name = |col: &str| format!("{prefix}.{col}");
        arrays.push_values(name("obs"), vec![n, o], std::mem::take(&mut self.obs))?;
        arrays.push_values(
            name("actions"),
            vec![n, a],
            std::mem::take(&mut self.actions),
        )?;
        arrays.push_values(name("rewards"), vec![n], std::mem::take(&mut self.rewards))?;
        arrays.push_values(
            name("next_obs"),
            vec![n, o],
            std::mem::take(&mut self.next_obs),
        )?;
        arrays.push_values(
            name("terminated"),
            vec![n],
            std::mem::take(&mut self.terminated),
        )?;
        arrays.push_values(
            name("truncated"),
            vec![n],
            std::mem::take(&mut self.truncated),
        )?;
        arrays.push_values(name("episode"), vec![n], std::mem::take(&mut self.episode))?;
        let steps = std::mem::take(&mut self.step_in_episode);
        arrays.push_values(name("step"), vec![n], steps)?;
        Ok(())
    }

    /// Takes back what [`take_arrays`](Self::take_arrays) moved out, checking every column's
    /// type and shape against the sizes.
    pub fn put_arrays(&mut self, prefix: &str, arrays: &mut Arrays) -> Result<()> {
        let (n, o, a) = (self.len, self.obs_dim, self.act_dim);
        let name = |col: &str| format!("{prefix}.{col}");
        self.obs = arrays.take(&name("obs"), &[n, o])?;
        self.actions = arrays.take(&name("actions"), &[n, a])?;
        self.rewards = arrays.take(&name("rewards"), &[n])?;
        self.next_obs = arrays.take(&name("next_obs"), &[n, o])?;
        self.terminated = arrays.take(&name("terminated"), &[n])?;
        self.truncated = arrays.take(&name("truncated"), &[n])?;
        self.episode = arrays.take(&name("episode"), &[n])?;
        self.step_in_episode = arrays.take(&name("step"), &[n])?;
        self.check()
    }

    /// Checks that the columns and the ring position fit the sizes (a buffer read from a
    /// checkpoint).
    pub fn check(&self) -> Result<()> {
        let (n, o, a) = (self.len, self.obs_dim, self.act_dim);
        let fits = n <= self.capacity
            && (self.next < self.capacity || self.capacity == 0)
            && (n == self.capacity || self.next == n % self.capacity.max(1))
            && self.obs.len() == n * o
            && self.next_obs.len() == n * o
            && self.actions.len() == n * a
            && [
                self.rewards.len(),
                self.terminated.len(),
                self.truncated.len(),
                self.episode.len(),
                self.step_in_episode.len(),
            ]
            .iter()
            .all(|&l| l == n);
        if fits {
            Ok(())
        } else {
            Err(RlError::Checkpoint(format!(
                "replay buffer of {n} transitions (capacity {}, next slot {}): its columns do not \
                 fit its sizes",
                self.capacity, self.next
            )))
        }
    }

    /// Whether transition `j` (oldest first) was cut by the time limit.
    pub fn truncated_at(&self, j: usize) -> bool {
        self.truncated[self.slot(j)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn filled(capacity: usize, episodes: &[usize]) -> ReplayBuffer {
        let mut rb = ReplayBuffer::new(capacity, 1, 1);
        let mut x = 0.0;
        for (e, &len) in episodes.iter().enumerate() {
            for t in 0..len {
                rb.push(&Transition {
                    obs: &[x],
                    action: &[0.5],
                    reward: x,
                    next_obs: &[x + 1.0],
                    terminated: false,
                    truncated: t + 1 == len,
                    episode: e as u64,
                    step: t as u64,
                })
                .unwrap();
                x += 1.0;
            }
            x += 100.0;
        }
        rb
    }

    #[test]
    fn action_scale_maps_whole_rows_and_rejects_the_rest() {
        let scale = ActionScale::new(&[-2.0, 0.0], &[2.0, 10.0]).unwrap();
        let mut out = Vec::new();
        scale.to_env(&[-1.0, 1.0, 0.5, 0.0], &mut out).unwrap();
        assert_eq!(out, vec![-2.0, 10.0, 1.0, 5.0]);
        scale.to_env_f32(&[1.0, -1.0], &mut out).unwrap();
        assert_eq!(out, vec![2.0, 0.0]);
        // Three values for a width of two: an error, not a silently wrapped row.
        let err = scale.to_env(&[0.0; 3], &mut out).unwrap_err().to_string();
        assert!(err.contains("to_env: 3 policy action values"), "{err}");
        assert!(scale.to_env_f32(&[0.0; 3], &mut out).is_err());
        // A scale built by hand (public fields) with no or mismatched bounds: an error, no panic.
        let empty = ActionScale {
            low: vec![],
            high: vec![],
        };
        assert!(empty.to_env(&[], &mut out).is_err());
        let ragged = ActionScale {
            low: vec![-1.0, -1.0],
            high: vec![1.0],
        };
        assert!(ragged.to_env(&[0.0, 0.0], &mut out).is_err());
    }

    #[test]
    fn ring_overwrites_the_oldest() {
        let rb = filled(5, &[8]);
        assert_eq!(rb.len(), 5);
        let data = rb
            .to_dataset(&ActionScale::new(&[-2.0], &[2.0]).unwrap())
            .unwrap();
        assert_eq!(data.rollouts().len(), 1);
        assert_eq!(
            data.rollouts()[0].observations,
            vec![3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
        );
        assert_eq!(data.rollouts()[0].actions, vec![1.0; 5]);
    }

    #[test]
    fn windows_stay_inside_episodes() {
        let rb = filled(50, &[4, 10, 3, 12]);
        let scale = ActionScale::new(&[-1.0], &[1.0]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let w = rb.sample_windows(64, 5, &scale, &mut rng).unwrap();
        for b in 0..64 {
            let mut s = w.start[b];
            for k in 0..5 {
                assert_eq!(w.targets[k * 64 + b], s + 1.0, "window {b} step {k}");
                s += 1.0;
            }
        }
        assert!(rb.sample_windows(4, 13, &scale, &mut rng).is_err());
        assert_eq!(rb.to_dataset(&scale).unwrap().rollouts().len(), 4);
    }

    #[test]
    fn a_scale_of_another_width_is_refused() {
        let rb = filled(50, &[10]);
        let wide = ActionScale::new(&[-1.0, -2.0], &[1.0, 2.0]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let names_both = |e: RlError| {
            assert!(
                matches!(&e, RlError::Input(m) if m.contains("action scale of width 2")
                    && m.contains("actions have 1")),
                "{e}"
            );
        };
        names_both(rb.sample_windows(4, 2, &wide, &mut rng).unwrap_err());
        names_both(rb.to_dataset(&wide).unwrap_err());
    }
}
