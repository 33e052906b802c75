//! PNG plots of the paper's figures with plotters (bitmap backend; text rendered with an
//! embedded DejaVu Sans Mono font through `ab_glyph`, so no system font libraries are needed).

use std::path::Path;
use std::sync::Once;

use anyhow::{Result, anyhow};
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::results::Collection;
use crate::stats::{mean_std, standard_error};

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

/// One curve: x values, mean, and the half-width of the band drawn around it (the std over
/// seeds, or for Figure 8 the standard error, as in the paper).
struct Curve {
    label: String,
    color: RGBColor,
    x: Vec<f64>,
    mean: Vec<f64>,
    band: Vec<f64>,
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

/// Whether a panel's values span so many orders of magnitude (top of the highest band `y1` over
/// the lowest curve's peak > 100) that a linear axis would hide all but the highest curve.
fn wide_range(curves: &[Curve], y1: f64) -> bool {
    let lowest_peak = curves
        .iter()
        .map(|c| c.mean.iter().copied().fold(0.0f64, f64::max))
        .fold(f64::INFINITY, f64::min);
    lowest_peak > 0.0 && lowest_peak.is_finite() && y1 / lowest_peak > 100.0
}

/// The smallest positive mean or lower band edge of a panel (the floor of a log axis).
fn smallest_positive(curves: &[Curve]) -> Option<f64> {
    curves
        .iter()
        .flat_map(|c| c.mean.iter().zip(&c.band).flat_map(|(&m, &s)| [m, m - s]))
        .filter(|&v| v > 0.0 && v.is_finite())
        .reduce(f64::min)
}

/// Draws panels of curves with their bands into a PNG. `nonneg`: the values cannot be negative
/// (errors), so the y axis and the bands start at 0, or, in a panel where a curve diverges
/// ([`wide_range`]), the y axis is logarithmic and says so in the panel's title.
fn draw_panels(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    log_x: bool,
    nonneg: bool,
    panels: &[(String, Vec<Curve>)],
) -> Result<()> {
    init_font();
    let (rows, cols) = panel_grid(panels.len());
    let size = (560 * cols as u32, 80 + 400 * rows as u32);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    let err = |e: &dyn std::fmt::Display| anyhow!("plotting {}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(title, ("sans-serif", 26).into_font())
        .map_err(|e| err(&e))?;
    let areas = root.split_evenly((rows, cols));
    for ((name, curves), area) in panels.iter().zip(areas) {
        let xs = curves.iter().flat_map(|c| c.x.iter().copied());
        let (mut x0, mut x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
        let mut y1 = curves
            .iter()
            .flat_map(|c| c.mean.iter().zip(&c.band).map(|(m, s)| m + s))
            .fold(0.0f64, f64::max);
        if !x0.is_finite() {
            (x0, x1) = (1.0, 2.0);
        }
        if x1 <= x0 {
            x1 = x0 + 1.0;
        }
        let mut y0 = if nonneg {
            0.0
        } else {
            curves
                .iter()
                .flat_map(|c| c.mean.iter().zip(&c.band).map(|(m, s)| m - s))
                .fold(0.0f64, f64::min)
        };
        if !(y1.is_finite() && y1 > 0.0) {
            y1 = 1.0;
        }
        if !y0.is_finite() {
            y0 = 0.0;
        }
        // An error curve that diverges (a one-step NN rolled out open loop can reach 1e9) would
        // flatten every other curve of a linear panel to zero: such panels get a log y axis.
        let log_y = nonneg && wide_range(curves, y1);
        let (lo, caption) = if log_y {
            let floor = smallest_positive(curves).unwrap_or(y1 * 1e-6) * 0.8;
            (y0, y1) = (floor, y1 * 1.5);
            (floor, format!("{name} (log scale)"))
        } else {
            (y1, y0) = (y1 * 1.08, y0 * 1.08);
            (if nonneg { 0.0 } else { f64::NEG_INFINITY }, name.clone())
        };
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
                            .zip(c.mean.iter().zip(&c.band))
                            .map(|(&x, (&m, &s))| (x, (m + s).max(lo)))
                            .chain(
                                c.x.iter()
                                    .zip(c.mean.iter().zip(&c.band))
                                    .rev()
                                    .map(|(&x, (&m, &s))| (x, (m - s).max(lo))),
                            )
                            .collect();
                    $chart
                        .draw_series(std::iter::once(Polygon::new(band, c.color.mix(0.2))))
                        .map_err(|e| err(&e))?;
                    let color = c.color;
                    $chart
                        .draw_series(LineSeries::new(
                            c.x.iter().copied().zip(c.mean.iter().map(|&m| m.max(lo))),
                            color.stroke_width(2),
                        ))
                        .map_err(|e| err(&e))?
                        .label(c.label.clone())
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                        });
                    if c.x.len() < 20 {
                        $chart
                            .draw_series(
                                c.x.iter()
                                    .zip(&c.mean)
                                    .map(|(&x, &m)| Circle::new((x, m.max(lo)), 3, color.filled())),
                            )
                            .map_err(|e| err(&e))?;
                    }
                }
                $chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 13))
                    .draw()
                    .map_err(|e| err(&e))?;
            }};
        }
        let xr = if log_x { x0 * 0.9..x1 * 1.1 } else { x0..x1 };
        match (log_x, log_y) {
            (true, true) => {
                let mut chart = builder
                    .build_cartesian_2d(xr.log_scale(), (y0..y1).log_scale())
                    .map_err(|e| err(&e))?;
                body!(chart);
            }
            (true, false) => {
                let mut chart = builder
                    .build_cartesian_2d(xr.log_scale(), y0..y1)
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
}

/// Figure 2: MPE vs number of training samples, one panel per task, one curve per model (mean
/// over seeds, std band).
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
                    let pts: Vec<(f64, f64, f64)> = samples
                        .iter()
                        .filter_map(|&n| c.mpe(&task, m, n).map(|(mu, s, _)| (n as f64, mu, s)))
                        .collect();
                    (!pts.is_empty()).then(|| Curve {
                        label: m.clone(),
                        color: model_color(m, k),
                        x: pts.iter().map(|p| p.0).collect(),
                        mean: pts.iter().map(|p| p.1).collect(),
                        band: pts.iter().map(|p| p.2).collect(),
                    })
                })
                .collect();
            (task, curves)
        })
        .collect();
    draw_panels(
        path,
        "Fig. 2: MPE vs training samples (mean ± std over seeds)",
        "training samples (transitions)",
        "MPE",
        true,
        true,
        &panels,
    )
}

