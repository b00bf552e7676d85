//! Learning-curve and arm-motion figures (plotters, with the DejaVu Sans font bundled so no
//! system font library is needed).

use crate::experiment::RunRecord;
use direx_core::Policy;
use direx_tasks::ViaPoint;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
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

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("plot: {e:?}")
}

/// Mean policy cost per trial on a log axis with ±1 std bands, one line per learner, and a
/// dashed line at the median switch iteration of learners that switch (the paper's Fig. 1,
/// right).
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
    let lo = runs
        .iter()
        .flat_map(|r| {
            r.mean
                .iter()
                .zip(&r.std)
                .map(|(m, s)| positive(m - s).min(*m))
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
            .map(|(x, (m, s))| (x, positive(m - s).max(bottom)))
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

/// The arm every 50 ms for θ₁ and for the learned θ, with the tip path and the via-point
/// (the paper's Fig. 1, left and middle).
fn arm_motion<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    task: &ViaPoint,
    learned: &[f64],
    learner: &str,
) -> DrawResult<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((1, 2));
    let thetas = [
        (
            task.theta_1().as_slice().to_vec(),
            "initial (θ₁)".to_owned(),
        ),
        (learned.to_vec(), format!("learned ({learner}, series 0)")),
    ];
    for (panel, (theta, title)) in panels.iter().zip(thetas) {
        let plan = task
            .policy()
            .plan(&crate::experiment::params(&theta))
            .map_err(err)?;
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(-0.4f64..1.1, -0.3f64..1.0)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .draw()
            .map_err(err)?;
        let arm = task.arm();
        let mut poses: Vec<Vec<f64>> = vec![task.dmp().start().to_vec()];
        poses.extend(
            (4..plan.len())
                .step_by(5)
                .map(|k| plan.position.row(k).iter().copied().collect()),
        );
        for (i, q) in poses.iter().enumerate() {
            let shade = 0.25 + 0.75 * i as f64 / poses.len() as f64;
            let pts: Vec<(f64, f64)> = arm.joints(q).iter().map(|p| (p[0], p[1])).collect();
            chart
                .draw_series(LineSeries::new(pts, BLACK.mix(shade).stroke_width(1)))
                .map_err(err)?;
        }
        let tip: Vec<(f64, f64)> = (0..plan.len())
            .map(|k| {
                let q: Vec<f64> = plan.position.row(k).iter().copied().collect();
                let p = arm.tip(&q);
                (p[0], p[1])
            })
            .collect();
        chart
            .draw_series(LineSeries::new(tip, COLORS[0].stroke_width(2)))
            .map_err(err)?;
        let v = task.config().via;
        chart
            .draw_series(std::iter::once(Cross::new(
                (v[0], v[1]),
                7,
                COLORS[1].stroke_width(3),
            )))
            .map_err(err)?;
    }
    root.present().map_err(err)
}

/// Writes `convergence.png`, `convergence.svg` and `arm.png` into `dir`.
pub fn write_viapoint_figures(
    dir: &Path,
    runs: &[RunRecord],
    task: &ViaPoint,
    title: &str,
) -> DrawResult<()> {
    register_font();
    {
        let png = dir.join("convergence.png");
        let root = BitMapBackend::new(&png, (900, 600)).into_drawing_area();
        convergence(&root, runs, title)?;
    }
    {
        let svg = dir.join("convergence.svg");
        let root = SVGBackend::new(&svg, (900, 600)).into_drawing_area();
        convergence(&root, runs, title)?;
    }
    if let Some(best) = runs.first() {
        let arm = dir.join("arm.png");
        let root = BitMapBackend::new(&arm, (1100, 520)).into_drawing_area();
        arm_motion(&root, task, &best.final_theta[0], &best.learner)?;
    }
    Ok(())
}
