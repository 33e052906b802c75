//! PNG plots of the paper's figures with plotters (bitmap backend; text rendered with an
//! embedded DejaVu Sans Mono font through `ab_glyph`, so no system font libraries are needed).
//! Each plot is drawn in memory and written atomically as a PNG that carries a `Software`
//! text chunk naming dynode ([`is_dynode_png`]): how a later report tells its own plots from a
//! user's file of the same name.

use std::path::Path;
use std::sync::Once;

use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::paper::{PAPER_MODELS, PAPER_TABLE1};
use crate::results::Collection;
use crate::stats::{SeedStats, mean_std, standard_error};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSansMono.ttf");

/// Registers the embedded font as "sans-serif" (once).
fn init_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            // The embedded font is a valid TTF; failure would only lose text, not the plot.
            let _ = plotters::style::register_font("sans-serif", style, FONT);
        }
    });
}

/// The `Software` text of every PNG dynode writes.
const PNG_SOFTWARE: &str = "dynode report";

/// Draws a `size` plot with `draw` in memory, then writes it to `path` atomically (a kill
/// leaves the old plot or the new one) as a PNG marked as dynode's.
fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()>,
) -> Result<()> {
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    draw(BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area())?;
    let mut png = Vec::new();
    let mut encoder = png::Encoder::new(&mut png, size.0, size.1);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let encode = || -> std::result::Result<(), png::EncodingError> {
        encoder.add_text_chunk("Software".into(), PNG_SOFTWARE.into())?;
        let mut writer = encoder.write_header()?;
        writer.write_image_data(&rgb)?;
        writer.finish()
    };
    encode().with_context(|| format!("encoding {}", path.display()))?;
    crate::rundir::write_atomic(path, &png)
}

/// Whether `bytes` is a PNG that dynode wrote (its `Software` text chunk).
pub fn is_dynode_png(bytes: &[u8]) -> bool {
    png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .is_ok_and(|r| {
            r.info()
                .uncompressed_latin1_text
                .iter()
                .any(|t| t.keyword == "Software" && t.text == PNG_SOFTWARE)
        })
}

/// Whether `bytes` looks like a plot of a dynode version that did not mark its PNGs: 8-bit
/// RGB, of a size dynode draws (panels of 560 x 400 under an 80-pixel title, or 800 x 600,
/// [`phase_space`]), with no text chunk.
pub fn is_unmarked_dynode_png(bytes: &[u8]) -> bool {
    png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .is_ok_and(|r| {
            let i = r.info();
            let (w, h) = (i.width, i.height);
            let panels = w > 0 && w % 560 == 0 && h > 80 && (h - 80) % 400 == 0;
            i.color_type == png::ColorType::Rgb
                && i.bit_depth == png::BitDepth::Eight
                && i.uncompressed_latin1_text.is_empty()
                && i.utf8_text.is_empty()
                && i.compressed_latin1_text.is_empty()
                && (panels || (w, h) == (800, 600))
        })
}

/// Colour of a model's curves.
fn model_color(model: &str, k: usize) -> RGBColor {
    match model {
        "nn" => RGBColor(31, 119, 180),
        "dynode-euler" => RGBColor(255, 127, 14),
        "dynode-rk4" => RGBColor(44, 160, 44),
        _ => {
            let c = Palette99::pick(k + 3).to_rgba();
            RGBColor(c.0, c.1, c.2)
        }
    }
}

/// One curve: x values, the line (the median over seeds; for Figure 8 the mean) and the band
/// around it (the 25% and 75% quantiles over seeds; for Figure 8 mean ± standard error, as in
/// the paper). A value of +∞ is a diverged median or quantile: drawn at the top of the panel.
struct Curve {
    label: String,
    color: RGBColor,
    x: Vec<f64>,
    center: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    /// Points of the paper in the same colour (Figure 2: its Table 1), drawn hollow.
    paper: Vec<(f64, f64)>,
}

fn panel_grid(n: usize) -> (usize, usize) {
    let cols = n.clamp(1, 2);
    (n.div_ceil(cols), cols)
}

