//! The via-point task's ILC model: how eq. (15)'s corrected tip path becomes θ, by the
//! norm-optimal step or by the paper's IK and refit ([`IlcMap`]).

use super::affine::Affine;
use super::{IlcMap, IlcObjective, JOINT_PATH, ViaPoint, ViaPointConfig};
use crate::error::TaskError;
use direx_core::{IlcModel, Params, Signal, Trial};
use direx_policies::PhaseModel;
use nalgebra::{DMatrix, DVector, Vector2};

/// The constant parts of [`IlcMap::NormOptimal`]: with p the position response at t_vp
/// and M_i = R_i + S_i joint i's block, `direction[i]` = M_i⁻¹ p, `gain[i]` = pᵀ M_i⁻¹ p,
/// and the target z_i = `forget[i]` θ_i + `offset[i]` that the step pulls θ_i towards
/// away from the correction: with [`IlcObjective::Change`] `forget[i]` = M_i⁻¹ S_i and no
/// offset; with [`IlcObjective::PlanCost`] the identity and `offset[i]` = M_i⁻¹ b_i, b_i =
/// (w_i/Σw) K_a Aᵀ q̈⁰_i the acceleration term's linear part.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct NormOptimalParts {
    direction: Vec<DVector<f64>>,
    gain: Vec<f64>,
    response: DVector<f64>,
    forget: Vec<DMatrix<f64>>,
    offset: Vec<DVector<f64>>,
}

impl NormOptimalParts {
    pub(super) fn new(
        config: &ViaPointConfig,
        affine: &Affine,
        joint_weights: &[f64],
        via_index: usize,
    ) -> Result<Self, TaskError> {
        let k = config.kernels;
        let n = affine.position.nrows() as f64;
        let a = &affine.acceleration;
        let p = affine.position.row(via_index).transpose();
        let wsum: f64 = joint_weights.iter().sum();
        let mut direction = Vec::with_capacity(joint_weights.len());
        let mut gain = Vec::with_capacity(joint_weights.len());
        let mut forget = Vec::with_capacity(joint_weights.len());
        let mut offset = Vec::with_capacity(joint_weights.len());
        for (i, w) in joint_weights.iter().enumerate() {
            let mut m = a.transpose() * a * config.k_a;
            for j in 0..k {
                m[(j, j)] += config.k_u * n;
            }
            m *= w / wsum;
            let chol = m.cholesky().ok_or(TaskError::Rule(
                "norm-optimal ILC needs a positive definite metric: k_a > 0 or k_u > 0",
            ))?;
            let d = chol.solve(&p);
            gain.push(p.dot(&d));
            direction.push(d);
            match config.ilc_objective {
                IlcObjective::Change => {
                    forget.push(chol.inverse() * (config.k_u * n * w / wsum));
                    offset.push(DVector::zeros(k));
                }
                IlcObjective::PlanCost => {
                    forget.push(DMatrix::identity(k, k));
                    let b = a.transpose() * affine.zero.2.column(i) * (config.k_a * w / wsum);
                    offset.push(chol.solve(&b));
                }
            }
        }
        Ok(Self {
            direction,
            gain,
            response: p,
            forget,
            offset,
        })
    }
}

