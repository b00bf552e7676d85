//! One pendulum rollout (3000 RK4 steps of the wrist + spherical pendulum, the cost and the
//! signals; target ≤ 300 µs), one trust-region ILC step (the default map: a time-varying
//! linearisation and a second-order cone program), and the Monte Carlo run of 10 series ×
//! 300 trials of ILC+PI² and PI² alone on two threads with the time-varying norm-optimal
//! map (target ≤ 5 s) and the LTI map.

use criterion::{Criterion, criterion_group, criterion_main};
use direx_core::{Policy, Purpose, StreamId, Task};
use direx_tasks::experiment::{Instance, RunSpec, run};
use direx_tasks::pendulum::{Pendulum, PendulumConfig, PendulumIlcMap};
use std::hint::black_box;

fn rollout(c: &mut Criterion) {
    let task = Pendulum::new(PendulumConfig::default().check().unwrap()).unwrap();
    let theta = task.theta_1().clone();
    let plan = task.policy().plan(&theta).unwrap();
    let mut rng = StreamId::ORIGIN.rng(Purpose::Task);
    c.bench_function("pendulum rollout (3000 RK4 steps + cost + signals)", |b| {
        b.iter(|| task.run(black_box(&plan), &theta, &mut rng).unwrap())
    });
    let command = task.policy().command(&theta);
    c.bench_function("pendulum simulation only", |b| {
        b.iter(|| task.simulate(black_box(&command)))
    });
}

fn trust_region_step(c: &mut Criterion) {
    use direx_core::{Exploration, IlcModel, ProposalId, Trial};
    let one_step = PendulumConfig {
        ilc_model_steps: 0,
        ..PendulumConfig::default()
    };
    let task = Pendulum::new(one_step.check().unwrap()).unwrap();
    let theta = task.theta_1().clone();
    let outcome = task.outcome(&task.policy().command(&theta)).unwrap();
    let trial = Trial {
        id: ProposalId {
            series: 0,
            index: 0,
        },
        iteration: 1,
        theta: theta.clone(),
        base: theta.clone(),
        exploration: Exploration::Directed,
        total: outcome.total(),
        outcome,
    };
    let u = task.control(&trial).unwrap();
    c.bench_function("pendulum trust-region ILC step (J + cone program)", |b| {
        b.iter(|| task.to_params(black_box(&u), &trial).unwrap())
    });
}

fn monte_carlo(c: &mut Criterion) {
    let mut group = c.benchmark_group("run pendulum 10 x 300");
    group.sample_size(10);
    let experiment = Instance::build::<Pendulum>(
        PendulumConfig {
            ilc_map: PendulumIlcMap::NormOptimalTv,
            ..PendulumConfig::default()
        }
        .check()
        .unwrap(),
    )
    .unwrap();
    let spec = RunSpec {
        threads: 2,
        ..RunSpec::defaults_for(&experiment)
    };
    group.bench_function("time-varying ILC, threads 2", |b| {
        b.iter(|| run(&experiment, black_box(&spec), &()).unwrap())
    });
    let lti = Instance::build::<Pendulum>(
        PendulumConfig {
            ilc_map: PendulumIlcMap::NormOptimal,
            ..PendulumConfig::default()
        }
        .check()
        .unwrap(),
    )
    .unwrap();
    group.bench_function("LTI ILC, threads 2", |b| {
        b.iter(|| run(&lti, black_box(&spec), &()).unwrap())
    });
    group.finish();
}

criterion_group!(pendulum_benches, rollout, trust_region_step, monte_carlo);
criterion_main!(pendulum_benches);