/// An axis tick label: plain for ordinary magnitudes, `1e9`-style for very large or small ones
/// (log axes reach 1e12 when a model diverges).
fn tick(v: &f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.0e}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// The ticks of a logarithmic x axis: the x values themselves (Figure 2: the sample sizes
/// run), ascending, leaving out any closer than 1/12 of the axis's span of decades to the one
/// before (so that labels do not overlap).
fn readable_ticks(xs: &[f64]) -> Vec<f64> {
    let mut xs: Vec<f64> = xs.iter().copied().filter(|x| *x > 0.0).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let (Some(&first), Some(&last)) = (xs.first(), xs.last()) else {
        return xs;
    };
    let gap = (last / first).log10() / 12.0;
    let mut out: Vec<f64> = Vec::new();
    for x in xs {
        if out.last().is_none_or(|&p| (x / p).log10() >= gap) {
            out.push(x);
        }
    }
    out
}

/// The finite values a panel shows: lines, band edges and the paper's points.
fn finite_values(curves: &[Curve]) -> impl Iterator<Item = f64> + '_ {
    curves
        .iter()
        .flat_map(|c| {
            c.center
                .iter()
                .chain(&c.lo)
                .chain(&c.hi)
                .copied()
                .chain(c.paper.iter().map(|p| p.1))
        })
        .filter(|v| v.is_finite())
}

/// Whether a panel's values span so many orders of magnitude (its highest finite value `y1`
/// over the lowest curve's peak > 20: that curve would fill under 5% of the panel's height)
/// that a linear axis would hide all but the highest curve.
fn wide_range(curves: &[Curve], y1: f64) -> bool {
    let lowest_peak = curves
        .iter()
        .map(|c| {
            c.center
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .fold(0.0f64, f64::max)
        })
        .fold(f64::INFINITY, f64::min);
    lowest_peak > 0.0 && lowest_peak.is_finite() && y1 / lowest_peak > 20.0
}

/// The smallest positive finite value of a panel (the floor of a log axis).
fn smallest_positive(curves: &[Curve]) -> Option<f64> {
    finite_values(curves).filter(|&v| v > 0.0).reduce(f64::min)
}

/// The runs of consecutive finite points of a curve (a line is not drawn through a diverged
/// median).
fn finite_runs(x: &[f64], y: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for (&x, &y) in x.iter().zip(y) {
        if y.is_finite() {
            runs.last_mut().expect("one").push((x, y));
        } else if !runs.last().expect("one").is_empty() {
            runs.push(Vec::new());
        }
    }
    runs.retain(|r| !r.is_empty());
    runs
}

/// The font size of a title of a figure `width` pixels wide: 26, smaller if the title would
/// not fit (a one-panel figure is 560 pixels wide; a character of the monospaced font is about
/// 0.6 of its size wide).
fn title_size(title: &str, width: u32) -> f64 {
    (f64::from(width) / (title.chars().count() as f64 * 0.62)).min(26.0)
}

/// How a figure of panels is drawn.
struct Figure<'a> {
    /// The figure's title.
    title: &'a str,
    /// The x axis' label.
    x_label: &'a str,
    /// The y axis' label.
    y_label: &'a str,
    /// A logarithmic x axis.
    log_x: bool,
    /// The values cannot be negative (see [`draw_panels`]).
    nonneg: bool,
    /// Where the legend goes (where the curves usually leave room).
    legend: SeriesLabelPosition,
}

