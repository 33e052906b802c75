//! Datasets of rollouts and the batches sampled from them: windows
//! `(s_t, a_t..a_{t+H-1}, s_{t+1}..s_{t+H})` that stay inside one rollout (DyNODE's path loss;
//! with `H = 1`, the one-step transitions of the NN baseline).
//!
//! A dataset is either fixed-step (every transition lasts the model's `dt`: the built-in
//! tasks) or *timed*: each rollout carries the duration of each of its transitions (logged
//! data sampled at irregular times), and its windows carry them along.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{DynamicsError, Result};

/// One rollout: `T + 1` observations, `T` actions and `T` rewards, flat row-major.
/// Action `t` takes observation `t` to observation `t + 1`; `rewards[t]` is its reward.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rollout {
    /// `(T + 1) x obs_dim`.
    pub observations: Vec<f64>,
    /// `T x act_dim`.
    pub actions: Vec<f64>,
    /// `T`.
    pub rewards: Vec<f64>,
}

impl Rollout {
    /// Number of transitions `T`.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// True when the rollout has no transition.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}

/// A collection of rollouts of possibly different lengths, all of one env: fixed-step, or
/// timed (every rollout with the duration of each transition, [`push_timed`](Self::push_timed)).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dataset {
    obs_dim: usize,
    act_dim: usize,
    rollouts: Vec<Rollout>,
    /// Per rollout, the duration of each transition; empty for a fixed-step dataset.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    dts: Vec<Vec<f64>>,
}

/// A batch of `batch` windows of `steps` steps, step-major:
/// `actions[k]` is `[batch, act_dim]` for step `k`, `targets[k]` the observations after it.
#[derive(Clone, Debug, PartialEq)]
pub struct Windows {
    /// Windows in the batch.
    pub batch: usize,
    /// Steps per window.
    pub steps: usize,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// `[batch, obs_dim]`: the first observation of each window.
    pub start: Vec<f64>,
    /// `steps x [batch, act_dim]`, flat.
    pub actions: Vec<f64>,
    /// `steps x [batch, obs_dim]`, flat: the observations after each action.
    pub targets: Vec<f64>,
    /// `steps x [batch]`, flat.
    pub rewards: Vec<f64>,
    /// `steps x [batch]`, flat: the duration of each transition; empty when every transition
    /// lasts the model's `dt` (fixed-step data).
    pub dts: Vec<f64>,
}

impl Windows {
    /// A batch of `batch` windows of `steps` steps with every value 0, to fill in.
    pub fn zeros(batch: usize, steps: usize, obs_dim: usize, act_dim: usize) -> Self {
        Windows {
            batch,
            steps,
            obs_dim,
            act_dim,
            start: vec![0.0; batch * obs_dim],
            actions: vec![0.0; steps * batch * act_dim],
            targets: vec![0.0; steps * batch * obs_dim],
            rewards: vec![0.0; steps * batch],
            dts: Vec::new(),
        }
    }

    /// Actions of step `k`, `[batch, act_dim]`.
    ///
    /// # Panics
    /// When `k >= steps` (or `actions` is shorter than its sizes say; see
    /// [`validate`](Self::validate)).
    #[track_caller]
    pub fn actions_at(&self, k: usize) -> &[f64] {
        self.step_slice("actions_at", &self.actions, k, self.act_dim)
    }

    /// Observations after step `k`, `[batch, obs_dim]`.
    ///
    /// # Panics
    /// When `k >= steps` (or `targets` is shorter than its sizes say; see
    /// [`validate`](Self::validate)).
    #[track_caller]
    pub fn targets_at(&self, k: usize) -> &[f64] {
        self.step_slice("targets_at", &self.targets, k, self.obs_dim)
    }

