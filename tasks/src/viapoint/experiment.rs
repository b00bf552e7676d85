//! The via-point task on the experiment path: its presets, its directed explorer, its
//! reference optimum and its figure.

use super::{Finish, IlcMap, IlcObjective, OptimumOptions, ViaPoint, ViaPointConfig};
use crate::experiment::{
    Color, Experiment, Learned, LearnerKind, LearnerSettings, Marker, MarkerShape, Panel, Polyline,
    Reference, Scene, Setup, SignalNeed, TaskDef, ThetaBlock, trajectory_ilc,
};
use direx_core::validate::Valid;
use direx_core::{Explorer, Params, Policy};
use direx_explorers::IlcConfig;
use std::sync::Arc;

impl TaskDef for ViaPoint {
    const NAME: &'static str = "viapoint";
    const SUMMARY: &'static str = "10-DOF planar arm through a via-point (paper §4.1, Fig. 1); ILC: norm-optimal or the paper's refit";
    const KEYS: &'static [(&'static str, &'static str)] = &[
        ("dof", "d, the number of joints of the planar arm"),
        ("link", "length of every link, m"),
        ("tau", "τ, the DMP's duration, s"),
        ("kernels", "kernels per joint (θ has dof × kernels entries)"),
        ("dt", "Euler step of the DMP rollout, s"),
        ("every", "record a plan sample every this many Euler steps"),
        (
            "k_a",
            "K_a, weight of the squared joint accelerations (eq. 19)",
        ),
        (
            "k_u",
            "K_u, weight of the squared weights, the parameter cost (eq. 19)",
        ),
        (
            "k_vp",
            "K_vp, weight of the squared via-point distance (eq. 19)",
        ),
        ("via", "the via point x_vp the tip must pass, [x, y] in m"),
        ("t_via", "t_vp, when the tip should pass the via point, s"),
        (
            "ilc_sigma",
            "σ of the ILC error weighting exp(−(t − t_vp)²/σ) of eq. (21), s²",
        ),
        (
            "ik_damping",
            "damping λ of the pseudo-inverse inverse kinematics",
        ),
        ("ik_iterations", "damped pseudo-inverse steps per sample"),
        (
            "ilc_map",
            "how ILC's corrected tip path becomes θ: norm-optimal, or refit (the paper's)",
        ),
        (
            "ilc_objective",
            "the norm-optimal map's objective: plan-cost (the whole cost, via-point as its penalty) or change (the change's acceleration, via-point as a constraint)",
        ),
        (
            "optimum_finish",
            "`direx optimum` only: weight of ending at rest at the goal (null: the paper's cost)",
        ),
    ];
    type Config = ViaPointConfig;

    fn from_config(config: Valid<ViaPointConfig>) -> direx_core::Result<Self> {
        Self::new(config)
    }
}

/// The via-point task on the experiment path (registered as `viapoint`).
impl Experiment for ViaPoint {
    fn setup(self: Arc<Self>) -> Setup {
        Setup::new(self.policy().clone(), self.theta_1().clone(), self)
    }

    fn title(&self) -> Option<String> {
        let c = self.config();
        Some(match c.ilc_map {
            IlcMap::NormOptimal => format!("via-point task (K_u = {})", c.k_u),
            IlcMap::Refit => format!("via-point task (K_u = {}, refit ILC map)", c.k_u),
        })
    }

    /// Trajectory ILC of eq. (15) on the tip path, with the prediction shift the task's
    /// ILC map needs ([`ViaPoint::ilc_shift`]).
    fn directed(
        self: Arc<Self>,
        settings: &LearnerSettings,
    ) -> Option<direx_core::Result<Box<dyn Explorer>>> {
        let config = IlcConfig {
            shift: self.ilc_shift(),
            ..IlcConfig::new(settings.kappa, settings.eta)
        };
        Some(trajectory_ilc(config, self))
    }