impl ViaPoint {
    /// θ_j + Δθ of [`IlcMap::NormOptimal`] for the corrected path `u` of a trial with
    /// joint path `q_path` and parameters `theta`.
    fn norm_optimal(
        &self,
        u: &Signal,
        q_path: &Signal,
        theta: &Params,
    ) -> direx_core::Result<Params> {
        let c = &self.config;
        let Some(parts) = &self.ilc_parts else {
            return Err(
                TaskError::Rule("the norm-optimal ILC step needs ilc_map = norm-optimal").into(),
            );
        };
        let v = self.via_index;
        if v >= u.len() {
            return Err(TaskError::from(direx_core::Invalid::Length {
                what: "ILC signal rows (they must reach t_vp)",
                expected: v + 1,
                found: u.len(),
            })
            .into());
        }
        direx_core::validate::same_len("trial theta", c.dof * c.kernels, theta.len())
            .map_err(TaskError::from)?;
        let q: Vec<f64> = q_path.values.row(v).iter().copied().collect();
        let x = self.arm.tip(&q);
        let delta = Vector2::new(u.values[(v, 0)] - x[0], u.values[(v, 1)] - x[1]);
        if !(delta.iter().all(|d| d.is_finite()) && theta.iter().all(|t| t.is_finite())) {
            return Err(TaskError::Rule(
                "norm-optimal ILC: the corrected path, joint path or theta is not finite at t_vp",
            )
            .into());
        }
        let jac = self.arm.jacobian(&q);
        // G M⁻¹ Gᵀ = Σ_i g_i J_i J_iᵀ (2 × 2), J_i the Jacobian's column i.
        let mut s = nalgebra::Matrix2::zeros();
        for (i, g) in parts.gain.iter().enumerate() {
            let ji = Vector2::new(jac[(0, i)], jac[(1, i)]);
            s += ji * ji.transpose() * *g;
        }
        let k = c.kernels;
        // z: (R + S)⁻¹ S θ, or θ + (R + S)⁻¹ b; and δ + G z.
        let z: Vec<DVector<f64>> = parts
            .forget
            .iter()
            .zip(&parts.offset)
            .enumerate()
            .map(|(i, (f, o))| f * theta.rows(i * k, k) + o)
            .collect();
        let mut delta = delta;
        for (i, zi) in z.iter().enumerate() {
            let pz = parts.response.dot(zi);
            delta += Vector2::new(jac[(0, i)], jac[(1, i)]) * pz;
        }
        if c.ilc_objective == IlcObjective::PlanCost && c.k_vp > 0.0 {
            // The via-point term as the cost's own penalty K_vp ‖δ − G Δθ‖² instead of the
            // constraint G Δθ = δ: (G M⁻¹ Gᵀ + I/K_vp) λ = δ + G z.
            s += nalgebra::Matrix2::identity() / c.k_vp;
        }
        let lambda = s
            .cholesky()
            .map(|ch| ch.solve(&delta))
            .ok_or_else(|| TaskError::Stuck { posture: q.clone() })?;
        let mut next = theta.clone();
        for (i, d) in parts.direction.iter().enumerate() {
            let scale = jac[(0, i)] * lambda[0] + jac[(1, i)] * lambda[1];
            for j in 0..k {
                next[i * k + j] += d[j] * scale - z[i][j];
            }
        }
        Ok(next)
    }
}

impl IlcModel for ViaPoint {
    /// θ for the corrected tip path `u`, by [`ViaPointConfig::ilc_map`]: the norm-optimal
    /// step from the trial's θ, or damped pseudo-inverse IK of `u` from the trial's joint
    /// path, then the least-squares refit (eq. 8) with τ, g and y₀ kept (the start posture
    /// at t = 0 is prepended so the fit sees where the motion begins).
    fn to_params(&self, u: &Signal, trial: &Trial) -> direx_core::Result<Params> {
        let q_path = trial
            .signal(JOINT_PATH)
            .ok_or(direx_core::Error::MissingSignal {
                name: JOINT_PATH,
                id: trial.id,
            })?;
        let c = &self.config;
        if u.len() != q_path.len() || u.dim() != 2 {
            return Err(TaskError::Shape {
                what: "ILC signal",
                rows: u.len(),
                cols: u.dim(),
                expected_rows: q_path.len(),
                expected_cols: 2,
            }
            .into());
        }
        if q_path.dim() != c.dof {
            return Err(TaskError::Shape {
                what: "joint path",
                rows: q_path.len(),
                cols: q_path.dim(),
                expected_rows: q_path.len(),
                expected_cols: c.dof,
            }
            .into());
        }
        if c.ilc_map == IlcMap::NormOptimal {
            return self.norm_optimal(u, q_path, &trial.theta);
        }
        let n = u.len();
        let mut t = Vec::with_capacity(n + 1);
        t.push(0.0);
        t.extend_from_slice(&q_path.stamps);
        let mut y = DMatrix::zeros(n + 1, c.dof);
        y.row_mut(0).copy_from_slice(self.dmp().start());
        for s in 0..n {
            let mut q = DVector::from_iterator(c.dof, q_path.values.row(s).iter().copied());
            let target = Vector2::new(u.values[(s, 0)], u.values[(s, 1)]);
            self.arm
                .solve_ik(&mut q, target, c.ik_iterations, c.ik_damping);
            y.row_mut(s + 1).copy_from_slice(q.as_slice());
        }
        Ok(self.dmp().refit(&t, &y, PhaseModel::Euler { dt: c.dt })?)
    }

