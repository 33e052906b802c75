//! Rerun recordings (`recording.rrd`, written with the Rerun SDK 0.36.3, crates `re_sdk` and
//! `re_sdk_types`; open with the Rerun viewer 0.36 or newer, e.g.
//! `pip install rerun-sdk==0.46.*` then `rerun FILE`).
//!
//! Entity layout of a run's recording ([`entities`]):
//! - `train/loss`, `train/grad_norm`: scalars on the `step` timeline (training iteration);
//! - `mpe/up_to`, `mpe/per_step`: MPE vs horizon (cumulative, and the error at each horizon) on
//!   the `horizon` timeline, children of `mpe` (one plot);
//! - `eval/seq<i>/<dim>/true` and `.../predicted`: true vs predicted observation per state
//!   dimension for each held-out sequence, on the `eval_step` timeline, children of
//!   `eval/seq<i>/<dim>` (one plot);
//! - `real/...` and `imagined/...`: the env drawing of the true sequence 0 and of the model's
//!   open-loop prediction of it, side by side, on `eval_step`;
//! - mountain car only: `phase_space/training` (the training points), `phase_space/true` and
//!   `phase_space/reconstructed` (sequence 0), position on x and velocity x 10 on y;
//! - `config`: the run's config as a text document.
//!
//! Every row on `step`, `horizon` or `eval_step` is also on the `overview` timeline, at the
//! same value, and the recording carries a blueprint (its default layout, `record/layout.rs`)
//! that opens the viewer on `overview` with one panel each for the loss, the gradient norm,
//! the MPE vs horizon, the real and imagined drawings, and true vs predicted per dimension
//! (sequence 0); the other sequences and the config are in the streams tree, a click away.
//!
//! An agent run's recording ([`write_agent_recording`]) holds every metric (`episode/return`,
//! `eval/return`, `train/critic_loss`, `model/loss`, ...) as scalars on the `step` timeline
//! (env steps), and `config`. Figure 3's recording (`fig3.rrd`, [`crate::fig3`]) holds the
//! phase space: `phase_space/training`, `phase_space/true`, `phase_space/<model>`.
//! These two keep the viewer's default (heuristic) layout.
//!
//! Every writer goes through [`write_recording`] (application id `dynode`, a file sink on a
//! temporary file renamed over `path` once flushed) and names its timelines from [`timelines`].

use std::path::Path;

use anyhow::{Context, Result};
use dynode_dynamics::EvalSet;
use dynode_envs::{Drawing, Shape, Trajectory};
use re_sdk::RecordingStream;
use re_sdk_types::archetypes::{LineStrips2D, Points2D, Scalars, TextDocument};
use re_sdk_types::components::Color;

use crate::config::agent::AgentRunSpec;
use crate::config::{RunSpec, to_ron};
use crate::results::{AgentMetric, MetricsRow, RunSummary};

mod layout;

/// The timelines of the recordings.
pub mod timelines {
    /// Training iterations (model runs) or env steps (agent runs).
    pub const STEP: &str = "step";
    /// Open-loop horizon of the MPE curves (1-based).
    pub const HORIZON: &str = "horizon";
    /// Step of the held-out sequences (0: their start).
    pub const EVAL_STEP: &str = "eval_step";
    /// A model run's every series at once: each row of [`STEP`], [`HORIZON`] and [`EVAL_STEP`]
    /// is also on this timeline, at the same value, so that the default layout (opened on it)
    /// shows the loss, the MPE curve, the eval sequences and the drawings together.
    pub const OVERVIEW: &str = "overview";
}

/// The entity paths of a model run's recording.
pub mod entities {
    /// Training loss, on `step`.
    pub const LOSS: &str = "train/loss";
    /// Gradient norm, on `step`.
    pub const GRAD_NORM: &str = "train/grad_norm";
    /// Parent of the two MPE curves (one plot).
    pub const MPE: &str = "mpe";
    /// Cumulative MPE up to each horizon, on `horizon`.
    pub const MPE_UP_TO: &str = "mpe/up_to";
    /// Error at each horizon, on `horizon`.
    pub const MPE_PER_STEP: &str = "mpe/per_step";
    /// The env drawing of held-out sequence 0, on `eval_step`.
    pub const REAL: &str = "real";
    /// The env drawing of the model's open-loop prediction of sequence 0, on `eval_step`.
    pub const IMAGINED: &str = "imagined";
    /// Mountain car's phase space (static).
    pub const PHASE_SPACE: &str = "phase_space";

