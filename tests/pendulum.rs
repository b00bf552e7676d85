//! The pendulum task end to end: the directed phase on the nominal and on a mismatched
//! plant, the paper's rule caught by the schedule, ILC+PI² against PI² alone, and `eval`.

use direx_tasks::experiment::{Instance, LearnerKind, Overrides, RunSpec, run};
use direx_tasks::pendulum::{Pendulum, PendulumConfig, PendulumIlcMap, Physical};
mod common;
use common::direx;

fn experiment(config: PendulumConfig) -> Instance {
    Instance::build::<Pendulum>(config.check().unwrap()).unwrap()
}

fn costs(e: &Instance, learner: LearnerKind, series: usize, trials: usize) -> Vec<Vec<f64>> {
    let spec = RunSpec {
        learners: vec![learner],
        series,
        iterations: trials,
        seed: 3,
        threads: 2,
        overrides: Overrides::default(),
        grid: Vec::new(),
    };
    run(e, &spec, &()).unwrap().runs.remove(0).costs
}

/// The best of the first `trials` trials is at least 80 % below the first.
fn ilc_phase_cuts_the_cost(e: &Instance, trials: usize, what: &str) {
    let c = &costs(e, LearnerKind::IlcPi2, 1, trials)[0];
    let best = c.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(best <= 0.2 * c[0], "{what}: {} -> {best}", c[0]);
}

/// The model-based maps and the trials each gets to cut the cost by 80 %: the
/// trust-region map with model steps (the default), with one linearised step a trial
/// (`ilc_model_steps = 0`), and the time-varying and LTI norm-optimal maps.
const MAPS: [(PendulumIlcMap, usize, usize); 4] = [
    (PendulumIlcMap::TrustRegion, 20, 20),
    (PendulumIlcMap::TrustRegion, 0, 30),
    (PendulumIlcMap::NormOptimalTv, 0, 30),
    (PendulumIlcMap::NormOptimal, 0, 30),
];

#[test]
fn norm_optimal_ilc_cuts_the_cost_by_80_percent_on_the_nominal_plant() {
    for (ilc_map, ilc_model_steps, trials) in MAPS {
        let config = PendulumConfig {
            ilc_map,
            ilc_model_steps,
            ..PendulumConfig::default()
        };
        // With model steps on the model itself the first step already does it.
        let trials = if ilc_model_steps > 0 { 3 } else { trials };
        let what = format!("{ilc_map:?}, {ilc_model_steps} model steps, nominal plant");
        ilc_phase_cuts_the_cost(&experiment(config), trials, &what);
    }
}

#[test]
fn norm_optimal_ilc_works_with_every_plant_parameter_20_percent_off_the_model() {
    // The model keeps the nominal parameters; the simulated plant has m_r, K, ζ, m and l
    // all 20 % up, all 20 % down, or alternately up and down.
    let nominal = Physical::default();
    assert_eq!(PendulumConfig::default().ilc_model_steps, MAPS[0].1);
    for (ilc_map, ilc_model_steps, trials) in MAPS {
        for scale in [
            [1.2; 5],
            [0.8; 5],
            [1.2, 0.8, 1.2, 0.8, 1.2],
            [0.8, 1.2, 0.8, 1.2, 0.8],
        ] {
            let config = PendulumConfig {
                plant: nominal.scaled(scale),
                ilc_map,
                ilc_model_steps,
                ..PendulumConfig::default()
            };
            let what =
                format!("{ilc_map:?}, {ilc_model_steps} model steps, plant scaled by {scale:?}");
            ilc_phase_cuts_the_cost(&experiment(config), trials, &what);
        }
    }
}

/// One series of ILC+PI² (deterministic while ILC directs, so the series is the mean).
fn ilc_pi2_policy(config: PendulumConfig, trials: usize) -> (Vec<f64>, Option<usize>) {
    let e = experiment(config);
    let spec = RunSpec {
        learners: vec![LearnerKind::IlcPi2],
        series: 1,
        iterations: trials,
        seed: 1,
        threads: 1,
        overrides: Overrides::default(),
        grid: Vec::new(),
    };
    let mut r = run(&e, &spec, &()).unwrap();
    let run = r.runs.remove(0);
    (run.mean, run.switch_iteration[0])
}

#[test]
fn the_time_varying_map_brings_ilc_pi2_to_5_5_within_300_trials() {
    let (policy, switch) = ilc_pi2_policy(
        PendulumConfig {
            ilc_map: PendulumIlcMap::NormOptimalTv,
            ..PendulumConfig::default()
        },
        300,
    );
    assert!(
        policy[299] <= 5.5,
        "policy cost at trial 300: {}",
        policy[299]
    );
    assert_eq!(switch, None, "ILC directs all 300 trials");
}

