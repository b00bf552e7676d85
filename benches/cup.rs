//! One cup rollout (the speed-profile DMP by Euler at 1 ms until 0.5 s after the end, the
//! slosh model, the sensor and the cost; target ≤ 200 µs) and the default Monte Carlo run
//! (8 series × 100 trials of ILC+PI² and PI² alone on two threads; target ≤ 3 s).

use criterion::{Criterion, criterion_group, criterion_main};
use direx_core::Params;
use direx_tasks::cup::{Cup, CupConfig};
use direx_tasks::experiment::{Instance, RunSpec, run};
use std::hint::black_box;

fn rollout(c: &mut Criterion) {
    let task = Cup::new(CupConfig::default().check().unwrap()).unwrap();
    // A learned-looking profile: about 1 s, near the ring.
    let theta = Params::from_column_slice(&[4.3, 0.6, 2.0, 1.8, 1.8, 1.8, 1.9, 2.1, 2.7, 3.5]);
    c.bench_function("cup rollout (DMP + slosh + sensor + cost)", |b| {
        b.iter(|| task.evaluate(black_box(&theta)).unwrap())
    });
    c.bench_function("cup rollout, demonstration's speed (3.5 s)", |b| {
        b.iter(|| task.evaluate(black_box(task.theta_1())).unwrap())
    });
}

fn monte_carlo(c: &mut Criterion) {
    let mut group = c.benchmark_group("run cup 8 x 100");
    group.sample_size(10);
    let experiment = Instance::build::<Cup>(CupConfig::default().check().unwrap()).unwrap();
    let spec = RunSpec {
        threads: 2,
        ..RunSpec::defaults_for(&experiment)
    };
    group.bench_function("threads 2", |b| {
        b.iter(|| run(&experiment, black_box(&spec), &()).unwrap())
    });
    group.finish();
}

criterion_group!(cup_benches, rollout, monte_carlo);
criterion_main!(cup_benches);
