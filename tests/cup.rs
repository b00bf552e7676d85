//! The cup task end to end: the cross-check against an independent implementation, the
//! slosh model and the timing, the directed phases, ILC+PI² against PI² alone, and `eval`.

use direx_core::{Params, Plan};
use direx_tasks::cup::{Cup, CupConfig, CupIlc, Liquid};
use direx_tasks::experiment::{Instance, LearnerKind, Overrides, Results, RunSpec, run};
use nalgebra::DMatrix;
mod common;
use common::direx;

fn cup(config: CupConfig) -> Cup {
    Cup::new(config.check().unwrap()).unwrap()
}

/// v such that ν ≡ `nu` (the normalised kernels sum to 1).
fn constant(nu: f64) -> Params {
    Params::from_element(10, nu - 1.0)
}

#[test]
fn matches_the_independent_cross_check() {
    let c = cup(CupConfig::default());
    let demo = c.evaluate(c.theta_1()).unwrap();
    assert!(
        (demo.outcome.total() - 149.885).abs() < 1e-3,
        "{}",
        demo.outcome.total()
    );
    assert!((demo.duration - 2.9977).abs() < 1e-4, "{}", demo.duration);
    assert_eq!(demo.spill_windows, 0);
    assert!(
        (demo.peak_level - 1.28e-3).abs() < 0.01e-3,
        "{}",
        demo.peak_level
    );
    let fast = c.evaluate(&constant(2.5)).unwrap();
    assert!(
        (fast.outcome.total() - 59.885).abs() < 1e-3,
        "{}",
        fast.outcome.total()
    );
    assert_eq!(fast.spill_windows, 0);
    // The smallest constant ν that spills is 2.70.
    assert_eq!(c.evaluate(&constant(2.69)).unwrap().spill_windows, 0);
    assert!(c.evaluate(&constant(2.70)).unwrap().spill_windows > 0);
    assert!(c.evaluate(&constant(3.0)).unwrap().spill_windows > 0);
}

#[test]
fn the_slosh_frequency_is_the_formula() {
    let config = CupConfig::default();
    let (g, xi, l) = (config.gravity, direx_tasks::cup::XI, Liquid::default());
    let expected = (g * xi / l.radius * (xi * l.fill / l.radius).tanh()).sqrt();
    assert!((config.omega() - expected).abs() < 1e-12);
    assert!(
        (config.omega() - 22.7151).abs() < 1e-4,
        "{}",
        config.omega()
    );
}

/// A plan of `steps` steps at rest with the horizontal acceleration `a` held throughout.
fn plan_with(c: &Cup, a: [f64; 2], steps: usize) -> Plan {
    let dt = c.config().dt;
    Plan {
        time: (0..steps).map(|k| k as f64 * dt).collect(),
        phase: (0..steps).map(|k| 1.0 - k as f64 / steps as f64).collect(),
        position: DMatrix::zeros(steps, 3),
        velocity: DMatrix::zeros(steps, 3),
        acceleration: DMatrix::from_fn(steps, 3, |_, j| if j < 2 { a[j] } else { 0.0 }),
    }
}

#[test]
fn no_acceleration_no_slosh_and_a_step_is_the_damped_oscillator() {
    let c = cup(CupConfig::default());
    assert!(
        c.levels(&plan_with(&c, [0.0, 0.0], 2000))
            .iter()
            .all(|&l| l == 0.0)
    );
    // A held acceleration a tilts the equivalent pendulum towards φ = −a/g, overshooting as
    // a damped oscillator: φ(t) = −(a/g)(1 − e^{−ζωt}(cos ω_d t + ζω/ω_d sin ω_d t)).
    let (a, config) = (0.8, c.config().clone());
    let (w, z) = (config.omega(), config.plant.zeta);
    let wd = w * (1.0 - z * z).sqrt();
    let k_r = config.plant.elevation_per_radian();
    let levels = c.levels(&plan_with(&c, [a, 0.0], 2000));
    for (k, level) in levels.iter().enumerate() {
        let t = k as f64 * config.dt;
        let phi = a / config.gravity
            * (1.0 - (-z * w * t).exp() * ((wd * t).cos() + z * w / wd * (wd * t).sin()));
        assert!((level - k_r * phi.abs()).abs() < 1e-12, "t = {t}");
    }
    // Both axes combine into the resultant.
    let both = c.levels(&plan_with(&c, [0.6, 0.8], 500));
    let one = c.levels(&plan_with(&c, [1.0, 0.0], 500));
    for (b, o) in both.iter().zip(&one) {
        assert!((b - o).abs() < 1e-15);
    }
}

