//! Figures of a run: the learning curves every task gets, and the task's own [`Scene`]
//! (plotters, with the DejaVu Sans font bundled so no system font library is needed).

use crate::text::Glyphs;
use direx::io::Staged;
use direx_tasks::experiment::{Color as SceneColor, MarkerShape, Panel, Results, RunRecord, Scene};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::sync::Once;

static FONT: Once = Once::new();

/// Registers the bundled DejaVu Sans as plotters' `sans-serif`.
fn register_font() {
    FONT.call_once(|| {
        // Registration only fails for malformed font bytes; the bundled font is well formed.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

type DrawResult<T> = Result<T, String>;

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// What a legend entry shows beside its text.
#[derive(Clone, Copy)]
enum Swatch {
    /// A line sample, solid or dashed.
    Line {
        color: RGBColor,
        width: u32,
        dashed: bool,
    },
    /// A filled band (a ± std region).
    Band(RGBColor),
    /// A cross marker.
    Cross(RGBColor),
    /// A dot marker.
    Dot(RGBColor),
}

/// Pixels of one legend row.
const LEGEND_ROW: u32 = 20;

/// The legend's entries packed into rows that fit `width` pixels: (entry, x offset) per
/// row, each entry as wide as its swatch and its text in the 13 px font.
fn legend_layout(entries: &[(String, Swatch)], width: u32) -> Vec<Vec<(usize, i32)>> {
    let mut rows: Vec<Vec<(usize, i32)>> = vec![vec![]];
    let mut x = 10i32;
    for (k, (label, _)) in entries.iter().enumerate() {
        let w = 52 + crate::text::width(label, 13.0).ceil() as i32;
        if x + w > width as i32 && x > 10 {
            rows.push(vec![]);
            x = 10;
        }
        if let Some(row) = rows.last_mut() {
            row.push((k, x));
        }
        x += w;
    }
    rows
}

/// The legend strip's height for `entries` across `width` pixels.
fn legend_height(entries: &[(String, Swatch)], width: u32) -> u32 {
    if entries.is_empty() {
        return 0;
    }
    legend_layout(entries, width).len() as u32 * LEGEND_ROW + 8
}

/// Draws a legend strip below a plot, so it never covers what is drawn: every line, band
/// and marker named, each with its own style (a dashed line's sample is dashed).
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Swatch)],
) -> DrawResult<()>
where
    DB::ErrorType: 'static,
{
    let (width, _) = area.dim_in_pixel();
    for (r, row) in legend_layout(entries, width).iter().enumerate() {
        let y = 4 + r as i32 * LEGEND_ROW as i32 + LEGEND_ROW as i32 / 2;
        for &(k, x) in row {
            let (label, swatch) = &entries[k];
            match *swatch {
                Swatch::Line {
                    color,
                    width,
                    dashed,
                } => {
                    let style = color.stroke_width(width);
                    if dashed {
                        for d in 0..3 {
                            let a = x + d * 10;
                            area.draw(&PathElement::new(vec![(a, y), (a + 6, y)], style))
                                .map_err(err)?;
                        }
                    } else {
                        area.draw(&PathElement::new(vec![(x, y), (x + 26, y)], style))
                            .map_err(err)?;
                    }
                }
                Swatch::Band(color) => {
                    area.draw(&Rectangle::new(
                        [(x, y - 5), (x + 26, y + 5)],
                        color.mix(0.25).filled(),
                    ))
                    .map_err(err)?;
                }
                Swatch::Cross(color) => {
                    area.draw(&Cross::new((x + 13, y), 5, color.stroke_width(2)))
                        .map_err(err)?;
                }
                Swatch::Dot(color) => {
                    area.draw(&Circle::new((x + 13, y), 4, color.filled()))
                        .map_err(err)?;
                }
            }
            area.draw(&Text::new(
                label.clone(),
                (x + 32, y - 7),
                ("sans-serif", 13).into_font(),
            ))
            .map_err(err)?;
        }
    }
    Ok(())
}

