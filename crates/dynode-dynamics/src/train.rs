//! The training loop: steps a model on a dataset, reporting metrics through a callback that may
//! stop early; non-finite losses stop it with an error naming the iteration and the op.

use std::ops::ControlFlow;

use crate::dataset::Dataset;
use crate::error::Result;
use crate::model::{DynamicsModel, TrainMetrics};

/// How a [`train`] call ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainSummary {
    /// Iterations the model has done in all (resumed runs count earlier ones).
    pub iterations: u64,
    /// The last step's metrics, if any step ran.
    pub last: Option<TrainMetrics>,
    /// The callback asked to stop.
    pub stopped_early: bool,
}

/// Trains `model` on `data` until it has done `iterations` steps in all (so a restored model
/// continues where its checkpoint left off). `on_step` sees every step's metrics and can
/// return `ControlFlow::Break(())` to stop (e.g. to write a checkpoint and exit).
pub fn train(
    model: &mut dyn DynamicsModel,
    data: &Dataset,
    iterations: u64,
    mut on_step: impl FnMut(&TrainMetrics) -> ControlFlow<()>,
) -> Result<TrainSummary> {
    let mut last = None;
    while model.iteration() < iterations {
        let m = model.train_step(data)?;
        last = Some(m);
        if on_step(&m).is_break() {
            return Ok(TrainSummary {
                iterations: model.iteration(),
                last,
                stopped_early: true,
            });
        }
    }
    Ok(TrainSummary {
        iterations: model.iteration(),
        last,
        stopped_early: false,
    })
}