/// Draws panels of curves with their bands into a PNG. `nonneg`: the values cannot be negative
/// (errors), so the y axis and the bands start at 0, or, in a panel where a curve diverges
/// ([`wide_range`]), the y axis is logarithmic and says so in the panel's title. A logarithmic
/// x axis has its ticks at the curves' x values ([`readable_ticks`]). The legend names the
/// paper's hollow markers and the triangles of diverged medians when a panel has them.
fn draw_panels(path: &Path, fig: &Figure, panels: &[(String, Vec<Curve>)]) -> Result<()> {
    let Figure {
        title,
        x_label,
        y_label,
        log_x,
        nonneg,
        ref legend,
    } = *fig;
    init_font();
    let (rows, cols) = panel_grid(panels.len());
    let size = (560 * cols as u32, 80 + 400 * rows as u32);
    render(path, size, |root| {
        let err = |e: &dyn std::fmt::Display| anyhow!("plotting {}: {e}", path.display());
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let root = root
            .titled(title, ("sans-serif", title_size(title, size.0)).into_font())
            .map_err(|e| err(&e))?;
        let areas = root.split_evenly((rows, cols));
        for ((name, curves), area) in panels.iter().zip(areas) {
            let xs: Vec<f64> = curves
                .iter()
                .flat_map(|c| c.x.iter().copied().chain(c.paper.iter().map(|p| p.0)))
                .collect();
            let (mut x0, mut x1) = xs
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                    (a.min(x), b.max(x))
                });
            let mut y1 = finite_values(curves).fold(0.0f64, f64::max);
            if !x0.is_finite() {
                (x0, x1) = (1.0, 2.0);
            }
            if x1 <= x0 {
                x1 = x0 + 1.0;
            }
            let mut y0 = if nonneg {
                0.0
            } else {
                finite_values(curves).fold(0.0f64, f64::min)
            };
            if !(y1.is_finite() && y1 > 0.0) {
                y1 = 1.0;
            }
            // An error curve that diverges (a one-step NN rolled out open loop can reach 1e9) would
            // flatten every other curve of a linear panel to zero: such panels get a log y axis.
            // `cap`: where a diverged (+inf) median or band edge is drawn, above every finite value.
            let log_y = nonneg && wide_range(curves, y1);
            let (lo, cap, caption) = if log_y {
                let floor = smallest_positive(curves).unwrap_or(y1 * 1e-6) * 0.8;
                let cap = y1 * 1.25;
                (y0, y1) = (floor, y1 * 1.6);
                (floor, cap, format!("{name} (log scale)"))
            } else {
                let cap = y1 * 1.05;
                (y1, y0) = (y1 * 1.1, y0 * 1.08);
                (
                    if nonneg { 0.0 } else { f64::NEG_INFINITY },
                    cap,
                    name.clone(),
                )
            };
            let at = |v: f64| if v == f64::INFINITY { cap } else { v.max(lo) };
            let has_paper = curves.iter().any(|c| !c.paper.is_empty());
            let has_diverged = curves.iter().any(|c| c.center.contains(&f64::INFINITY));
            let mut builder = ChartBuilder::on(&area);
            builder
                .caption(caption, ("sans-serif", 20).into_font())
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60);
            macro_rules! body {
                ($chart:ident) => {{
                    $chart
                        .configure_mesh()
                        .x_desc(x_label)
                        .y_desc(y_label)
                        .x_label_formatter(&tick)
                        .y_label_formatter(&tick)
                        .label_style(("sans-serif", 13))
                        .draw()
                        .map_err(|e| err(&e))?;
                    for c in curves {
                        let band: Vec<(f64, f64)> =
                            c.x.iter()
                                .zip(&c.hi)
                                .map(|(&x, &h)| (x, at(h)))
                                .chain(c.x.iter().zip(&c.lo).rev().map(|(&x, &l)| (x, at(l))))
                                .filter(|p| p.1.is_finite())
                                .collect();
                        $chart
                            .draw_series(std::iter::once(Polygon::new(band, c.color.mix(0.2))))
                            .map_err(|e| err(&e))?;
                        let color = c.color;
                        for (k, run) in finite_runs(&c.x, &c.center).into_iter().enumerate() {
                            let line = $chart
                                .draw_series(LineSeries::new(
                                    run.into_iter().map(|(x, y)| (x, y.max(lo))),
                                    color.stroke_width(2),
                                ))
                                .map_err(|e| err(&e))?;
                            if k == 0 {
                                line.label(c.label.clone()).legend(move |(x, y)| {
                                    PathElement::new(
                                        vec![(x, y), (x + 20, y)],
                                        color.stroke_width(2),
                                    )
                                });
                            }
                        }
                        if c.x.len() < 20 {
                            $chart
                                .draw_series(
                                    c.x.iter().zip(&c.center).filter(|p| p.1.is_finite()).map(
                                        |(&x, &m)| Circle::new((x, m.max(lo)), 3, color.filled()),
                                    ),
                                )
                                .map_err(|e| err(&e))?;
                        }
                        $chart
                            .draw_series(
                                c.x.iter()
                                    .zip(&c.center)
                                    .filter(|p| *p.1 == f64::INFINITY)
                                    .map(|(&x, _)| {
                                        TriangleMarker::new((x, cap), 6, color.filled())
                                    }),
                            )
                            .map_err(|e| err(&e))?;
                        $chart
                            .draw_series(
                                c.paper
                                    .iter()
                                    .map(|&(x, y)| Circle::new((x, y), 6, color.stroke_width(2))),
                            )
                            .map_err(|e| err(&e))?;
                    }
                    if has_paper {
                        $chart
                            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                            .map_err(|e| err(&e))?
                            .label("paper (Table 1)")
                            .legend(|(x, y)| Circle::new((x + 10, y), 5, BLACK.stroke_width(2)));
                    }
                    if has_diverged {
                        $chart
                            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                            .map_err(|e| err(&e))?
                            .label("median diverged")
                            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLACK.filled()));
                    }
                    $chart
                        .configure_series_labels()
                        .position(legend.clone())
                        .background_style(WHITE.mix(0.8))
                        .border_style(BLACK)
                        .label_font(("sans-serif", 13))
                        .draw()
                        .map_err(|e| err(&e))?;
                }};
            }
            let xr = if log_x { x0 * 0.85..x1 * 1.15 } else { x0..x1 };
            let ticks = readable_ticks(&xs);
            match (log_x, log_y) {
                (true, true) => {
                    let mut chart = builder
                        .build_cartesian_2d(
                            xr.log_scale().with_key_points(ticks),
                            (y0..y1).log_scale(),
                        )
                        .map_err(|e| err(&e))?;
                    body!(chart);
                }
                (true, false) => {
                    let mut chart = builder
                        .build_cartesian_2d(xr.log_scale().with_key_points(ticks), y0..y1)
                        .map_err(|e| err(&e))?;
                    body!(chart);
                }
                (false, true) => {
                    let mut chart = builder
                        .build_cartesian_2d(xr, (y0..y1).log_scale())
                        .map_err(|e| err(&e))?;
                    body!(chart);
                }
                (false, false) => {
                    let mut chart = builder
                        .build_cartesian_2d(xr, y0..y1)
                        .map_err(|e| err(&e))?;
                    body!(chart);
                }
            }
        }
        root.present().map_err(|e| err(&e))?;
        Ok(())
    })
}

