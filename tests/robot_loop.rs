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