    /// Parent of the `true` and `predicted` series of state dimension `dim` of held-out
    /// sequence `seq` (one plot), on `eval_step`.
    pub fn eval_dim(seq: usize, dim: &str) -> String {
        format!("eval/seq{seq}/{dim}")
    }
}

/// The entity holding a run's config (a text document).
pub const CONFIG_ENTITY: &str = "config";

/// The Rerun application id of every recording.
const APPLICATION_ID: &str = "dynode";

/// Writes the recording `recording_id` to `path`, atomically: a file sink on a temporary file
/// beside it, filled by `log`, flushed, then renamed over `path`. Errors name the file.
pub fn write_recording(
    path: &Path,
    recording_id: String,
    log: impl FnOnce(&RecordingStream) -> Result<()>,
) -> Result<()> {
    let tmp = path.with_extension("rrd.tmp");
    let rec = re_sdk::RecordingStreamBuilder::new(APPLICATION_ID)
        .recording_id(recording_id)
        .save(&tmp)
        .with_context(|| format!("creating Rerun recording {}", tmp.display()))?;
    log(&rec).with_context(|| format!("logging to {}", tmp.display()))?;
    rec.flush_blocking()
        .with_context(|| format!("flushing {}", tmp.display()))?;
    drop(rec);
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

/// Logs a run's spec as the static text document [`CONFIG_ENTITY`] (its `config.ron` text).
fn log_config(rec: &RecordingStream, spec: &impl serde::Serialize) -> Result<()> {
    rec.log_static(CONFIG_ENTITY, &TextDocument::new(to_ron(spec)))?;
    Ok(())
}

/// Logs the training data of a phase-space view as the static points `phase_space/training`.
fn log_phase_training(rec: &RecordingStream, pts: Vec<[f32; 2]>) -> Result<()> {
    rec.log_static(
        "phase_space/training",
        &Points2D::new(pts)
            .with_radii([0.004])
            .with_colors([Color::from_unmultiplied_rgba(120, 120, 120, 90)]),
    )?;
    Ok(())
}

/// Velocity is scaled by this in the MountainCar phase-space view, so both axes are visible.
pub const PHASE_VELOCITY_SCALE: f64 = 10.0;

fn color(c: dynode_envs::Color) -> Color {
    let [r, g, b, a] = c.0;
    Color::from_unmultiplied_rgba(r, g, b, a)
}

/// Logs a [`Drawing`] under `root`, one entity per shape.
pub fn log_drawing(rec: &RecordingStream, root: &str, d: &Drawing) -> Result<()> {
    for (i, s) in d.shapes.iter().enumerate() {
        match s {
            Shape::Line {
                from,
                to,
                width,
                color: c,
                label,
            } => rec.log(
                format!("{root}/{i}_{label}"),
                &LineStrips2D::new([[
                    [from[0] as f32, from[1] as f32],
                    [to[0] as f32, to[1] as f32],
                ]])
                .with_radii([(*width as f32) / 2.0])
                .with_colors([color(*c)]),
            )?,
            Shape::Rect {
                center,
                half_size,
                angle,
                color: c,
                label,
            } => {
                let (sn, cs) = angle.sin_cos();
                let corner = |sx: f64, sy: f64| {
                    let (x, y) = (sx * half_size[0], sy * half_size[1]);
                    [
                        (center[0] + cs * x - sn * y) as f32,
                        (center[1] + sn * x + cs * y) as f32,
                    ]
                };
                let pts = [
                    corner(-1.0, -1.0),
                    corner(1.0, -1.0),
                    corner(1.0, 1.0),
                    corner(-1.0, 1.0),
                    corner(-1.0, -1.0),
                ];
                rec.log(
                    format!("{root}/{i}_{label}"),
                    &LineStrips2D::new([pts]).with_colors([color(*c)]),
                )?
            }
            Shape::Circle {
                center,
                radius,
                color: c,
                label,
            } => rec.log(
                format!("{root}/{i}_{label}"),
                &Points2D::new([[center[0] as f32, center[1] as f32]])
                    .with_radii([*radius as f32])
                    .with_colors([color(*c)]),
            )?,
            Shape::Polyline {
                points,
                width,
                color: c,
                label,
            } => rec.log(
                format!("{root}/{i}_{label}"),
                &LineStrips2D::new([points
                    .iter()
                    .map(|p| [p[0] as f32, p[1] as f32])
                    .collect::<Vec<_>>()])
                .with_radii([(*width as f32) / 2.0])
                .with_colors([color(*c)]),
            )?,
        }
    }
    Ok(())
}

/// Observation `k` (after action `k`) of sequence `i` of an eval set's layout
/// (`horizon x [sequences, obs_dim]`).
fn obs_at<'a>(flat: &'a [f64], set: &EvalSet, k: usize, i: usize) -> &'a [f64] {
    let o = set.obs_dim;
    let at = (k * set.sequences + i) * o;
    &flat[at..at + o]
}