/// A curve of seed statistics: the median as the line, the 25% to 75% quantiles as the band.
fn quantile_curve(label: String, color: RGBColor, points: &[(f64, SeedStats)]) -> Curve {
    Curve {
        label,
        color,
        x: points.iter().map(|p| p.0).collect(),
        center: points.iter().map(|p| p.1.median).collect(),
        lo: points.iter().map(|p| p.1.q25).collect(),
        hi: points.iter().map(|p| p.1.q75).collect(),
        paper: Vec::new(),
    }
}

/// The paper's Table 1 values of a task and model at the given sample sizes.
fn paper_points(task: &str, model: &str, samples: &[usize]) -> Vec<(f64, f64)> {
    let Some(k) = PAPER_MODELS.iter().position(|m| *m == model) else {
        return Vec::new();
    };
    PAPER_TABLE1
        .iter()
        .filter(|r| r.2 == Some(task) && samples.contains(&r.0))
        .map(|r| (r.0 as f64, r.3[k].0))
        .collect()
}

/// Figure 2: MPE vs number of training samples, one panel per task, one curve per model (the
/// median over seeds with the 25% to 75% band; a diverged seed ranks above every other, see
/// [`crate::stats`]), and the paper's Table 1 values as hollow markers of the model's colour.
/// A model's legend says how many of its runs diverged.
pub fn fig2(c: &Collection, path: &Path) -> Result<()> {
    let samples = c.samples();
    let panels: Vec<(String, Vec<Curve>)> = c
        .tasks()
        .into_iter()
        .map(|task| {
            let curves = c
                .models()
                .iter()
                .enumerate()
                .filter_map(|(k, m)| {
                    let pts: Vec<(f64, SeedStats)> = samples
                        .iter()
                        .filter_map(|&n| c.mpe(&task, m, n).map(|s| (n as f64, s)))
                        .collect();
                    let (runs, diverged) = pts
                        .iter()
                        .fold((0, 0), |(r, d), p| (r + p.1.n, d + p.1.diverged));
                    let label = match diverged {
                        0 => m.clone(),
                        d => format!("{m} ({d} of {runs} runs diverged)"),
                    };
                    (!pts.is_empty()).then(|| Curve {
                        paper: paper_points(&task, m, &samples),
                        ..quantile_curve(label, model_color(m, k), &pts)
                    })
                })
                .collect();
            (task, curves)
        })
        .collect();
    draw_panels(
        path,
        &Figure {
            title: "Fig. 2: MPE vs training samples (median, 25-75% over seeds)",
            x_label: "training samples (transitions)",
            y_label: "MPE",
            log_x: true,
            nonneg: true,
            legend: SeriesLabelPosition::UpperRight,
        },
        &panels,
    )
}

