//! CMA-ES against values worked out from Hansen's tutorial (2016, arXiv:1604.00772) without
//! the code under test: the strategy constants of its Table 1 for n = 2 (computed
//! separately, to 16 digits), whole generations from C = I with known samples (the mean,
//! σ, C, and through the next generation p_σ and p_c), the stall rule h_σ on both sides of
//! its threshold, and the sampling factor A with A Aᵀ = σ² C after every generation.

use direx_updaters::CmaEsConfig;
use nalgebra::{DMatrix, DVector};

/// Relative closeness for values that went through a few dozen floating-point operations.
fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-13 * (1.0 + b.abs())
}

fn close_m(a: &DMatrix<f64>, b: &DMatrix<f64>) -> bool {
    a.shape() == b.shape() && a.iter().zip(b.iter()).all(|(x, y)| close(*x, *y))
}

/// Table 1 for n = 2, computed from its formulas outside this code base (Python, f64):
/// λ = 4 + ⌊3 ln 2⌋ = 6, μ = 3, w_i ∝ ln 3.5 − ln i.
const WEIGHTS: [f64; 3] = [0.6370425712412168, 0.28457025743803294, 0.07838717132075033];
const MU_EFF: f64 = 2.0286114646100617;
const C_SIGMA: f64 = 0.44620498737831715;
const D_SIGMA: f64 = 1.4462049873783172;
const C_C: f64 = 0.6245545390268264;
const C_1: f64 = 0.1548153998964136;
const C_MU: f64 = 0.057859085071916304;
const CHI_N: f64 = 1.254272742818995;

#[test]
fn the_strategy_constants_are_table_1s_for_two_dimensions() {
    let s = CmaEsConfig::new(0.5).check(2).unwrap().strategy().clone();
    assert_eq!((s.n, s.lambda, s.mu), (2, 6, 3));
    for (w, hand) in s.weights.iter().zip(WEIGHTS) {
        assert!(close(*w, hand), "{w} vs {hand}");
    }
    for (name, got, hand) in [
        ("mu_eff", s.mu_eff, MU_EFF),
        ("c_sigma", s.c_sigma, C_SIGMA),
        ("d_sigma", s.d_sigma, D_SIGMA),
        ("c_c", s.c_c, C_C),
        ("c_1", s.c_1, C_1),
        ("c_mu", s.c_mu, C_MU),
        ("chi_n", s.chi_n, CHI_N),
    ] {
        assert!(close(got, hand), "{name}: {got} vs {hand}");
    }
    // ⌈1/(10 n (c₁ + c_μ))⌉ = ⌈0.235…⌉ = 1: a decomposition every generation.
    assert_eq!(s.eigen_gap, 1);
}

fn v(x: f64, y: f64) -> DVector<f64> {
    DVector::from_vec(vec![x, y])
}

/// The tutorial's generation from mean `m`, step size `sigma`, paths `p_sigma`, `p_c`,
/// covariance `c` (decomposed for C^{−1/2}) at generation `g` (1-based after it): the new
/// (m, σ, p_σ, p_c, C, h_σ), written from its Appendix A equations for this test.
#[allow(clippy::type_complexity)]
fn by_hand(
    m: &DVector<f64>,
    sigma: f64,
    p_sigma: &DVector<f64>,
    p_c: &DVector<f64>,
    c: &DMatrix<f64>,
    g: i32,
    ranked: &[DVector<f64>],
) -> (
    DVector<f64>,
    f64,
    DVector<f64>,
    DVector<f64>,
    DMatrix<f64>,
    bool,
) {
    by_hand_with(m, sigma, p_sigma, p_c, c, g, ranked, C_1, C_MU)
}

