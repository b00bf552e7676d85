//! Sweeps over learner settings: the grid, its expansion into a run's variants, and the
//! table of each setting's mean ± std policy cost.

use super::{ExperimentError, LearnerSettings, Overrides, Result, Results};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The most points a sweep's grid may have.
pub const MAX_GRID_POINTS: usize = 100_000;

/// A learner setting a sweep can vary (the `--grid` keys).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GridKey {
    /// σ (CMA-ES: σ₀).
    Sigma,
    /// N_b.
    NBest,
    /// The eliteness h.
    H,
    /// The ILC gain η.
    Eta,
    /// The decay γ.
    Decay,
    /// CMA-ES's λ.
    Lambda,
}

impl GridKey {
    /// Every key, as `--grid` names them.
    pub const ALL: [GridKey; 6] = [
        GridKey::Sigma,
        GridKey::NBest,
        GridKey::H,
        GridKey::Eta,
        GridKey::Decay,
        GridKey::Lambda,
    ];

    /// The name `--grid` takes.
    pub fn name(self) -> &'static str {
        match self {
            GridKey::Sigma => "sigma",
            GridKey::NBest => "n_best",
            GridKey::H => "h",
            GridKey::Eta => "eta",
            GridKey::Decay => "decay",
            GridKey::Lambda => "lambda",
        }
    }

    /// Whether the setting is a count (N_b, λ).
    fn is_count(self) -> bool {
        matches!(self, GridKey::NBest | GridKey::Lambda)
    }

    /// This setting's value in `s` (λ unset is Hansen's default, reported as NaN).
    pub fn value(self, s: &LearnerSettings) -> f64 {
        match self {
            GridKey::Sigma => s.sigma,
            GridKey::NBest => s.n_best as f64,
            GridKey::H => s.h,
            GridKey::Eta => s.eta,
            GridKey::Decay => s.decay,
            GridKey::Lambda => s.lambda.map_or(f64::NAN, |l| l as f64),
        }
    }

    fn set(self, o: &mut Overrides, v: f64) {
        match self {
            GridKey::Sigma => o.sigma = Some(v),
            GridKey::NBest => o.n_best = Some(v as usize),
            GridKey::H => o.h = Some(v),
            GridKey::Eta => o.eta = Some(v),
            GridKey::Decay => o.decay = Some(v),
            GridKey::Lambda => o.lambda = Some(v as usize),
        }
    }
}

/// Why a sweep's grid or table settings cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GridError {
    /// A `--grid` argument that is not `key=v1,v2,…`.
    #[error("--grid `{0}`: expected key=v1,v2,…")]
    Syntax(String),
    /// A key the grid does not vary.
    #[error("--grid: unknown key `{key}` (valid keys: {valid})")]
    UnknownKey {
        /// The key given.
        key: String,
        /// The valid keys, comma-separated.
        valid: String,
    },
    /// A key given twice.
    #[error("--grid: `{0}` is given twice")]
    Twice(&'static str),
    /// A value that is not a number.
    #[error("--grid {key}: `{value}` is not a number")]
    NotNumber {
        /// The key.
        key: &'static str,
        /// The value given.
        value: String,
    },
    /// A value its key cannot take.
    #[error("--grid {key}: `{value}` is not {requirement}")]
    BadValue {
        /// The key.
        key: &'static str,
        /// The value given.
        value: String,
        /// What the key needs.
        requirement: &'static str,
    },
    /// A grid of more than [`MAX_GRID_POINTS`] points.
    #[error("--grid: more than {MAX_GRID_POINTS} points")]
    TooLarge,
    /// A table trial outside the run.
    #[error("--at {trial}: the trials run from 1 to {iterations}")]
    At {
        /// The trial asked for.
        trial: usize,
        /// The run's trials.
        iterations: usize,
    },
    /// A threshold that is not finite.
    #[error("--threshold must be finite, got {}", direx_core::validate::Num(*.0))]
    Threshold(f64),
}

/// A grid error as the experiment path's.
fn grid_error(e: GridError) -> ExperimentError {
    ExperimentError::Grid(e)
}