/// Figure 4: cumulative prediction error (MPE over the first h steps) vs horizon h, models
/// trained on `samples` transitions; one panel per task; the median over seeds with the 25% to
/// 75% band. A run's error up to h counts as diverged by Table 1's rule
/// ([`crate::stats::diverged`]: not finite, or over 1000 x the run's no-change MPE) and ranks
/// above every other.
pub fn fig4(c: &Collection, samples: usize, path: &Path) -> Result<()> {
    let panels: Vec<(String, Vec<Curve>)> = c
        .tasks()
        .into_iter()
        .map(|task| {
            let curves = c
                .models()
                .iter()
                .enumerate()
                .filter_map(|(k, m)| {
                    let g = c.group(&task, m, samples)?;
                    let h = g.iter().map(|s| s.eval.mpe_up_to.len()).min()?;
                    let pts: Vec<(f64, SeedStats)> = (0..h)
                        .map(|i| {
                            let s =
                                SeedStats::new(g.iter().map(|s| (s.ranked_mpe_up_to(i), false)));
                            ((i + 1) as f64, s)
                        })
                        .collect();
                    Some(quantile_curve(m.clone(), model_color(m, k), &pts))
                })
                .collect();
            (task, curves)
        })
        .collect();
    draw_panels(
        path,
        &Figure {
            title: &format!("Fig. 4: error vs horizon ({samples} samples; median, 25-75%)"),
            x_label: "horizon (steps)",
            y_label: "MPE up to horizon",
            log_x: false,
            nonneg: true,
            legend: SeriesLabelPosition::UpperLeft,
        },
        &panels,
    )
}

/// Colour of an algorithm's curves.
fn algorithm_color(algorithm: &str, k: usize) -> RGBColor {
    match algorithm {
        "sac" => RGBColor(31, 119, 180),
        "mve-sac" => RGBColor(255, 127, 14),
        "dynode-sac" => RGBColor(44, 160, 44),
        _ => model_color("", k),
    }
}

/// Figure 8: evaluation return vs environment steps, one panel per task, one curve per
/// algorithm (mean ± standard error over seeds, the paper's band, at the evaluation steps all
/// seeds share).
pub fn fig8(c: &Collection, path: &Path) -> Result<()> {
    let mut tasks: Vec<String> = Vec::new();
    for (t, _) in c.agents.keys() {
        if !tasks.contains(t) {
            tasks.push(t.clone());
        }
    }
    let panels: Vec<(String, Vec<Curve>)> = tasks
        .into_iter()
        .map(|task| {
            let curves = c
                .agents
                .iter()
                .filter(|((t, _), _)| *t == task)
                .enumerate()
                .filter_map(|(k, ((_, algo), g))| {
                    let n = g.iter().map(|s| s.evals.len()).min()?;
                    let first = g.first()?;
                    let (mut x, mut mean, mut se) = (Vec::new(), Vec::new(), Vec::new());
                    for i in 0..n {
                        let xs: Vec<f64> = g.iter().map(|s| s.evals[i].mean()).collect();
                        let (m, s) = mean_std(&xs);
                        x.push(first.evals[i].step as f64);
                        mean.push(m);
                        se.push(standard_error(s, xs.len()));
                    }
                    (n > 0).then(|| Curve {
                        label: format!("{algo} (n={})", g.len()),
                        color: algorithm_color(algo, k),
                        x,
                        lo: mean.iter().zip(&se).map(|(m, s)| m - s).collect(),
                        hi: mean.iter().zip(&se).map(|(m, s)| m + s).collect(),
                        center: mean,
                        paper: Vec::new(),
                    })
                })
                .collect();
            (task, curves)
        })
        .collect();
    draw_panels(
        path,
        &Figure {
            title: "Fig. 8: eval return (mean ± standard error over seeds)",
            x_label: "environment steps",
            y_label: "evaluation return",
            log_x: false,
            nonneg: false,
            legend: SeriesLabelPosition::LowerRight,
        },
        &panels,
    )
}

