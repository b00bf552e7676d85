//! One update of each updater for 50 parameters (10 DOF × 5 kernels), N_b = 10 trials of
//! N = 50 steps (target for PI²: ≤ 20 µs).

use criterion::{Criterion, criterion_group, criterion_main};
use direx_core::*;
use direx_policies::{Dmp, DmpPolicy, Gains, Kernels, Sampling};
use direx_updaters::*;
use nalgebra::DVector;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let kernels = Kernels::spaced(5, Gains::default().alpha_x).unwrap();
    let dmp = Dmp::zero(
        0.5,
        Gains::default(),
        kernels,
        DVector::zeros(10),
        DVector::from_element(10, 0.3),
    )
    .unwrap();
    let sampling = Sampling {
        every: 10,
        include_start: false,
        ..Sampling::every_step(0.001)
    };
    let policy = DmpPolicy::new(dmp, sampling).unwrap();
    let plan = policy.plan(&Params::zeros(50)).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let theta = Params::zeros(50);
    let mut history = History::new();
    for k in 0..10 {
        let eps = DVector::from_fn(50, |_, _| StandardNormal.sample(&mut rng));
        let costs: Vec<f64> = (0..50)
            .map(|_| StandardNormal.sample(&mut rng))
            .map(|v: f64| v * v)
            .collect();
        let outcome = Outcome::new(costs, 1.0).with_phase(plan.phase.clone());
        history.push(Trial {
            id: ProposalId {
                series: 0,
                index: k,
            },
            iteration: k as usize + 1,
            theta: &theta + eps,
            base: theta.clone(),
            exploration: Exploration::Random,
            total: outcome.total(),
            outcome,
        });
    }
    let ctx = UpdateContext {
        theta: &theta,
        history: &history,
        policy: &policy,
        n_best: 10,
        iteration: 10,
    };
    let mut cases: Vec<(&str, Box<dyn Updater>)> = vec![
        (
            "PI2 (Algorithm 1) 10x5, N_b=10, N=50",
            Box::new(Pi2Config::default().check().unwrap()),
        ),
        (
            "PI2 batch 10x5, K=10, N=50",
            Box::new(Pi2BatchConfig::default().check().unwrap()),
        ),
        (
            "PI-BB + covariance adaptation 10x5, K=10",
            Box::new(
                PiBbConfig {
                    covariance: CovarianceUpdate::Adapt {
                        sigma0: 1.0,
                        blend: 1.0,
                        floor: 1e-3,
                    },
                    ..Default::default()
                }
                .check()
                .unwrap(),
            ),
        ),
        (
            "PoWER episodic 10x5, N_b=10",
            Box::new(PowerConfig::default().check().unwrap()),
        ),
        (
            "PoWER per-step 10x5, N_b=10, N=50",
            Box::new(
                PowerConfig {
                    form: PowerForm::PerStep,
                    ..Default::default()
                }
                .check()
                .unwrap(),
            ),
        ),
        (
            "RWR 10x5, N_b=10",
            Box::new(RwrConfig::default().check().unwrap()),
        ),
    ];
    for (name, updater) in cases.iter_mut() {
        c.bench_function(name, |b| {
            b.iter(|| updater.update(black_box(&ctx)).unwrap())
        });
    }
}

criterion_group!(updater_benches, benches);
criterion_main!(updater_benches);