    /// Step `k`'s `[batch, width]` block of the step-major `values`.
    #[track_caller]
    fn step_slice<'a>(&self, op: &str, values: &'a [f64], k: usize, width: usize) -> &'a [f64] {
        let n = self.batch * width;
        assert!(
            k < self.steps && values.len() >= (k + 1) * n,
            "Windows::{op}: step {k} of windows with {} steps ({} values for batch {} x width \
             {width} per step)",
            self.steps,
            values.len(),
            self.batch
        );
        &values[k * n..(k + 1) * n]
    }

    /// Checks sizes and finiteness (for batches built by hand).
    pub fn validate(&self) -> Result<()> {
        let (b, h, o, a) = (self.batch, self.steps, self.obs_dim, self.act_dim);
        let sizes = [
            ("start", self.start.len(), b * o),
            ("actions", self.actions.len(), h * b * a),
            ("targets", self.targets.len(), h * b * o),
            ("rewards", self.rewards.len(), h * b),
        ];
        for (name, got, want) in sizes {
            if got != want {
                return Err(DynamicsError::Data(format!(
                    "windows `{name}` has {got} values, batch {b} x steps {h} needs {want}"
                )));
            }
        }
        if !self.dts.is_empty() && self.dts.len() != h * b {
            return Err(DynamicsError::Data(format!(
                "windows `dts` has {} values, batch {b} x steps {h} needs {} (or none)",
                self.dts.len(),
                h * b
            )));
        }
        check_finite("windows.start", &self.start)?;
        check_finite("windows.actions", &self.actions)?;
        check_finite("windows.targets", &self.targets)?;
        check_durations("windows.dts", &self.dts)
    }

    /// Durations of step `k`'s transitions, `[batch]`; `None` for fixed-step windows.
    ///
    /// # Panics
    /// When `k >= steps` for timed windows (as [`actions_at`](Self::actions_at)).
    #[track_caller]
    pub fn dts_at(&self, k: usize) -> Option<&[f64]> {
        (!self.dts.is_empty()).then(|| self.step_slice("dts_at", &self.dts, k, 1))
    }
}

/// Checks that every duration is finite and > 0.
pub(crate) fn check_durations(what: &str, dts: &[f64]) -> Result<()> {
    match dts.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
        None => Ok(()),
        Some(i) => Err(DynamicsError::Data(format!(
            "{what}[{i}] is {} (durations must be finite and > 0)",
            dts[i]
        ))),
    }
}

pub(crate) fn check_finite(what: &str, x: &[f64]) -> Result<()> {
    match x.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(DynamicsError::Data(format!(
            "{what}[{i}] is {} (values must be finite)",
            x[i]
        ))),
    }
}

