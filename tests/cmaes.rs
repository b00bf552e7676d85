//! CMA-ES through the learner: agreement with the reference implementation on standard
//! functions, invariance of the whole path, snapshots, and the CMA-ES learners of a run.

#[path = "support/cma.rs"]
#[allow(dead_code)]
mod cma;

use cma::{Function, Objective, evaluations_to, learner, median};
use direx_core::{Exploration, Learner, Params};
use direx_tasks::experiment::{Instance, LearnerKind, Overrides, RunSpec, run};
use direx_tasks::{ViaPoint, ViaPointConfig};
use direx_updaters::CmaEsConfig;

fn config() -> CmaEsConfig {
    CmaEsConfig {
        lambda: Some(10),
        ..CmaEsConfig::new(0.5)
    }
}

/// Median evaluations to f ≤ 1e-10 over seeds 0–6, 10-D, λ = 10, σ₀ = 0.5, against pycma 4's
/// median over 21 seeds (active CMA off): within 1.25× either way.
fn agrees_with_pycma(function: Function, pycma: f64) {
    let runs: Vec<Option<usize>> = (0..7)
        .map(|seed| evaluations_to(function, 10, config(), seed, 1e-10, 20_000))
        .collect();
    let m = median(&runs).unwrap_or(f64::INFINITY);
    assert!(
        m <= 1.25 * pycma && m >= pycma / 1.25,
        "{function:?}: median {m} evaluations, pycma {pycma}; runs {runs:?}"
    );
}

#[test]
fn sphere_takes_as_many_evaluations_as_pycma() {
    agrees_with_pycma(Function::Sphere, 1640.0);
}

#[test]
fn ellipsoid_takes_as_many_evaluations_as_pycma() {
    agrees_with_pycma(Function::Ellipsoid, 5880.0);
}

#[test]
fn rosenbrock_takes_as_many_evaluations_as_pycma() {
    agrees_with_pycma(Function::Rosenbrock, 6190.0);
}

#[test]
fn sep_cma_solves_the_separable_ellipsoid_faster_than_full_cma() {
    let sep = CmaEsConfig {
        diagonal: true,
        ..config()
    };
    let full: Vec<_> = (0..3)
        .map(|s| evaluations_to(Function::Ellipsoid, 10, config(), s, 1e-10, 20_000))
        .collect();
    let diag: Vec<_> = (0..3)
        .map(|s| evaluations_to(Function::Ellipsoid, 10, sep, s, 1e-10, 20_000))
        .collect();
    assert!(
        median(&diag).unwrap() < median(&full).unwrap(),
        "{diag:?} vs {full:?}"
    );
}

fn thetas(l: &Learner) -> Vec<Params> {
    l.history()
        .trials()
        .iter()
        .map(|t| t.theta.clone())
        .collect()
}

fn run_trials(l: &mut Learner, trials: usize) {
    for _ in 0..trials {
        l.step().unwrap();
    }
}

#[test]
fn a_strictly_increasing_cost_transform_gives_the_same_path() {
    let start = Function::Rosenbrock.start(6);
    let task = |transform: fn(f64) -> f64| Objective {
        function: Function::Rosenbrock,
        offset: Params::zeros(6),
        transform,
    };
    let mut plain = learner(task(|f| f), start.clone(), config(), 3);
    let mut monotone = learner(task(|f| (f + 1.0).ln() * 7.0 - 2.0), start, config(), 3);
    run_trials(&mut plain, 400);
    run_trials(&mut monotone, 400);
    assert_eq!(thetas(&plain), thetas(&monotone));
}

#[test]
fn translating_the_start_and_the_optimum_together_gives_the_same_costs() {
    let offset = Params::from_fn(6, |i, _| 0.75 * i as f64 - 1.5);
    let task = |offset: Params| Objective {
        function: Function::Ellipsoid,
        offset,
        transform: |f| f,
    };
    let start = Function::Ellipsoid.start(6);
    let mut here = learner(task(Params::zeros(6)), start.clone(), config(), 5);
    let mut there = learner(task(offset.clone()), start + offset, config(), 5);
    run_trials(&mut here, 300);
    run_trials(&mut there, 300);
    for (a, b) in here.history().trials().iter().zip(there.history().trials()) {
        assert!(
            (a.total - b.total).abs() <= 1e-9 * a.total.abs().max(1e-12),
            "{} vs {}",
            a.total,
            b.total
        );
    }
}