/// Mean cost per trial on a log axis with ±1 std bands, one line per learner, and a dashed
/// line at the median switch trial of learners that switch (the paper's Fig. 1, right),
/// with the legend below the plot naming every line. A log axis cannot show m − s ≤ 0, so
/// the band's lower edge is drawn no lower than a tenth of the mean (one decade), and the
/// axis does not stretch for it. Trials are integers on the x axis.
fn convergence<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    runs: &[RunRecord],
    title: &str,
    y_desc: &str,
) -> DrawResult<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let iterations = runs.iter().map(|r| r.mean.len()).max().unwrap_or(1).max(2);
    let positive = |v: f64| v.max(1e-12);
    let lower_edge = |m: f64, s: f64| positive((m - s).max(m / 10.0));
    if let Some(r) = runs
        .iter()
        .find(|r| r.mean.iter().chain(&r.std).any(|v| !v.is_finite()))
    {
        return Err(format!(
            "cannot plot {}: its mean or std cost is not finite",
            r.learner
        ));
    }
    let lo = runs
        .iter()
        .flat_map(|r| {
            r.mean
                .iter()
                .zip(&r.std)
                .map(|(m, s)| lower_edge(*m, *s).min(*m))
        })
        .fold(f64::INFINITY, f64::min)
        .max(1e-12);
    let hi = runs
        .iter()
        .flat_map(|r| r.mean.iter().zip(&r.std).map(|(m, s)| m + s))
        .fold(f64::NEG_INFINITY, f64::max);
    // Whole decades, so a curve that spans less than one still gets labelled ticks.
    let bottom = 10f64.powf((lo * 0.8).log10().floor());
    let top = 10f64.powf((hi * 1.25).log10().ceil());
    let switch_of = |r: &RunRecord| -> Option<usize> {
        let mut switches: Vec<usize> = r.switch_iteration.iter().flatten().copied().collect();
        switches.sort_unstable();
        switches.get(switches.len() / 2).copied()
    };
    let mut entries: Vec<(String, Swatch)> = Vec::new();
    for (i, r) in runs.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        entries.push((
            format!("{} (mean)", r.learner),
            Swatch::Line {
                color,
                width: 2,
                dashed: false,
            },
        ));
        if r.std.iter().any(|s| *s > 0.0) {
            entries.push((format!("{} ± 1 std", r.learner), Swatch::Band(color)));
        }
        if let Some(s) = switch_of(r) {
            entries.push((
                format!(
                    "{}: switch to random exploration (median, trial {s})",
                    r.learner
                ),
                Swatch::Line {
                    color,
                    width: 1,
                    dashed: true,
                },
            ));
        }
    }
    let (width, height) = root.dim_in_pixel();
    let (plot_area, legend_area) =
        root.split_vertically(height.saturating_sub(legend_height(&entries, width)));
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .margin_right(28)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(1i32..iterations as i32, (bottom..top).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("trial")
        .y_desc(y_desc)
        .x_labels(iterations.min(11))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(err)?;
    for (i, r) in runs.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let xs = (1..=r.mean.len()).map(|k| k as i32);
        let upper: Vec<(i32, f64)> = xs
            .clone()
            .zip(r.mean.iter().zip(&r.std))
            .map(|(x, (m, s))| (x, m + s))
            .collect();
        let lower: Vec<(i32, f64)> = xs
            .clone()
            .zip(r.mean.iter().zip(&r.std))
            .map(|(x, (m, s))| (x, lower_edge(*m, *s).max(bottom)))
            .collect();
        let band: Vec<(i32, f64)> = upper
            .iter()
            .copied()
            .chain(lower.iter().rev().copied())
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, color.mix(0.18))))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                xs.zip(r.mean.iter().copied()),
                color.stroke_width(2),
            ))
            .map_err(err)?;
        if let Some(s) = switch_of(r) {
            let s = s as i32;
            let dashes = (0..20).map(|k| {
                let a = bottom.ln() + (top / bottom).ln() * k as f64 / 20.0;
                let b = a + (top / bottom).ln() / 40.0;
                PathElement::new(vec![(s, a.exp()), (s, b.exp())], color.stroke_width(1))
            });
            chart.draw_series(dashes).map_err(err)?;
        }
    }
    legend(&legend_area, &entries)?;
    root.present().map_err(err)
}

fn color(c: SceneColor) -> RGBColor {
    match c {
        SceneColor::Palette(i) => COLORS[i % COLORS.len()],
        SceneColor::Gray(level) => {
            let v = (255.0 * (1.0 - level.clamp(0.0, 1.0))).round() as u8;
            RGBColor(v, v, v)
        }
    }
}