/// Figure 4: cumulative prediction error (MPE over the first h steps) vs horizon h, models
/// trained on `samples` transitions; one panel per task.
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
                    let g = c.groups.get(&(task.clone(), m.clone(), samples))?;
                    let h = g.iter().map(|s| s.eval.mpe_up_to.len()).min()?;
                    let (mut mean, mut std) = (Vec::with_capacity(h), Vec::with_capacity(h));
                    for i in 0..h {
                        let xs: Vec<f64> = g.iter().map(|s| s.eval.mpe_up_to[i]).collect();
                        let (mu, s) = mean_std(&xs);
                        mean.push(mu);
                        std.push(s);
                    }
                    Some(Curve {
                        label: m.clone(),
                        color: model_color(m, k),
                        x: (1..=h).map(|i| i as f64).collect(),
                        mean,
                        band: std,
                    })
                })
                .collect();
            (task, curves)
        })
        .collect();
    draw_panels(
        path,
        &format!("Fig. 4: prediction error vs horizon ({samples} training samples)"),
        "horizon (steps)",
        "MPE up to horizon",
        false,
        true,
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
                    let (mut x, mut mean, mut band) = (Vec::new(), Vec::new(), Vec::new());
                    for i in 0..n {
                        let xs: Vec<f64> = g.iter().map(|s| s.evals[i].mean()).collect();
                        let (m, s) = mean_std(&xs);
                        x.push(first.evals[i].step as f64);
                        mean.push(m);
                        band.push(standard_error(s, xs.len()));
                    }
                    (n > 0).then(|| Curve {
                        label: format!("{algo} (n={})", g.len()),
                        color: algorithm_color(algo, k),
                        x,
                        mean,
                        band,
                    })
                })
                .collect();
            (task, curves)
        })
        .collect();
    draw_panels(
        path,
        "Fig. 8: eval return (mean ± standard error over seeds)",
        "environment steps",
        "evaluation return",
        false,
        false,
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
    let root = BitMapBackend::new(path, (800, 600)).into_drawing_area();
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
            training
                .iter()
                .map(|&(x, v)| Circle::new((x, v), 2, RGBColor(150, 150, 150).mix(0.5).filled())),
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
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(mean: &[f64], band: &[f64]) -> Curve {
        Curve {
            label: String::new(),
            color: BLACK,
            x: (0..mean.len()).map(|i| i as f64).collect(),
            mean: mean.to_vec(),
            band: band.to_vec(),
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
        // the floor is the smallest positive mean or lower band edge (0.1 - 0.05)
        assert_eq!(smallest_positive(&wild), Some(0.05));
        assert_eq!(smallest_positive(&[curve(&[0.0], &[1.0])]), None);
    }

    #[test]
    fn tick_labels_stay_short() {
        assert_eq!(tick(&2000.0), "2000");
        assert_eq!(tick(&0.025), "0.025");
        assert_eq!(tick(&1e12), "1e12");
        assert_eq!(tick(&0.0001), "1e-4");
        assert_eq!(tick(&0.0), "0");
    }
}
