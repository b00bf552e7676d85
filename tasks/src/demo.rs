//! The smallest real learning run: a 2-DOF DMP learns to pass a via-point.
//!
//! The DMP is fitted to a minimum-jerk motion from (0, 0) to (1, 1) over τ = 0.5 s, then
//! learns with Gaussian exploration and reward-weighted regression to pass (0.2, 0.9) at
//! t = 0.3 s while keeping accelerations small. It has no directed explorer, so only the
//! random-exploration learners run on it. [`ViaPoint2`] and [`DemoTask`] are also the
//! template for plugging a task of one's own into a [`Learner`](direx_core::Learner) and
//! into the experiment path (`direx run demo`).

use crate::experiment::{Experiment, LearnerKind, LearnerSettings, Setup, TaskDef, ThetaBlock};
use direx_core::validate::{Check, Valid, at_least, finite, non_negative, positive};
use direx_core::{Explorer, Outcome, Params, Plan, Result, StreamRng, Task};
use direx_policies::{Demo, DmpPolicy, FitOptions, Sampling, fit};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Joint-space via-point task: r(n) = K_a ‖ÿ(t_n)‖² at every sample, plus
/// K_vp ‖y(t_vp) − y_vp‖² at the sample nearest t_vp. Its settings are its configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ViaPoint2 {
    /// The via-point y_vp.
    pub via: [f64; 2],
    /// Its time t_vp in seconds.
    pub t_via: f64,
    /// Weight K_a of the squared acceleration.
    pub k_acc: f64,
    /// Weight K_vp of the squared via-point distance.
    pub k_via: f64,
    /// Kernels per DOF of the fitted DMP.
    pub kernels: usize,
}

impl Default for ViaPoint2 {
    fn default() -> Self {
        Self {
            via: [0.2, 0.9],
            t_via: 0.3,
            k_acc: 1e-6,
            k_via: 1e3,
            kernels: 8,
        }
    }
}

impl Check for ViaPoint2 {
    type Error = direx_core::Invalid;

    fn validate(&self) -> std::result::Result<(), direx_core::Invalid> {
        finite("via", &self.via)?;
        positive("t_via", self.t_via)?;
        non_negative("k_acc", self.k_acc)?;
        non_negative("k_via", self.k_via)?;
        at_least("kernels", self.kernels, 1)?;
        Ok(())
    }
}

impl Task for ViaPoint2 {
    fn run(&self, plan: &Plan, _theta: &Params, _rng: &mut StreamRng) -> Result<Outcome> {
        let mut costs: Vec<f64> = (0..plan.len())
            .map(|k| self.k_acc * plan.acceleration.row(k).norm_squared())
            .collect();
        let k = plan.nearest_sample(self.t_via);
        let miss = (plan.position[(k, 0)] - self.via[0]).powi(2)
            + (plan.position[(k, 1)] - self.via[1]).powi(2);
        costs[k] += self.k_via * miss;
        Ok(Outcome::new(costs, 0.0)
            .with_phase(plan.phase.clone())
            .with_part("via_point", self.k_via * miss))
    }
}

/// The demonstration: minimum-jerk from (0, 0) to (1, 1) over 0.5 s, sampled every 10 ms.
pub fn demonstration() -> Demo {
    let t: Vec<f64> = (0..=50).map(|k| k as f64 * 0.01).collect();
    let y = DMatrix::from_fn(51, 2, |k, _| {
        let s = t[k] / 0.5;
        10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5)
    });
    Demo::from_positions(t, y).expect("the built-in demonstration is valid")
}

/// The demo on the experiment path (registered as `demo`): a DMP fitted to
/// [`demonstration`], sampled every 10 ms, and the [`ViaPoint2`] task.
#[derive(Debug, Clone)]
pub struct DemoTask {
    task: Arc<ViaPoint2>,
    policy: Arc<DmpPolicy>,
    theta_1: Params,
}

impl TaskDef for DemoTask {
    const NAME: &'static str = "demo";
    const SUMMARY: &'static str =
        "2-DOF joint-space via-point DMP, the smallest learning run (no directed explorer)";
    const KEYS: &'static [(&'static str, &'static str)] = &[
        ("via", "the via point y_vp, one value per DOF"),
        ("t_via", "t_vp, when the DMP should pass it, s"),
        ("k_acc", "K_a, weight of the squared acceleration"),
        ("k_via", "K_vp, weight of the squared via-point distance"),
        (
            "kernels",
            "kernels per DOF of the fitted DMP (θ has 2 × kernels entries)",
        ),
    ];
    type Config = ViaPoint2;

    fn from_config(config: Valid<ViaPoint2>) -> Result<Self> {
        let task = config.into_inner();
        let dmp = fit(&demonstration(), &FitOptions::with_kernels(task.kernels)?)?;
        let theta_1 = dmp.theta();
        let sampling = Sampling {
            every: 10,
            include_start: false,
            ..Sampling::every_step(0.001)
        };
        Ok(Self {
            task: Arc::new(task),
            policy: Arc::new(DmpPolicy::new(dmp, sampling)?),
            theta_1,
        })
    }
}

impl Experiment for DemoTask {
    fn setup(self: Arc<Self>) -> Setup {
        Setup {
            policy: self.policy.clone(),
            theta_1: self.theta_1.clone(),
            task: self.task.clone(),
        }
    }

    fn directed(self: Arc<Self>, _settings: &LearnerSettings) -> Option<Result<Box<dyn Explorer>>> {
        None
    }

    fn default_learners(&self) -> Vec<LearnerKind> {
        vec![LearnerKind::Rwr]
    }

    /// The untuned defaults (σ = 20 on the weights, N_b = 10, h = 10) for every learner.
    fn preset(&self, _kind: LearnerKind) -> LearnerSettings {
        LearnerSettings::default()
    }

    fn cost_parts(&self) -> &'static [&'static str] {
        &["via_point"]
    }

    /// DOF-major: DOF 1's kernel weights, then DOF 2's.
    fn layout(&self) -> Vec<ThetaBlock> {
        let k = self.theta_1.len() / 2;
        (1..=2)
            .map(|d| {
                ThetaBlock::new(
                    format!("dof {d}"),
                    k,
                    format!("forcing-term weights w of DOF {d}'s DMP, kernels 1–{k} (eq. 2)"),
                    "plan units",
                )
            })
            .collect()
    }

    fn default_run(&self) -> (usize, usize) {
        (10, 200)
    }
}