/// Writes a run's recording to `path` (atomically: a temporary file, then a rename).
pub fn write_run_recording(
    path: &Path,
    spec: &RunSpec,
    metrics: &[MetricsRow],
    summary: &RunSummary,
    set: &EvalSet,
    pred: &[f64],
    train: &[Trajectory],
) -> Result<()> {
    let id = format!(
        "{}-{}-n{}-seed{}",
        spec.task,
        spec.model.name(),
        spec.samples,
        spec.seed
    );
    write_recording(path, id, |rec| {
        log_run(rec, spec, metrics, summary, set, pred, train)
    })
}

fn log_run(
    rec: &RecordingStream,
    spec: &RunSpec,
    metrics: &[MetricsRow],
    summary: &RunSummary,
    set: &EvalSet,
    pred: &[f64],
    train: &[Trajectory],
) -> Result<()> {
    log_config(rec, spec)?;
    // Logged data name their state columns, and have no env to draw.
    let names = match &spec.logs {
        Some(l) => l.source.state.clone(),
        None => crate::tasks::task_info(&spec.task)?.observation_spec.names,
    };
    let dims: Vec<String> = (0..set.obs_dim)
        .map(|d| names.get(d).cloned().unwrap_or_else(|| format!("dim{d}")))
        .collect();
    let mountaincar = spec.logs.is_none() && spec.task == "mountaincar-continuous";
    layout::send(rec, &dims, set.steps, mountaincar)?;
    layout::log_series_styles(rec, set.sequences, &dims)?;
    for r in metrics {
        at(rec, timelines::STEP, r.iteration as i64);
        rec.log(entities::LOSS, &Scalars::single(r.loss))?;
        rec.log(entities::GRAD_NORM, &Scalars::single(r.grad_norm))?;
    }
    rec.reset_time();
    for (h, (cum, per)) in summary
        .eval
        .mpe_up_to
        .iter()
        .zip(&summary.eval.per_step)
        .enumerate()
    {
        at(rec, timelines::HORIZON, (h + 1) as i64);
        rec.log(entities::MPE_UP_TO, &Scalars::single(*cum))?;
        rec.log(entities::MPE_PER_STEP, &Scalars::single(*per))?;
    }
    rec.reset_time();
    for i in 0..set.sequences {
        for k in 0..=set.steps {
            at(rec, timelines::EVAL_STEP, k as i64);
            let (t, p): (&[f64], &[f64]) = if k == 0 {
                let s = &set.start[i * set.obs_dim..(i + 1) * set.obs_dim];
                (s, s)
            } else {
                (
                    obs_at(&set.observations, set, k - 1, i),
                    obs_at(pred, set, k - 1, i),
                )
            };
            for (d, name) in dims.iter().enumerate() {
                let base = entities::eval_dim(i, name);
                rec.log(format!("{base}/true"), &Scalars::single(t[d]))?;
                rec.log(format!("{base}/predicted"), &Scalars::single(p[d]))?;
            }
        }
    }
    // Drawings of the real and imagined sequence 0.
    let env = match &spec.logs {
        Some(_) => None,
        None => Some(crate::tasks::make(&spec.task)?),
    };
    for k in 0..=set.steps {
        let Some(env) = &env else { break };
        at(rec, timelines::EVAL_STEP, k as i64);
        let (t, p): (&[f64], &[f64]) = if k == 0 {
            (&set.start[..set.obs_dim], &set.start[..set.obs_dim])
        } else {
            (
                obs_at(&set.observations, set, k - 1, 0),
                obs_at(pred, set, k - 1, 0),
            )
        };
        log_drawing(rec, entities::REAL, &env.draw_observation(t)?)?;
        // A diverged prediction cannot be drawn: skip the frame rather than fail the run.
        if let Ok(d) = env.draw_observation(p) {
            log_drawing(rec, entities::IMAGINED, &d)?;
        }
    }
    rec.reset_time();
    if mountaincar {
        let scale = |o: &[f64]| [o[0] as f32, (o[1] * PHASE_VELOCITY_SCALE) as f32];
        let pts: Vec<[f32; 2]> = train
            .iter()
            .flat_map(|t| t.observations.chunks(t.obs_dim).map(scale))
            .collect();
        log_phase_training(rec, pts)?;
        let seq = |flat: &[f64]| -> Vec<[f32; 2]> {
            std::iter::once(scale(&set.start[..set.obs_dim]))
                .chain((0..set.steps).map(|k| scale(obs_at(flat, set, k, 0))))
                .collect()
        };
        rec.log_static(
            "phase_space/true",
            &LineStrips2D::new([seq(&set.observations)])
                .with_colors([Color::from_rgb(200, 200, 200)]),
        )?;
        rec.log_static(
            "phase_space/reconstructed",
            &LineStrips2D::new([seq(pred)]).with_colors([Color::from_rgb(220, 60, 30)]),
        )?;
    }
    Ok(())
}