/// [`by_hand`] with the rank-one and rank-μ rates given (sep-CMA scales them).
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
fn by_hand_with(
    m: &DVector<f64>,
    sigma: f64,
    p_sigma: &DVector<f64>,
    p_c: &DVector<f64>,
    c: &DMatrix<f64>,
    g: i32,
    ranked: &[DVector<f64>],
    c_1: f64,
    c_mu: f64,
) -> (
    DVector<f64>,
    f64,
    DVector<f64>,
    DVector<f64>,
    DMatrix<f64>,
    bool,
) {
    let ys: Vec<DVector<f64>> = ranked.iter().take(3).map(|t| (t - m) / sigma).collect();
    let y_w: DVector<f64> = ys.iter().zip(WEIGHTS).map(|(y, w)| y * w).sum();
    let m_new = m + &y_w * sigma;
    let eig = c.clone().symmetric_eigen();
    let d_inv = DMatrix::from_diagonal(&eig.eigenvalues.map(|e| 1.0 / e.sqrt()));
    let c_inv_sqrt = &eig.eigenvectors * d_inv * eig.eigenvectors.transpose();
    let ps =
        p_sigma * (1.0 - C_SIGMA) + c_inv_sqrt * &y_w * (C_SIGMA * (2.0 - C_SIGMA) * MU_EFF).sqrt();
    let threshold = (1.4 + 2.0 / 3.0) * CHI_N;
    let h = ps.norm() / (1.0 - (1.0 - C_SIGMA).powi(2 * g)).sqrt() < threshold;
    let hf = if h { 1.0 } else { 0.0 };
    let pc = p_c * (1.0 - C_C) + &y_w * (hf * (C_C * (2.0 - C_C) * MU_EFF).sqrt());
    let delta = (1.0 - hf) * C_C * (2.0 - C_C);
    let rank_mu: DMatrix<f64> = ys
        .iter()
        .zip(WEIGHTS)
        .map(|(y, w)| y * y.transpose() * w)
        .sum();
    let c_new = c * (1.0 + c_1 * delta - c_1 - c_mu) + &pc * pc.transpose() * c_1 + rank_mu * c_mu;
    let sigma_new = sigma * ((C_SIGMA / D_SIGMA) * (ps.norm() / CHI_N - 1.0)).exp();
    (m_new, sigma_new, ps, pc, c_new, h)
}

/// The samples of a generation, listed worst first, and their costs (the sample's index
/// from the end: the last is the best), so the ranking reverses the order given.
fn generation(samples: &[DVector<f64>]) -> (Vec<&DVector<f64>>, Vec<f64>, Vec<DVector<f64>>) {
    let costs: Vec<f64> = (0..samples.len())
        .map(|k| (samples.len() - k) as f64)
        .collect();
    let ranked: Vec<DVector<f64>> = samples.iter().rev().cloned().collect();
    (samples.iter().collect(), costs, ranked)
}

#[test]
fn two_generations_from_the_identity_match_the_tutorial_by_hand() {
    let mut cma = CmaEsConfig::new(0.5).check(2).unwrap();
    let m0 = v(0.1, -0.2);
    let first = [
        v(0.9, 0.4),
        v(-0.6, 0.5),
        v(0.3, -0.9),
        v(0.2, 0.1),
        v(-0.1, -0.5),
        v(0.35, -0.3),
    ];
    let (thetas, costs, ranked) = generation(&first);
    let m1 = cma.generation_update(&m0, &thetas, &costs).unwrap();
    let zero = DVector::zeros(2);
    let eye = DMatrix::identity(2, 2);
    let (hm, hs, hps, hpc, hc, h) = by_hand(&m0, 0.5, &zero, &zero, &eye, 1, &ranked);
    assert!(h, "a small step keeps h_sigma = 1");
    assert!(close(m1[0], hm[0]) && close(m1[1], hm[1]), "{m1} vs {hm}");
    assert!(close(cma.sigma(), hs), "{} vs {hs}", cma.sigma());
    assert!(close_m(cma.c(), &hc), "{} vs {hc}", cma.c());
    assert_eq!(cma.generation(), 1);
    // The second generation reads p_σ, p_c and C^{−1/2} of the first: any of them wrong
    // shows here.
    let second = [
        v(1.0, 1.0),
        v(-0.4, 0.2),
        v(0.5, -0.6),
        v(0.0, -0.1),
        v(0.3, 0.2),
        v(0.25, -0.35),
    ];
    let (thetas, costs, ranked) = generation(&second);
    let m2 = cma.generation_update(&m1, &thetas, &costs).unwrap();
    let (hm2, hs2, _, _, hc2, h2) = by_hand(&hm, hs, &hps, &hpc, &hc, 2, &ranked);
    assert!(h2);
    assert!(
        close(m2[0], hm2[0]) && close(m2[1], hm2[1]),
        "{m2} vs {hm2}"
    );
    assert!(close(cma.sigma(), hs2), "{} vs {hs2}", cma.sigma());
    assert!(close_m(cma.c(), &hc2), "{} vs {hc2}", cma.c());
    assert_eq!(cma.generation(), 2);
}