#[test]
fn the_one_step_trust_region_map_brings_ilc_pi2_below_2_within_100_trials() {
    // One linearised step a trial; the time-varying norm-optimal map is at 5.58 here.
    let one_step = PendulumConfig {
        ilc_model_steps: 0,
        ..PendulumConfig::default()
    };
    let (policy, switch) = ilc_pi2_policy(one_step, 100);
    assert!(
        policy[99] <= 2.0,
        "policy cost at trial 100: {}",
        policy[99]
    );
    assert!(policy.windows(2).all(|w| w[1] <= w[0]), "{policy:?}");
    assert_eq!(switch, None, "ILC directs all 100 trials");
}

#[test]
fn the_papers_rule_diverges_and_the_schedule_catches_it() {
    let e = experiment(PendulumConfig {
        ilc_map: PendulumIlcMap::Paper,
        ..PendulumConfig::default()
    });
    let spec = RunSpec {
        learners: vec![LearnerKind::IlcPi2],
        series: 1,
        iterations: 6,
        seed: 3,
        threads: 1,
        overrides: Overrides::default(),
        grid: Vec::new(),
    };
    let r = run(&e, &spec, &()).unwrap();
    let c = &r.runs[0].costs[0];
    assert!(c[1] > 1.3 * c[0], "the paper's gains raise the cost: {c:?}");
    // The first directed trial that does not lower the best cost (trial 2) ends the
    // directed phase: trial 3 is random.
    assert_eq!(r.runs[0].switch_iteration[0], Some(3));
    assert!(
        r.runs[0].mean[5] <= c[0] * 1.01,
        "the policy stays at θ₁'s cost"
    );
}

/// `direx optimum pendulum`'s cost (docs/experiments/pendulum.md), rounded up.
const REFERENCE_OPTIMUM: f64 = 0.7958;

#[test]
fn ilc_pi2_is_below_pi2_alone_from_trial_10_and_near_the_optimum_by_trial_40() {
    let e = experiment(PendulumConfig::default());
    let spec = RunSpec {
        learners: vec![LearnerKind::IlcPi2, LearnerKind::Pi2],
        series: 2,
        iterations: 40,
        seed: 1,
        threads: 2,
        overrides: Overrides::default(),
        grid: Vec::new(),
    };
    let r = run(&e, &spec, &()).unwrap();
    let (ilc, pi2) = (&r.runs[0].mean, &r.runs[1].mean);
    for k in 9..40 {
        assert!(
            ilc[k] < 0.5 * pi2[k],
            "trial {}: {} vs {}",
            k + 1,
            ilc[k],
            pi2[k]
        );
    }
    // The default map's model steps: the policy never rises while ILC directs, and it is
    // within 5 % of the reference optimum by trial 40.
    assert!(ilc.windows(2).all(|w| w[1] <= w[0]), "{ilc:?}");
    assert_eq!(r.runs[0].switch_iteration, vec![None, None]);
    assert!(ilc[39] <= 1.05 * REFERENCE_OPTIMUM, "trial 40: {}", ilc[39]);
}

#[test]
fn eval_scores_theta_and_raw_commands_and_names_bad_lines() {
    let e = experiment(PendulumConfig::default());
    let theta = serde_json::to_string(e.theta_1().as_slice()).unwrap();
    let pendulum = Pendulum::new(PendulumConfig::default().check().unwrap()).unwrap();
    let desired: Vec<[f64; 2]> = pendulum.desired().to_vec();
    let raw = serde_json::json!({ "p_r": desired }).to_string();
    // A command so large that the simulation overflows: an error, never a null cost.
    let wild: Vec<[f64; 2]> = (0..300)
        .map(|k| [if k > 0 { 1e200 } else { 0.0 }, 0.0])
        .collect();
    let wild = serde_json::json!({ "p_r": wild }).to_string();
    let input = format!("{theta}\n{raw}\n{{\"p_r\": [[0, 0]]}}\nnot json\n{theta}\n{wild}\n");
    let (code, out, err) = direx(&["eval", "pendulum"], &input);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 6);
    for key in ["total", "square", "hold", "max_error"] {
        assert!(lines[0][key].is_number(), "{key}: {}", lines[0]);
    }
    // p_r = p_d given directly: the cross-checked 58.9466.
    let direct = lines[1]["total"].as_f64().unwrap();
    assert!((direct - 58.9466).abs() < 1e-3, "{direct}");
    assert_eq!(lines[2]["line"], 3);
    assert!(
        lines[2]["error"].as_str().unwrap().contains("p_r rows"),
        "{}",
        lines[2]
    );
    assert_eq!(lines[3]["line"], 4);
    assert_eq!(lines[4]["total"], lines[0]["total"]);
    assert_eq!(lines[5]["line"], 6);
    assert!(
        lines[5]["error"].as_str().unwrap().contains("not finite"),
        "{}",
        lines[5]
    );
}
