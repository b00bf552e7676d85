//! Figures of a run: the learning curves every task gets, and the task's own [`Scene`]
//! (plotters, with the DejaVu Sans font bundled so no system font library is needed).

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

/// Mean policy cost per trial on a log axis with ±1 std bands, one line per learner, and a
/// dashed line at the median switch iteration of learners that switch (the paper's Fig. 1,
/// right). A log axis cannot show m − s ≤ 0, so the band's lower edge is drawn no lower than
/// a tenth of the mean (one decade), and the axis does not stretch for it.
fn convergence<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    runs: &[RunRecord],
    title: &str,
) -> DrawResult<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let iterations = runs.iter().map(|r| r.mean.len()).max().unwrap_or(1);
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
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(1f64..iterations as f64, (bottom..top).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("trial")
        .y_desc("policy cost (mean ± std)")
        .y_label_formatter(&|v| format!("{v:.1e}"))
        .draw()
        .map_err(err)?;
    for (i, r) in runs.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let xs = (1..=r.mean.len()).map(|k| k as f64);
        let upper: Vec<(f64, f64)> = xs
            .clone()
            .zip(r.mean.iter().zip(&r.std))
            .map(|(x, (m, s))| (x, m + s))
            .collect();
        let lower: Vec<(f64, f64)> = xs
            .clone()
            .zip(r.mean.iter().zip(&r.std))
            .map(|(x, (m, s))| (x, lower_edge(*m, *s).max(bottom)))
            .collect();
        let band: Vec<(f64, f64)> = upper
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
            .map_err(err)?
            .label(r.learner.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        let mut switches: Vec<usize> = r.switch_iteration.iter().flatten().copied().collect();
        if !switches.is_empty() {
            switches.sort_unstable();
            let s = switches[switches.len() / 2] as f64;
            let dashes = (0..20).map(|k| {
                let a = bottom.ln() + (top / bottom).ln() * k as f64 / 20.0;
                let b = a + (top / bottom).ln() / 40.0;
                PathElement::new(vec![(s, a.exp()), (s, b.exp())], color.stroke_width(1))
            });
            chart.draw_series(dashes).map_err(err)?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)?;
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

/// One panel of a scene.
fn panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> DrawResult<()>
where
    DB::ErrorType: 'static,
{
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
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(range(p.x_range, xs), range(p.y_range, ys))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(p.x_label.as_str())
        .y_desc(p.y_label.as_str())
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(err)?;
    let mut legend = false;
    for line in &p.lines {
        let c = color(line.color);
        let style = c.stroke_width(line.width);
        let points: Vec<(f64, f64)> = line.points.iter().map(|q| (q[0], q[1])).collect();
        let drawn = if line.dashed {
            chart
                .draw_series(DashedLineSeries::new(points, 6, 4, style))
                .map_err(err)?
        } else {
            chart
                .draw_series(LineSeries::new(points, style))
                .map_err(err)?
        };
        if let Some(label) = &line.legend {
            legend = true;
            let w = line.width;
            drawn.label(label.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(w))
            });
        }
    }
    for m in &p.markers {
        let c = color(m.color);
        let size = m.size as i32;
        let drawn = match m.shape {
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
        if let Some(label) = &m.legend {
            legend = true;
            drawn
                .label(label.as_str())
                .legend(move |(x, y)| Cross::new((x + 10, y), 5, c.stroke_width(2)));
        }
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
    if legend {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// An axis tick: plain for moderate magnitudes, scientific otherwise, so it fits the
/// label area.
fn tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-2..1e4).contains(&a) {
        format!("{v:.3}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_owned()
    } else {
        format!("{v:.2e}")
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

/// Writes `convergence.png` and `convergence.svg` (every learner's mean ± std policy cost,
/// switch marked) and the task's scene as `<file>.png` into `out`; returns the file names.
pub fn write_figures(
    out: &mut Staged,
    results: &Results,
    task_scene: Option<&Scene>,
    title: &str,
) -> DrawResult<Vec<String>> {
    register_font();
    let mut names = vec![];
    {
        let png = out.path("convergence.png");
        let root = BitMapBackend::new(&png, (900, 600)).into_drawing_area();
        convergence(&root, &results.runs, title).map_err(|e| format!("convergence.png: {e}"))?;
        names.push("convergence.png".to_owned());
    }
    {
        let svg = out.path("convergence.svg");
        let root = SVGBackend::new(&svg, (900, 600)).into_drawing_area();
        convergence(&root, &results.runs, title).map_err(|e| format!("convergence.svg: {e}"))?;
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
    let png = out.path(&name);
    let width = 550 * s.panels.len().max(1) as u32;
    let root = BitMapBackend::new(&png, (width, 520)).into_drawing_area();
    scene(&root, s).map_err(|e| format!("{name}: {e}"))?;
    Ok(name)
}
