//! The robot-loop benchmark: an external robot session (ILC+PI² on the user's DMP, the
//! defaults of `direx session new --task external --demo`) driven on the stand-in robots of
//! [`direx::standin`], as a user's script drives a real robot.
//!
//! ```text
//! cargo run --release --example robot_loop [-- TRIALS [KEY=VALUE ...]]
//! ```
//!
//! The plan is a 2-DOF minimum-jerk reach of 2 s from (0, 0) to (0.3, 0.2) m, fitted with
//! 20 kernels and sampled every 10 ms (201 samples). Each `KEY=VALUE` is a setting of the
//! `external` task (as `session new --set`), applied to every robot. Printed, per robot:
//! RMS and peak error after 1, 5, 10 and 30 trials, the peak over the directed trials
//! against trial 1's, the switch trial, and the trials after the switch whose cost exceeds
//! 1.5× the best cost before them.

use direx::session::{Session, SessionSpec};
use direx::standin::{StandIn, TrialReport, drive};
use direx::tasks::experiment::{Instance, LearnerKind, Registry, resolve_config};
use direx_core::Exploration;
use direx_policies::file::DmpFile;
use direx_policies::{Demo, FitOptions, fit};
use nalgebra::DMatrix;

fn main() {
    if let Err(e) = run() {
        eprintln!("robot_loop: {e}");
        std::process::exit(1);
    }
}

/// The minimum-jerk reach from `a` to `b` over `duration`, sampled every `dt`.
fn min_jerk(a: [f64; 2], b: [f64; 2], duration: f64, dt: f64) -> Demo {
    let n = (duration / dt).round() as usize + 1;
    let t: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
    let s = |k: usize| t[k] / duration;
    let shape = |x: f64| {
        (
            10.0 * x.powi(3) - 15.0 * x.powi(4) + 6.0 * x.powi(5),
            (30.0 * x.powi(2) - 60.0 * x.powi(3) + 30.0 * x.powi(4)) / duration,
            (60.0 * x - 180.0 * x.powi(2) + 120.0 * x.powi(3)) / (duration * duration),
        )
    };
    let col = |f: &dyn Fn(usize, usize) -> f64| DMatrix::from_fn(n, 2, f);
    let y = col(&|k, c| a[c] + (b[c] - a[c]) * shape(s(k)).0);
    let yd = col(&|k, c| (b[c] - a[c]) * shape(s(k)).1);
    let ydd = col(&|k, c| (b[c] - a[c]) * shape(s(k)).2);
    Demo::new(t, y, yd, ydd).expect("a valid demonstration")
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let trials: usize = match args.first() {
        Some(n) => n
            .parse()
            .map_err(|_| format!("TRIALS must be a number, got {n}"))?,
        None => 30,
    };
    let sets: Vec<String> = args.iter().skip(1).cloned().collect();
    let demo = min_jerk([0.0, 0.0], [0.3, 0.2], 2.0, 0.01);
    let dmp = fit(
        &demo,
        &FitOptions::with_kernels(20).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    let registry = Registry::builtin();
    let entry = registry.get("external").map_err(|e| e.to_string())?;
    let mut config = serde_json::json!({ "dmp": DmpFile::from(dmp) });
    let resolved = resolve_config(entry, Some(config.take()), &sets).map_err(|e| e.to_string())?;
    println!(
        "| robot | RMS 1 / 5 / 10 / 30, mm | peak 1 / 5 / 10 / 30, mm | directed peak / trial 1 | switch | after switch > 1.5× best |"
    );
    println!("|---|---|---|---|---|---|");
    for (k, (name, robot)) in StandIn::benchmark().into_iter().enumerate() {
        let instance: Instance = entry.build(resolved.clone()).map_err(|e| e.to_string())?;
        let dir = std::env::temp_dir().join(format!("direx-robot-loop-{}-{k}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let spec = SessionSpec::new(&instance, LearnerKind::IlcPi2);
        let mut session = Session::create_from(&dir, spec, instance).map_err(|e| e.to_string())?;
        let reference = session
            .reference()
            .ok_or("the session has no reference path")?;
        let reports = drive(&mut session, &robot, &reference, trials).map_err(|e| e.to_string())?;
        let switch = session.learner().history().switch_iteration();
        drop(session);
        let _ = std::fs::remove_dir_all(&dir);
        println!("{}", row(name, &reports, switch));
    }
    Ok(())
}

/// One table row.
fn row(name: &str, reports: &[TrialReport], switch: Option<usize>) -> String {
    let at = |k: usize, f: fn(&TrialReport) -> f64| {
        reports
            .get(k - 1)
            .map_or("–".to_owned(), |r| format!("{:.2}", 1e3 * f(r)))
    };
    let series = |f: fn(&TrialReport) -> f64| {
        [1, 5, 10, 30]
            .iter()
            .map(|&k| at(k, f))
            .collect::<Vec<_>>()
            .join(" / ")
    };
    let first_peak = reports.first().map_or(f64::NAN, |r| r.peak);
    let directed_peak = reports
        .iter()
        .filter(|r| r.exploration == Exploration::Directed)
        .map(|r| r.peak)
        .fold(0.0, f64::max);
    let mut best = f64::INFINITY;
    let mut wasted = Vec::new();
    for r in reports {
        if r.exploration != Exploration::Directed && r.cost > 1.5 * best {
            wasted.push(r.trial.to_string());
        }
        best = best.min(r.cost);
    }
    format!(
        "| {name} | {} | {} | {:.2} | {} | {} |",
        series(|r| r.rms),
        series(|r| r.peak),
        directed_peak / first_peak,
        switch.map_or("none".to_owned(), |s| s.to_string()),
        if wasted.is_empty() {
            "none".to_owned()
        } else {
            format!("{} ({})", wasted.len(), wasted.join(", "))
        }
    )
}