/// Sets the time of the next rows on `timeline` and on [`timelines::OVERVIEW`], the timeline
/// the default layout shows (so the loss, the MPE curve and the eval sequences plot together).
fn at(rec: &RecordingStream, timeline: &'static str, t: i64) {
    rec.set_time_sequence(timeline, t);
    rec.set_time_sequence(timelines::OVERVIEW, t);
}

/// Writes an agent run's recording to `path` (atomically): its config as a text document, and
/// every metric of `metrics.csv` as a scalar entity named like the metric (`eval/return`,
/// `episode/return`, `train/critic_loss`, ...) on the `step` timeline (env steps).
pub fn write_agent_recording(
    path: &Path,
    spec: &AgentRunSpec,
    metrics: &[AgentMetric],
) -> Result<()> {
    let id = format!(
        "{}-{}-seed{}",
        spec.task,
        spec.rl.algorithm.name(),
        spec.rl.seed
    );
    write_recording(path, id, |rec| {
        log_config(rec, spec)?;
        for m in metrics {
            rec.set_time_sequence(timelines::STEP, m.step as i64);
            rec.log(m.name.as_str(), &Scalars::single(m.value))?;
        }
        Ok(())
    })
}

/// Writes Figure 3's phase-space recording to `path` (atomically): `phase_space/training`
/// (points) and one line strip per trajectory, `phase_space/<name>` (`true`, then each
/// model's reconstruction); position on x, velocity x [`PHASE_VELOCITY_SCALE`] on y.
pub fn write_phase_space_recording(
    path: &Path,
    training: &[(f64, f64)],
    lines: &[(String, Vec<(f64, f64)>)],
) -> Result<()> {
    let scale = |&(x, v): &(f64, f64)| [x as f32, (v * PHASE_VELOCITY_SCALE) as f32];
    let palette = [
        Color::from_rgb(200, 200, 200),
        Color::from_rgb(31, 119, 180),
        Color::from_rgb(220, 60, 30),
        Color::from_rgb(44, 160, 44),
        Color::from_rgb(148, 103, 189),
    ];
    write_recording(path, "fig3".to_string(), |rec| {
        log_phase_training(rec, training.iter().map(scale).collect())?;
        for (k, (name, pts)) in lines.iter().enumerate() {
            rec.log_static(
                format!("phase_space/{name}"),
                &LineStrips2D::new([pts.iter().map(scale).collect::<Vec<_>>()])
                    .with_colors([palette[k % palette.len()]]),
            )?;
        }
        Ok(())
    })
}