    /// 0 for [`IlcMap::NormOptimal`] (its correction is read at t_vp itself); any shift
    /// for [`IlcMap::Refit`].
    fn required_shift(&self) -> Option<usize> {
        (self.config.ilc_map == IlcMap::NormOptimal).then_some(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use direx_core::Policy;

    #[test]
    fn goal_is_a_semicircle() {
        let task = ViaPoint::new(ViaPointConfig::default().check().unwrap()).unwrap();
        let tip = task.arm().tip(&ViaPoint::goal_of(10));
        assert!(
            tip[0].abs() < 1e-12 && (tip[1] - 0.6392).abs() < 1e-3,
            "{tip}"
        );
    }

    #[test]
    fn cost_of_theta_1_matches_the_independent_cross_check() {
        // An independent implementation of the same definition gives, to five digits,
        // 7.3544e6 in all (acceleration 234.8, parameter 1.3810e6, via-point 5.9732e6) and
        // 5.9734e6 with K_u = 0. The README states the agreement: 0.005 % for the totals,
        // 0.02 % for each part.
        let task = ViaPoint::new(ViaPointConfig::default().check().unwrap()).unwrap();
        let c = task.cost(task.theta_1()).unwrap();
        let within = |a: f64, b: f64, fraction: f64| (a - b).abs() <= fraction * b;
        assert!(within(c.total, 7.3544e6, 5e-5), "{c:?}");
        assert!(
            within(c.acceleration, 234.8, 2e-4)
                && within(c.parameter, 1.3810e6, 2e-4)
                && within(c.via_point, 5.9732e6, 2e-4),
            "{c:?}"
        );
        let free = ViaPoint::new(
            ViaPointConfig {
                k_u: 0.0,
                ..Default::default()
            }
            .check()
            .unwrap(),
        )
        .unwrap();
        let free_total = free.cost(free.theta_1()).unwrap().total;
        assert!(within(free_total, 5.9734e6, 5e-5), "{free_total}");
    }

    /// The tip path and joint path of θ, as a trial records them.
    fn paths(task: &ViaPoint, theta: &Params) -> (Signal, Signal) {
        let plan = task.policy().plan(theta).unwrap();
        let tip = DMatrix::from_fn(plan.len(), 2, |s, a| {
            task.arm().tip_of(plan.position.row(s).iter().copied())[a]
        });
        (
            Signal::new(plan.time.clone(), tip),
            Signal::new(plan.time.clone(), plan.position.clone()),
        )
    }

    /// R + S's quadratic form plus the S-term's linear part: what the step minimises.
    fn objective(task: &ViaPoint, theta: &Params, step: &DVector<f64>) -> f64 {
        let c = task.config();
        let (k, n) = (c.kernels, task.affine().position.nrows() as f64);
        let a = &task.affine().acceleration;
        let wsum: f64 = task.joint_weights.iter().sum();
        task.joint_weights
            .iter()
            .enumerate()
            .map(|(i, w)| {
                let d = step.rows(i * k, k);
                let next = theta.rows(i * k, k) + d;
                w / wsum * (c.k_a * (a * d).norm_squared() + c.k_u * n * next.norm_squared())
            })
            .sum()
    }

    /// Checks the norm-optimal step from `theta` for the tip correction `delta` at t_vp: the
    /// linearised tip moves by exactly `delta`, and the step is the least-cost one that
    /// does (the objective's gradient has no component in the null space of G, the KKT
    /// condition, and moving within that null space costs more). Returns the step.
    fn check_norm_optimal(task: &ViaPoint, theta: &Params, delta: [f64; 2]) -> DVector<f64> {
        let k_u = task.config().k_u;
        let (tip, q_path) = paths(task, theta);
        let v = task.via_index();
        let mut u = tip.clone();
        u.values[(v, 0)] += delta[0];
        u.values[(v, 1)] += delta[1];
        let step = task.norm_optimal(&u, &q_path, theta).unwrap() - theta;
        let q: Vec<f64> = q_path.values.row(v).iter().copied().collect();
        let jac = task.arm().jacobian(&q);
        let p = task.affine().position.row(v).transpose();
        let g = DMatrix::from_fn(2, 50, |a, i| jac[(a, i / 5)] * p[i % 5]);
        let predicted = &g * &step;
        for (got, want) in predicted.iter().zip(delta) {
            assert!((got - want).abs() < 1e-9, "K_u = {k_u}: {predicted}");
        }
        let null = DMatrix::<f64>::identity(50, 50)
            - g.transpose() * (&g * g.transpose()).try_inverse().unwrap() * &g;
        let h = 1e-3;
        let gradient = DVector::from_fn(50, |i, _| {
            let mut e = DVector::zeros(50);
            e[i] = h;
            (objective(task, theta, &(&step + &e)) - objective(task, theta, &(&step - &e)))
                / (2.0 * h)
        });
        let tangential = (&null * &gradient).norm();
        assert!(
            tangential < 1e-6 * gradient.norm().max(1.0),
            "K_u = {k_u}: {tangential} of {}",
            gradient.norm()
        );
        let best = objective(task, theta, &step);
        for seed in 0..5 {
            let raw = DVector::from_fn(50, |i, _| ((i * 7 + seed * 13) as f64).sin());
            let other = &step + &null * raw * 1e-2;
            assert!(objective(task, theta, &other) > best, "K_u = {k_u}");
        }
        step
    }

    /// The change objective's task: its step meets G Δθ = δ exactly (the whole-cost
    /// step's is tested by its fixed point below).
    fn task_with(k_u: f64) -> ViaPoint {
        ViaPoint::new(
            ViaPointConfig {
                k_u,
                ilc_objective: IlcObjective::Change,
                ..Default::default()
            }
            .check()
            .unwrap(),
        )
        .unwrap()
    }

    #[test]
    fn norm_optimal_step_moves_the_tip_by_the_correction_at_least_cost() {
        for k_u in [0.0, 0.5] {
            let task = task_with(k_u);
            let theta = task.theta_1().clone();
            let delta = [2e-4, -1e-4];
            let step = check_norm_optimal(&task, &theta, delta);
            // Without the parameter term the step is small, and the real rollout's tip
            // moves by the correction too, to first order.
            if k_u == 0.0 {
                let v = task.via_index();
                let (tip, _) = paths(&task, &theta);
                let (moved, _) = paths(&task, &(&theta + step));
                for (a, want) in delta.iter().enumerate() {
                    let got = moved.values[(v, a)] - tip.values[(v, a)];
                    assert!((got - want).abs() < 1e-2 * 2e-4, "{got}");
                }
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        #[test]
        fn norm_optimal_step_is_optimal_anywhere(
            k_u in proptest::sample::select(vec![0.0, 0.1, 0.5]),
            dx in -0.05f64..0.05,
            dy in -0.05f64..0.05,
            offsets in proptest::collection::vec(-100.0f64..100.0, 50),
        ) {
            let task = task_with(k_u);
            let theta = task.theta_1() + DVector::from_vec(offsets);
            check_norm_optimal(&task, &theta, [dx, dy]);
        }
    }

    #[test]
    fn norm_optimal_rejects_short_or_non_finite_signals() {
        let task = ViaPoint::new(ViaPointConfig::default().check().unwrap()).unwrap();
        let theta = task.theta_1().clone();
        let (tip, q_path) = paths(&task, &theta);
        let short = |s: &Signal| Signal::new(s.stamps[..10].to_vec(), s.values.rows(0, 10).into());
        let e = task
            .norm_optimal(&short(&tip), &short(&q_path), &theta)
            .unwrap_err();
        assert!(e.to_string().contains("must reach t_vp"), "{e}");
        assert!(
            e.to_string().contains("expected length 30, found 10"),
            "{e}"
        );
        let mut bad = tip.clone();
        bad.values[(task.via_index(), 1)] = f64::NAN;
        let e = task.norm_optimal(&bad, &q_path, &theta).unwrap_err();
        assert!(e.to_string().contains("not finite"), "{e}");
        let e = task
            .norm_optimal(&tip, &q_path, &DVector::zeros(3))
            .unwrap_err();
        assert!(e.to_string().contains("trial theta"), "{e}");
        assert!(e.to_string().contains("expected length 50, found 3"), "{e}");
    }

    /// A recorded trial of `theta` on `task`, with the signals the ILC model reads.
    fn trial_of(task: &ViaPoint, theta: &Params) -> Trial {
        let plan = task.policy().plan(theta).unwrap();
        let mut rng = direx_core::StreamId::ORIGIN.rng(direx_core::Purpose::Task);
        let outcome = direx_core::Task::run(task, &plan, theta, &mut rng).unwrap();
        Trial {
            id: direx_core::ProposalId {
                series: 0,
                index: 0,
            },
            iteration: 1,
            theta: theta.clone(),
            base: theta.clone(),
            exploration: direx_core::Exploration::Directed,
            total: outcome.total(),
            outcome,
        }
    }

    /// The ILC step with gain η from a trial of `theta`: u = x + η e (the error's weight
    /// is 1 at t_vp, the only sample the norm-optimal map reads).
    fn step(task: &ViaPoint, theta: &Params, eta: f64) -> Params {
        let trial = trial_of(task, theta);
        let x = trial.signal(direx_core::signal::ILC_CONTROL).unwrap();
        let e = trial.signal(direx_core::signal::ILC_ERROR).unwrap();
        let u = Signal::new(x.stamps.clone(), &x.values + &e.values * eta);
        task.to_params(&u, &trial).unwrap()
    }

    #[test]
    fn the_whole_cost_steps_fixed_point_is_the_optimum_and_the_change_steps_is_not() {
        for k_u in [0.0, 0.5] {
            let task = |objective| {
                ViaPoint::new(
                    ViaPointConfig {
                        k_u,
                        ilc_objective: objective,
                        ..Default::default()
                    }
                    .check()
                    .unwrap(),
                )
                .unwrap()
            };
            let (whole, change) = (task(IlcObjective::PlanCost), task(IlcObjective::Change));
            let optimum = whole
                .reference_optimum(whole.theta_1(), &crate::viapoint::OptimumOptions::default())
                .unwrap();
            let theta = &optimum.theta;
            let scale = theta.norm();
            let still = (step(&whole, theta, 1.0) - theta).norm();
            assert!(
                still <= 1e-6 * scale,
                "K_u {k_u}: the step moves {still} of {scale}"
            );
            // Iterated from θ₁ (at each objective's preset gain), the whole-cost step goes
            // to the optimum; the change step stops at another path through the via-point.
            let (mut a, mut b) = (whole.theta_1().clone(), change.theta_1().clone());
            for _ in 0..25 {
                a = step(&whole, &a, 1.0);
                b = step(&change, &b, 0.4);
            }
            let best = optimum.cost.total;
            let (ca, cb) = (
                whole.cost(&a).unwrap().total,
                change.cost(&b).unwrap().total,
            );
            assert!(ca <= best * (1.0 + 1e-6), "K_u {k_u}: {ca} vs {best}");
            assert!(cb >= 1.005 * best, "K_u {k_u}: {cb} vs {best}");
        }
    }

    #[test]
    fn the_refit_map_returns_a_trials_own_path_and_follows_a_correction() {
        let task = ViaPoint::new(
            ViaPointConfig {
                ilc_map: IlcMap::Refit,
                ..Default::default()
            }
            .check()
            .unwrap(),
        )
        .unwrap();
        assert_eq!(task.required_shift(), None);
        assert_eq!(task.ilc_shift(), 1);
        let theta = task.theta_1().clone();
        let trial = trial_of(&task, &theta);
        let tip = trial
            .signal(direx_core::signal::ILC_CONTROL)
            .unwrap()
            .clone();
        // Its own tip path: IK stays on the joint path, and the refit retraces it as well as
        // five kernels fitted to 10 ms samples by finite differences can (about 1 cm).
        let same = task.to_params(&tip, &trial).unwrap();
        let (retraced, _) = paths(&task, &same);
        let gap = (&retraced.values - &tip.values).amax();
        assert!(gap < 0.02, "own path retraced within {gap} m");
        // The path moved 2 cm towards +x around t_vp: the new θ's tip moves that way there.
        let v = task.via_index();
        let mut moved = tip.clone();
        for s in 0..moved.len() {
            let w = (-(moved.stamps[s] - 0.3f64).powi(2) / 0.005).exp();
            moved.values[(s, 0)] += 0.02 * w;
        }
        let next = task.to_params(&moved, &trial).unwrap();
        let (after, _) = paths(&task, &next);
        let shift = after.values[(v, 0)] - retraced.values[(v, 0)];
        assert!(
            shift > 0.01 && shift < 0.03,
            "tip moved {shift} m in x at t_vp"
        );
        // The signals must fit the trial.
        let wrong = Signal::new(tip.stamps.clone(), DMatrix::zeros(tip.len(), 3));
        assert!(task.to_params(&wrong, &trial).is_err());
        let mut bare = trial.clone();
        bare.outcome.signals = Default::default();
        let e = task.to_params(&tip, &bare).unwrap_err();
        assert!(e.to_string().contains(JOINT_PATH), "{e}");
        // The norm-optimal map reads the correction at t_vp itself.
        let norm = ViaPoint::new(ViaPointConfig::default().check().unwrap()).unwrap();
        assert_eq!(norm.required_shift(), Some(0));
        assert_eq!(norm.ilc_shift(), 0);
        let e = task.norm_optimal(&tip, &tip, &theta).unwrap_err();
        assert!(e.to_string().contains("ilc_map = norm-optimal"), "{e}");
    }

    #[test]
    fn norm_optimal_ilc_needs_a_metric() {
        let e = ViaPointConfig {
            k_a: 0.0,
            k_u: 0.0,
            ..Default::default()
        }
        .check()
        .unwrap_err();
        assert!(e.to_string().contains("k_a > 0 or k_u > 0"), "{e}");
        // The paper's map needs none.
        assert!(
            ViaPoint::new(
                ViaPointConfig {
                    k_a: 0.0,
                    k_u: 0.0,
                    ilc_map: IlcMap::Refit,
                    ..Default::default()
                }
                .check()
                .unwrap()
            )
            .is_ok()
        );
    }
}