#[test]
fn a_restored_snapshot_continues_bit_for_bit() {
    let task = || Objective {
        function: Function::Rosenbrock,
        offset: Params::zeros(5),
        transform: |f| f,
    };
    let start = Function::Rosenbrock.start(5);
    let mut straight = learner(task(), start.clone(), config(), 9);
    run_trials(&mut straight, 125);
    let mut first = learner(task(), start, config(), 9);
    // 73 trials: in the middle of a generation, with asked proposals pending.
    run_trials(&mut first, 73);
    let pending = first.ask().unwrap();
    let json = serde_json::to_string(&first.snapshot()).unwrap();
    let mut resumed = Learner::builder()
        .policy(cma::Direct(5))
        .explorer(
            direx_explorers::GaussianConfig::isotropic(5, 1.0)
                .check()
                .unwrap(),
        )
        .updater(config().check(5).unwrap())
        .task(task())
        .restore(serde_json::from_str(&json).unwrap())
        .build()
        .unwrap();
    assert_eq!(resumed.pending()[0], &pending);
    // The objective is deterministic: any stream will do to execute the pending proposal.
    let outcome = {
        use direx_core::Task;
        let mut rng = direx_core::StreamId::ORIGIN.rng(direx_core::Purpose::Task);
        task().run(&pending.plan, &pending.theta, &mut rng).unwrap()
    };
    resumed.tell(pending.id, outcome).unwrap();
    run_trials(&mut resumed, 125 - 74);
    assert_eq!(thetas(&straight), thetas(&resumed));
}

fn viapoint(k_u: f64) -> Instance {
    let config = ViaPointConfig {
        k_u,
        ..Default::default()
    };
    Instance::build::<ViaPoint>(config.check().unwrap()).unwrap()
}

fn spec(learners: Vec<LearnerKind>, threads: usize) -> RunSpec {
    RunSpec {
        learners,
        series: 3,
        iterations: 60,
        seed: 4,
        threads,
        overrides: Overrides::default(),
        grid: Vec::new(),
    }
}

#[test]
fn cma_es_runs_are_bit_identical_on_any_thread_count() {
    let experiment = viapoint(0.5);
    let learners = vec![LearnerKind::CmaEs, LearnerKind::IlcCmaEs];
    let serial = run(&experiment, &spec(learners.clone(), 1), &()).unwrap();
    let parallel = run(&experiment, &spec(learners, 2), &()).unwrap();
    assert_eq!(serial.runs, parallel.runs);
    // CMA-ES lowers the cost from θ₁ within 60 trials.
    let cma = &serial.runs[0];
    assert!(cma.mean[59] < 0.9 * cma.mean[0], "{:?}", cma.mean);
}

#[test]
fn ilc_cma_es_directs_one_trial_per_iteration_then_samples_lambda() {
    let experiment = viapoint(0.5);
    let settings = experiment.preset(LearnerKind::IlcCmaEs);
    let mut l =
        direx_tasks::experiment::assemble(&experiment, LearnerKind::IlcCmaEs, &settings, 4, 0)
            .unwrap();
    run_trials(&mut l, 60);
    let trials = l.history().trials();
    let switch = l
        .history()
        .switch_iteration()
        .expect("the schedule switches");
    let directed: Vec<_> = trials
        .iter()
        .filter(|t| t.exploration == Exploration::Directed)
        .collect();
    assert_eq!(directed.len(), switch - 1);
    assert!(
        directed
            .iter()
            .enumerate()
            .all(|(k, t)| t.iteration == k + 1)
    );
    // Hansen's λ = 4 + ⌊3 ln 50⌋ = 15 random samples per iteration after the switch.
    let first_random = trials
        .iter()
        .position(|t| t.exploration == Exploration::Random)
        .unwrap();
    let per_iteration = trials[first_random..]
        .iter()
        .filter(|t| t.iteration == switch)
        .count();
    assert_eq!(per_iteration, 15);
    // Before the switch the policy is the best directed trial, and CMA-ES starts there.
    let best = directed
        .iter()
        .min_by(|a, b| a.total.total_cmp(&b.total))
        .unwrap();
    assert_eq!(trials[first_random].base, best.theta);
}