/// Calls `f` on every chunk of the recording at `path` with the kind of its store (the
/// recording's data, or the blueprint of its layout), in file order.
fn for_each_chunk(
    path: &Path,
    mut f: impl FnMut(re_sdk::StoreKind, &re_sdk::log::Chunk),
) -> Result<()> {
    use re_sdk::external::re_log_encoding::DecoderApp;
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let decoder = DecoderApp::decode_eager(std::io::BufReader::new(file))
        .with_context(|| format!("{} is not a Rerun recording", path.display()))?;
    for msg in decoder {
        let msg = msg.with_context(|| format!("decoding {}", path.display()))?;
        let re_sdk::log::LogMsg::ArrowMsg(store, arrow) = msg else {
            continue;
        };
        let chunk = re_sdk::log::Chunk::from_arrow_msg(&arrow)
            .with_context(|| format!("decoding a chunk of {}", path.display()))?;
        f(store.kind(), &chunk);
    }
    Ok(())
}

/// Decodes the scalars of a recording: for each entity path with [`Scalars`], its
/// `(time on timeline, value)` pairs, in file order. Used by tests to check that logged values
/// come back, and usable to post-process recordings without the viewer.
pub fn read_scalars(
    path: &Path,
    timeline: &str,
) -> Result<std::collections::BTreeMap<String, Vec<(i64, f64)>>> {
    let component = Scalars::descriptor_scalars().component;
    let timeline = re_sdk::TimelineName::try_new(timeline)
        .map_err(|e| anyhow::anyhow!("timeline {timeline:?}: {e}"))?;
    let mut out: std::collections::BTreeMap<String, Vec<(i64, f64)>> = Default::default();
    for_each_chunk(path, |kind, chunk| {
        if kind != re_sdk::StoreKind::Recording || chunk.components().get_array(component).is_none()
        {
            return;
        }
        let entity = chunk.entity_path().to_string();
        let entity = entity.trim_start_matches('/').to_string();
        let times: Vec<i64> = chunk
            .iter_indices(&timeline)
            .map(|(t, _)| t.as_i64())
            .collect();
        let values: Vec<&[f64]> = chunk.iter_slices::<f64>(component).collect();
        let entry = out.entry(entity).or_default();
        for (t, v) in times.iter().zip(values) {
            for x in v {
                entry.push((*t, *x));
            }
        }
    })?;
    Ok(out)
}

/// The views of the blueprint a recording carries, as `(view class, space origin)` pairs
/// (e.g. `("TimeSeries", "/eval/seq0/position")`), in file order; empty without a blueprint.
/// Used by tests to check the default layout.
pub fn read_views(path: &Path) -> Result<Vec<(String, String)>> {
    use re_sdk_types::blueprint::archetypes::ViewBlueprint;
    let class = ViewBlueprint::descriptor_class_identifier().component;
    let origin = ViewBlueprint::descriptor_space_origin().component;
    let mut out = Vec::new();
    for_each_chunk(path, |kind, chunk| {
        if kind != re_sdk::StoreKind::Blueprint {
            return;
        }
        let classes: Vec<_> = chunk.iter_slices::<String>(class).collect();
        let origins: Vec<_> = chunk.iter_slices::<String>(origin).collect();
        for (c, o) in classes.iter().zip(&origins) {
            if let (Some(c), Some(o)) = (c.first(), o.first()) {
                out.push((c.as_str().to_owned(), o.as_str().to_owned()));
            }
        }
    })?;
    Ok(out)
}
