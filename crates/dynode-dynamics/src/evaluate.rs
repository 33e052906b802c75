//! The paper's evaluation: open-loop prediction of held-out sequences from their true first
//! state through their recorded actions, scored by the mean prediction error (MPE).

use serde::{Deserialize, Serialize};

use crate::dataset::{Rollout, check_durations, check_finite};
use crate::error::{DynamicsError, Result};
use crate::model::DynamicsModel;

/// Held-out sequences of one length (paper: 10 random-policy sequences of 200 steps from fresh
/// resets, the same for every model), stored step-major for one batched rollout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalSet {
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Steps per sequence.
    pub steps: usize,
    /// Number of sequences.
    pub sequences: usize,
    /// `[sequences, obs_dim]`: the true first observation of each sequence.
    pub start: Vec<f64>,
    /// `steps x [sequences, act_dim]`.
    pub actions: Vec<f64>,
    /// `steps x [sequences, obs_dim]`: the true observations after each action.
    pub observations: Vec<f64>,
    /// `steps x [sequences]`: how long each action was held (data logged at irregular
    /// times); empty when every step lasts the model's `dt`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dts: Vec<f64>,
}

impl EvalSet {
    /// The first `steps` steps of each rollout (each must have at least that many).
    pub fn from_rollouts(
        rollouts: &[Rollout],
        obs_dim: usize,
        act_dim: usize,
        steps: usize,
    ) -> Result<Self> {
        let n = rollouts.len();
        if n == 0 || steps == 0 {
            return Err(DynamicsError::Data(format!(
                "an evaluation set needs at least one sequence and one step ({n} rollouts, \
                 steps {steps})"
            )));
        }
        let mut set = EvalSet {
            obs_dim,
            act_dim,
            steps,
            sequences: n,
            start: vec![0.0; n * obs_dim],
            actions: vec![0.0; steps * n * act_dim],
            observations: vec![0.0; steps * n * obs_dim],
            dts: Vec::new(),
        };
        for (i, r) in rollouts.iter().enumerate() {
            if r.len() < steps
                || r.observations.len() != (r.len() + 1) * obs_dim
                || r.actions.len() != r.len() * act_dim
            {
                return Err(DynamicsError::Data(format!(
                    "evaluation rollout {i} has {} transitions (need {steps}) or the wrong \
                     widths",
                    r.len()
                )));
            }
            let (o, a) = (obs_dim, act_dim);
            set.start[i * o..(i + 1) * o].copy_from_slice(&r.observations[..o]);
            for k in 0..steps {
                set.actions[(k * n + i) * a..(k * n + i + 1) * a]
                    .copy_from_slice(&r.actions[k * a..(k + 1) * a]);
                set.observations[(k * n + i) * o..(k * n + i + 1) * o]
                    .copy_from_slice(&r.observations[(k + 1) * o..(k + 2) * o]);
            }
        }
        check_finite("evaluation observations", &set.observations)?;
        Ok(set)
    }

    /// This set with the durations of its steps: `dts[i]` holds (at least) the first `steps`
    /// durations of sequence `i`.
    pub fn with_durations(mut self, dts: &[&[f64]]) -> Result<Self> {
        let (n, h) = (self.sequences, self.steps);
        if dts.len() != n || dts.iter().any(|d| d.len() < h) {
            return Err(DynamicsError::Data(format!(
                "durations for {} sequences (need {n}, each of at least {h} steps)",
                dts.len()
            )));
        }
        self.dts = (0..h).flat_map(|k| dts.iter().map(move |d| d[k])).collect();
        check_durations("evaluation durations", &self.dts)?;
        Ok(self)
    }
}

/// Prediction errors of a model on an [`EvalSet`], in observation units.
///
/// A diverged model's errors are infinite or NaN, a legitimate result: JSON has no such numbers
/// (serde_json writes `null`), so the fields read `null` back as NaN ([`null_as_nan`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Mean of `|s - ŝ|` over dimensions, steps and sequences: the paper's MPE.
    #[serde(deserialize_with = "null_as_nan::f64")]
    pub mpe: f64,
    /// The same with each dimension's error divided by that dimension's std over the set.
    #[serde(deserialize_with = "null_as_nan::f64")]
    pub normalized_mpe: f64,
    /// Mean error at each step `1..=steps` (over dimensions and sequences).
    #[serde(deserialize_with = "null_as_nan::vec")]
    pub per_step: Vec<f64>,
    /// MPE of the first `h` steps, for `h = 1..=steps` (error vs prediction length).
    #[serde(deserialize_with = "null_as_nan::vec")]
    pub mpe_up_to: Vec<f64>,
    /// Mean error per observation dimension.
    #[serde(deserialize_with = "null_as_nan::vec")]
    pub per_dim: Vec<f64>,
    /// MPE of each sequence.
    #[serde(deserialize_with = "null_as_nan::vec")]
    pub per_sequence: Vec<f64>,
}

