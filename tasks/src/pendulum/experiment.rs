//! The pendulum task on the experiment path: presets, the directed explorer, the eval
//! input of raw command samples, and the figure of the paths (the paper's Fig. 4).

use super::trust::TrustIlc;
use super::{Pendulum, PendulumConfig, PendulumIlcMap, PendulumOptimumOptions};
use crate::experiment::{
    Color, Experiment, ExperimentError, Learned, LearnerKind, LearnerSettings, Panel, Polyline,
    Reference, Result, Scene, Setup, SignalNeed, TaskDef, ThetaBlock, trajectory_ilc,
};
use direx_core::validate::Valid;
use direx_core::{Explorer, Outcome, Params};
use direx_explorers::{EndRule, IlcConfig, SwitchRule};
use std::sync::Arc;

impl TaskDef for Pendulum {
    const NAME: &'static str = "pendulum";
    const SUMMARY: &'static str = "pendulum on a compliant wrist traces a square (paper §4.2, Figs. 3-4); ILC: norm-optimal on a nominal model or the paper's";
    const KEYS: &'static [(&'static str, &'static str)] = &[
        (
            "plant",
            "the simulated plant: g (m/s²), k (N/m), l (m), m (kg), m_r (kg), zeta",
        ),
        (
            "model",
            "the nominal model the model-based ILC uses, same fields as plant",
        ),
        ("side", "the square's side, m"),
        ("speed", "the speed along the square, m/s"),
        (
            "hold",
            "how long the pendulum must stay still at the end, s",
        ),
        ("samples", "command samples"),
        ("sample_dt", "time between command samples, s"),
        ("steps_per_sample", "RK4 steps per command sample"),
        ("kernels", "kernels per axis (θ has 2 × kernels entries)"),
        (
            "kernel_width",
            "kernel standard deviation in units of the centre spacing",
        ),
        (
            "ilc_map",
            "how ILC's correction becomes θ: trust-region, norm-optimal-tv, norm-optimal, or paper",
        ),
        (
            "ilc_lead",
            "the paper's map: the lead in samples of e(k + lead)",
        ),
        (
            "ilc_q_cutoff",
            "the paper's map: cutoff of the zero-phase low-pass on the correction, Hz (null: none)",
        ),
        (
            "ilc_regularisation",
            "the norm-optimal maps: λ relative to the normal matrix's mean diagonal (null: the map's default)",
        ),
        (
            "ilc_tv_states",
            "the time-varying map: linearise along the model's states (model) or the measured ones",
        ),
        (
            "ilc_l1_epsilon",
            "the norm-optimal maps: weigh each sample by 1/(‖e‖ + ε), ε in m (null: all alike)",
        ),
        (
            "optimum_iterations",
            "`direx optimum pendulum`: the most subproblems the reference optimum solves",
        ),
        (
            "ilc_trust_radius",
            "the trust-region map: the first radius on ‖Δθ‖, m (without model steps)",
        ),
        (
            "ilc_patience",
            "the trust-region map: directed trials in a row without a new best before random exploration",
        ),
        (
            "ilc_model_steps",
            "the trust-region map: subproblems on the measurement-corrected model between trials (0: one linearised step a trial)",
        ),
        (
            "ilc_model_slope",
            "the model steps' slope correction: estimated (both Jacobians from estimated states), exact (the model's exact one against the measured-states one) or none (true and false read as exact and none)",
        ),
        (
            "ilc_model_radius",
            "the model steps' first region on ‖θ − θ_b‖, m (null: unbounded until a directed trial fails)",
        ),
        (
            "scp_metric",
            "the optimum's and the model steps' trust-region norm: μ in ‖JΔ‖²/s + μ‖Δ‖² (null: ‖Δθ‖)",
        ),
    ];
    type Config = PendulumConfig;

    fn from_config(config: Valid<PendulumConfig>) -> direx_core::Result<Self> {
        Self::new(config)
    }
}

/// The pendulum task on the experiment path (registered as `pendulum`).
impl Experiment for Pendulum {
    fn setup(self: Arc<Self>) -> Setup {
        Setup::new(self.policy().clone(), self.theta_1().clone(), self)
    }

    fn title(&self) -> Option<String> {
        Some(match self.config().ilc_map {
            PendulumIlcMap::NormOptimal => "pendulum task (LTI ILC)".into(),
            PendulumIlcMap::NormOptimalTv => "pendulum task (time-varying norm-optimal ILC)".into(),
            PendulumIlcMap::Paper => "pendulum task (paper's ILC)".into(),
            PendulumIlcMap::TrustRegion => "pendulum task".into(),
        })
    }

