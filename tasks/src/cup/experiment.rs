//! The cup task on the experiment path: the speed ILC, presets, and the figure of the speed
//! along the path (the paper's Fig. 8).

use super::{Cup, CupConfig, CupIlc, CupOptimumOptions, LevelIlc, ModelIlc, Screened};
use crate::experiment::{
    Color, Experiment, Learned, LearnerKind, LearnerSettings, Marker, MarkerShape, Panel, Polyline,
    Reference, Scene, Setup, SignalNeed, TaskDef, ThetaBlock,
};
use direx_core::validate::Valid;
use direx_core::{Explorer, IlcModel, Params};
use direx_explorers::{SpeedIlc, SpeedIlcConfig};
use std::sync::Arc;

impl TaskDef for Cup {
    const NAME: &'static str = "cup";
    const SUMMARY: &'static str = "carry a glass of water along an S-bend as fast as possible without spilling (paper §4.3, Figs. 7-8); speed-profile ILC";
    const KEYS: &'static [(&'static str, &'static str)] = &[
        (
            "demo_duration",
            "T₀, the demonstration's duration and the DMP's τ, s",
        ),
        ("dt", "the Euler step and the sensor's reading interval, s"),
        ("kernels", "kernels per DOF of the shape DMP"),
        (
            "speed_kernels",
            "M, kernels of the speed profile (θ has M entries)",
        ),
        ("nu_min", "ν_min, the floor of the speed profile"),
        ("end_phase", "the phase at which the motion ends"),
        (
            "settle",
            "how long the simulation and the sensor go on after the end, s",
        ),
        (
            "plant",
            "the simulated glass and liquid: fill (m), radius (m), zeta",
        ),
        (
            "model",
            "the nominal glass and liquid the model-based ILC uses",
        ),
        ("gravity", "g, m/s²"),
        ("ring", "the ring's height above the resting level, m"),
        (
            "sensor_high",
            "the sensor's reading while the liquid touches the ring, V",
        ),
        ("u0", "U₀ of eqs. (22)–(23), V"),
        ("gamma", "γ of eq. (22)"),
        ("window", "readings per cost window"),
        (
            "duration_weight",
            "the terminal cost per second of duration",
        ),
        (
            "ilc",
            "which speed ILC directs the first phase: model, level, or paper",
        ),
        (
            "ilc_margin",
            "model and level ILC: the target peak elevation as a fraction of the ring height",
        ),
        (
            "ilc_step_limit",
            "level ILC: the largest factor by which one step changes ν",
        ),
        ("ilc_nu_cap", "level ILC: the highest ν a step may set"),
        (
            "ilc_trust",
            "model ILC: the longest step in v (the first step's, with the adaptive rule)",
        ),
        (
            "ilc_trust_rule",
            "model ILC: adaptive (from the best directed trial, the step length growing after trials that lower the best cost and shrinking after those that do not) or fixed (from the last trial, ilc_trust long)",
        ),
        (
            "ilc_trust_growth",
            "model ILC, adaptive rule: the trust length's factor of growth and of shrinking",
        ),
        (
            "ilc_trust_max",
            "model ILC, adaptive rule: the longest the trust length grows",
        ),
        (
            "explore_screen",
            "directed learners' random phase: draws whose nominal-model peak is above this fraction of the ring are moved back towards the policy (null: every draw as drawn)",
        ),
        (
            "ilc_patience",
            "model ILC, adaptive rule: directed trials in a row that do not lower the best cost before the switch to random exploration",
        ),
        ("nu_max", "ν_max of eq. (16) (paper ILC)"),
        ("xi_nu", "ξ_ν of eq. (16) (paper ILC)"),
        ("xi_d", "ξ_d of eq. (16) (paper ILC)"),
        ("delta_t", "δt of eq. (18), s (paper ILC)"),
    ];
    type Config = CupConfig;

    fn from_config(config: Valid<CupConfig>) -> direx_core::Result<Self> {
        Ok(Self::new(config)?)
    }
}

/// The cup task on the experiment path (registered as `cup`).
impl Experiment for Cup {
    fn setup(self: Arc<Self>) -> Setup {
        Setup::new(self.policy().clone(), self.theta_1().clone(), self)
    }

    fn title(&self) -> Option<String> {
        Some(match self.config().ilc {
            CupIlc::Model => "cup task".into(),
            CupIlc::Level => "cup task (peak-level ILC)".into(),
            CupIlc::Paper => "cup task (paper's speed ILC)".into(),
        })
    }

