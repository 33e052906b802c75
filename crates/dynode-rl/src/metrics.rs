//! Metrics: what a run reports, through a sink the caller provides (the experiments crate
//! writes CSV / Rerun; tests collect into a [`VecSink`]).
//!
//! Every value is recorded with the global environment step it belongs to. Names:
//!
//! | name | when |
//! |---|---|
//! | `episode/return`, `episode/length` | at the end of every training episode |
//! | `train/critic_loss`, `train/q` (mean of both critics on the batch), `train/target` (mean critic target) | every `log_every` updates |
//! | `train/actor_loss`, `train/alpha`, `train/alpha_loss`, `train/entropy` (mean `-log pi`) | every `log_every` updates (when the actor updated) |
//! | `model/loss`, `model/reward_loss` | after each model training round (mean over its steps) |
//! | `eval/return` (mean), `eval/return_std`, `eval/return_min`, `eval/return_max` | every `eval.every` steps |

/// Receives metrics.
pub trait MetricsSink {
    /// One value of metric `name` at environment step `step`.
    fn record(&mut self, step: u64, name: &str, value: f64);
}

/// Discards everything.
#[derive(Clone, Copy, Debug, Default)]
pub struct NullSink;

impl MetricsSink for NullSink {
    fn record(&mut self, _step: u64, _name: &str, _value: f64) {}
}

/// Keeps every record in memory (tests, small runs).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VecSink {
    /// `(step, name, value)` in recording order.
    pub records: Vec<(u64, String, f64)>,
}

impl VecSink {
    /// An empty sink.
    pub fn new() -> Self {
        Self::default()
    }

    /// `(step, value)` of every record of `name`.
    pub fn series(&self, name: &str) -> Vec<(u64, f64)> {
        self.records
            .iter()
            .filter(|(_, n, _)| n == name)
            .map(|&(s, _, v)| (s, v))
            .collect()
    }

    /// The last value of `name`.
    pub fn last(&self, name: &str) -> Option<f64> {
        self.records
            .iter()
            .rev()
            .find(|(_, n, _)| n == name)
            .map(|r| r.2)
    }
}

impl MetricsSink for VecSink {
    fn record(&mut self, step: u64, name: &str, value: f64) {
        self.records.push((step, name.to_string(), value));
    }
}

impl<S: MetricsSink + ?Sized> MetricsSink for &mut S {
    fn record(&mut self, step: u64, name: &str, value: f64) {
        (**self).record(step, name, value);
    }
}