    /// The settings of `kind` with this task's K_u and ILC map. How they were chosen
    /// (15 series × 100 trials, `direx run viapoint` with `--sigma`, `--h`, `--n-best`,
    /// `--eta` sweeps; the results are in the README):
    ///
    /// - PI² alone was tuned for its own best mean policy cost at trial 100 over
    ///   σ ∈ {2, 5, 10, 20, 40, 80}, N_b ∈ {3, 5, 8, 10}, h ∈ {3, 10, 30} (seed 1):
    ///   `direx sweep viapoint [--ku 0] --learner pi2 --grid sigma=2,5,10,20,40,80
    ///   --grid n_best=3,5,8,10 --grid h=3,10,30` reproduces it.
    /// - ILC+PI² with the norm-optimal map and the whole plan cost as its objective (the
    ///   default) takes the full step, η = 1, κ = 1; the rest as below.
    /// - ILC+PI² with the norm-optimal map's change objective keeps the paper's gains κ = 1, η = 0.4 and was
    ///   swept on seeds 1–3 over σ ∈ {0.5, 2, 5, 10, 20}, N_b ∈ {3, 5} and η ∈ {0.2, 0.3,
    ///   0.4} (K_u > 0) or {0.4, 0.7, 1} (K_u = 0); N_b = 3, σ = 2 was best or near best for
    ///   both K_u (`direx sweep viapoint --learner ilc-pi2 --grid sigma=0.5,2,5,10,20 --grid
    ///   n_best=3,5 --grid eta=0.2,0.3,0.4 --seed 1`, and seeds 2, 3).
    /// - With the paper's refit map it was swept over σ ∈ {2, 5, 10, 20, 40}, N_b ∈ {3, 5,
    ///   10}, h ∈ {10, 30} and decay ∈ {1, 0.99}; with K_u > 0 it uses η = 0.15, the gain
    ///   whose first ILC step costs least over η ∈ {0.05 … 0.4} (the paper's 0.4 makes the
    ///   first step cost more than θ₁, because a refit step trades a lower via-point term
    ///   for larger weights).
    /// - CMA-ES keeps Hansen's λ = 15 (n = 50) and had its σ₀ tuned over {20, 40, 80, 160,
    ///   320} (seed 1; `direx sweep viapoint --learner cma-es --grid sigma=20,40,80,160,320`):
    ///   80 with K_u > 0, 160 with K_u = 0. ILC followed by CMA-ES keeps ILC+PI²'s directed
    ///   gains and had σ₀ tuned over {0.05, 0.2, 0.5, 1, 2, 5, 10} (`--learner ilc-cma-es
    ///   --grid sigma=0.05,0.2,0.5,1,2,5,10`): 5 with K_u > 0, 0.2 with K_u = 0.
    /// - The other learners use σ = 20, N_b = 10, h = 10 untuned (decay 0.98 for the batch
    ///   learners).
    fn preset(&self, kind: LearnerKind) -> LearnerSettings {
        let base = LearnerSettings::default();
        let parameter_cost = self.config().k_u > 0.0;
        let refit = self.config().ilc_map == IlcMap::Refit;
        let plan_cost = !refit && self.config().ilc_objective == IlcObjective::PlanCost;
        match kind {
            LearnerKind::IlcPi2 if refit && parameter_cost => LearnerSettings {
                n_best: 3,
                sigma: 10.0,
                eta: 0.15,
                ..base
            },
            LearnerKind::IlcPi2 => LearnerSettings {
                n_best: 3,
                sigma: 2.0,
                // The whole-cost step's fixed point is the optimum at η = 1 only (with
                // η < 1 it weighs the via-point term by η).
                eta: if plan_cost { 1.0 } else { base.eta },
                ..base
            },
            LearnerKind::Pi2 if parameter_cost => LearnerSettings { n_best: 5, ..base },
            LearnerKind::Pi2 => LearnerSettings {
                n_best: 5,
                sigma: 40.0,
                h: 30.0,
                ..base
            },
            LearnerKind::CmaEs => LearnerSettings {
                sigma: if parameter_cost { 80.0 } else { 160.0 },
                ..base
            },
            LearnerKind::IlcCmaEs => LearnerSettings {
                sigma: if parameter_cost { 5.0 } else { 0.2 },
                ..self.preset(LearnerKind::IlcPi2)
            },
            LearnerKind::Pi2Batch | LearnerKind::PiBb => LearnerSettings {
                decay: 0.98,
                ..base
            },
            _ => base,
        }
    }

