//! The robot loop on stand-in robots (a lagging joint with a gain error and a sag, a pure
//! delay, an underdamped joint), driven through a stored session as a user's script
//! drives a robot, with the external task's defaults: within 10 trials the RMS error falls
//! by at least 70 %, the peak error never grows by more than 10 % while ILC directs, and
//! no random trial after the switch costs more than 1.5 × the best trial before it.

use direx::session::{Session, SessionSpec};
use direx::standin::{StandIn, drive};
use direx::tasks::experiment::{LearnerKind, Registry, resolve_config};
use direx_core::Exploration;
use direx_policies::file::DmpFile;
use direx_policies::{Demo, FitOptions, fit};
use nalgebra::DMatrix;

mod common;

/// A 2 s minimum-jerk reach from (0, 0) to (0.3, 0.2) m sampled every 10 ms.
fn reach() -> Demo {
    let n = 201;
    let t: Vec<f64> = (0..n).map(|k| k as f64 * 0.01).collect();
    let d = [0.3, 0.2];
    let s = |k: usize| t[k] / 2.0;
    let y = DMatrix::from_fn(n, 2, |k, c| {
        let x = s(k);
        d[c] * (10.0 * x.powi(3) - 15.0 * x.powi(4) + 6.0 * x.powi(5))
    });
    let yd = DMatrix::from_fn(n, 2, |k, c| {
        let x = s(k);
        d[c] * (30.0 * x.powi(2) - 60.0 * x.powi(3) + 30.0 * x.powi(4)) / 2.0
    });
    let ydd = DMatrix::from_fn(n, 2, |k, c| {
        let x = s(k);
        d[c] * (60.0 * x - 180.0 * x.powi(2) + 120.0 * x.powi(3)) / 4.0
    });
    Demo::new(t, y, yd, ydd).unwrap()
}

#[test]
fn every_stand_in_robot_learns_fast_without_a_growing_peak_or_a_wasted_random_trial() {
    let dmp = fit(&reach(), &FitOptions::with_kernels(20).unwrap()).unwrap();
    let registry = Registry::builtin();
    let entry = registry.get("external").unwrap();
    let config = resolve_config(
        entry,
        Some(serde_json::json!({ "dmp": DmpFile::from(dmp) })),
        &[],
    )
    .unwrap();
    for (k, (name, robot)) in StandIn::benchmark().into_iter().enumerate() {
        let instance = entry.build(config.clone()).unwrap();
        let dir = common::scratch("robot-loop", &format!("robot{k}"));
        let spec = SessionSpec::new(&instance, LearnerKind::IlcPi2);
        let mut session = Session::create_from(&dir.join("s"), spec, instance).unwrap();
        let reference = session.reference().unwrap();
        let trials = drive(&mut session, &robot, &reference, 30).unwrap();
        let first = trials[0];
        let best_rms_by_10 = trials[..10]
            .iter()
            .map(|t| t.rms)
            .fold(f64::INFINITY, f64::min);
        assert!(
            best_rms_by_10 <= 0.3 * first.rms,
            "{name}: RMS {} → {best_rms_by_10} within 10 trials",
            first.rms
        );
        for t in trials
            .iter()
            .filter(|t| t.exploration == Exploration::Directed)
        {
            assert!(
                t.peak <= 1.1 * first.peak,
                "{name}: peak {} at directed trial {} against {} at trial 1",
                t.peak,
                t.trial,
                first.peak
            );
        }
        let mut best = f64::INFINITY;
        for t in &trials {
            if t.exploration != Exploration::Directed {
                assert!(
                    t.cost <= 1.5 * best,
                    "{name}: random trial {} costs {} against the best {best}",
                    t.trial,
                    t.cost
                );
            }
            best = best.min(t.cost);
        }
    }
}

