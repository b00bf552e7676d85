//! Properties of the pose DMP: unit norm by construction, fit accuracy, sign invariance,
//! the policy path, the JSON form and bad input.

use direx_core::{Params, Policy};
use direx_policies::pose::{angular, unit};
use direx_policies::quat::{self, Quat};
use direx_policies::*;
use nalgebra::DMatrix;

/// A smooth pose demonstration over `tau` seconds sampled every `dt`: minimum-jerk
/// position from (0, 0.1, 0.2) to (0.4, −0.2, 0.5) m with a bump, and an orientation
/// turning by up to 1.2 rad about a slowly changing axis.
fn pose_demo(tau: f64, dt: f64) -> (Vec<f64>, DMatrix<f64>, Vec<Quat>) {
    let n = (tau / dt).round() as usize + 1;
    let t: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
    let s = |k: usize| t[k] / tau;
    let mj = |s: f64| 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
    let bump = |s: f64| (s * (1.0 - s)).powi(2) * 16.0;
    let (a, b) = ([0.0, 0.1, 0.2], [0.4, -0.2, 0.5]);
    let y = DMatrix::from_fn(n, 3, |k, j| {
        a[j] + (b[j] - a[j]) * mj(s(k)) + 0.05 * bump(s(k)) * (j as f64 + 1.0)
    });
    let raw = [0.9, 0.1, -0.3, 0.2];
    let q0 = unit("q0", 0, &raw.map(|c| c / quat::norm(&raw))).unwrap();
    let q: Vec<Quat> = (0..n)
        .map(|k| {
            let m = mj(s(k));
            let r = [0.8 * m, -0.6 * m + 0.3 * bump(s(k)), 0.5 * m];
            quat::rotate(&r, &q0)
        })
        .collect();
    (t, y, q)
}

fn fitted(kernels: usize, dt: f64) -> (PoseDmp, PoseDemo) {
    let (t, y, q) = pose_demo(1.0, dt);
    let demo = PoseDemo::from_poses(t, y, &q).unwrap();
    let mut options = FitOptions::with_kernels(kernels).unwrap();
    options.phase = PhaseModel::Euler { dt };
    (fit_pose(&demo, &options).unwrap(), demo)
}

fn qrow(m: &DMatrix<f64>, k: usize) -> Quat {
    [m[(k, 3)], m[(k, 4)], m[(k, 5)], m[(k, 6)]]
}

#[test]
fn orientation_keeps_unit_norm_over_ten_thousand_steps() {
    let (dmp, _) = fitted(20, 0.01);
    // Large, uneven weights over a long run: the exponential update keeps the norm.
    let mut theta = dmp.theta();
    for (i, v) in theta.iter_mut().enumerate() {
        *v += 300.0 * ((i as f64) * 1.7).sin();
    }
    let mut long = dmp.clone();
    long.set_theta(theta.as_slice()).unwrap();
    let sampling = Sampling {
        duration: Some(10.0),
        ..Sampling::every_step(0.001)
    };
    let plan = long.rollout(&sampling).unwrap();
    assert_eq!(plan.len(), 10_001);
    let worst = (0..plan.len())
        .map(|k| (quat::norm(&qrow(&plan.position, k)) - 1.0).abs())
        .fold(0.0f64, f64::max);
    assert!(worst <= 1e-12, "‖q‖ drifts by {worst:e}");
}

#[test]
fn a_fitted_pose_dmp_reproduces_its_demonstration() {
    let dt = 0.002;
    let (dmp, demo) = fitted(30, dt);
    let plan = dmp.rollout(&Sampling::every_step(dt)).unwrap();
    assert_eq!(plan.len(), demo.time().len());
    let n = plan.len() as f64;
    let (mut pos, mut rot) = (0.0, 0.0);
    for k in 0..plan.len() {
        for j in 0..3 {
            pos += (plan.position[(k, j)] - demo.position().positions()[(k, j)]).powi(2);
        }
        let e = quat::difference(&qrow(&plan.position, k), &demo.orientation()[k]);
        rot += e.iter().map(|v| v * v).sum::<f64>();
    }
    let (pos, rot) = ((pos / n).sqrt(), (rot / n).sqrt());
    assert!(pos <= 1e-3, "position RMS {pos} m");
    assert!(rot <= 0.01, "orientation RMS {rot} rad");
    // It ends at the goals.
    let last = plan.len() - 1;
    let end = quat::difference(&qrow(&plan.position, last), &dmp.orientation_goal());
    assert!(end.iter().all(|v| v.abs() < 0.02), "{end:?}");
}

#[test]
fn sign_flipped_demonstrations_give_the_same_dmp() {
    let (t, y, q) = pose_demo(1.0, 0.005);
    let flipped: Vec<Quat> = q
        .iter()
        .enumerate()
        .map(|(k, q)| {
            if k % 3 == 1 || k > 150 {
                [-q[0], -q[1], -q[2], -q[3]]
            } else {
                *q
            }
        })
        .collect();
    let options = FitOptions::with_kernels(15).unwrap();
    let a = fit_pose(
        &PoseDemo::from_poses(t.clone(), y.clone(), &q).unwrap(),
        &options,
    )
    .unwrap();
    let b = fit_pose(&PoseDemo::from_poses(t, y, &flipped).unwrap(), &options).unwrap();
    assert_eq!(a, b);
    // The goal term is sign-blind too: −g gives the same motion.
    let mut c = a.clone();
    let g = a.orientation_goal();
    c.set_goal(
        [
            a.position().goal()[0],
            a.position().goal()[1],
            a.position().goal()[2],
        ],
        [-g[0], -g[1], -g[2], -g[3]],
    )
    .unwrap();
    let s = Sampling::every_step(0.001);
    assert_eq!(a.rollout(&s).unwrap(), c.rollout(&s).unwrap());
}