#[test]
fn the_stall_rules_bias_correction_uses_the_generation_count() {
    // At generation 2 the correction is √(1 − (1 − c_σ)⁴); a second step whose ‖p_σ‖ keeps
    // h_σ = 1 only under that correction (not under √(1 − (1 − c_σ)^(2/g)) or the first
    // generation's) is chosen from the formulas, then the code must agree with them.
    let m0 = v(0.0, 0.0);
    let first = [
        v(0.9, 0.4),
        v(-0.6, 0.5),
        v(0.3, -0.9),
        v(0.2, 0.1),
        v(-0.1, -0.5),
        v(0.05, 0.02),
    ];
    let zero = DVector::zeros(2);
    let eye = DMatrix::identity(2, 2);
    let (_, _, _, _, _, h1) = by_hand(&m0, 0.5, &zero, &zero, &eye, 1, &generation(&first).2);
    assert!(h1);
    let threshold = (1.4 + 2.0 / 3.0) * CHI_N;
    let mut found = false;
    for step in (1..200).map(|k| k as f64 * 0.01) {
        let mut cma = CmaEsConfig::new(0.5).check(2).unwrap();
        let (thetas, costs, ranked) = generation(&first);
        let m1 = cma.generation_update(&m0, &thetas, &costs).unwrap();
        let (hm, hs, hps, hpc, hc, _) = by_hand(&m0, 0.5, &zero, &zero, &eye, 1, &ranked);
        let best = &hm + v(step, 0.0);
        let second = [
            v(-3.0, 1.0),
            v(-2.0, 2.0),
            v(1.0, -3.0),
            best.clone(),
            best.clone(),
            best,
        ];
        let (_, _, ps, _, _, h2) = by_hand(&hm, hs, &hps, &hpc, &hc, 2, &generation(&second).2);
        let first_bias = (1.0 - (1.0 - C_SIGMA).powi(2)).sqrt();
        if h2 && ps.norm() / first_bias >= threshold {
            let (thetas, costs, ranked) = generation(&second);
            cma.generation_update(&m1, &thetas, &costs).unwrap();
            let (_, _, _, _, hc2, _) = by_hand(&hm, hs, &hps, &hpc, &hc, 2, &ranked);
            assert!(close_m(cma.c(), &hc2), "step {step}: {} vs {hc2}", cma.c());
            found = true;
            break;
        }
    }
    assert!(found, "no step separates the two corrections");
}

#[test]
fn a_generation_of_the_wrong_size_is_refused() {
    let mut cma = CmaEsConfig::new(0.5).check(2).unwrap();
    let m = v(0.0, 0.0);
    let six: Vec<DVector<f64>> = (0..6).map(|k| v(k as f64, 0.0)).collect();
    let refs: Vec<&DVector<f64>> = six.iter().collect();
    assert!(cma.generation_update(&m, &refs[..5], &[1.0; 5]).is_err());
    assert!(cma.generation_update(&m, &refs, &[1.0; 5]).is_err());
    assert!(cma.generation_update(&m, &refs[..5], &[1.0; 6]).is_err());
    assert_eq!(cma.generation(), 0, "nothing changed");
    assert!(cma.generation_update(&m, &refs, &[1.0; 6]).is_ok());
}