    /// The paper's rule, except for the model ILC's adaptive trust rule, whose rejected
    /// steps are part of the method: it hands over after `ilc_patience` of them in a row.
    fn switch_rule(&self) -> direx_explorers::SwitchRule {
        let c = self.config();
        match (c.ilc, c.ilc_trust_rule) {
            (CupIlc::Model, super::CupTrustRule::Adaptive) => {
                direx_explorers::SwitchRule::Patience(c.ilc_patience)
            }
            _ => direx_explorers::SwitchRule::FirstNonDecrease,
        }
    }

    /// The Gaussian screened by the nominal model ([`Screened`]) unless `explore_screen` is
    /// `null`.
    fn random_explorer(
        &self,
        gaussian: direx_explorers::Gaussian,
        _settings: &LearnerSettings,
    ) -> Box<dyn Explorer> {
        match self.config().explore_screen {
            Some(screen) => Box::new(Screened::new(
                Box::new(gaussian),
                Arc::new(self.clone()),
                screen,
            )),
            None => Box::new(gaussian),
        }
    }

    /// Speed-profile ILC with the learner's κ and η: [`LevelIlc`] on the measured elevation
    /// (the default), or the paper's eqs. (16)–(18) on the spill sensor with the task's
    /// ν_max, ξ_ν, ξ_d and δt (`ilc = paper`).
    fn directed(
        self: Arc<Self>,
        settings: &LearnerSettings,
    ) -> Option<direx_core::Result<Box<dyn Explorer>>> {
        let c = self.config();
        match c.ilc {
            CupIlc::Level => {
                return Some(Ok(Box::new(LevelIlc::new(
                    self.clone(),
                    settings.kappa,
                    settings.eta,
                ))));
            }
            CupIlc::Model => {
                return Some(Ok(Box::new(ModelIlc::new(self.clone(), settings.eta))));
            }
            CupIlc::Paper => {}
        }
        let dmp = self.policy().dmp();
        let config = SpeedIlcConfig {
            kappa: settings.kappa,
            eta: settings.eta,
            xi_nu: c.xi_nu,
            xi_d: c.xi_d,
            nu_max: c.nu_max,
            delta_t: c.delta_t,
            alpha_x: dmp.gains().alpha_x,
            tau: dmp.tau(),
        };
        let model: Arc<dyn IlcModel> = self.clone();
        Some(
            config
                .check()
                .map(|valid| Box::new(SpeedIlc::new(valid, model)) as Box<dyn Explorer>)
                .map_err(Into::into),
        )
    }

    fn signals(&self) -> Vec<SignalNeed> {
        vec![
            SignalNeed::new(
                direx_core::signal::ILC_DEVIATION,
                1,
                "the spill sensor's deviation b = U − U₀ of eq. (23), V",
            ),
            SignalNeed::new(
                super::LEVEL,
                1,
                "the peak wall elevation of each cost window, m",
            ),
        ]
    }

    fn default_run(&self) -> (usize, usize) {
        (8, 100)
    }

    /// How the presets were chosen (`direx run cup --learner … --sigma … --n-best …`, 8
    /// series × 100 trials, seed 1; the results are in the README):
    ///
    /// - ILC+PI² with the model-based ILC takes its full step (η = 1); the random phase was
    ///   swept over σ ∈ {0.005, 0.01, 0.02, 0.05} and N_b ∈ {1, 2, 3, 5} for the mean at
    ///   trials 40 and 100: σ = 0.01, N_b = 3 (N_b hardly matters: the best trial dominates).
    /// - The paper's speed ILC keeps the paper's κ = 1, η = 0.01; the peak-level ILC uses
    ///   η = ½ (the ν² law); both with the same random phase.
    /// - PI² alone was tuned over σ ∈ {0.05, 0.1, 0.2, 0.4} and N_b ∈ {3, 5, 10}: σ = 0.2,
    ///   N_b = 3 (`direx sweep cup --learner pi2 --grid sigma=0.05,0.1,0.2,0.4 --grid
    ///   n_best=3,5,10`).
    /// - CMA-ES from θ₁: σ₀ over {0.1, 0.3, 0.5, 1}: 0.3 (Hansen's λ = 10 for n = 10).
    ///   ILC followed by CMA-ES: ILC+PI²'s directed gains, σ₀ over {0.01, 0.03, 0.1}: 0.01.
    /// - The other learners use σ = 0.2, N_b = 10, h = 10 untuned.
    fn preset(&self, kind: LearnerKind) -> LearnerSettings {
        let base = LearnerSettings {
            sigma: 0.2,
            kappa: 1.0,
            eta: 0.01,
            ..LearnerSettings::default()
        };
        let directed = LearnerSettings {
            n_best: 3,
            sigma: 0.01,
            eta: match self.config().ilc {
                CupIlc::Paper => 0.01,
                CupIlc::Level => 0.5,
                CupIlc::Model => 1.0,
            },
            ..base
        };
        match kind {
            LearnerKind::IlcPi2 => directed,
            LearnerKind::Pi2 => LearnerSettings { n_best: 3, ..base },
            LearnerKind::CmaEs => LearnerSettings { sigma: 0.3, ..base },
            LearnerKind::IlcCmaEs => directed,
            _ => base,
        }
    }

