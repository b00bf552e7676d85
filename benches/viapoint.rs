//! One via-point rollout: DMP integration (10 DOF × 5 kernels, 500 Euler steps), kinematics
//! and the cost of eqs. (19)–(20) (target ≤ 20 µs); one norm-optimal ILC step; and
//! the Monte Carlo run of `direx run viapoint --series 15 --iterations 300` with one and
//! with two threads (target: two at least 1.8× faster; compare the two medians); and a
//! sweep of PI² over 12 settings (σ × N_b, 15 series × 100 trials each) on two threads, as
//! `direx sweep viapoint --learner pi2 --grid sigma=5,10,20,40 --grid n_best=3,5,10` runs
//! it (target ≤ 10 s).

use criterion::{Criterion, criterion_group, criterion_main};
use direx_core::{IlcModel, Policy, Purpose, Signal, StreamId, Task, signal};
use direx_tasks::experiment::{Instance, LearnerKind, RunSpec, expand_grid, parse_grid, run};
use direx_tasks::{ViaPoint, ViaPointConfig};
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let task = ViaPoint::new(ViaPointConfig::default().check().unwrap()).unwrap();
    let theta = task.theta_1().clone();
    c.bench_function("via-point cost (plan + kinematics + cost)", |b| {
        b.iter(|| task.cost(black_box(&theta)).unwrap())
    });
    let mut rng = StreamId::ORIGIN.rng(Purpose::Task);
    c.bench_function("via-point trial (plan + run with ILC signals)", |b| {
        b.iter(|| {
            let plan = task.policy().plan(black_box(&theta)).unwrap();
            task.run(&plan, &theta, &mut rng).unwrap()
        })
    });
    let plan = task.policy().plan(&theta).unwrap();
    c.bench_function("via-point plan only (DMP 10x5, 500 steps)", |b| {
        b.iter(|| task.policy().plan(black_box(&theta)).unwrap())
    });
    c.bench_function("via-point run only (kinematics + cost + signals)", |b| {
        b.iter(|| task.run(black_box(&plan), &theta, &mut rng).unwrap())
    });
    let outcome = task.run(&plan, &theta, &mut rng).unwrap();
    let trial = direx_core::Trial {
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
    };
    let tip = trial.signal(signal::ILC_CONTROL).unwrap();
    let error = trial.signal(signal::ILC_ERROR).unwrap();
    let corrected = Signal::new(tip.stamps.clone(), &tip.values + &error.values * 0.4);
    c.bench_function("via-point norm-optimal ILC step (to_params)", |b| {
        b.iter(|| task.to_params(black_box(&corrected), &trial).unwrap())
    });
}

fn monte_carlo(c: &mut Criterion) {
    let mut group = c.benchmark_group("run viapoint 15 x 300");
    group.sample_size(10);
    let experiment =
        Instance::build::<ViaPoint>(ViaPointConfig::default().check().unwrap()).unwrap();
    for threads in [1, 2] {
        let spec = RunSpec {
            iterations: 300,
            threads,
            ..RunSpec::defaults_for(&experiment)
        };
        group.bench_function(format!("threads {threads}"), |b| {
            b.iter(|| run(&experiment, black_box(&spec), &()).unwrap())
        });
    }
    group.finish();
}

fn sweep(c: &mut Criterion) {
    let mut group = c.benchmark_group("sweep viapoint 12 x 15 x 100");
    group.sample_size(10);
    let experiment =
        Instance::build::<ViaPoint>(ViaPointConfig::default().check().unwrap()).unwrap();
    let axes = parse_grid(&["sigma=5,10,20,40".into(), "n_best=3,5,10".into()]).unwrap();
    let spec = RunSpec {
        learners: vec![LearnerKind::Pi2],
        threads: 2,
        grid: expand_grid(&axes),
        ..RunSpec::defaults_for(&experiment)
    };
    group.bench_function("threads 2", |b| {
        b.iter(|| run(&experiment, black_box(&spec), &()).unwrap())
    });
    group.finish();
}

criterion_group!(viapoint_benches, benches, monte_carlo, sweep);
criterion_main!(viapoint_benches);
