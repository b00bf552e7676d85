//! The smallest real learning run direx can do: a 2-DOF DMP learns to pass a via-point.
//!
//! This is the main job until the paper's 10-DOF via-point task lands. The DMP is fitted to
//! a minimum-jerk motion from (0, 0) to (1, 1) over τ = 0.5 s, then learns with Gaussian
//! exploration and reward-weighted regression to pass (0.2, 0.9) at t = 0.3 s while keeping
//! accelerations small. [`ViaPoint2`] is also a template for plugging a task of one's own
//! into a [`Learner`].

use direx_core::{Learner, Outcome, Params, Plan, Result, StreamRng, Task};
use direx_explorers::GaussianConfig;
use direx_policies::{Demo, DmpPolicy, FitOptions, Sampling, fit};
use direx_updaters::RwrConfig;
use nalgebra::DMatrix;
use std::sync::Arc;

/// Joint-space via-point task: r(n) = K_a ‖ÿ(t_n)‖² at every sample, plus
/// K_vp ‖y(t_vp) − y_vp‖² at the sample nearest t_vp.
#[derive(Debug, Clone, PartialEq)]
pub struct ViaPoint2 {
    /// The via-point y_vp.
    pub via: [f64; 2],
    /// Its time t_vp in seconds.
    pub t_via: f64,
    /// Weight K_a of the squared acceleration.
    pub k_acc: f64,
    /// Weight K_vp of the squared via-point distance.
    pub k_via: f64,
}

impl Default for ViaPoint2 {
    fn default() -> Self {
        Self {
            via: [0.2, 0.9],
            t_via: 0.3,
            k_acc: 1e-6,
            k_via: 1e3,
        }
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

/// Learning curves of a demo run: the cost of the current policy θ_{i+1} after each
/// iteration, per series.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoRun {
    /// `policy_costs[s][i]`: series s, after iteration i + 1.
    pub policy_costs: Vec<Vec<f64>>,
    /// Cost of θ₁.
    pub initial_cost: f64,
}

impl DemoRun {
    /// Mean and standard deviation over series at each iteration.
    pub fn mean_std(&self) -> Vec<(f64, f64)> {
        let n = self.policy_costs.len() as f64;
        (0..self.policy_costs[0].len())
            .map(|i| {
                let m = self.policy_costs.iter().map(|c| c[i]).sum::<f64>() / n;
                let v = self
                    .policy_costs
                    .iter()
                    .map(|c| (c[i] - m).powi(2))
                    .sum::<f64>()
                    / n;
                (m, v.sqrt())
            })
            .collect()
    }
}

/// Runs `series` independent learners for `iterations` trials each (Gaussian σ = 20 on the
/// weights, RWR with h = 10, N_b = 10) from `seed`.
pub fn run(series: usize, iterations: usize, seed: u64) -> Result<DemoRun> {
    let dmp = fit(&demonstration(), &FitOptions::with_kernels(8)?)?;
    let theta_1 = dmp.theta();
    let sampling = Sampling {
        every: 10,
        include_start: false,
        ..Sampling::every_step(0.001)
    };
    let policy = Arc::new(DmpPolicy::new(dmp, sampling)?);
    let task = Arc::new(ViaPoint2::default());
    let mut policy_costs = Vec::with_capacity(series);
    let mut initial_cost = 0.0;
    for s in 0..series {
        let mut learner = Learner::builder()
            .shared_policy(policy.clone())
            .explorer(GaussianConfig::isotropic(theta_1.len(), 20.0).check()?)
            .updater(RwrConfig::default().check()?)
            .shared_task(task.clone())
            .theta_1(theta_1.clone())
            .seed(seed)
            .series(s as u64)
            .n_best(10)
            .build()?;
        initial_cost = learner.evaluate()?.total();
        let mut curve = Vec::with_capacity(iterations);
        for _ in 0..iterations {
            learner.step()?;
            curve.push(learner.evaluate()?.total());
        }
        policy_costs.push(curve);
    }
    Ok(DemoRun {
        policy_costs,
        initial_cost,
    })
}