#[test]
fn plan_columns_are_the_derivatives_and_omega_reads_back() {
    let (dmp, _) = fitted(15, 0.005);
    let dt = 0.001;
    let plan = dmp.rollout(&Sampling::every_step(dt)).unwrap();
    let (q, omega, omega_dot) = angular(&plan).unwrap();
    for k in [100, 400, 700] {
        for c in 0..7 {
            let fd = (plan.position[(k + 1, c)] - plan.position[(k - 1, c)]) / (2.0 * dt);
            let v = plan.velocity[(k, c)];
            assert!(
                (fd - v).abs() < 2e-3 * (1.0 + v.abs()),
                "column {c} at {k}: {fd} vs {v}"
            );
            let fd = (plan.velocity[(k + 1, c)] - plan.velocity[(k - 1, c)]) / (2.0 * dt);
            let a = plan.acceleration[(k, c)];
            assert!(
                (fd - a).abs() < 2e-2 * (1.0 + a.abs()),
                "column {c} at {k}: {fd} vs {a}"
            );
        }
        // ω is exactly the rotation per second of the next Euler step (q_{n+1} =
        // exp(dt ω_n / 2) ⊗ q_n).
        let step = quat::difference(&q[k + 1], &q[k]);
        for j in 0..3 {
            let fd = step[j] / dt;
            assert!(
                (fd - omega[(k, j)]).abs() < 1e-9,
                "{k} {j}: {fd} vs {}",
                omega[(k, j)]
            );
            // and ω̇_n is exactly the next step's change of ω.
            let fd = (omega[(k + 1, j)] - omega[(k, j)]) / dt;
            let wd = omega_dot[(k, j)];
            assert!(
                (fd - wd).abs() < 1e-6 * (1.0 + fd.abs()),
                "{k} {j}: {fd} vs {wd}"
            );
        }
    }
}

#[test]
fn the_policy_renders_the_rollout_bit_for_bit_and_shares_one_basis() {
    let (dmp, _) = fitted(12, 0.005);
    let s = Sampling::every_step(0.001);
    let policy = PosePolicy::new(dmp.clone(), s).unwrap();
    assert_eq!(policy.n_params(), 72);
    let theta: Params = dmp.theta();
    assert_eq!(policy.plan(&theta).unwrap(), dmp.rollout(&s).unwrap());
    let basis = policy.basis().unwrap();
    assert_eq!((basis.blocks(), basis.per_block()), (6, 12));
    // Changing an orientation weight moves only the orientation columns.
    let mut other = theta.clone();
    other[50] += 100.0;
    let (a, b) = (policy.plan(&theta).unwrap(), policy.plan(&other).unwrap());
    assert_eq!(a.position.columns(0, 3), b.position.columns(0, 3));
    assert_ne!(a.position.columns(3, 4), b.position.columns(3, 4));
    // With a speed profile the orientation follows the same phase.
    let m = Kernels::spaced(4, dmp.position().gains().alpha_x).unwrap();
    let slow = dmp
        .clone()
        .with_speed(SpeedProfile::new(m, vec![-0.4; 4]).unwrap());
    let p = slow.rollout(&s).unwrap();
    assert!(p.len() > a.len());
    let last = p.len() - 1;
    let end = quat::difference(&qrow(&p.position, last), &qrow(&a.position, a.len() - 1));
    assert!(end.iter().all(|v| v.abs() < 1e-3), "{end:?}");
}

#[test]
fn json_round_trips_exactly() {
    let (dmp, _) = fitted(8, 0.005);
    let text = dmp.to_json();
    assert!(text.contains("\"orientation\""));
    assert_eq!(PoseDmp::from_json(&text).unwrap(), dmp);
    let bad = text.replacen("\"orientation\"", "\"orientations\"", 1);
    assert!(PoseDmp::from_json(&bad).is_err());
}

#[test]
fn bad_pose_input_gives_errors_naming_the_problem() {
    let (t, y, mut q) = pose_demo(1.0, 0.01);
    q[7] = [0.5, 0.5, 0.5, 0.9];
    let err = PoseDemo::from_poses(t.clone(), y.clone(), &q).unwrap_err();
    assert!(
        err.to_string()
            .contains("demo orientation[7] is not a unit quaternion"),
        "{err}"
    );
    q[7] = [f64::NAN, 0.0, 0.0, 1.0];
    assert!(PoseDemo::from_poses(t.clone(), y.clone(), &q).is_err());
    let err = PoseDemo::from_poses(t.clone(), y.columns(0, 2).into_owned(), &q).unwrap_err();
    assert!(err.to_string().contains("position columns"), "{err}");
    let err = PoseDemo::from_poses(t, y, &q[..5]).unwrap_err();
    assert!(err.to_string().contains("orientations"), "{err}");
    let (dmp, _) = fitted(8, 0.005);
    let mut d = dmp.clone();
    assert!(d.set_theta(&[0.0; 5]).is_err());
    assert!(d.set_goal([0.0; 3], [0.0; 4]).is_err());
}