/// A pose reach: 2 s minimum-jerk from (0, 0, 0.3) to (0.3, 0.2, 0.4) m while turning by
/// 0.8 rad about a tilted axis, sampled every 10 ms.
fn pose_reach() -> direx_policies::PoseDemo {
    use direx_policies::quat;
    let n = 201;
    let t: Vec<f64> = (0..n).map(|k| k as f64 * 0.01).collect();
    let mj = |k: usize| {
        let x = t[k] / 2.0;
        10.0 * x.powi(3) - 15.0 * x.powi(4) + 6.0 * x.powi(5)
    };
    let (a, b) = ([0.0, 0.0, 0.3], [0.3, 0.2, 0.4]);
    let y = DMatrix::from_fn(n, 3, |k, c| a[c] + (b[c] - a[c]) * mj(k));
    let q: Vec<_> = (0..n)
        .map(|k| quat::rotate(&[0.48 * mj(k), 0.0, 0.64 * mj(k)], &quat::IDENTITY))
        .collect();
    direx_policies::PoseDemo::from_poses(t, y, &q).unwrap()
}

/// A pose session (ILC on position and orientation, the error's rotation part
/// 2 log(q_desired ⊗ q̄_measured)) learns away an arm's lag, position offset and tool
/// tilt: within 10 trials each part's RMS error after the first 0.5 s falls by at least
/// 85 % (the plan starts at the DMP's own start, so the offset at t = 0 stays until the
/// transformation system has moved off it), and over the whole plan by at least 60 %.
#[test]
fn a_pose_session_learns_away_an_orientation_offset_and_lag() {
    use direx::standin::{PoseStandIn, pose_tracking_error};
    use direx_core::{Outcome, Signal, signal};
    let options = FitOptions::with_kernels(20).unwrap();
    let dmp = direx_policies::fit_pose(&pose_reach(), &options).unwrap();
    let registry = Registry::builtin();
    let entry = registry.get("external").unwrap();
    let config = resolve_config(
        entry,
        Some(serde_json::json!({ "pose": direx_policies::PoseDmpFile::from(dmp) })),
        &[],
    )
    .unwrap();
    let instance = entry.build(config).unwrap();
    let dir = common::scratch("robot-loop", "pose");
    let spec = SessionSpec::new(&instance, LearnerKind::IlcPi2);
    let mut session = Session::create_from(&dir.join("s"), spec, instance).unwrap();
    assert_eq!(session.signals()[0].columns, 6);
    let reference = session.reference().unwrap();
    assert_eq!(reference.dof(), 7);
    let robot = PoseStandIn {
        tau: 0.05,
        offset: [0.0, -0.01, 0.005],
        tilt: [0.05, 0.0, -0.03],
    };
    let rms = |e: &DMatrix<f64>, first: usize, from: usize| {
        let part = e.view((from, first), (e.nrows() - from, 3));
        (part.norm_squared() / part.len() as f64).sqrt()
    };
    let mut errors = Vec::new();
    for _ in 0..10 {
        let p = session.ask().unwrap();
        let measured = robot.execute(&p.plan.time, &p.plan.position);
        let e = pose_tracking_error(&reference.position, &measured);
        let costs: Vec<f64> = e.row_iter().map(|r| r.norm_squared()).collect();
        errors.push([rms(&e, 0, 0), rms(&e, 3, 0), rms(&e, 0, 50), rms(&e, 3, 50)]);
        let outcome = Outcome::new(costs, 0.0)
            .with_signal(signal::ILC_ERROR, Signal::new(p.plan.time.clone(), e));
        session.tell(p.id.index, outcome).unwrap();
    }
    assert!(errors[0][1] > 0.03, "the tilt shows in trial 1: {errors:?}");
    for (part, fall) in [(0, 0.6), (1, 0.6), (2, 0.85), (3, 0.85)] {
        let best = errors.iter().map(|e| e[part]).fold(f64::INFINITY, f64::min);
        assert!(
            best <= (1.0 - fall) * errors[0][part],
            "part {part}: RMS {} → {best}: {errors:?}",
            errors[0][part]
        );
    }
}
