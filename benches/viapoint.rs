//! One via-point rollout: DMP integration (10 DOF × 5 kernels, 500 Euler steps), kinematics
//! and the cost of eqs. (19)–(20) (issue target ≤ 20 µs).

use criterion::{Criterion, criterion_group, criterion_main};
use direx_core::{Policy, Purpose, StreamId, Task};
use direx_tasks::{ViaPoint, ViaPointConfig};
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let task = ViaPoint::new(ViaPointConfig::default()).unwrap();
    let theta = task.theta_1().clone();
    c.bench_function("via-point cost (plan + kinematics + cost)", |b| {
        b.iter(|| task.cost(black_box(&theta)).unwrap())
    });
    let mut rng = StreamId {
        seed: 0,
        series: 0,
        iteration: 0,
        slot: 0,
    }
    .rng(Purpose::Task);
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
}

criterion_group!(viapoint_benches, benches);
criterion_main!(viapoint_benches);
