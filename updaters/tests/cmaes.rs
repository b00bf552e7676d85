//! Property tests of CMA-ES's invariants, on the generation update itself.

use direx_updaters::{CmaEs, CmaEsConfig};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

/// A seeded sequence of generations: the samples are m + A z_k with z_k from `zs` (cycled)
/// and the costs come from `cost`. Returns the means after each generation.
fn path(
    cma: &mut CmaEs,
    start: &DVector<f64>,
    zs: &[f64],
    generations: usize,
    cost: &dyn Fn(&DVector<f64>) -> f64,
) -> Vec<DVector<f64>> {
    let n = start.len();
    let lambda = cma.strategy().lambda;
    let mut m = start.clone();
    let mut means = Vec::new();
    let mut k = 0;
    for _ in 0..generations {
        let a = cma.sampling_factor_matrix();
        let thetas: Vec<DVector<f64>> = (0..lambda)
            .map(|_| {
                let z = DVector::from_fn(n, |_, _| {
                    k += 1;
                    zs[k % zs.len()]
                });
                &m + &a * z
            })
            .collect();
        let costs: Vec<f64> = thetas.iter().map(cost).collect();
        let refs: Vec<&DVector<f64>> = thetas.iter().collect();
        m = cma.generation_update(&m, &refs, &costs).unwrap();
        means.push(m.clone());
    }
    means
}

fn symmetric_positive_definite(c: &DMatrix<f64>) -> bool {
    let n = c.nrows();
    let scale = c.amax();
    (0..n).all(|i| (0..n).all(|j| (c[(i, j)] - c[(j, i)]).abs() <= 1e-12 * scale))
        && nalgebra::Cholesky::new(c.clone()).is_some()
}

fn ellipsoid(x: &DVector<f64>) -> f64 {
    let n = x.len();
    x.iter()
        .enumerate()
        .map(|(i, v)| 10f64.powf(3.0 * i as f64 / (n.max(2) - 1) as f64) * v * v)
        .sum()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn weights_are_positive_decreasing_and_sum_to_one(n in 1usize..400, lambda in proptest::option::of(2usize..60)) {
        let cma = CmaEsConfig { lambda, ..CmaEsConfig::new(1.0) }.check(n).unwrap();
        let s = cma.strategy();
        prop_assert_eq!(s.mu, s.lambda / 2);
        prop_assert!(s.weights.iter().all(|w| *w > 0.0));
        prop_assert!(s.weights.windows(2).all(|w| w[0] >= w[1]));
        prop_assert!((s.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        prop_assert!(s.c_1 > 0.0 && s.c_mu >= 0.0 && s.c_1 + s.c_mu <= 1.0);
        prop_assert!(s.c_sigma > 0.0 && s.c_sigma < 1.0 && s.c_c > 0.0 && s.c_c <= 1.0);
        prop_assert!(s.d_sigma > 0.0 && s.eigen_gap >= 1);
    }

    #[test]
    fn c_stays_symmetric_positive_definite_and_sigma_positive(
        n in 2usize..12,
        diagonal in any::<bool>(),
        zs in proptest::collection::vec(-3.0f64..3.0, 7..40),
        costs in proptest::collection::vec(-1e6f64..1e6, 5..30),
    ) {
        let mut cma = CmaEsConfig { diagonal, ..CmaEsConfig::new(0.3) }.check(n).unwrap();
        // Arbitrary costs (unrelated to θ) drive arbitrary rankings.
        let counter = std::cell::Cell::new(0usize);
        let cost = |_: &DVector<f64>| {
            counter.set(counter.get() + 1);
            costs[counter.get() % costs.len()]
        };
        let start = DVector::from_element(n, 1.0);
        path(&mut cma, &start, &zs, 40, &cost);
        prop_assert!(cma.sigma().is_finite() && cma.sigma() > 0.0);
        prop_assert!(symmetric_positive_definite(cma.c()), "{}", cma.c());
    }

    #[test]
    fn the_mean_is_the_weighted_mean_of_the_mu_best(
        n in 1usize..10,
        zs in proptest::collection::vec(-3.0f64..3.0, 20..60),
        offset in -100.0f64..100.0,
    ) {
        let mut cma = CmaEsConfig::new(0.5).check(n).unwrap();
        let s = cma.strategy().clone();
        let m = DVector::from_element(n, offset);
        let thetas: Vec<DVector<f64>> = (0..s.lambda)
            .map(|k| DVector::from_fn(n, |i, _| offset + zs[(k * n + i) % zs.len()]))
            .collect();
        let costs: Vec<f64> = thetas.iter().map(ellipsoid).collect();
        let refs: Vec<&DVector<f64>> = thetas.iter().collect();
        let next = cma.generation_update(&m, &refs, &costs).unwrap();
        let mut order: Vec<usize> = (0..s.lambda).collect();
        order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]));
        let best = &order[..s.mu];
        for i in 0..n {
            let combo: f64 = best.iter().zip(&s.weights).map(|(&k, w)| w * thetas[k][i]).sum();
            prop_assert!((next[i] - combo).abs() <= 1e-12 * (1.0 + combo.abs()));
            let lo = best.iter().map(|&k| thetas[k][i]).fold(f64::INFINITY, f64::min);
            let hi = best.iter().map(|&k| thetas[k][i]).fold(f64::NEG_INFINITY, f64::max);
            prop_assert!(next[i] >= lo - 1e-12 * lo.abs().max(1.0) && next[i] <= hi + 1e-12 * hi.abs().max(1.0));
        }
    }

    #[test]
    fn a_strictly_increasing_cost_transform_gives_the_same_path(
        n in 2usize..8,
        zs in proptest::collection::vec(-3.0f64..3.0, 7..40),
        scale in 0.01f64..100.0,
        shift in -1e3f64..1e3,
    ) {
        let start = DVector::from_element(n, 1.0);
        let config = CmaEsConfig::new(0.5);
        let plain = path(&mut config.check(n).unwrap(), &start, &zs, 25, &ellipsoid);
        let transformed = path(
            &mut config.check(n).unwrap(),
            &start,
            &zs,
            25,
            &|x| (scale * ellipsoid(x)).sqrt().mul_add(3.0, shift),
        );
        prop_assert_eq!(plain, transformed);
    }
}

#[test]
fn state_survives_save_and_restore_exactly() {
    use direx_core::Updater;
    let zs: Vec<f64> = (0..97)
        .map(|k| ((k * 37 % 97) as f64 / 48.5) - 1.0)
        .collect();
    let start = DVector::from_element(6, 1.0);
    let mut a = CmaEsConfig::new(0.5).check(6).unwrap();
    path(&mut a, &start, &zs, 7, &ellipsoid);
    let mut b = CmaEsConfig::new(0.5).check(6).unwrap();
    b.restore_state(&a.save_state()).unwrap();
    assert_eq!(a, b);
    let wrong = CmaEsConfig::new(0.5).check(5).unwrap().save_state();
    assert!(b.restore_state(&wrong).is_err());
}
