//! One update of each updater for 50 parameters (10 DOF × 5 kernels), N_b = 10 trials of
//! N = 50 steps (target for PI²: ≤ 20 µs), and one CMA-ES generation for n = 50, λ = 10
//! with its share of the lazy eigendecompositions (target ≤ 20 µs).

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
    cma_generation(c);
}

/// CMA-ES on the 50-D sphere, λ = 10: only the generation updates are timed (drawing the
/// samples is the explorer's work). A run restarts from σ₀ every 400 generations, before σ
/// becomes tiny; each restart is outside the timing, and every generation, including those
/// that recompute B and D, counts once. Three gaps between eigendecompositions: the
/// tutorial's default, n/(10 λ (c₁ + c_μ)) generations, and none at all (the generation's
/// O(n²) part alone).
fn cma_generation(c: &mut Criterion) {
    let (n, lambda) = (50usize, 10usize);
    let hansen = CmaEsConfig {
        lambda: Some(lambda),
        ..CmaEsConfig::new(0.5)
    };
    let s = hansen.check(n).unwrap().strategy().clone();
    let slow = (n as f64 / (10.0 * lambda as f64 * (s.c_1 + s.c_mu))).round() as usize;
    for gap in [s.eigen_gap, slow, usize::MAX] {
        let config = CmaEsConfig {
            eigen_gap: Some(gap),
            ..hansen
        };
        let name = if gap == usize::MAX {
            "CMA-ES generation n=50, lambda=10, no eigendecomposition".to_owned()
        } else {
            format!("CMA-ES generation n=50, lambda=10, eigendecomposition every {gap} generations")
        };
        cma_bench(c, &name, config, n, lambda);
    }
}

fn cma_bench(c: &mut Criterion, name: &str, config: CmaEsConfig, n: usize, lambda: usize) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    c.bench_function(name, |b| {
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            let mut cma = config.check(n).unwrap();
            let mut mean = Params::from_element(n, 1.0);
            for g in 0..iters {
                if g % 400 == 0 {
                    cma = config.check(n).unwrap();
                    mean = Params::from_element(n, 1.0);
                }
                let a = cma.sampling_factor().unwrap().unwrap();
                let thetas: Vec<Params> = (0..lambda)
                    .map(|_| {
                        &mean + &a * DVector::from_fn(n, |_, _| StandardNormal.sample(&mut rng))
                    })
                    .collect();
                let costs: Vec<f64> = thetas.iter().map(|t| t.norm_squared()).collect();
                let refs: Vec<&Params> = thetas.iter().collect();
                let start = std::time::Instant::now();
                mean = cma
                    .generation_update(black_box(&mean), &refs, black_box(&costs))
                    .unwrap();
                total += start.elapsed();
            }
            total
        })
    });
}

criterion_group!(updater_benches, benches);
criterion_main!(updater_benches);
