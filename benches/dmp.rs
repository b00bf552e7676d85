//! DMP fit, rollout and single-step costs (targets: rollout 10×5 × 1000 steps ≤ 50 µs,
//! one 10×50 step ≤ 1 µs, fit 10×50 ≤ 2 ms on a 2-core machine).

use criterion::{Criterion, criterion_group, criterion_main};
use direx_core::Policy;
use direx_policies::{Demo, DmpPolicy, FitOptions, Sampling, fit};
use nalgebra::DMatrix;
use std::hint::black_box;

/// A smooth `dof`-dimensional demonstration over 1 s at 1 ms.
fn demo(dof: usize) -> Demo {
    let t: Vec<f64> = (0..=1000).map(|k| k as f64 * 0.001).collect();
    let y = DMatrix::from_fn(1001, dof, |k, j| {
        let s = t[k];
        let mj = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        (j as f64 + 1.0) * mj + 0.2 * (std::f64::consts::PI * s * (j as f64 + 1.0)).sin() * mj
    });
    Demo::from_positions(t, y).unwrap()
}

fn benches(c: &mut Criterion) {
    let sampling = Sampling::every_step(0.001);
    for (dof, kernels) in [(1, 5), (10, 5), (10, 50)] {
        let d = demo(dof);
        let options = FitOptions::with_kernels(kernels).unwrap();
        c.bench_function(&format!("fit {dof}x{kernels} (1001 samples)"), |b| {
            b.iter(|| fit(black_box(&d), &options).unwrap())
        });
        let dmp = fit(&d, &options).unwrap();
        c.bench_function(&format!("rollout {dof}x{kernels} x 1000 steps"), |b| {
            b.iter(|| dmp.rollout(black_box(&sampling)).unwrap())
        });
        let policy = DmpPolicy::new(dmp.clone(), sampling).unwrap();
        let theta = dmp.theta();
        c.bench_function(
            &format!("policy plan (cached phase) {dof}x{kernels} x 1000 steps"),
            |b| b.iter(|| policy.plan(black_box(&theta)).unwrap()),
        );
        if (dof, kernels) == (10, 50) {
            let mut state = dmp.initial_state();
            c.bench_function("single step 10x50", |b| {
                b.iter(|| {
                    dmp.step(black_box(&mut state), 0.001);
                    if state.x < 1e-3 {
                        state = dmp.initial_state();
                    }
                })
            });
        }
    }
}

criterion_group!(dmp_benches, benches);
criterion_main!(dmp_benches);