/// Reads `--grid key=v1,v2,…` arguments: each key once, finite values (whole non-negative
/// numbers for `n_best` and `lambda`), at most [`MAX_GRID_POINTS`] points in all.
pub fn parse_grid(args: &[String]) -> Result<Vec<(GridKey, Vec<f64>)>> {
    let names: Vec<&str> = GridKey::ALL.iter().map(|k| k.name()).collect();
    let mut axes: Vec<(GridKey, Vec<f64>)> = Vec::new();
    for arg in args {
        let (key, values) = arg
            .split_once('=')
            .ok_or_else(|| grid_error(GridError::Syntax(arg.clone())))?;
        let key = GridKey::ALL
            .into_iter()
            .find(|k| k.name() == key.trim())
            .ok_or_else(|| {
                grid_error(GridError::UnknownKey {
                    key: key.trim().to_owned(),
                    valid: names.join(", "),
                })
            })?;
        if axes.iter().any(|(k, _)| *k == key) {
            return Err(grid_error(GridError::Twice(key.name())));
        }
        let mut parsed = Vec::new();
        for v in values.split(',') {
            let x: f64 = v.trim().parse().map_err(|_| {
                grid_error(GridError::NotNumber {
                    key: key.name(),
                    value: v.trim().to_owned(),
                })
            })?;
            let whole = x >= 0.0 && x.fract() == 0.0 && x < 1e9;
            if !x.is_finite() || (key.is_count() && !whole) {
                return Err(grid_error(GridError::BadValue {
                    key: key.name(),
                    value: v.trim().to_owned(),
                    requirement: if key.is_count() {
                        "a whole non-negative number"
                    } else {
                        "finite"
                    },
                }));
            }
            parsed.push(x);
        }
        axes.push((key, parsed));
    }
    let points = axes
        .iter()
        .try_fold(1usize, |n, (_, v)| n.checked_mul(v.len()))
        .filter(|&n| n <= MAX_GRID_POINTS);
    if points.is_none() {
        return Err(grid_error(GridError::TooLarge));
    }
    Ok(axes)
}

/// Every point of the product of `axes`, the last axis varying fastest.
pub fn expand_grid(axes: &[(GridKey, Vec<f64>)]) -> Vec<Overrides> {
    let mut points = vec![Overrides::default()];
    for (key, values) in axes {
        points = points
            .iter()
            .flat_map(|p| {
                values.iter().map(move |&v| {
                    let mut o = *p;
                    key.set(&mut o, v);
                    o
                })
            })
            .collect();
    }
    points
}

/// What a sweep reports: the keys it varies, the trials its table shows, and optionally the
/// cost whose first crossing it counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepSpec {
    /// The varied settings, in `--grid` order.
    pub keys: Vec<GridKey>,
    /// The trials (1-based) at which the table shows mean ± std.
    pub at: Vec<usize>,
    /// The cost whose first crossing (mean policy cost ≤ it) the table counts.
    pub threshold: Option<f64>,
}

impl SweepSpec {
    /// Whether the spec fits a run of `iterations` trials: every trial of `at` in 1 to
    /// `iterations`, and a finite threshold.
    pub fn check(&self, iterations: usize) -> Result<()> {
        if let Some(&t) = self.at.iter().find(|&&t| t == 0 || t > iterations) {
            return Err(grid_error(GridError::At {
                trial: t,
                iterations,
            }));
        }
        if let Some(c) = self.threshold
            && !c.is_finite()
        {
            return Err(grid_error(GridError::Threshold(c)));
        }
        Ok(())
    }
}

/// One setting of a sweep: its learner, settings and results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepRow {
    /// The learner.
    pub learner: String,
    /// The grid point's values, by key name.
    pub point: BTreeMap<String, f64>,
    /// Its full settings.
    pub settings: LearnerSettings,
    /// Mean policy cost at each trial of [`SweepSpec::at`].
    pub mean: Vec<f64>,
    /// Population std of the policy cost at the same trials.
    pub std: Vec<f64>,
    /// The first trial whose mean policy cost is ≤ the threshold, if any.
    pub trials_to_threshold: Option<usize>,
}

/// A sweep's table, as `sweep.json` holds it (`sweep.csv` is the same, flat).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepTable {
    /// The task.
    pub task: String,
    /// Series per setting.
    pub series: usize,
    /// Trials per series.
    pub iterations: usize,
    /// Master seed.
    pub seed: u64,
    /// What the sweep reports.
    pub spec: SweepSpec,
    /// One row per (learner, grid point), in run order.
    pub rows: Vec<SweepRow>,
}

impl SweepTable {
    /// The table of `results` as `spec` asks (trials past the run's end are refused).
    pub fn of(results: &Results, spec: &SweepSpec) -> Result<Self> {
        spec.check(results.iterations)?;
        let rows = results
            .runs
            .iter()
            .map(|r| SweepRow {
                learner: r.learner.clone(),
                point: spec
                    .keys
                    .iter()
                    .map(|k| (k.name().to_owned(), k.value(&r.settings)))
                    .collect(),
                settings: r.settings,
                mean: spec.at.iter().map(|&t| r.mean[t - 1]).collect(),
                std: spec.at.iter().map(|&t| r.std[t - 1]).collect(),
                trials_to_threshold: spec
                    .threshold
                    .and_then(|c| r.mean.iter().position(|&m| m <= c).map(|k| k + 1)),
            })
            .collect();
        Ok(Self {
            task: results.task.clone(),
            series: results.series,
            iterations: results.iterations,
            seed: results.seed,
            spec: spec.clone(),
            rows,
        })
    }