/// The range of `values` with a 5 % margin, or `fixed`.
fn range(fixed: Option<[f64; 2]>, values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    if let Some([a, b]) = fixed {
        return a..b;
    }
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !(lo.is_finite() && hi.is_finite()) {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad)..(hi + pad)
}

/// `range` grown about its centre so that it spans `units_per_px` × `pixels`.
fn grow(range: std::ops::Range<f64>, units_per_px: f64, pixels: f64) -> std::ops::Range<f64> {
    let half = units_per_px * pixels / 2.0;
    let mid = (range.start + range.end) / 2.0;
    (mid - half)..(mid + half)
}

/// One panel of a scene, with its legend below the axes.
fn panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> DrawResult<()>
where
    DB::ErrorType: 'static,
{
    const MARGIN: u32 = 10;
    const X_LABELS: u32 = 40;
    const Y_LABELS: u32 = 60;
    let xs = p
        .lines
        .iter()
        .flat_map(|l| l.points.iter().map(|q| q[0]))
        .chain(p.markers.iter().map(|m| m.at[0]));
    let ys = p
        .lines
        .iter()
        .flat_map(|l| l.points.iter().map(|q| q[1]))
        .chain(p.markers.iter().map(|m| m.at[1]));
    let mut entries: Vec<(String, Swatch)> = Vec::new();
    for line in &p.lines {
        if let Some(label) = &line.legend {
            entries.push((
                label.clone(),
                Swatch::Line {
                    color: color(line.color),
                    width: line.width,
                    dashed: line.dashed,
                },
            ));
        }
    }
    for m in &p.markers {
        if let Some(label) = &m.legend {
            let c = color(m.color);
            let swatch = match m.shape {
                MarkerShape::Cross => Swatch::Cross(c),
                MarkerShape::Circle => Swatch::Dot(c),
            };
            entries.push((label.clone(), swatch));
        }
    }
    let (width, height) = area.dim_in_pixel();
    let (upper, legend_area) =
        area.split_vertically(height.saturating_sub(legend_height(&entries, width)));
    let body = upper.titled(&p.title, ("sans-serif", 18)).map_err(err)?;
    let (mut x_range, mut y_range) = (range(p.x_range, xs), range(p.y_range, ys));
    if p.equal_axes {
        let (w, h) = body.dim_in_pixel();
        let pw = f64::from(w.saturating_sub(2 * MARGIN + Y_LABELS).max(1));
        let ph = f64::from(h.saturating_sub(2 * MARGIN + X_LABELS).max(1));
        let ux = (x_range.end - x_range.start) / pw;
        let uy = (y_range.end - y_range.start) / ph;
        if ux > uy {
            y_range = grow(y_range, ux, ph);
        } else {
            x_range = grow(x_range, uy, pw);
        }
    }
    let mut chart = ChartBuilder::on(&body)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(x_range, y_range)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(p.x_label.as_str())
        .y_desc(p.y_label.as_str())
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(err)?;
    for line in &p.lines {
        let style = color(line.color).stroke_width(line.width);
        let points: Vec<(f64, f64)> = line.points.iter().map(|q| (q[0], q[1])).collect();
        if line.dashed {
            chart
                .draw_series(DashedLineSeries::new(points, 6, 4, style))
                .map_err(err)?;
        } else {
            chart
                .draw_series(LineSeries::new(points, style))
                .map_err(err)?;
        }
    }
    for m in &p.markers {
        let c = color(m.color);
        let size = m.size as i32;
        match m.shape {
            MarkerShape::Cross => chart
                .draw_series(std::iter::once(Cross::new(
                    (m.at[0], m.at[1]),
                    size,
                    c.stroke_width(3),
                )))
                .map_err(err)?,
            MarkerShape::Circle => chart
                .draw_series(std::iter::once(Circle::new(
                    (m.at[0], m.at[1]),
                    size,
                    c.filled(),
                )))
                .map_err(err)?,
        };
    }
    for l in &p.labels {
        chart
            .draw_series(std::iter::once(Text::new(
                l.text.clone(),
                (l.at[0], l.at[1]),
                ("sans-serif", 14),
            )))
            .map_err(err)?;
    }
    legend(&legend_area, &entries)
}