    /// Trajectory ILC of eq. (15): on the command with the lead `ilc_lead` (the paper's
    /// map), or on the bob's path with no shift (the norm-optimal map); past the end the
    /// last error is held.
    fn directed(
        self: Arc<Self>,
        settings: &LearnerSettings,
    ) -> Option<direx_core::Result<Box<dyn Explorer>>> {
        if self.config().ilc_map == PendulumIlcMap::TrustRegion {
            return Some(Ok(Box::new(TrustIlc::new(self.clone(), settings.eta))));
        }
        let config = IlcConfig {
            shift: self.required_shift_for_map(),
            end: EndRule::Hold,
            ..IlcConfig::new(settings.kappa, settings.eta)
        };
        Some(trajectory_ilc(config, self.clone()))
    }

    /// The paper's rule, except for the trust-region map, whose rejected steps are part of
    /// the method: it hands over after `ilc_patience` of them in a row.
    fn switch_rule(&self) -> SwitchRule {
        match self.config().ilc_map {
            PendulumIlcMap::TrustRegion => SwitchRule::Patience(self.config().ilc_patience),
            _ => SwitchRule::FirstNonDecrease,
        }
    }

    fn default_run(&self) -> (usize, usize) {
        (10, 300)
    }

    /// How the presets were chosen (`direx run pendulum --learner … --sigma … --n-best …
    /// --h …`, 10 series × 300 trials, seed 1; the results are in the README):
    ///
    /// - ILC+PI² with either norm-optimal map: η = 1 (the full correction the model
    ///   predicts), κ = 1; the random phase swept on the LTI map (where it starts at trial
    ///   54) over σ ∈ {0.3, 0.6, 1, 2} mm, N_b ∈ {3, 5, 10}, h ∈ {10, 30} for the best mean
    ///   at trial 300: σ = 0.6 mm, N_b = 3, h = 10. With the time-varying map (the default)
    ///   ILC directs all 300 trials, and over N_b ∈ {1, 2, 3, 5}, h ∈ {10, 30} the cost at
    ///   trial 300 stays within 4.30–4.32.
    /// - ILC+PI² with the paper's map keeps the paper's κ = 1, ν = 0.5 (and its lead of one
    ///   sample) with the same random phase.
    /// - PI² alone was tuned for its own best mean at trial 300 over σ ∈ {2, 5, 10, 20} mm
    ///   and N_b ∈ {3, 5, 10} (h = 10): σ = 10 mm, N_b = 5 (`direx sweep pendulum --learner
    ///   pi2 --grid sigma=0.002,0.005,0.01,0.02 --grid n_best=3,5,10`).
    /// - CMA-ES keeps Hansen's λ = 17 (n = 80); σ₀ tuned over {2, 5, 10, 20, 40, 80} mm for
    ///   the mean at trial 300: 40 mm. ILC followed by CMA-ES keeps ILC+PI²'s directed gains;
    ///   σ₀ tuned over {0.3, 0.6, 1, 2, 4} mm: 0.6 mm.
    /// - The other learners use σ = 2 mm, N_b = 10, h = 10 untuned.
    fn preset(&self, kind: LearnerKind) -> LearnerSettings {
        let base = LearnerSettings {
            sigma: 0.002,
            ..LearnerSettings::default()
        };
        let paper = self.config().ilc_map == PendulumIlcMap::Paper;
        match kind {
            LearnerKind::IlcPi2 => LearnerSettings {
                n_best: 3,
                sigma: 0.0006,
                eta: if paper { 0.5 } else { 1.0 },
                ..base
            },
            LearnerKind::Pi2 => LearnerSettings {
                n_best: 5,
                sigma: 0.01,
                ..base
            },
            LearnerKind::CmaEs => LearnerSettings {
                sigma: 0.04,
                ..base
            },
            LearnerKind::IlcCmaEs => LearnerSettings {
                sigma: 0.0006,
                ..self.preset(LearnerKind::IlcPi2)
            },
            _ => base,
        }
    }