    /// The table as CSV: learner, the keys, then mean and std at each trial, then the trials
    /// to the threshold when one was given (empty where it was not reached).
    pub fn csv(&self) -> String {
        let mut out = String::from("learner");
        for k in &self.spec.keys {
            out.push(',');
            out.push_str(k.name());
        }
        for t in &self.spec.at {
            out.push_str(&format!(",mean_{t},std_{t}"));
        }
        if self.spec.threshold.is_some() {
            out.push_str(",trials_to_threshold");
        }
        out.push('\n');
        for r in &self.rows {
            out.push_str(&r.learner);
            for k in &self.spec.keys {
                out.push_str(&format!(",{}", r.point[k.name()]));
            }
            for (m, s) in r.mean.iter().zip(&r.std) {
                out.push_str(&format!(",{m},{s}"));
            }
            if self.spec.threshold.is_some() {
                out.push(',');
                if let Some(t) = r.trials_to_threshold {
                    out.push_str(&t.to_string());
                }
            }
            out.push('\n');
        }
        out
    }
}

impl SweepTable {
    /// The figure `sweep.png`: each row's mean policy cost at the last trial of
    /// [`SweepSpec::at`] against the setting's position in the grid, one line per learner,
    /// each point labelled with its values.
    pub fn scene(&self) -> super::Scene {
        use super::{Color, Label, Marker, MarkerShape, Panel, Polyline, Scene};
        let last = self.spec.at.len().saturating_sub(1);
        let trial = self.spec.at.get(last).copied().unwrap_or(self.iterations);
        let mut learners: Vec<&str> = Vec::new();
        for r in &self.rows {
            if !learners.contains(&r.learner.as_str()) {
                learners.push(&r.learner);
            }
        }
        let mut lines = Vec::new();
        let mut markers = Vec::new();
        let mut labels = Vec::new();
        for (i, learner) in learners.iter().enumerate() {
            let points: Vec<[f64; 2]> = self
                .rows
                .iter()
                .enumerate()
                .filter(|(_, r)| r.learner == *learner)
                .map(|(k, r)| {
                    [
                        k as f64 + 1.0,
                        r.mean.get(last).copied().unwrap_or(f64::NAN),
                    ]
                })
                .collect();
            for p in &points {
                markers.push(Marker {
                    at: *p,
                    shape: MarkerShape::Circle,
                    color: Color::Palette(i),
                    size: 4,
                    legend: None,
                });
            }
            lines.push(Polyline::new(points, Color::Palette(i), 2).legend(learner.to_string()));
        }
        for (k, r) in self.rows.iter().enumerate() {
            let text: Vec<String> = self
                .spec
                .keys
                .iter()
                .map(|k| format!("{}={}", k.name(), r.point[k.name()]))
                .collect();
            labels.push(Label {
                at: [
                    k as f64 + 1.0,
                    r.mean.get(last).copied().unwrap_or(f64::NAN),
                ],
                text: text.join(" "),
            });
        }
        Scene {
            file: "sweep".into(),
            panels: vec![Panel {
                title: format!("{}: mean policy cost at trial {trial}", self.task),
                x_label: "setting (grid order)".into(),
                y_label: "mean policy cost".into(),
                x_range: Some([0.5, self.rows.len() as f64 + 0.5]),
                y_range: None,
                equal_axes: false,
                lines,
                markers,
                labels,
            }],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_parse_and_expand_in_order() {
        let axes = parse_grid(&["sigma=1,2,5".into(), "n_best=3,5".into()]).unwrap();
        let points = expand_grid(&axes);
        assert_eq!(points.len(), 6);
        assert_eq!((points[0].sigma, points[0].n_best), (Some(1.0), Some(3)));
        assert_eq!((points[1].sigma, points[1].n_best), (Some(1.0), Some(5)));
        assert_eq!((points[5].sigma, points[5].n_best), (Some(5.0), Some(5)));
        assert_eq!(expand_grid(&[]).len(), 1);
    }

    #[test]
    fn bad_grids_are_named() {
        let err = |a: &[&str]| {
            let v: Vec<String> = a.iter().map(|s| s.to_string()).collect();
            parse_grid(&v).unwrap_err().to_string()
        };
        assert!(err(&["sigma"]).contains("expected key=v1,v2"));
        assert!(err(&["tau=1"]).contains("unknown key `tau`"));
        assert!(err(&["sigma=1", "sigma=2"]).contains("given twice"));
        assert!(err(&["sigma=1,x"]).contains("`x` is not a number"));
        assert!(err(&["sigma=inf"]).contains("not finite"));
        assert!(err(&["n_best=2.5"]).contains("whole"));
        assert!(
            err(&[
                "sigma=1,2,3,4,5,6,7,8,9,10",
                "h=1,2,3,4,5,6,7,8,9,10",
                "eta=1,2,3,4,5,6,7,8,9,10",
                "decay=1,2,3,4,5,6,7,8,9,10",
                "lambda=1,2,3,4,5,6,7,8,9,10,11"
            ])
            .contains("more than")
        );
    }
}