impl Dataset {
    /// An empty dataset for observations of `obs_dim` and actions of `act_dim`.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        Dataset {
            obs_dim,
            act_dim,
            rollouts: Vec::new(),
            dts: Vec::new(),
        }
    }

    /// Adds a rollout after checking its sizes and that every value is finite (a fixed-step
    /// dataset only).
    pub fn push(&mut self, rollout: Rollout) -> Result<()> {
        if self.is_timed() {
            return Err(DynamicsError::Data(
                "a rollout without durations in a timed dataset: use push_timed".into(),
            ));
        }
        self.check_rollout(&rollout)?;
        self.rollouts.push(rollout);
        Ok(())
    }

    /// Adds a rollout with the duration of each of its transitions (`dts[t]`: from
    /// observation `t` to `t + 1`; finite, > 0). A dataset is timed from its first rollout on.
    pub fn push_timed(&mut self, rollout: Rollout, dts: Vec<f64>) -> Result<()> {
        if !self.rollouts.is_empty() && !self.is_timed() {
            return Err(DynamicsError::Data(
                "a timed rollout in a fixed-step dataset".into(),
            ));
        }
        self.check_rollout(&rollout)?;
        if dts.len() != rollout.len() {
            return Err(DynamicsError::Data(format!(
                "rollout with {} transitions has {} durations",
                rollout.len(),
                dts.len()
            )));
        }
        check_durations("rollout.dts", &dts)?;
        self.rollouts.push(rollout);
        self.dts.push(dts);
        Ok(())
    }

    /// Whether the rollouts carry their transitions' durations.
    pub fn is_timed(&self) -> bool {
        !self.dts.is_empty()
    }

    /// The durations of rollout `i`'s transitions (`None`: fixed-step, or no such rollout).
    pub fn dts(&self, i: usize) -> Option<&[f64]> {
        self.dts.get(i).map(Vec::as_slice)
    }

    fn check_rollout(&self, rollout: &Rollout) -> Result<()> {
        let t = rollout.rewards.len();
        if rollout.observations.len() != (t + 1) * self.obs_dim
            || rollout.actions.len() != t * self.act_dim
        {
            return Err(DynamicsError::Data(format!(
                "rollout with {t} rewards has {} observation values (need {}) and {} action \
                 values (need {})",
                rollout.observations.len(),
                (t + 1) * self.obs_dim,
                rollout.actions.len(),
                t * self.act_dim
            )));
        }
        check_finite("rollout.observations", &rollout.observations)?;
        check_finite("rollout.actions", &rollout.actions)?;
        check_finite("rollout.rewards", &rollout.rewards)
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The rollouts.
    pub fn rollouts(&self) -> &[Rollout] {
        &self.rollouts
    }

    /// Total transitions (the paper counts dataset sizes in these "samples").
    pub fn transitions(&self) -> usize {
        self.rollouts.iter().map(Rollout::len).sum()
    }

    /// The first `samples` transitions, in rollout order (the last rollout cut short).
    pub fn first_transitions(&self, samples: usize) -> Dataset {
        let mut out = Dataset::new(self.obs_dim, self.act_dim);
        let mut left = samples;
        for (i, r) in self.rollouts.iter().enumerate() {
            if left == 0 {
                break;
            }
            let t = r.len().min(left);
            out.rollouts.push(Rollout {
                observations: r.observations[..(t + 1) * self.obs_dim].to_vec(),
                actions: r.actions[..t * self.act_dim].to_vec(),
                rewards: r.rewards[..t].to_vec(),
            });
            if let Some(dts) = self.dts(i) {
                out.dts.push(dts[..t].to_vec());
            }
            left -= t;
        }
        out
    }

    /// Number of windows of `steps` steps that fit inside rollouts.
    pub fn window_count(&self, steps: usize) -> usize {
        self.rollouts
            .iter()
            .map(|r| (r.len() + 1).saturating_sub(steps))
            .sum()
    }

    /// `batch` windows of `steps` steps, uniform over all windows inside rollouts.
    pub fn sample_windows(
        &self,
        batch: usize,
        steps: usize,
        rng: &mut impl Rng,
    ) -> Result<Windows> {
        let total = self.window_count(steps);
        if steps == 0 || total == 0 {
            return Err(DynamicsError::Dataset(format!(
                "no window of {steps} steps fits: the longest of {} rollouts has {} transitions",
                self.rollouts.len(),
                self.rollouts.iter().map(Rollout::len).max().unwrap_or(0)
            )));
        }
        let (o, a) = (self.obs_dim, self.act_dim);
        let mut w = Windows::zeros(batch, steps, o, a);
        if self.is_timed() {
            w.dts = vec![0.0; steps * batch];
        }
        for b in 0..batch {
            let (r, t) = self.window_at(rng.random_range(0..total), steps);
            let ro = &self.rollouts[r];
            if let Some(dts) = self.dts(r) {
                for k in 0..steps {
                    w.dts[k * batch + b] = dts[t + k];
                }
            }
            w.start[b * o..(b + 1) * o].copy_from_slice(&ro.observations[t * o..(t + 1) * o]);
            for k in 0..steps {
                let src_a = &ro.actions[(t + k) * a..(t + k + 1) * a];
                w.actions[(k * batch + b) * a..(k * batch + b + 1) * a].copy_from_slice(src_a);
                let src_s = &ro.observations[(t + k + 1) * o..(t + k + 2) * o];
                w.targets[(k * batch + b) * o..(k * batch + b + 1) * o].copy_from_slice(src_s);
                w.rewards[k * batch + b] = ro.rewards[t + k];
            }
        }
        Ok(w)
    }

    /// The `index`-th window of `steps` steps: (rollout, start step).
    fn window_at(&self, mut index: usize, steps: usize) -> (usize, usize) {
        for (r, ro) in self.rollouts.iter().enumerate() {
            let n = (ro.len() + 1).saturating_sub(steps);
            if index < n {
                return (r, index);
            }
            index -= n;
        }
        unreachable!("index below window_count")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn rollout(t: usize, base: f64) -> Rollout {
        // obs = [base + step], action = [step], reward = step.
        Rollout {
            observations: (0..=t).map(|i| base + i as f64).collect(),
            actions: (0..t).map(|i| i as f64).collect(),
            rewards: (0..t).map(|i| i as f64).collect(),
        }
    }

    #[test]
    fn windows_stay_inside_one_rollout() {
        let mut d = Dataset::new(1, 1);
        d.push(rollout(5, 0.0)).unwrap();
        d.push(rollout(2, 100.0)).unwrap();
        d.push(rollout(8, 1000.0)).unwrap();
        assert_eq!(d.transitions(), 15);
        // 3 windows in the first rollout, none in the 2-step one, 6 in the last.
        assert_eq!(d.window_count(3), 9);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let w = d.sample_windows(500, 3, &mut rng).unwrap();
        for b in 0..500 {
            let s0 = w.start[b];
            for k in 0..3 {
                // Consecutive observations of the same rollout.
                assert_eq!(w.targets_at(k)[b], s0 + (k + 1) as f64);
                assert_eq!(w.actions_at(k)[b], s0 % 100.0 + k as f64);
            }
            assert!(
                !(100.0..1000.0).contains(&s0),
                "the 2-step rollout has no 3-window"
            );
        }
        assert!(d.sample_windows(1, 9, &mut rng).is_err());
    }

    #[test]
    #[should_panic(expected = "Windows::actions_at: step 3 of windows with 3 steps")]
    fn actions_at_out_of_range_names_the_step() {
        let _ = Windows::zeros(2, 3, 1, 1).actions_at(3);
    }

    #[test]
    #[should_panic(expected = "Windows::targets_at: step 5 of windows with 2 steps")]
    fn targets_at_out_of_range_names_the_step() {
        let _ = Windows::zeros(2, 2, 1, 1).targets_at(5);
    }

    #[test]
    #[should_panic(expected = "Windows::dts_at: step 2 of windows with 2 steps")]
    fn dts_at_out_of_range_names_the_step() {
        let mut w = Windows::zeros(1, 2, 1, 1);
        w.dts = vec![0.1, 0.1];
        let _ = w.dts_at(2);
    }

    #[test]
    fn bad_rollouts_are_rejected() {
        let mut d = Dataset::new(2, 1);
        assert!(d.push(rollout(3, 0.0)).is_err(), "wrong obs width");
        let mut r = Rollout {
            observations: vec![0.0; 8],
            actions: vec![0.0; 3],
            rewards: vec![0.0; 3],
        };
        r.observations[5] = f64::NAN;
        assert!(
            d.push(r)
                .unwrap_err()
                .to_string()
                .contains("observations[5]")
        );
    }

    #[test]
    fn first_transitions_cuts_the_last_rollout() {
        let mut d = Dataset::new(1, 1);
        d.push(rollout(5, 0.0)).unwrap();
        d.push(rollout(5, 10.0)).unwrap();
        let s = d.first_transitions(7);
        assert_eq!(s.transitions(), 7);
        assert_eq!(s.rollouts()[1].observations, vec![10.0, 11.0, 12.0]);
    }
}