#[test]
fn the_stall_rule_decides_on_both_sides_of_its_threshold() {
    // After one generation from p_σ = 0 and C = I, ‖p_σ‖/√(1 − (1 − c_σ)²) = 1.42427 ‖y_w‖
    // against (1.4 + 2/(n + 1)) χ_n = 2.59216: h_σ = 1 up to ‖y_w‖ = 1.81996. All three
    // best samples at one point make y_w that point over σ.
    let m = v(0.0, 0.0);
    for (norm, expect) in [(1.7, true), (1.9, false), (2.5, false)] {
        let mut cma = CmaEsConfig::new(0.5).check(2).unwrap();
        let best = v(0.5 * norm, 0.0);
        let samples = [
            v(-3.0, 1.0),
            v(-2.0, 2.0),
            v(1.0, -3.0),
            best.clone(),
            best.clone(),
            best.clone(),
        ];
        let (thetas, costs, ranked) = generation(&samples);
        cma.generation_update(&m, &thetas, &costs).unwrap();
        let zero = DVector::zeros(2);
        let (_, _, _, _, hc, h) =
            by_hand(&m, 0.5, &zero, &zero, &DMatrix::identity(2, 2), 1, &ranked);
        assert_eq!(h, expect, "‖y_w‖ = {norm}");
        // With h_σ = 0, p_c stays 0 and C loses c₁ δ(h_σ)'s share instead.
        assert!(close_m(cma.c(), &hc), "‖y_w‖ = {norm}: {} vs {hc}", cma.c());
    }
}

#[test]
fn the_sampling_factor_squares_to_sigma_squared_c_after_every_generation() {
    let mut cma = CmaEsConfig::new(0.3).check(2).unwrap();
    let mut m = v(0.4, -0.1);
    let mut stream = 0.37_f64;
    for g in 0..12 {
        let a = cma.sampling_factor_matrix();
        let samples: Vec<DVector<f64>> = (0..6)
            .map(|_| {
                let mut z = || {
                    stream = (stream * 9301.0 + 0.49297).fract();
                    2.0 * stream - 1.0
                };
                let zk = v(z(), z());
                &m + &a * zk
            })
            .collect();
        let refs: Vec<&DVector<f64>> = samples.iter().collect();
        let costs: Vec<f64> = samples
            .iter()
            .map(|x| (x[0] - 1.0).powi(2) + 10.0 * (x[1] + 0.5).powi(2))
            .collect();
        m = cma.generation_update(&m, &refs, &costs).unwrap();
        let a = cma.sampling_factor_matrix();
        let s2c = cma.c() * cma.sigma().powi(2);
        let aat = &a * a.transpose();
        assert!(
            aat.iter()
                .zip(s2c.iter())
                .all(|(x, y)| (x - y).abs() <= 1e-12 * s2c.norm()),
            "generation {g}: A Aᵀ = {aat} but σ²C = {s2c}"
        );
    }
}

/// Two generations of sep-CMA (a diagonal C, c₁ and c_μ scaled by (n + 2)/3 = 4/3): the
/// diagonal of the full update with those rates, and C^{−1/2} = diag(1/√c_ii).
#[test]
fn sep_cma_keeps_the_diagonal_of_the_update_with_scaled_rates() {
    let config = CmaEsConfig {
        diagonal: true,
        ..CmaEsConfig::new(0.5)
    };
    let mut cma = config.check(2).unwrap();
    let (c_1, c_mu) = (C_1 * 4.0 / 3.0, C_MU * 4.0 / 3.0);
    assert!(close(cma.strategy().c_1, c_1) && close(cma.strategy().c_mu, c_mu));
    let diagonal = |c: &DMatrix<f64>| DMatrix::from_diagonal(&c.diagonal());
    let m0 = v(0.1, -0.2);
    let first = [
        v(0.9, 0.4),
        v(-0.6, 0.5),
        v(0.3, -0.9),
        v(0.2, 0.1),
        v(-0.1, -0.5),
        v(0.35, -0.3),
    ];
    let (thetas, costs, ranked) = generation(&first);
    let m1 = cma.generation_update(&m0, &thetas, &costs).unwrap();
    let zero = DVector::zeros(2);
    let eye = DMatrix::identity(2, 2);
    let (hm, hs, hps, hpc, hc, _) =
        by_hand_with(&m0, 0.5, &zero, &zero, &eye, 1, &ranked, c_1, c_mu);
    let hc = diagonal(&hc);
    assert!(close(m1[0], hm[0]) && close(m1[1], hm[1]));
    assert!(close(cma.sigma(), hs));
    assert!(close_m(cma.c(), &hc), "{} vs {hc}", cma.c());
    let second = [
        v(1.0, 1.0),
        v(-0.4, 0.2),
        v(0.5, -0.6),
        v(0.0, -0.1),
        v(0.3, 0.2),
        v(0.25, -0.35),
    ];
    let (thetas, costs, ranked) = generation(&second);
    cma.generation_update(&m1, &thetas, &costs).unwrap();
    let (_, hs2, _, _, hc2, _) = by_hand_with(&hm, hs, &hps, &hpc, &hc, 2, &ranked, c_1, c_mu);
    assert!(close(cma.sigma(), hs2), "{} vs {hs2}", cma.sigma());
    assert!(close_m(cma.c(), &diagonal(&hc2)), "{} vs {hc2}", cma.c());
    // A = σ diag(√c_ii).
    let a = cma.sampling_factor_matrix();
    for i in 0..2 {
        assert!(close(a[(i, i)], cma.sigma() * cma.c()[(i, i)].sqrt()));
    }
    assert_eq!(a[(0, 1)], 0.0);
}