    fn cost_parts(&self) -> &'static [&'static str] {
        &["acceleration", "parameter", "via_point"]
    }

    /// Joint-major: joint 1's kernel weights, then joint 2's, …
    fn layout(&self) -> Vec<ThetaBlock> {
        let c = self.config();
        (1..=c.dof)
            .map(|j| {
                ThetaBlock::new(
                    format!("joint {j}"),
                    c.kernels,
                    format!(
                        "forcing-term weights w of joint {j}'s DMP, kernels 1–{} (eq. 2)",
                        c.kernels
                    ),
                    "rad",
                )
            })
            .collect()
    }

    fn signals(&self) -> Vec<SignalNeed> {
        vec![
            SignalNeed::new(
                direx_core::signal::ILC_ERROR,
                2,
                "the tip's error toward the via-point, eq. (21), m",
            ),
            SignalNeed::new(direx_core::signal::ILC_CONTROL, 2, "the tip path x(t), m"),
            SignalNeed::new(
                super::JOINT_PATH,
                self.config().dof,
                "the joint path q(t), rad",
            ),
        ]
    }

    /// Levenberg–Marquardt from θ₁ on the task's own model ([`ViaPoint::reference_optimum`]),
    /// with the finish requirement when `optimum_finish` is set.
    fn optimum(&self) -> Option<direx_core::Result<Reference>> {
        let options = OptimumOptions {
            finish: self.config().optimum_finish.map(|weight| Finish { weight }),
            ..Default::default()
        };
        let theta_1 = self.theta_1();
        Some(
            self.reference_optimum(theta_1, &options)
                .map(|o| Reference {
                    total: o.cost.total,
                    parts: Reference::named(&[
                        ("acceleration", o.cost.acceleration),
                        ("parameter", o.cost.parameter),
                        ("via_point", o.cost.via_point),
                    ]),
                    extra: Reference::named(&[
                        ("end_miss", o.end_miss),
                        ("end_speed", o.end_speed),
                        ("distance_from_theta_1", (&o.theta - theta_1).norm()),
                    ]),
                    theta: o.theta,
                    iterations: o.iterations,
                }),
        )
    }

    /// The arm every 50 ms with its tip path and the via-point, for θ₁ and for the learned
    /// θ of up to three learners (series 0): the paper's Fig. 1, left and middle.
    fn scene(&self, learned: &[Learned]) -> direx_core::Result<Option<Scene>> {
        let mut panels = vec![self.arm_panel(self.theta_1(), "initial (θ₁)".into())?];
        for l in learned.iter().take(3) {
            panels.push(self.arm_panel(&l.theta, format!("learned ({}, series 0)", l.learner))?);
        }
        Ok(Some(Scene {
            file: "arm".into(),
            panels,
        }))
    }
}

impl ViaPoint {
    fn arm_panel(&self, theta: &Params, title: String) -> direx_core::Result<Panel> {
        let task = self;
        let plan = task.policy().plan(theta)?;
        let arm = task.arm();
        let mut poses: Vec<Vec<f64>> = vec![task.dmp().start().to_vec()];
        poses.extend(
            (4..plan.len())
                .step_by(5)
                .map(|k| plan.position.row(k).iter().copied().collect()),
        );
        let count = poses.len();
        let mut lines: Vec<Polyline> = poses
            .iter()
            .enumerate()
            .map(|(i, q)| {
                let shade = 0.25 + 0.75 * i as f64 / count as f64;
                let points = arm.joints(q).iter().map(|p| [p[0], p[1]]).collect();
                Polyline::new(points, Color::Gray(shade), 1)
            })
            .collect();
        let tip: Vec<[f64; 2]> = (0..plan.len())
            .map(|k| {
                let p = arm.tip_of(plan.position.row(k).iter().copied());
                [p[0], p[1]]
            })
            .collect();
        lines.push(Polyline::new(tip, Color::Palette(0), 2).legend("tip path"));
        let v = task.config().via;
        Ok(Panel {
            title,
            x_label: "x [m]".into(),
            y_label: "y [m]".into(),
            x_range: None,
            y_range: None,
            equal_axes: true,
            lines,
            markers: vec![Marker {
                at: v,
                shape: MarkerShape::Cross,
                color: Color::Palette(1),
                size: 7,
                legend: Some("via-point".into()),
            }],
            labels: vec![],
        })
    }
}