/// An axis tick: plain for moderate magnitudes (`0.25`, `100`), otherwise a short
/// exponent form with at most three significant digits (`1e5`, `2.5e-3`), so it fits the
/// label area.
fn tick(v: f64) -> String {
    let a = v.abs();
    // Rounding leaves ticks such as −2.8e-17 where the axis crosses zero.
    if a < 1e-12 {
        return "0".to_owned();
    }
    if (1e-2..1e4).contains(&a) {
        return format!("{v:.3}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_owned();
    }
    let text = format!("{v:.2e}");
    match text.split_once('e') {
        Some((mantissa, exponent)) if mantissa.contains('.') => format!(
            "{}e{exponent}",
            mantissa.trim_end_matches('0').trim_end_matches('.')
        ),
        _ => text,
    }
}

/// Draws a scene's panels side by side.
fn scene<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, s: &Scene) -> DrawResult<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let areas = root.split_evenly((1, s.panels.len().max(1)));
    for (area, p) in areas.iter().zip(&s.panels) {
        panel(area, p)?;
    }
    root.present().map_err(err)
}

/// Writes `convergence.png` and `convergence.svg` (every learner's mean ± std cost, named
/// `y_desc` on the axis, switch marked) and the task's scene as `<file>.png` into `out`; returns the file names.
pub fn write_figures(
    out: &mut Staged,
    results: &Results,
    task_scene: Option<&Scene>,
    title: &str,
    y_desc: &str,
) -> DrawResult<Vec<String>> {
    register_font();
    let mut names = vec![];
    {
        let png = out.path("convergence.png")?;
        let root = Glyphs::new(BitMapBackend::new(&png, (900, 640))).into_drawing_area();
        convergence(&root, &results.runs, title, y_desc)
            .map_err(|e| format!("convergence.png: {e}"))?;
        names.push("convergence.png".to_owned());
    }
    {
        let svg = out.path("convergence.svg")?;
        let root = SVGBackend::new(&svg, (900, 640)).into_drawing_area();
        convergence(&root, &results.runs, title, y_desc)
            .map_err(|e| format!("convergence.svg: {e}"))?;
        names.push("convergence.svg".to_owned());
    }
    if let Some(s) = task_scene {
        names.push(write_scene(out, s)?);
    }
    Ok(names)
}

/// Writes `scene` as `<file>.png` into `out`, 550 pixels wide per panel; returns the name.
pub fn write_scene(out: &mut Staged, s: &Scene) -> DrawResult<String> {
    register_font();
    let name = format!("{}.png", s.file);
    let png = out.path(&name)?;
    let width = 550 * s.panels.len().max(1) as u32;
    let root = Glyphs::new(BitMapBackend::new(&png, (width, 520))).into_drawing_area();
    scene(&root, s).map_err(|e| format!("{name}: {e}"))?;
    Ok(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_short_and_zero_is_zero() {
        assert_eq!(tick(100.0), "100");
        assert_eq!(tick(0.25), "0.25");
        assert_eq!(tick(1e5), "1e5");
        assert_eq!(tick(2.5e6), "2.5e6");
        assert_eq!(tick(1.23456e7), "1.23e7");
        assert_eq!(tick(2.5e-3), "2.5e-3");
        assert_eq!(tick(-2.78e-17), "0");
    }

    #[test]
    fn a_legend_wraps_into_rows_that_fit() {
        let line = Swatch::Line {
            color: COLORS[0],
            width: 2,
            dashed: false,
        };
        let entries: Vec<(String, Swatch)> = (0..6)
            .map(|k| (format!("learner {k} (mean)"), line))
            .collect();
        let wide = legend_layout(&entries, 2000);
        assert_eq!(wide.len(), 1);
        let narrow = legend_layout(&entries, 300);
        assert!(narrow.len() >= 3, "{}", narrow.len());
        for row in &narrow {
            assert!(!row.is_empty());
            assert!(row.iter().all(|&(_, x)| x < 300));
        }
        assert_eq!(narrow.iter().map(Vec::len).sum::<usize>(), 6);
        assert_eq!(legend_height(&[], 300), 0);
    }

    #[test]
    fn grow_keeps_the_centre_and_sets_the_span() {
        let r = grow(0.0..1.0, 0.01, 300.0);
        assert!(
            (r.start + 1.0).abs() < 1e-12 && (r.end - 2.0).abs() < 1e-12,
            "{r:?}"
        );
    }
}