#[test]
fn with_a_gap_of_three_the_factor_is_renewed_every_third_generation() {
    let config = CmaEsConfig {
        eigen_gap: Some(3),
        ..CmaEsConfig::new(0.5)
    };
    let mut cma = config.check(2).unwrap();
    let mut m = v(0.0, 0.0);
    for g in 1..=6 {
        let samples: Vec<DVector<f64>> = (0..6)
            .map(|k| v(0.1 * k as f64 - 0.2, 0.05 * (k * k) as f64 - 0.3))
            .map(|d| &m + d)
            .collect();
        let refs: Vec<&DVector<f64>> = samples.iter().collect();
        let costs: Vec<f64> = samples
            .iter()
            .map(|x| x[0] * x[0] + 5.0 * x[1] * x[1])
            .collect();
        m = cma.generation_update(&m, &refs, &costs).unwrap();
        let a = cma.sampling_factor_matrix();
        let aat = &a * a.transpose();
        let s2c = cma.c() * cma.sigma().powi(2);
        let renewed = aat
            .iter()
            .zip(s2c.iter())
            .all(|(x, y)| (x - y).abs() <= 1e-12 * s2c.norm());
        assert_eq!(renewed, g % 3 == 0, "generation {g}");
        if g < 3 {
            // Still the initial decomposition: A = σ I.
            assert!(
                close_m(&a, &(DMatrix::identity(2, 2) * cma.sigma())),
                "generation {g}: {a}"
            );
        }
    }
}