/// Serde readers for `f64` fields that may legitimately be non-finite: JSON writers such as
/// serde_json write NaN and infinities as `null`, which these read back as NaN (an infinity
/// therefore comes back as NaN: still "not a number one can use", and readable).
pub mod null_as_nan {
    use serde::{Deserialize, Deserializer};

    /// An `f64`, `null` read as NaN.
    pub fn f64<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    /// A `Vec<f64>`, each `null` read as NaN.
    pub fn vec<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        let v = Vec::<Option<f64>>::deserialize(d)?;
        Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
    }
}

/// Predicts every sequence open-loop from its true first observation and scores it.
pub fn evaluate(model: &dyn DynamicsModel, set: &EvalSet) -> Result<EvalReport> {
    if model.obs_dim() != set.obs_dim || model.act_dim() != set.act_dim {
        return Err(DynamicsError::Data(format!(
            "evaluation set has obs_dim {}, act_dim {}; the model obs_dim {}, act_dim {}",
            set.obs_dim,
            set.act_dim,
            model.obs_dim(),
            model.act_dim()
        )));
    }
    Ok(score(set, &predict(model, set)?))
}

/// The model's open-loop predictions of every sequence of the set, `steps x [sequences,
/// obs_dim]` (over each step's own duration when the set has them).
pub fn predict(model: &dyn DynamicsModel, set: &EvalSet) -> Result<Vec<f64>> {
    if set.dts.is_empty() {
        model.rollout(&set.start, &set.actions, set.sequences)
    } else {
        model.rollout_timed(&set.start, &set.actions, &set.dts, set.sequences)
    }
}

/// Scores predictions `steps x [sequences, obs_dim]` against the set.
///
/// # Panics
/// If `pred` does not hold `steps x sequences x obs_dim` values (a programming error:
/// [`predict`] returns exactly that many).
pub fn score(set: &EvalSet, pred: &[f64]) -> EvalReport {
    let (h, n, o) = (set.steps, set.sequences, set.obs_dim);
    assert_eq!(
        pred.len(),
        h * n * o,
        "score: {} predicted values for {h} steps x {n} sequences x {o} dims",
        pred.len()
    );
    let mut per_step = vec![0.0; h];
    let mut per_dim = vec![0.0; o];
    let mut per_sequence = vec![0.0; n];
    for k in 0..h {
        for i in 0..n {
            for j in 0..o {
                let idx = (k * n + i) * o + j;
                let e = (set.observations[idx] - pred[idx]).abs();
                per_step[k] += e;
                per_dim[j] += e;
                per_sequence[i] += e;
            }
        }
    }
    per_step.iter_mut().for_each(|e| *e /= (n * o) as f64);
    per_dim.iter_mut().for_each(|e| *e /= (n * h) as f64);
    per_sequence.iter_mut().for_each(|e| *e /= (h * o) as f64);
    let mpe = per_step.iter().sum::<f64>() / h as f64;
    let mut mpe_up_to = Vec::with_capacity(h);
    let mut acc = 0.0;
    for (k, e) in per_step.iter().enumerate() {
        acc += e;
        mpe_up_to.push(acc / (k + 1) as f64);
    }
    // Std of each dimension over every true observation of the set.
    let count = (h * n) as f64;
    let normalized_mpe = (0..o)
        .map(|j| {
            let vals = (0..h * n).map(|r| set.observations[r * o + j]);
            let mean = vals.clone().sum::<f64>() / count;
            let var = vals.map(|v| (v - mean) * (v - mean)).sum::<f64>() / count;
            let std = var.sqrt();
            per_dim[j] / if std > 1e-12 { std } else { 1.0 }
        })
        .sum::<f64>()
        / o as f64;
    EvalReport {
        mpe,
        normalized_mpe,
        per_step,
        mpe_up_to,
        per_dim,
        per_sequence,
    }
}

/// The "no change" baseline: predicts that every observation stays at the first one.
pub fn constant_prediction(set: &EvalSet) -> Vec<f64> {
    let mut out = Vec::with_capacity(set.observations.len());
    for _ in 0..set.steps {
        out.extend_from_slice(&set.start);
    }
    out
}
