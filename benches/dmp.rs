//! DMP fit, rollout and single-step costs (targets: rollout 10×5 × 1000 steps ≤ 50 µs,
//! one 10×50 step ≤ 1 µs, fit 10×50 ≤ 2 ms on a 2-core machine), and the cached plan
//! rollout beside a plain C loop of the same arithmetic at `-O3` and `-O3 -march=native`
//! (target: the plan ≤ 25 µs and at least 1.8× as fast as the faster C build, in one run),
//! and on every instruction set this CPU offers.

use criterion::{Criterion, criterion_group, criterion_main};
use direx_bench_c::{Build, Rollout};
use direx_core::Policy;
use direx_policies::{Demo, Dmp, DmpPolicy, FitOptions, Isa, Sampling, fit};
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
        let mut reused = policy.plan(&theta).unwrap();
        c.bench_function(
            &format!("policy plan_into (cached phase, reused plan) {dof}x{kernels} x 1000 steps"),
            |b| b.iter(|| policy.plan_into(black_box(&theta), &mut reused).unwrap()),
        );
        if (dof, kernels) == (10, 5) {
            c_loops(c, &dmp, &policy, &sampling, &policy.plan(&theta).unwrap());
            for isa in Isa::available() {
                c.bench_function(&format!("rollout {dof}x{kernels} on {isa:?}"), |b| {
                    b.iter(|| dmp.rollout_on(black_box(&sampling), isa).unwrap())
                });
            }
        }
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

/// The C loop at both optimisation levels on the cached plan's inputs. The `-O3` build must
/// reproduce `plan` bit for bit (the same arithmetic); the native build may fuse
/// multiply-adds, so only its distance is printed.
fn c_loops(
    c: &mut Criterion,
    dmp: &Dmp,
    policy: &DmpPolicy,
    sampling: &Sampling,
    plan: &direx_core::Plan,
) {
    let (dof, k) = (dmp.dof(), dmp.n_kernels());
    let gains = dmp.gains();
    let inv_tau = 1.0 / dmp.tau();
    let steps = plan.len();
    // The cached phase: the same recurrence as the policy's (x₀ = 1, ẋ = −α_x x/τ).
    let mut gs = vec![0.0; steps * k];
    let mut x = 1.0f64;
    for g in gs.chunks_exact_mut(k) {
        dmp.kernels().forcing_into(x, g);
        x += -(gains.alpha_x * x) * inv_tau * sampling.dt;
    }
    let weights = dmp.theta();
    let job = Rollout {
        weights: weights.as_slice(),
        start: dmp.start(),
        goal: dmp.goal(),
        gs: &gs,
        k,
        inv_tau,
        dt: sampling.dt,
        alpha_z: gains.alpha_z,
        beta_z: gains.beta_z,
    };
    let n = steps * dof;
    let (mut pos, mut vel, mut acc) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    interleaved(policy, &job, &mut pos, &mut vel, &mut acc);
    for build in [Build::O3, Build::Native] {
        direx_bench_c::run(build, &job, &mut pos, &mut vel, &mut acc);
        let gap = [
            (&pos, &plan.position),
            (&vel, &plan.velocity),
            (&acc, &plan.acceleration),
        ]
        .iter()
        .flat_map(|(c, r)| c.iter().zip(r.as_slice()).map(|(a, b)| (a - b).abs()))
        .fold(0.0f64, f64::max);
        if build == Build::O3 {
            assert!(
                gap == 0.0,
                "the -O3 C loop differs from the rollout by {gap}"
            );
        }
        eprintln!("C loop {build:?}: largest difference from the rollout {gap:e}");
        c.bench_function(&format!("C loop {build:?} {dof}x{k} x 1000 steps"), |b| {
            b.iter(|| {
                direx_bench_c::run(build, black_box(&job), &mut pos, &mut vel, &mut acc);
                black_box(&pos);
            })
        });
    }
}

/// The plan (allocated per call, and into one reused plan) and both C builds timed in
/// alternation, round after round, so that the machine's load drifts over all of them alike
/// (separate criterion runs do not share it): prints each one's median time per call and
/// the plan's speed relative to each build as the median of the per-round ratios, with
/// their 10th and 90th percentiles.
fn interleaved(
    policy: &DmpPolicy,
    job: &Rollout<'_>,
    pos: &mut [f64],
    vel: &mut [f64],
    acc: &mut [f64],
) {
    const ROUNDS: usize = 300;
    const CALLS: u32 = 40;
    let theta = policy.dmp().theta();
    let mut reused = policy.plan(&theta).unwrap();
    let mut times = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
    for _ in 0..ROUNDS {
        for (which, t) in times.iter_mut().enumerate() {
            let start = std::time::Instant::now();
            for _ in 0..CALLS {
                match which {
                    0 => drop(black_box(policy.plan(black_box(&theta)).unwrap())),
                    1 => policy.plan_into(black_box(&theta), &mut reused).unwrap(),
                    2 => direx_bench_c::run(Build::O3, black_box(job), pos, vel, acc),
                    _ => direx_bench_c::run(Build::Native, black_box(job), pos, vel, acc),
                }
                black_box((&*pos, &reused));
            }
            t.push(start.elapsed().as_secs_f64() / f64::from(CALLS));
        }
    }
    let quantile = |v: &[f64], q: f64| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * q).round() as usize]
    };
    let [plan, into, o3, native] = &times;
    eprintln!(
        "interleaved ({ROUNDS} rounds of {CALLS} calls), median per call: plan {:.1} µs, \
         plan_into {:.1} µs, C -O3 {:.1} µs, C native {:.1} µs",
        quantile(plan, 0.5) * 1e6,
        quantile(into, 0.5) * 1e6,
        quantile(o3, 0.5) * 1e6,
        quantile(native, 0.5) * 1e6
    );
    for (what, p) in [("plan", plan), ("plan_into", into)] {
        for (build, c) in [("-O3", o3), ("native", native)] {
            let ratios: Vec<f64> = c.iter().zip(p).map(|(c, p)| c / p).collect();
            eprintln!(
                "  {what} against C {build}: {:.2}x as fast (p10 {:.2}x, p90 {:.2}x)",
                quantile(&ratios, 0.5),
                quantile(&ratios, 0.1),
                quantile(&ratios, 0.9)
            );
        }
    }
}

criterion_group!(dmp_benches, benches);
criterion_main!(dmp_benches);