#[test]
fn a_step_size_that_overflows_is_an_error() {
    let mut cma = CmaEsConfig::new(0.5).check(2).unwrap();
    let m = v(0.0, 0.0);
    // ‖y_w‖ ≈ 2·10⁴ makes exp((c_σ/d_σ)(‖p_σ‖/χ_n − 1)) overflow while C stays finite.
    let far: Vec<DVector<f64>> = (0..6).map(|k| v(1e4, k as f64 * 1e3)).collect();
    let refs: Vec<&DVector<f64>> = far.iter().collect();
    let e = cma.generation_update(&m, &refs, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    assert!(e.is_err(), "{e:?}");
}

mod as_updater {
    //! The [`Updater`] side: the batch, which trials form a generation, what the learner
    //! reads back (σ²C and the factor) and the state's save and restore.
    use super::*;
    use direx_core::{
        Exploration, History, Outcome, Params, Plan, Policy, ProposalId, Trial, UpdateContext,
        Updater,
    };

    struct Free;
    impl Policy for Free {
        fn n_params(&self) -> usize {
            2
        }
        fn plan(&self, _: &Params) -> direx_core::Result<Plan> {
            unreachable!("CMA-ES never plans")
        }
    }

    fn trial(iteration: usize, index: u64, theta: Params, total: f64, kind: Exploration) -> Trial {
        Trial {
            id: ProposalId { series: 0, index },
            iteration,
            base: theta.clone(),
            theta,
            exploration: kind,
            total,
            outcome: Outcome::new(vec![total], 0.0),
        }
    }

    fn update(cma: &mut CmaEs, theta: &Params, history: &History, iteration: usize) -> Params {
        cma.update(&UpdateContext {
            theta,
            history,
            policy: &Free,
            n_best: 3,
            iteration,
        })
        .unwrap()
    }

    use direx_updaters::CmaEs;

    #[test]
    fn a_generation_is_the_last_iterations_lambda_random_trials() {
        let mut cma = CmaEsConfig::new(0.5).check(2).unwrap();
        assert_eq!(cma.batch(), 6);
        let mut twin = cma.clone();
        let m = v(0.1, -0.2);
        let samples = [
            v(0.9, 0.4),
            v(-0.6, 0.5),
            v(0.3, -0.9),
            v(0.2, 0.1),
            v(-0.1, -0.5),
            v(0.35, -0.3),
        ];
        let mut history = History::new();
        // Earlier iterations' trials, better than all: not part of this generation.
        for k in 0..3 {
            history.push(trial(
                1 + k,
                k as u64,
                v(5.0, 5.0),
                -100.0,
                Exploration::Random,
            ));
        }
        for (k, s) in samples.iter().enumerate() {
            let cost = (6 - k) as f64;
            history.push(trial(4, 3 + k as u64, s.clone(), cost, Exploration::Random));
        }
        let next = update(&mut cma, &m, &history, 4);
        let (thetas, costs, _) = generation(&samples);
        let expected = twin.generation_update(&m, &thetas, &costs).unwrap();
        assert_eq!(next, expected);
        assert_eq!(cma.generation(), 1);
        assert_eq!(cma.sigma(), twin.sigma());
        // What the learner samples the next generation with.
        let s2c = cma.c() * cma.sigma().powi(2);
        assert!(close_m(&cma.covariance().unwrap(), &s2c));
        assert_eq!(
            cma.sampling_factor().unwrap(),
            Some(cma.sampling_factor_matrix())
        );
        assert!(!close(cma.sigma(), 0.5), "sigma moved");
    }

    #[test]
    fn an_iteration_that_is_not_a_generation_follows_the_best_trial() {
        let m = v(0.0, 0.0);
        // Directed trials, or fewer than λ random ones: the best θ so far, no generation.
        for (kind, count) in [(Exploration::Directed, 1), (Exploration::Random, 5)] {
            let mut cma = CmaEsConfig::new(0.5).check(2).unwrap();
            let mut history = History::new();
            history.push(trial(1, 0, v(2.0, 0.0), 3.0, Exploration::Directed));
            for k in 0..count {
                history.push(trial(2, 1 + k, v(k as f64, 1.0), 10.0 + k as f64, kind));
            }
            assert_eq!(update(&mut cma, &m, &history, 2), v(2.0, 0.0));
            assert_eq!(cma.generation(), 0);
            assert_eq!(cma.sigma(), 0.5);
        }
    }

    #[test]
    fn the_state_restores_and_a_state_of_another_size_is_refused() {
        let mut cma = CmaEsConfig::new(0.5).check(2).unwrap();
        let samples: Vec<DVector<f64>> = (0..6).map(|k| v(k as f64 * 0.1, 0.2)).collect();
        let refs: Vec<&DVector<f64>> = samples.iter().collect();
        cma.generation_update(&v(0.0, 0.0), &refs, &[6.0, 5.0, 4.0, 3.0, 2.0, 1.0])
            .unwrap();
        let saved = cma.save_state();
        let mut other = CmaEsConfig::new(0.5).check(2).unwrap();
        other.restore_state(&saved).unwrap();
        assert_eq!(other.sigma(), cma.sigma());
        assert_eq!(other.c(), cma.c());
        other.restore_state(&serde_json::Value::Null).unwrap();
        assert_eq!((other.sigma(), other.generation()), (0.5, 0));
        let three = CmaEsConfig::new(0.5).check(3).unwrap().save_state();
        assert!(other.restore_state(&three).is_err());
        // Each size on its own: p_σ, C's rows, C's columns.
        for field in ["p_sigma", "c_rows", "c_cols"] {
            let mut bad = saved.clone();
            match field {
                "p_sigma" => bad["p_sigma"] = three["p_sigma"].clone(),
                "c_rows" => bad["c"] = serde_json::json!([[1.0, 0.0, 0.0, 1.0, 0.0, 0.0], 3, 2]),
                _ => bad["c"] = serde_json::json!([[1.0, 0.0, 0.0, 1.0, 0.0, 0.0], 2, 3]),
            }
            assert!(other.restore_state(&bad).is_err(), "{field}");
        }
    }
}
