//! The default layout of a model run's recording: a Rerun blueprint sent with the recording
//! (the Rust SDK's `re_sdk::blueprint`, stored first in the `.rrd`), so that the viewer opens on
//! the training loss, the gradient norm and the MPE vs horizon (top row), the env drawings of
//! the real and the imagined sequence 0 side by side (beside them) and one plot per state
//! dimension with the true and the predicted series of sequence 0 (bottom grid), on the
//! [`timelines::OVERVIEW`] timeline, playing the eval steps in a loop.
//!
//! The series styles ([`log_series_styles`]) name and colour the curves of each plot.

use anyhow::Result;
use re_sdk::RecordingStream;
use re_sdk::blueprint::components::{LoopMode, PanelState, PlayState};
use re_sdk::blueprint::{
    Blueprint, BlueprintActivation, BlueprintPanel, ContainerLike, Grid, Horizontal,
    SelectionPanel, Spatial2DView, TimePanel, TimeSeriesView, Vertical,
};
use re_sdk::time::TimeInt;
use re_sdk_types::archetypes::SeriesLines;
use re_sdk_types::components::Color;

use super::{entities, timelines};

/// The colour of the true series (and of the cumulative MPE): light grey.
const TRUE_RGB: [u8; 3] = [200, 200, 200];
/// The colour of the predicted series (and of the per-step error): orange.
const PREDICTED_RGB: [u8; 3] = [255, 140, 30];

/// Sends the default layout of a model run whose state dimensions are `dims`, with eval
/// sequences of `steps` steps; `phase_space` adds the phase-space view (mountain car).
pub(super) fn send(
    rec: &RecordingStream,
    dims: &[String],
    steps: usize,
    phase_space: bool,
) -> Result<()> {
    let series = |name: &str, origin: &str| -> ContainerLike {
        TimeSeriesView::new(name).with_origin(origin).into()
    };
    let drawing = |name: &str, origin: &str| -> ContainerLike {
        Spatial2DView::new(name).with_origin(origin).into()
    };
    let top = Horizontal::new([
        series("training loss", entities::LOSS),
        series("gradient norm", entities::GRAD_NORM),
        series("MPE vs horizon", entities::MPE),
        drawing("real (sequence 0)", entities::REAL),
        drawing("imagined (sequence 0)", entities::IMAGINED),
    ]);
    let mut cells: Vec<ContainerLike> = dims
        .iter()
        .map(|d| {
            series(
                &format!("{d}: true vs predicted"),
                &entities::eval_dim(0, d),
            )
        })
        .collect();
    if phase_space {
        cells.push(drawing("phase space (velocity x10)", entities::PHASE_SPACE));
    }
    let columns = grid_columns(cells.len());
    let grid = Grid::new(cells).with_grid_columns(columns);
    let root = Vertical::new([top.into(), grid.into()]).with_row_shares([1.0, 2.0]);
    let time = TimePanel::new()
        .with_state(PanelState::Collapsed)
        .with_timeline(timelines::OVERVIEW)
        .with_time_selection(TimeInt::new_temporal(0)..=TimeInt::new_temporal(steps as i64))
        .with_loop_mode(LoopMode::Selection)
        .with_play_state(PlayState::Playing);
    Blueprint::new(root)
        .with_auto_views(false)
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(time)
        .send(
            rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )?;
    Ok(())
}

/// The columns of a grid of `n` plots: all in one row up to 3, else a near-square grid of at
/// least 3 columns.
fn grid_columns(n: usize) -> u32 {
    let side = (1..=n).find(|c| c * c >= n).unwrap_or(1);
    n.min(side.max(3)).max(1) as u32
}

/// Logs the static series styles: `true` and `predicted` of every dimension and sequence, and
/// the two MPE curves, each named and coloured.
pub(super) fn log_series_styles(
    rec: &RecordingStream,
    sequences: usize,
    dims: &[String],
) -> Result<()> {
    let style = |name: &str, [r, g, b]: [u8; 3]| {
        SeriesLines::new()
            .with_names([name])
            .with_colors([Color::from_rgb(r, g, b)])
    };
    rec.log_static(entities::MPE_UP_TO, &style("MPE up to horizon", TRUE_RGB))?;
    rec.log_static(
        entities::MPE_PER_STEP,
        &style("error at horizon", PREDICTED_RGB),
    )?;
    for i in 0..sequences {
        for d in dims {
            let base = entities::eval_dim(i, d);
            rec.log_static(format!("{base}/true"), &style("true", TRUE_RGB))?;
            rec.log_static(
                format!("{base}/predicted"),
                &style("predicted", PREDICTED_RGB),
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::grid_columns;

    #[test]
    fn grids_are_at_most_three_wide_until_near_square() {
        let cols: Vec<u32> = [1, 2, 3, 4, 5, 9, 17, 24].map(grid_columns).to_vec();
        assert_eq!(cols, [1, 2, 3, 3, 3, 3, 5, 5]);
    }
}