/// A MountainCar phase-space plot (Figure 3 style): training points, a true trajectory and its
/// reconstructions.
pub fn phase_space(
    path: &Path,
    title: &str,
    training: &[(f64, f64)],
    lines: &[(String, Vec<(f64, f64)>)],
) -> Result<()> {
    init_font();
    render(path, (800, 600), |root| {
        let err = |e: &dyn std::fmt::Display| anyhow!("plotting {}: {e}", path.display());
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22).into_font())
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(-1.25..0.65, -0.075..0.075)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("position")
            .y_desc("velocity")
            .draw()
            .map_err(|e| err(&e))?;
        chart
            .draw_series(
                training.iter().map(|&(x, v)| {
                    Circle::new((x, v), 2, RGBColor(150, 150, 150).mix(0.5).filled())
                }),
            )
            .map_err(|e| err(&e))?;
        for (k, (label, pts)) in lines.iter().enumerate() {
            let color = Palette99::pick(k);
            let style = color.stroke_width(2);
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), style))
                .map_err(|e| err(&e))?
                .label(label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A curve with a band of `half` around `center`.
    fn curve(center: &[f64], half: &[f64]) -> Curve {
        Curve {
            label: String::new(),
            color: BLACK,
            x: (0..center.len()).map(|i| i as f64).collect(),
            center: center.to_vec(),
            lo: center.iter().zip(half).map(|(m, s)| m - s).collect(),
            hi: center.iter().zip(half).map(|(m, s)| m + s).collect(),
            paper: Vec::new(),
        }
    }

    #[test]
    fn a_diverging_curve_makes_the_panel_logarithmic() {
        let tame = [
            curve(&[0.1, 0.3], &[0.05, 0.1]),
            curve(&[0.2, 0.4], &[0.0, 0.1]),
        ];
        assert!(!wide_range(&tame, 0.5));
        let wild = [
            curve(&[0.1, 0.3], &[0.05, 0.1]),
            curve(&[0.2, 1e9], &[0.0, 2e9]),
        ];
        assert!(wide_range(&wild, 3e9));
        // the floor is the smallest positive finite value (0.1 - 0.05)
        assert_eq!(smallest_positive(&wild), Some(0.05));
        assert_eq!(smallest_positive(&[curve(&[0.0], &[1.0])]), Some(1.0));
        // A diverged (+inf) median or band edge is not a value of the axis range.
        let diverged = [curve(&[0.1, f64::INFINITY], &[0.25, 0.0])];
        assert_eq!(finite_values(&diverged).fold(0.0, f64::max), 0.35);
        let mut paper = curve(&[0.1], &[0.0]);
        paper.paper = vec![(0.0, 0.02)];
        assert_eq!(smallest_positive(&[paper]), Some(0.02));
    }

    #[test]
    fn lines_break_at_diverged_points() {
        let inf = f64::INFINITY;
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(
            finite_runs(&x, &[0.1, 0.2, inf, 0.4, 0.5]),
            vec![vec![(1.0, 0.1), (2.0, 0.2)], vec![(4.0, 0.4), (5.0, 0.5)]]
        );
        assert!(finite_runs(&x[..1], &[inf]).is_empty());
    }

    #[test]
    fn log_ticks_are_the_sample_sizes_without_overlaps() {
        assert_eq!(
            readable_ticks(&[3000.0, 200.0, 500.0, 200.0]),
            vec![200.0, 500.0, 3000.0]
        );
        let fig2 = [100.0, 200.0, 500.0, 1000.0, 2000.0, 3000.0];
        assert_eq!(readable_ticks(&fig2), fig2);
        // 600..1000 over 100..3000 (1.48 decades): steps under 0.123 decades are dropped.
        assert_eq!(
            readable_ticks(&[100.0, 600.0, 700.0, 800.0, 900.0, 1000.0, 3000.0]),
            vec![100.0, 600.0, 800.0, 3000.0]
        );
        assert_eq!(readable_ticks(&[]), Vec::<f64>::new());
    }

    #[test]
    fn titles_fit_their_figure() {
        assert_eq!(title_size("Fig. 2", 1120), 26.0);
        let long = "Fig. 2: MPE vs training samples (median, 25-75% over seeds)";
        let size = title_size(long, 560);
        assert!(size < 26.0 && size * 0.62 * long.len() as f64 <= 560.0 + 1e-9);
    }

    #[test]
    fn tick_labels_stay_short() {
        assert_eq!(tick(&2000.0), "2000");
        assert_eq!(tick(&0.025), "0.025");
        assert_eq!(tick(&1e12), "1e12");
        assert_eq!(tick(&0.0001), "1e-4");
        assert_eq!(tick(&0.0), "0");
    }

    #[test]
    fn the_paper_points_are_table_1s_at_the_sizes_run() {
        assert_eq!(
            paper_points("cartpole-swingup", "dynode-euler", &[200, 1000, 3000]),
            vec![(200.0, 0.309), (3000.0, 0.253)]
        );
        assert!(paper_points("cartpole-swingup", "dynode-dopri5", &[200]).is_empty());
    }
}