    fn cost_parts(&self) -> &'static [&'static str] {
        &["square", "hold", "max_error"]
    }

    /// Sequential convex programming from θ₁ on the simulated plant
    /// ([`Pendulum::reference_optimum`]), at most `optimum_iterations` subproblems.
    fn optimum(&self) -> Option<direx_core::Result<Reference>> {
        let theta_1 = self.theta_1();
        Some(
            self.reference_optimum(
                theta_1,
                &PendulumOptimumOptions {
                    max_iterations: self.config().optimum_iterations,
                    metric: self.config().scp_metric,
                    ..PendulumOptimumOptions::default()
                },
            )
            .map(|o| Reference {
                total: o.total,
                parts: Reference::named(&[
                    ("square", o.square),
                    ("hold", o.hold),
                    ("max_error", o.max_error),
                ]),
                extra: Reference::named(&[
                    ("last_predicted_fall", o.last_predicted_fall),
                    ("distance_from_theta_1", (&o.theta - theta_1).norm()),
                ]),
                theta: o.theta,
                iterations: o.iterations,
            }),
        )
    }

    /// The x weights, then the y weights, of the robot's Cartesian command.
    fn layout(&self) -> Vec<ThetaBlock> {
        let k = self.config().kernels;
        ["x", "y"]
            .iter()
            .map(|axis| {
                ThetaBlock::new(
                    *axis,
                    k,
                    format!("kernel weights of the robot's {axis} command, offsets from the start, kernels 1–{k}"),
                    "m",
                )
            })
            .collect()
    }

    fn signals(&self) -> Vec<SignalNeed> {
        vec![
            SignalNeed::new(
                direx_core::signal::ILC_ERROR,
                2,
                "the tracking error e = p_d − p_p, m",
            ),
            SignalNeed::new(super::COMMAND, 2, "the commanded wrist path p_r, m"),
            SignalNeed::new(super::BOB, 2, "the measured bob path p_p, m"),
            SignalNeed::new(super::WRIST, 2, "the measured wrist path, m"),
        ]
    }

    /// `{"p_r": [[x, y], …]}`: the command samples given directly, one per t_k.
    fn evaluate_input(&self, input: &serde_json::Value) -> Option<Result<Outcome>> {
        let object = input.as_object()?;
        Some((|| {
            if let Some(key) = object.keys().find(|k| *k != "p_r") {
                return Err(ExperimentError::EvalUnknownKey {
                    key: direx_policies::limits::echo(key),
                    expected: "p_r",
                });
            }
            let rows = object.get("p_r").ok_or(ExperimentError::EvalKey("p_r"))?;
            let command: Vec<[f64; 2]> =
                serde_json::from_value(rows.clone()).map_err(|source| {
                    ExperimentError::EvalInput {
                        what: "p_r must be rows [x, y] of numbers",
                        source,
                    }
                })?;
            Ok(self.outcome(&command)?)
        })())
    }

    /// The paths in the plane: desired (dashed), commanded, wrist and bob, for θ₁, after
    /// ILC (the best directed trial of the first learner that has one) and at the end (the
    /// first learner's final θ), series 0: the paper's Fig. 4.
    fn scene(&self, learned: &[Learned]) -> direx_core::Result<Option<Scene>> {
        let mut panels = vec![self.paths(self.theta_1(), "initial (θ₁)".into())?];
        if let Some((l, directed)) = learned
            .iter()
            .find_map(|l| l.directed.as_ref().map(|d| (l, d)))
        {
            panels.push(self.paths(directed, format!("after ILC ({})", l.learner))?);
        }
        if let Some(l) = learned.first() {
            panels.push(self.paths(&l.theta, format!("final ({})", l.learner))?);
        }
        Ok(Some(Scene {
            file: "paths".into(),
            panels,
        }))
    }
}

impl Pendulum {
    fn paths(&self, theta: &Params, title: String) -> direx_core::Result<Panel> {
        let command = self.policy().command(theta);
        let response = self.simulate(&command);
        let line = |p: &[[f64; 2]]| p.to_vec();
        let cost = self.outcome(&command)?.total();
        Ok(Panel {
            title: format!("{title}: C = {cost:.2}"),
            x_label: "x [m]".into(),
            y_label: "y [m]".into(),
            x_range: None,
            y_range: None,
            equal_axes: true,
            lines: vec![
                Polyline::new(line(self.desired()), Color::Gray(1.0), 1)
                    .dashed()
                    .legend("desired p_d"),
                Polyline::new(line(&command), Color::Palette(0), 1).legend("command p_r"),
                Polyline::new(line(&response.wrist), Color::Palette(2), 1).legend("wrist"),
                Polyline::new(line(&response.bob), Color::Palette(1), 2).legend("pendulum p_p"),
            ],
            markers: vec![],
            labels: vec![],
        })
    }
}
