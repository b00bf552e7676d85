//! CMA-ES through direx's learner on the 10-D sphere, ellipsoid (condition 1e6) and
//! Rosenbrock functions, λ = 10, σ₀ = 0.5: evaluations to reach f ≤ 1e-10 over 21 seeds,
//! to compare with the reference implementation (pycma). Run with
//! `cargo run --release --example cma_benchmarks`.

#[path = "../tests/support/cma.rs"]
#[allow(dead_code)]
mod cma;

use cma::{Function, evaluations_to, median};
use direx_updaters::CmaEsConfig;

fn main() {
    let config = CmaEsConfig {
        lambda: Some(10),
        ..CmaEsConfig::new(0.5)
    };
    println!("function    median  [min – max] evaluations to f <= 1e-10, successes of 21");
    for f in [Function::Sphere, Function::Ellipsoid, Function::Rosenbrock] {
        let runs: Vec<Option<usize>> = (0..21)
            .map(|seed| evaluations_to(f, 10, config, seed, 1e-10, 100_000))
            .collect();
        let ok: Vec<usize> = runs.iter().flatten().copied().collect();
        let (lo, hi) = (ok.iter().min(), ok.iter().max());
        println!(
            "{:<11} {:>6}  [{} – {}]  {}/21",
            format!("{f:?}"),
            median(&runs).map_or("–".into(), |m| format!("{m}")),
            lo.map_or("–".into(), |v| v.to_string()),
            hi.map_or("–".into(), |v| v.to_string()),
            ok.len()
        );
    }
}