    fn cost_parts(&self) -> &'static [&'static str] {
        &["duration", "spill_windows", "peak_level"]
    }

    /// Sequential quadratic programming from θ₁ on the simulated plant
    /// ([`Cup::reference_optimum`]).
    fn optimum(&self) -> Option<direx_core::Result<Reference>> {
        Some(
            self.reference_optimum(self.theta_1(), &CupOptimumOptions::default())
                .map(|o| Reference {
                    total: o.total,
                    parts: Reference::named(&[
                        ("duration", o.duration),
                        ("spill_windows", 0.0),
                        ("peak_level", o.peak_level),
                    ]),
                    extra: Vec::new(),
                    theta: o.theta,
                    iterations: o.iterations,
                }),
        )
    }

    /// The speed profile's weights.
    fn layout(&self) -> Vec<ThetaBlock> {
        let m = self.config().speed_kernels;
        vec![ThetaBlock::new(
            "v",
            m,
            format!("speed-profile weights of ν(x) = 1 + vᵀΨ(x), kernels 1–{m} (eq. 9)"),
            "",
        )]
    }

    /// The cup's speed against the normalised arc length s for θ₁ (the demonstration's
    /// timing), the best directed trial and the final θ of the first learner (series 0),
    /// with a marker where the liquid came closest to the ring: the paper's Fig. 8.
    fn scene(&self, learned: &[Learned]) -> direx_core::Result<Option<Scene>> {
        let mut lines = Vec::new();
        let mut markers = Vec::new();
        let mut profile = |theta: &Params, name: String, color: Color| -> direx_core::Result<()> {
            let (points, peak, run) = self.speed_profile(theta)?;
            lines.push(Polyline::new(points, color, 2).legend(format!(
                "{name}: {:.3} s, C = {:.1}",
                run.duration,
                run.outcome.total()
            )));
            markers.push(Marker {
                at: peak,
                shape: MarkerShape::Circle,
                color,
                size: 4,
                legend: None,
            });
            Ok(())
        };
        profile(
            self.theta_1(),
            "demonstration (θ₁)".into(),
            Color::Gray(0.6),
        )?;
        if let Some((l, directed)) = learned
            .iter()
            .find_map(|l| l.directed.as_ref().map(|d| (l, d)))
        {
            profile(
                directed,
                format!("after ILC ({})", l.learner),
                Color::Palette(2),
            )?;
        }
        for (i, l) in learned.iter().take(2).enumerate() {
            profile(
                &l.theta,
                format!("final ({})", l.learner),
                Color::Palette(i),
            )?;
        }
        Ok(Some(Scene {
            file: "speed".into(),
            panels: vec![Panel {
                title: "speed along the path (dots: liquid closest to the ring)".into(),
                x_label: "normalised arc length s".into(),
                y_label: "speed [m/s]".into(),
                x_range: Some([0.0, 1.0]),
                y_range: None,
                equal_axes: false,
                lines,
                markers,
                labels: vec![],
            }],
        }))
    }
}

impl Cup {
    /// The speed |ẏ| against the arc length travelled over the path's length, up to the end
    /// of the motion, the point of the peak wall elevation, and the scored run.
    fn speed_profile(
        &self,
        theta: &Params,
    ) -> direx_core::Result<(Vec<[f64; 2]>, [f64; 2], super::CupRun)> {
        let plan = self.policy().rollout(theta)?;
        let run = self.score(&plan)?;
        let length = super::path(0.0)[1]
            .iter()
            .map(|d| d * d)
            .sum::<f64>()
            .sqrt();
        let mut s = 0.0;
        let mut points = Vec::with_capacity(plan.len());
        let mut peak = [0.0, 0.0];
        for r in 0..plan.len() {
            if r > 0 {
                let d = plan.position.row(r) - plan.position.row(r - 1);
                s += d.norm() / length;
            }
            let speed = plan.velocity.row(r).norm();
            if r == run.peak_step {
                peak = [s, speed];
            }
            if plan.time[r] <= run.duration {
                points.push([s, speed]);
            }
        }
        Ok((points, peak, run))
    }
}