#[test]
fn durations_follow_the_euler_phase_and_scale_as_one_over_nu() {
    let c = cup(CupConfig::default());
    let config = c.config();
    let dmp = c.policy().dmp();
    let (alpha, tau, dt) = (dmp.gains().alpha_x, dmp.tau(), config.dt);
    let t1 = c.evaluate(&constant(1.0)).unwrap().duration;
    for nu in [0.5, 1.0, 2.0, 3.0, 4.5] {
        let d = c.evaluate(&constant(nu)).unwrap().duration;
        // x_k = q^k with q = 1 − α_x ν dt/τ; the crossing of 0.01 interpolated linearly.
        let q = 1.0 - alpha * nu * dt / tau;
        let k = (config.end_phase.ln() / q.ln()).ceil();
        let (xp, x) = (q.powf(k - 1.0), q.powf(k));
        let expected = dt * (k - 1.0 + (xp - config.end_phase) / (xp - x));
        assert!((d - expected).abs() < 1e-9, "ν = {nu}: {d} vs {expected}");
        // To first order in dt the duration is T/ν.
        assert!((d * nu - t1).abs() < 4e-3 * t1, "ν = {nu}: {d}");
    }
}

#[test]
fn the_tabulated_phase_functions_agree_with_exact_kernels() {
    let c = cup(CupConfig::default());
    let wavy = Params::from_fn(10, |j, _| 1.5 + 0.8 * (j as f64 * 1.3).sin());
    for theta in [constant(1.0), constant(2.5), wavy] {
        let fast = c.score(&c.policy().rollout(&theta).unwrap()).unwrap();
        let exact = c.score(&c.policy().rollout_exact(&theta).unwrap()).unwrap();
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-12);
        assert!(rel(fast.outcome.total(), exact.outcome.total()) < 1e-6);
        assert!(rel(fast.duration, exact.duration) < 1e-6);
        assert!(rel(fast.peak_level, exact.peak_level) < 1e-6);
    }
}

fn experiment(config: CupConfig) -> Instance {
    Instance::build::<Cup>(config.check().unwrap()).unwrap()
}

fn run_cup(e: &Instance, learners: &[LearnerKind], threads: usize) -> Results {
    let spec = RunSpec {
        threads,
        ..RunSpec::defaults_for(e)
    };
    let spec = RunSpec {
        learners: learners.to_vec(),
        overrides: Overrides::default(),
        ..spec
    };
    run(e, &spec, &()).unwrap()
}

#[test]
fn ilc_pi2_is_within_5_percent_of_the_optimum_by_trial_20_its_directed_trials_never_spill_and_it_beats_pi2_alone()
 {
    let e = experiment(CupConfig::default());
    let cup = Cup::new(CupConfig::default().check().unwrap()).unwrap();
    let results = run_cup(&e, &[LearnerKind::IlcPi2, LearnerKind::Pi2], 2);
    let (ilc, pi2) = (&results.runs[0], &results.runs[1]);
    assert_eq!(ilc.policy_costs.len(), 8);
    assert!(ilc.mean[39] <= 50.0, "{}", ilc.mean[39]);
    // While the model-based ILC directs, every trial is cheaper than the one before it (a
    // spill would add γ to its window's cost), and every final policy is spill-free.
    for (series, costs) in ilc.costs.iter().enumerate() {
        let directed = ilc.switch_iteration[series].map_or(costs.len(), |s| s - 1);
        assert!(directed >= 20, "series {series}: switched at {directed}");
        assert!(
            costs[..directed].windows(2).all(|w| w[1] < w[0]),
            "series {series}: {costs:?}"
        );
    }
    for theta in &ilc.final_theta {
        let run = cup.evaluate(&Params::from_column_slice(theta)).unwrap();
        assert_eq!(run.spill_windows, 0, "{theta:?}");
    }
    for k in 4..100 {
        assert!(ilc.mean[k] < pi2.mean[k], "trial {}", k + 1);
    }
    // Within 5 % of the reference optimum (`direx optimum cup`) by trial 20, and on to
    // trial 100.
    let optimum = cup
        .reference_optimum(cup.theta_1(), &Default::default())
        .unwrap()
        .total;
    assert!(optimum < 44.6, "{optimum}");
    assert!(
        ilc.mean[19] <= 1.05 * optimum,
        "{} vs {optimum}",
        ilc.mean[19]
    );
    assert!(ilc.mean[99] <= 48.0, "{}", ilc.mean[99]);
    // The same on one thread, bit for bit.
    let serial = run_cup(&e, &[LearnerKind::IlcPi2, LearnerKind::Pi2], 1);
    assert_eq!(serial.runs, results.runs);
}

