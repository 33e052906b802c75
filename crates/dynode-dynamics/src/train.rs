//! The training loop: steps a model on a dataset until it has done its iterations, showing
//! every step to a callback that logs, checkpoints, or stops it; non-finite losses stop it
//! with an error naming the iteration and the op.

use std::ops::ControlFlow;

use crate::dataset::Dataset;
use crate::error::Result;
use crate::model::{DynamicsModel, TrainMetrics};

/// How a [`train`] call ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainSummary<B = ()> {
    /// Iterations the model has done in all (resumed runs count earlier ones).
    pub iterations: u64,
    /// The last step's metrics, if any step ran.
    pub last: Option<TrainMetrics>,
    /// What the callback stopped the loop with, if it did.
    pub stopped: Option<B>,
}

/// Trains `model` on `data` until it has done `iterations` steps in all (so a restored model
/// continues where its checkpoint left off). `on_step` sees the model and every step's metrics
/// and can return `ControlFlow::Break(b)` to stop (e.g. after writing a checkpoint, or with
/// the error a checkpoint write returned); `b` comes back in [`TrainSummary::stopped`].
///
/// ```
/// # use dynode_dynamics::{Dataset, ModelConfig, Rollout, build_model, train};
/// # use std::ops::ControlFlow;
/// let mut data = Dataset::new(1, 1);
/// data.push(Rollout { observations: vec![0.0, 0.1, 0.3], actions: vec![1.0, 1.0],
///                     rewards: vec![0.0; 2] }).unwrap();
/// let mut config = ModelConfig::nn();
/// config.hidden = vec![8];
/// let mut model = build_model(&config, 1, 1, 0.1).unwrap();
/// let mut losses = Vec::new();
/// let summary = train(model.as_mut(), &data, 10, |_model, m| {
///     losses.push(m.loss);
///     if m.iteration == 4 { ControlFlow::Break("stopped at 4") } else { ControlFlow::Continue(()) }
/// })
/// .unwrap();
/// assert_eq!((summary.iterations, summary.stopped, losses.len()), (4, Some("stopped at 4"), 4));
/// ```
pub fn train<B>(
    model: &mut dyn DynamicsModel,
    data: &Dataset,
    iterations: u64,
    mut on_step: impl FnMut(&dyn DynamicsModel, &TrainMetrics) -> ControlFlow<B>,
) -> Result<TrainSummary<B>> {
    let mut last = None;
    while model.iteration() < iterations {
        let m = model.train_step(data)?;
        last = Some(m);
        if let ControlFlow::Break(b) = on_step(&*model, &m) {
            return Ok(TrainSummary {
                iterations: model.iteration(),
                last,
                stopped: Some(b),
            });
        }
    }
    Ok(TrainSummary {
        iterations: model.iteration(),
        last,
        stopped: None,
    })
}