#[test]
fn the_papers_speed_ilc_speeds_up_until_it_spills_and_the_schedule_catches_it() {
    let config = CupConfig {
        ilc: CupIlc::Paper,
        ..Default::default()
    };
    let e = experiment(config);
    let results = run_cup(&e, &[LearnerKind::IlcPi2], 2);
    let c = &results.runs[0].costs[0];
    let switch = results.runs[0].switch_iteration[0].expect("the schedule switches");
    // Directed trials lower the cost until the one before the switch, which does not.
    assert!(c[..switch - 2].windows(2).all(|w| w[1] < w[0]), "{c:?}");
    assert!(c[switch - 2] >= c[switch - 3]);
    let best = c[..switch - 1]
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert!(best > 54.0 && best < 58.0, "{best}");
}

#[test]
fn model_based_ilc_still_improves_with_a_mismatched_liquid() {
    for fill in [0.07, 0.11] {
        let config = CupConfig {
            plant: Liquid {
                fill,
                zeta: 0.03,
                ..Liquid::default()
            },
            ..Default::default()
        };
        let e = experiment(config);
        let results = run_cup(&e, &[LearnerKind::IlcPi2], 2);
        let c = &results.runs[0].costs[0];
        let switch = results.runs[0].switch_iteration[0].unwrap_or(c.len() + 1);
        let best = c[..switch - 1]
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        assert!(best < 0.4 * c[0], "fill {fill}: {} -> {best}", c[0]);
    }
}

#[test]
fn eval_scores_speed_weights_and_names_bad_lines() {
    let input = format!(
        "{}\n{}\n[1, 2]\nnot json\n",
        serde_json::to_string(&[0.0; 10]).unwrap(),
        serde_json::to_string(&[1.5; 10]).unwrap()
    );
    let (code, out, err) = direx(&["eval", "cup"], &input);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4, "{out}");
    let total = |l: &serde_json::Value| l["total"].as_f64().unwrap();
    assert!((total(&lines[0]) - 149.885).abs() < 1e-3);
    assert!((total(&lines[1]) - 59.885).abs() < 1e-3);
    assert_eq!(lines[0]["spill_windows"], 0.0);
    assert!((lines[0]["duration"].as_f64().unwrap() - 2.9977).abs() < 1e-4);
    assert!(lines[0]["peak_level"].as_f64().unwrap() > 0.0);
    assert_eq!(lines[2]["line"], 3);
    assert!(
        lines[2]["error"].as_str().unwrap().contains("10"),
        "{}",
        lines[2]
    );
    assert_eq!(lines[3]["line"], 4);
}

#[test]
fn the_run_writes_the_speed_figure() {
    let dir = std::env::temp_dir().join(format!("direx-cup-{}", std::process::id()));
    let (code, out, err) = direx(
        &[
            "run",
            "cup",
            "--series",
            "2",
            "--iterations",
            "20",
            "--out",
            dir.to_str().unwrap(),
        ],
        "",
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("speed.png"), "{out}");
    for f in [
        "results.json",
        "convergence.png",
        "convergence.svg",
        "speed.png",
    ] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
