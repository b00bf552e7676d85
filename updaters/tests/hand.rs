//! The updaters against small examples worked out by hand from their formulas (the paper's
//! Algorithm 1 for PI², the crate docs for the others), so a wrong weight, a dropped term or
//! a wrong selection of trials shows as a wrong number, not only as a broken invariance.

use direx_core::*;
use direx_updaters::*;
use nalgebra::{DMatrix, DVector};

/// One block of two kernels with activations given at three phases:
/// g(0.9) = (1, 0), g(0.5) = (2, 1), g(0.2) = (0, 1), repeated for `blocks` DOFs.
struct Table {
    blocks: usize,
}

const PHASES: [f64; 3] = [0.9, 0.5, 0.2];

impl LinearBasis for Table {
    fn blocks(&self) -> usize {
        self.blocks
    }
    fn per_block(&self) -> usize {
        2
    }
    fn activations_into(&self, x: f64, out: &mut [f64]) {
        let g = match x {
            0.9 => [1.0, 0.0],
            0.5 => [2.0, 1.0],
            0.2 => [0.0, 1.0],
            _ => panic!("phase {x} is not in the table"),
        };
        out.copy_from_slice(&g);
    }
}

impl Policy for Table {
    fn n_params(&self) -> usize {
        2 * self.blocks
    }
    fn plan(&self, _theta: &Params) -> Result<Plan> {
        unreachable!("the updaters never plan")
    }
    fn basis(&self) -> Option<&dyn LinearBasis> {
        Some(self)
    }
}

/// A trial with per-step costs at [`PHASES`], its terminal cost and θ.
fn trial(index: u64, theta: &[f64], costs: [f64; 3], terminal: f64) -> Trial {
    let outcome = Outcome::new(costs.to_vec(), terminal).with_phase(PHASES.to_vec());
    Trial {
        id: ProposalId { series: 0, index },
        iteration: index as usize + 1,
        theta: DVector::from_row_slice(theta),
        base: DVector::zeros(theta.len()),
        exploration: Exploration::Random,
        total: outcome.total(),
        outcome,
    }
}

fn history(trials: Vec<Trial>) -> History {
    let mut h = History::new();
    for t in trials {
        h.push(t);
    }
    h
}

fn update(
    updater: &mut dyn Updater,
    blocks: usize,
    theta: &[f64],
    h: &History,
    n_best: usize,
) -> Params {
    let policy = Table { blocks };
    let theta = DVector::from_row_slice(theta);
    updater
        .update(&UpdateContext {
            theta: &theta,
            history: h,
            policy: &policy,
            n_best,
            iteration: h.len(),
        })
        .unwrap()
}

fn assert_close(found: &Params, expected: &[f64], tol: f64) {
    assert_eq!(found.len(), expected.len());
    for (i, (f, e)) in found.iter().zip(expected).enumerate() {
        assert!((f - e).abs() <= tol, "entry {i}: {f} vs {e} (all: {found})");
    }
}

/// Algorithm 1's δθ for one block of the [`Table`] basis, two trials with exploration
/// ε₁ = (a₁, b₁), ε₂ = (a₂, b₂), and trial 1's weight p₁(n) at the three steps (p₂ = 1 − p₁).
///
/// By hand: ε̄(n) = p₁ ε₁ + p₂ ε₂;
/// n = 1, g = (1, 0): M ε̄ = (ε̄₁, 0);
/// n = 2, g = (2, 1): M ε̄ = m (2, 1) with m = (2 ε̄₁ + ε̄₂)/5;
/// n = 3, g = (0, 1): M ε̄ = (0, ε̄₂);
/// time weights N + 1 − n = 3, 2, 1, so
/// δθ₁ = (3·1·ε̄₁(1) + 2·2·2m) / (3·1 + 2·2),
/// δθ₂ = (2·1·m + 1·1·ε̄₂(3)) / (2·1 + 1·1).
fn hand_pi2(e1: [f64; 2], e2: [f64; 2], p1: [f64; 3]) -> [f64; 2] {
    let mean = |n: usize| {
        let (w1, w2) = (p1[n], 1.0 - p1[n]);
        [w1 * e1[0] + w2 * e2[0], w1 * e1[1] + w2 * e2[1]]
    };
    let first = mean(0);
    let second = mean(1);
    let m = (2.0 * second[0] + second[1]) / 5.0;
    let third = mean(2);
    [(3.0 * first[0] + 8.0 * m) / 7.0, (2.0 * m + third[1]) / 3.0]
}

/// Trial 1: costs (1, 2, 3) + terminal 4, so S₁ = (10, 9, 7); trial 2: costs (2, 2, 2) +
/// terminal 1, so S₂ = (7, 5, 3). Trial 2 is the better one (total 7 against 10).
fn two_trials(blocks: usize) -> (Vec<f64>, [Vec<f64>; 2], History) {
    let theta: Vec<f64> = (0..2 * blocks).map(|i| 0.5 - 0.25 * i as f64).collect();
    // Block b explores by ε₁ = (1 + b, −b), ε₂ = (−b, 2 − b/2).
    let mut e = [Vec::new(), Vec::new()];
    for b in 0..blocks {
        let b = b as f64;
        e[0].extend([1.0 + b, -b]);
        e[1].extend([-b, 2.0 - b / 2.0]);
    }
    let at = |eps: &[f64]| -> Vec<f64> { theta.iter().zip(eps).map(|(t, e)| t + e).collect() };
    let h = history(vec![
        trial(0, &at(&e[0]), [1.0, 2.0, 3.0], 4.0),
        trial(1, &at(&e[1]), [2.0, 2.0, 2.0], 1.0),
    ]);
    (theta, e, h)
}

fn expected_pi2(theta: &[f64], e: &[Vec<f64>; 2], p1: [f64; 3]) -> Vec<f64> {
    let mut out = theta.to_vec();
    for b in 0..theta.len() / 2 {
        let d = hand_pi2(
            [e[0][2 * b], e[0][2 * b + 1]],
            [e[1][2 * b], e[1][2 * b + 1]],
            p1,
        );
        out[2 * b] += d[0];
        out[2 * b + 1] += d[1];
    }
    out
}

#[test]
fn pi2_with_fixed_lambda_matches_algorithm_1_by_hand_including_the_terminal_cost() {
    // λ = 2: p₁(n) = 1/(1 + exp((S₁ − S₂)/λ)) with S₁ − S₂ = (3, 4, 4).
    let p1 = [
        1.0 / (1.0 + 1.5f64.exp()),
        1.0 / (1.0 + 2.0f64.exp()),
        1.0 / (1.0 + 2.0f64.exp()),
    ];
    // One block takes the mean-first evaluation order and four blocks the projection-first
    // one: both must give Algorithm 1's numbers.
    for blocks in [1, 4] {
        let (theta, e, h) = two_trials(blocks);
        let mut pi2 = Pi2Config {
            temperature: Temperature::Fixed(2.0),
        }
        .check()
        .unwrap();
        let found = update(&mut pi2, blocks, &theta, &h, 2);
        assert_close(&found, &expected_pi2(&theta, &e, p1), 1e-12);
    }
}

#[test]
fn pi2_with_the_spread_temperature_weights_the_worse_trial_by_exp_minus_h() {
    // Two trials: the worse one gets exp(−h)/(1 + exp(−h)) at every step where they differ.
    let h_value = 1.5f64;
    let worse = (-h_value).exp() / (1.0 + (-h_value).exp());
    for blocks in [1, 4] {
        let (theta, e, h) = two_trials(blocks);
        let mut pi2 = Pi2Config {
            temperature: Temperature::Spread(h_value),
        }
        .check()
        .unwrap();
        let found = update(&mut pi2, blocks, &theta, &h, 2);
        assert_close(&found, &expected_pi2(&theta, &e, [worse; 3]), 1e-12);
    }
}

#[test]
fn pi2_uses_only_the_n_best_trials() {
    let (theta, e, h) = two_trials(1);
    let mut trials = h.trials().to_vec();
    // A third trial, worse than both, far away in θ: with N_b = 2 it must not count.
    trials.push(trial(2, &[50.0, -50.0], [3.0, 3.0, 3.0], 3.0));
    let h3 = history(trials);
    let fixed = Temperature::Fixed(2.0);
    let mut pi2 = Pi2Config { temperature: fixed }.check().unwrap();
    let p1 = [
        1.0 / (1.0 + 1.5f64.exp()),
        1.0 / (1.0 + 2.0f64.exp()),
        1.0 / (1.0 + 2.0f64.exp()),
    ];
    assert_close(
        &update(&mut pi2, 1, &theta, &h3, 2),
        &expected_pi2(&theta, &e, p1),
        1e-12,
    );
    // With N_b = 3 it does (its weight is small but not zero at λ = 2).
    let all = update(&mut pi2, 1, &theta, &h3, 3);
    assert!(
        (all[0] - expected_pi2(&theta, &e, p1)[0]).abs() > 1e-6,
        "{all}"
    );
}

#[test]
fn pi2_batch_reweights_the_fresh_rollouts_with_the_best_earlier_ones() {
    let (theta, e, h) = two_trials(1);
    // Earlier: a poor trial (total 30) and a good one (total 8); fresh: the two trials of
    // the hand example. K = 2, n_reuse = 1 → the fresh two and the good earlier one.
    let good = trial(10, &[0.0, 1.0], [3.0, 3.0, 1.0], 1.0);
    let poor = trial(11, &[9.0, 9.0], [10.0, 10.0, 10.0], 0.0);
    let mut trials = vec![poor, good.clone()];
    trials.extend(h.trials().iter().cloned());
    let with_history = history(trials);
    let mut batch = Pi2BatchConfig {
        rollouts: 2,
        n_reuse: 1,
        temperature: Temperature::Fixed(2.0),
    }
    .check()
    .unwrap();
    assert_eq!(batch.batch(), 2);
    let found = update(&mut batch, 1, &theta, &with_history, 1);
    // The same three trials as plain PI² over its whole history (checked by hand above).
    let mut used = vec![good];
    used.extend(h.trials().iter().cloned());
    let mut pi2 = Pi2Config {
        temperature: Temperature::Fixed(2.0),
    }
    .check()
    .unwrap();
    let expected = update(&mut pi2, 1, &theta, &history(used), 3);
    assert_close(&found, expected.as_slice(), 1e-12);
    // Reusing none: the two fresh rollouts alone, i.e. the hand example.
    let mut fresh_only = Pi2BatchConfig {
        rollouts: 2,
        n_reuse: 0,
        temperature: Temperature::Fixed(2.0),
    }
    .check()
    .unwrap();
    let p1 = [
        1.0 / (1.0 + 1.5f64.exp()),
        1.0 / (1.0 + 2.0f64.exp()),
        1.0 / (1.0 + 2.0f64.exp()),
    ];
    assert_close(
        &update(&mut fresh_only, 1, &theta, &with_history, 1),
        &expected_pi2(&theta, &e, p1),
        1e-12,
    );
}

/// Three trials with totals 1, 3, 2 and θ_i = (1, −1): ε = (2, 0), (0, 4), (−2, 2).
fn three_totals() -> (Vec<f64>, History) {
    let theta = vec![1.0, -1.0];
    let h = history(vec![
        trial(0, &[3.0, -1.0], [0.5, 0.25, 0.25], 0.0),
        trial(1, &[1.0, 3.0], [1.0, 1.0, 0.5], 0.5),
        trial(2, &[-1.0, 1.0], [1.0, 0.5, 0.5], 0.0),
    ]);
    (theta, h)
}

#[test]
fn pi_bb_and_rwr_move_by_the_eliteness_weighted_mean_of_the_exploration() {
    let (theta, h) = three_totals();
    // h = 1 over totals (1, 3, 2): raw weights 1, e⁻¹, e^(−1/2).
    let raw = [1.0, (-1.0f64).exp(), (-0.5f64).exp()];
    let z: f64 = raw.iter().sum();
    let eps = [[2.0, 0.0], [0.0, 4.0], [-2.0, 2.0]];
    let mean = |i: usize| (0..3).map(|k| raw[k] / z * eps[k][i]).sum::<f64>();
    let expected = [theta[0] + mean(0), theta[1] + mean(1)];
    let mut pibb = PiBbConfig {
        rollouts: 3,
        h: 1.0,
        covariance: CovarianceUpdate::Keep,
    }
    .check()
    .unwrap();
    assert_close(&update(&mut pibb, 1, &theta, &h, 3), &expected, 1e-12);
    assert_eq!(pibb.covariance(), None);
    let mut rwr = RwrConfig { h: 1.0 }.check().unwrap();
    assert_close(&update(&mut rwr, 1, &theta, &h, 3), &expected, 1e-12);

    // PI-BB takes the last K rollouts, RWR the N_b best: with two, trial 0 drops out of
    // PI-BB's batch and trial 1 (the worst) out of RWR's.
    let mut pibb2 = PiBbConfig {
        rollouts: 2,
        h: 1.0,
        covariance: CovarianceUpdate::Keep,
    }
    .check()
    .unwrap();
    // PI-BB over totals (3, 2): the spread is 1, weights 1/(1 + e) for trial 1, e/(1 + e)…
    let w1 = (-1.0f64).exp() / (1.0 + (-1.0f64).exp());
    let pibb_expected = [
        theta[0] + w1 * eps[1][0] + (1.0 - w1) * eps[2][0],
        theta[1] + w1 * eps[1][1] + (1.0 - w1) * eps[2][1],
    ];
    assert_close(&update(&mut pibb2, 1, &theta, &h, 3), &pibb_expected, 1e-12);
    // RWR over totals (1, 2): trial 2 gets e⁻¹/(1 + e⁻¹).
    let rwr_expected = [
        theta[0] + (1.0 - w1) * eps[0][0] + w1 * eps[2][0],
        theta[1] + (1.0 - w1) * eps[0][1] + w1 * eps[2][1],
    ];
    assert_close(&update(&mut rwr, 1, &theta, &h, 2), &rwr_expected, 1e-12);
}

#[test]
fn pi_bb_covariance_decays_geometrically_and_adapts_to_the_weighted_exploration() {
    let (theta, h) = three_totals();
    let mut decay = PiBbConfig {
        rollouts: 3,
        h: 1.0,
        covariance: CovarianceUpdate::Decay {
            sigma0: 3.0,
            gamma: 0.5,
        },
    }
    .check()
    .unwrap();
    assert_eq!(decay.batch(), 3);
    // Σ₁ = (σ₀ γ)² I = 2.25, Σ₂ = (σ₀ γ²)² I = 0.5625.
    update(&mut decay, 1, &theta, &h, 3);
    assert_eq!(decay.covariance(), Some(DMatrix::identity(2, 2) * 2.25));
    update(&mut decay, 1, &theta, &h, 3);
    assert_eq!(decay.covariance(), Some(DMatrix::identity(2, 2) * 0.5625));

    let blend = 0.25;
    let mut adapt = PiBbConfig {
        rollouts: 3,
        h: 1.0,
        covariance: CovarianceUpdate::Adapt {
            sigma0: 2.0,
            blend,
            floor: 0.5,
        },
    }
    .check()
    .unwrap();
    update(&mut adapt, 1, &theta, &h, 3);
    // Σ = (1 − β) σ₀² I + β Σ_k w_k ε_k ε_kᵀ, then the diagonal lifted to the floor.
    let raw = [1.0, (-1.0f64).exp(), (-0.5f64).exp()];
    let z: f64 = raw.iter().sum();
    let eps = [[2.0, 0.0], [0.0, 4.0], [-2.0, 2.0]];
    let est = |i: usize, j: usize| {
        (0..3)
            .map(|k| raw[k] / z * eps[k][i] * eps[k][j])
            .sum::<f64>()
    };
    let expected = [
        [(1.0 - blend) * 4.0 + blend * est(0, 0), blend * est(0, 1)],
        [blend * est(1, 0), (1.0 - blend) * 4.0 + blend * est(1, 1)],
    ];
    let s = adapt.covariance().unwrap();
    for i in 0..2 {
        for j in 0..2 {
            assert!((s[(i, j)] - expected[i][j]).abs() < 1e-12, "{s}");
        }
    }
    // A floor above the diagonal lifts it and leaves the off-diagonal alone.
    let mut floored = PiBbConfig {
        rollouts: 3,
        h: 1.0,
        covariance: CovarianceUpdate::Adapt {
            sigma0: 0.1,
            blend: 1.0,
            floor: 100.0,
        },
    }
    .check()
    .unwrap();
    update(&mut floored, 1, &theta, &h, 3);
    let f = floored.covariance().unwrap();
    assert_eq!((f[(0, 0)], f[(1, 1)]), (100.0, 100.0));
    assert!((f[(0, 1)] - est(0, 1)).abs() < 1e-12, "{f}");
}

#[test]
fn power_episodic_weights_by_the_normalised_returns() {
    let (theta, h) = three_totals();
    let eps = [[2.0, 0.0], [0.0, 4.0], [-2.0, 2.0]];
    // Range returns over totals (1, 3, 2): q = (max − C)/(max − min) = (1, 0, 1/2), and the
    // step is Σ q ε / Σ q.
    let q = [1.0, 0.0, 0.5];
    let step = |i: usize| (0..3).map(|k| q[k] * eps[k][i]).sum::<f64>() / 1.5;
    let mut range = PowerConfig {
        returns: Returns::Range,
        form: PowerForm::Episodic,
    }
    .check()
    .unwrap();
    assert_close(
        &update(&mut range, 1, &theta, &h, 3),
        &[theta[0] + step(0), theta[1] + step(1)],
        1e-12,
    );
    // Exponential returns with h = 1: the eliteness weights.
    let raw = [1.0, (-1.0f64).exp(), (-0.5f64).exp()];
    let z: f64 = raw.iter().sum();
    let mean = |i: usize| (0..3).map(|k| raw[k] / z * eps[k][i]).sum::<f64>();
    let mut exp = PowerConfig {
        returns: Returns::Exponential(1.0),
        form: PowerForm::Episodic,
    }
    .check()
    .unwrap();
    assert_close(
        &update(&mut exp, 1, &theta, &h, 3),
        &[theta[0] + mean(0), theta[1] + mean(1)],
        1e-12,
    );
    // N_b = 2 leaves out the worst (total 3): q over (1, 2) = (1, 0), the best alone.
    assert_close(
        &update(&mut range, 1, &theta, &h, 2),
        &[theta[0] + eps[0][0], theta[1] + eps[0][1]],
        1e-12,
    );
}

#[test]
fn power_per_step_solves_the_weighted_normal_equations_by_hand() {
    // S₁ = (7, 7, 2) and S₂ = (8, 4, 3): trial 1 is better at steps 1 and 3, trial 2 at
    // step 2, so with range returns q = (1, 0), (0, 1), (1, 0).
    // W_n = g gᵀ/(gᵀ g): W₁ = [[1, 0], [0, 0]], W₂ = [[4, 2], [2, 1]]/5, W₃ = [[0, 0], [0, 1]].
    // A = Σ_n W_n = [[1.8, 0.4], [0.4, 1.2]], b = W₁ ε₁ + W₂ ε₂ + W₃ ε₁ with ε₁ = (1, 0),
    // ε₂ = (0, 1): b = (1.4, 0.2); A⁻¹ b = (0.8, −0.1).
    let theta = [0.25, 0.5];
    let h = history(vec![
        trial(0, &[1.25, 0.5], [0.0, 5.0, 1.0], 1.0),
        trial(1, &[0.25, 1.5], [4.0, 1.0, 2.0], 1.0),
    ]);
    let mut power = PowerConfig {
        returns: Returns::Range,
        form: PowerForm::PerStep,
    }
    .check()
    .unwrap();
    assert_close(
        &update(&mut power, 1, &theta, &h, 2),
        &[0.25 + 0.8, 0.5 - 0.1],
        1e-12,
    );
    // Two blocks: the second explores by ε₁ = (0, 2), ε₂ = (1, 1); b = W₁ε₁ + W₂ε₂ + W₃ε₁ =
    // (0, 0) + (1.2, 0.6) + (0, 2) = (1.2, 2.6); A⁻¹ b = (1.2·1.2 − 0.4·2.6, −0.4·1.2 +
    // 1.8·2.6)/2 = (0.2, 2.1).
    let h2 = history(vec![
        trial(0, &[1.25, 0.5, 0.0, 2.0], [0.0, 5.0, 1.0], 1.0),
        trial(1, &[0.25, 1.5, 1.0, 1.0], [4.0, 1.0, 2.0], 1.0),
    ]);
    assert_close(
        &update(&mut power, 2, &[0.25, 0.5, 0.0, 0.0], &h2, 2),
        &[1.05, 0.4, 0.2, 2.1],
        1e-12,
    );
}

/// A policy without a linear basis (e.g. a black box).
struct Opaque;

impl Policy for Opaque {
    fn n_params(&self) -> usize {
        2
    }
    fn plan(&self, _theta: &Params) -> Result<Plan> {
        unreachable!("the updaters never plan")
    }
}

#[test]
fn updates_that_cannot_be_computed_are_typed_errors() {
    let (theta, _, h) = two_trials(1);
    let theta = DVector::from_vec(theta);
    let ctx = |h: &History, policy: &dyn Policy| {
        let mut pi2 = Pi2Config::default().check().unwrap();
        pi2.update(&UpdateContext {
            theta: &theta,
            history: h,
            policy,
            n_best: 2,
            iteration: 2,
        })
    };
    let err = |r: Result<Params>| r.unwrap_err().to_string();
    // PI² and per-step PoWER need the basis; every updater needs a trial.
    assert!(err(ctx(&h, &Opaque)).contains("PI²"));
    assert!(err(ctx(&History::new(), &Table { blocks: 1 })).contains("trial"));
    let mut per_step = PowerConfig {
        returns: Returns::Range,
        form: PowerForm::PerStep,
    }
    .check()
    .unwrap();
    let opaque_ctx = UpdateContext {
        theta: &theta,
        history: &h,
        policy: &Opaque,
        n_best: 2,
        iteration: 2,
    };
    assert!(
        per_step
            .update(&opaque_ctx)
            .unwrap_err()
            .to_string()
            .contains("per-step PoWER")
    );
    // The episodic updaters need no basis.
    for mut u in [
        Box::new(RwrConfig::default().check().unwrap()) as Box<dyn Updater>,
        Box::new(PowerConfig::default().check().unwrap()),
        Box::new(PiBbConfig::default().check().unwrap()),
    ] {
        assert!(u.update(&opaque_ctx).is_ok());
        let empty = History::new();
        let none = UpdateContext {
            history: &empty,
            ..opaque_ctx
        };
        assert!(u.update(&none).is_err());
    }
    // A trial without phase stamps for its costs cannot be aligned.
    let mut no_phase = h.trials()[1].clone();
    no_phase.outcome.phase.clear();
    let broken = history(vec![h.trials()[0].clone(), no_phase]);
    assert!(err(ctx(&broken, &Table { blocks: 1 })).contains("phase"));
    let mut per_step_broken = per_step;
    let c = UpdateContext {
        history: &broken,
        policy: &Table { blocks: 1 },
        ..opaque_ctx
    };
    assert!(
        per_step_broken
            .update(&c)
            .unwrap_err()
            .to_string()
            .contains("phase")
    );
}

#[test]
fn range_returns_of_equal_costs_weigh_every_trial_alike() {
    // Equal totals: Q = 1 for each, so PoWER moves to the plain mean of the exploration.
    let theta = [0.0, 0.0];
    let h = history(vec![
        trial(0, &[1.0, 2.0], [1.0, 1.0, 1.0], 0.0),
        trial(1, &[3.0, -2.0], [1.0, 1.0, 1.0], 0.0),
    ]);
    let mut range = PowerConfig {
        returns: Returns::Range,
        form: PowerForm::Episodic,
    }
    .check()
    .unwrap();
    assert_close(&update(&mut range, 1, &theta, &h, 2), &[2.0, 0.0], 1e-12);
    // And PI² with a fixed λ does not underflow for huge costs: only differences count.
    // S₁ − S₂ = (3, 2, 1) on top of 3e6, λ = 2.
    let far = history(vec![
        trial(0, &[1.0, 2.0], [1e6 + 1.0, 1e6 + 1.0, 1e6 + 1.0], 0.0),
        trial(1, &[3.0, -2.0], [1e6, 1e6, 1e6], 0.0),
    ]);
    let mut pi2 = Pi2Config {
        temperature: Temperature::Fixed(2.0),
    }
    .check()
    .unwrap();
    let t = update(&mut pi2, 1, &theta, &far, 2);
    let p1 = [1.5f64, 1.0, 0.5].map(|d| 1.0 / (1.0 + d.exp()));
    let expect = hand_pi2([1.0, 2.0], [3.0, -2.0], p1);
    assert_close(&t, &expect, 1e-9);
}

#[test]
fn past_the_end_of_a_shorter_trial_its_cost_to_go_is_its_terminal_cost() {
    // The best trial sets the grid (0.9, 0.5, 0.2); the other stopped at phase 0.5 with
    // costs (3, 2) and terminal 4: its cost-to-go at the grid is (9, 6, 4) against the
    // best's (7, 5, 3), so with λ = 2, p₁ = 1/(1 + exp((2, 1, 1)/2)).
    let (theta, e, h) = two_trials(1);
    let best = h.trials()[1].clone();
    let mut short = h.trials()[0].clone();
    short.outcome = Outcome::new(vec![3.0, 2.0], 4.0).with_phase(vec![0.9, 0.5]);
    short.total = short.outcome.total();
    let mut pi2 = Pi2Config {
        temperature: Temperature::Fixed(2.0),
    }
    .check()
    .unwrap();
    let found = update(&mut pi2, 1, &theta, &history(vec![short, best]), 2);
    let p1 = [1.0f64, 0.5, 0.5].map(|d| 1.0 / (1.0 + d.exp()));
    assert_close(&found, &expected_pi2(&theta, &e, p1), 1e-12);
}

/// One block whose kernels have the same activations g at every phase, one parameter each.
struct Constant(&'static [f64]);

impl LinearBasis for Constant {
    fn blocks(&self) -> usize {
        1
    }
    fn per_block(&self) -> usize {
        self.0.len()
    }
    fn activations_into(&self, _x: f64, out: &mut [f64]) {
        out.copy_from_slice(self.0);
    }
}

impl Policy for Constant {
    fn n_params(&self) -> usize {
        self.0.len()
    }
    fn plan(&self, _theta: &Params) -> Result<Plan> {
        unreachable!("the updaters never plan")
    }
    fn basis(&self) -> Option<&dyn LinearBasis> {
        Some(self)
    }
}

#[test]
fn a_kernel_never_active_keeps_its_weight_and_no_kernels_is_no_step() {
    let (theta, e, h) = two_trials(1);
    let theta_v = DVector::from_vec(theta.clone());
    let mut pi2 = Pi2Config {
        temperature: Temperature::Fixed(2.0),
    }
    .check()
    .unwrap();
    let found = pi2
        .update(&UpdateContext {
            theta: &theta_v,
            history: &h,
            // Two kernels of which the second is never active: g = (1, 0) everywhere.
            policy: &Constant(&[1.0, 0.0]),
            n_best: 2,
            iteration: 2,
        })
        .unwrap();
    // Kernel 1: M = [[1, 0], [0, 0]] at every step, so δθ₁ = Σ_n w_n ε̄₁(n)/Σ_n w_n with
    // w = (3, 2, 1); kernel 2 gets no information and stays.
    let p1 = [1.5f64, 2.0, 2.0].map(|d| 1.0 / (1.0 + d.exp()));
    let mean = |n: usize| p1[n] * e[0][0] + (1.0 - p1[n]) * e[1][0];
    let d0 = (3.0 * mean(0) + 2.0 * mean(1) + mean(2)) / 6.0;
    assert_close(&found, &[theta[0] + d0, theta[1]], 1e-12);
    // A policy with no parameters: nothing to update, and no panic.
    let mut empty = h.trials().to_vec();
    for t in &mut empty {
        t.theta = DVector::zeros(0);
    }
    let empty = history(empty);
    let ctx = UpdateContext {
        theta: &DVector::zeros(0),
        history: &empty,
        policy: &Constant(&[]),
        n_best: 2,
        iteration: 2,
    };
    assert_eq!(pi2.update(&ctx).unwrap().len(), 0);
    let mut per_step = PowerConfig {
        returns: Returns::Range,
        form: PowerForm::PerStep,
    }
    .check()
    .unwrap();
    assert_eq!(per_step.update(&ctx).unwrap().len(), 0);
}

#[test]
fn temperatures_weigh_one_steps_costs_as_documented() {
    // Fixed λ = 2 over S = (1, 3, 2): ∝ (1, e⁻¹, e^(−1/2)); spread h = 4: ∝ (1, e⁻⁴, e⁻²).
    let z = 1.0 + (-1.0f64).exp() + (-0.5f64).exp();
    let fixed = Temperature::Fixed(2.0).weights(&[1.0, 3.0, 2.0]);
    assert_close(
        &DVector::from_vec(fixed),
        &[1.0 / z, (-1.0f64).exp() / z, (-0.5f64).exp() / z],
        1e-15,
    );
    let z = 1.0 + (-4.0f64).exp() + (-2.0f64).exp();
    let spread = Temperature::Spread(4.0).weights(&[1.0, 3.0, 2.0]);
    assert_close(
        &DVector::from_vec(spread),
        &[1.0 / z, (-4.0f64).exp() / z, (-2.0f64).exp() / z],
        1e-15,
    );
    assert_eq!(Temperature::default(), Temperature::Spread(10.0));
    assert_eq!(
        RwrConfig { h: 3.0 }.check().unwrap().config(),
        RwrConfig { h: 3.0 }
    );
}

#[test]
fn a_trial_whose_theta_has_another_length_is_a_typed_error_for_every_updater() {
    let (theta, _, h) = two_trials(1);
    let mut trials = h.trials().to_vec();
    trials[0].theta = DVector::zeros(3);
    let bad = history(trials);
    let theta = DVector::from_vec(theta);
    let ctx = UpdateContext {
        theta: &theta,
        history: &bad,
        policy: &Table { blocks: 1 },
        n_best: 2,
        iteration: 2,
    };
    let updaters: Vec<Box<dyn Updater>> = vec![
        Box::new(Pi2Config::default().check().unwrap()),
        Box::new(PiBbConfig::default().check().unwrap()),
        Box::new(RwrConfig::default().check().unwrap()),
        Box::new(PowerConfig::default().check().unwrap()),
        Box::new(
            PowerConfig {
                returns: Returns::Range,
                form: PowerForm::PerStep,
            }
            .check()
            .unwrap(),
        ),
    ];
    for mut u in updaters {
        let e = u.update(&ctx).unwrap_err().to_string();
        assert!(e.contains("expected length 2, found 3"), "{e}");
    }
    // Per-step PoWER also checks the basis against θ_i.
    let mut per_step = PowerConfig {
        returns: Returns::Range,
        form: PowerForm::PerStep,
    }
    .check()
    .unwrap();
    let e = per_step
        .update(&UpdateContext {
            history: &h,
            policy: &Table { blocks: 3 },
            ..ctx
        })
        .unwrap_err()
        .to_string();
    // 3 blocks × 2 kernels (a product that is not also the sum).
    assert!(
        e.contains("the policy basis: expected length 2, found 6"),
        "{e}"
    );
}

#[test]
fn pi_bb_keeps_its_adapted_covariance_positive_definite_and_checks_its_settings() {
    // One rollout exploring along (1, 1): Σ = ε εᵀ = [[1, 1], [1, 1]] with blend 1, whose
    // diagonal already clears the floor 0.5 but which is singular, so the floor is added
    // to the whole diagonal: [[1.5, 1], [1, 1.5]].
    let theta = [0.0, 0.0];
    let h = history(vec![trial(0, &[1.0, 1.0], [1.0, 1.0, 1.0], 0.0)]);
    let mut adapt = PiBbConfig {
        rollouts: 1,
        h: 1.0,
        covariance: CovarianceUpdate::Adapt {
            sigma0: 1.0,
            blend: 1.0,
            floor: 0.5,
        },
    }
    .check()
    .unwrap();
    update(&mut adapt, 1, &theta, &h, 1);
    assert_eq!(
        adapt.covariance(),
        Some(DMatrix::from_row_slice(2, 2, &[1.5, 1.0, 1.0, 1.5]))
    );
    let with = |covariance| {
        PiBbConfig {
            rollouts: 2,
            h: 1.0,
            covariance,
        }
        .check()
    };
    for (name, covariance) in [
        (
            "sigma0",
            CovarianceUpdate::Decay {
                sigma0: 0.0,
                gamma: 0.5,
            },
        ),
        (
            "gamma",
            CovarianceUpdate::Decay {
                sigma0: 1.0,
                gamma: 0.0,
            },
        ),
        (
            "blend",
            CovarianceUpdate::Adapt {
                sigma0: 1.0,
                blend: 0.0,
                floor: 0.1,
            },
        ),
        (
            "blend",
            CovarianceUpdate::Adapt {
                sigma0: 1.0,
                blend: 1.5,
                floor: 0.1,
            },
        ),
        (
            "floor",
            CovarianceUpdate::Adapt {
                sigma0: 1.0,
                blend: 0.5,
                floor: f64::INFINITY,
            },
        ),
    ] {
        assert!(
            matches!(with(covariance), Err(UpdaterError::Invalid(direx_core::Invalid::Setting { name: n, .. })) if n == name),
            "{name}: {covariance:?}"
        );
    }
    // The edges that are allowed: γ = 1 (no decay), blend = 1 (the estimate alone).
    assert!(
        with(CovarianceUpdate::Decay {
            sigma0: 1.0,
            gamma: 1.0
        })
        .is_ok()
    );
    assert!(
        with(CovarianceUpdate::Adapt {
            sigma0: 1.0,
            blend: 1.0,
            floor: 0.1
        })
        .is_ok()
    );
    assert!(matches!(
        PiBbConfig {
            h: 0.0,
            ..Default::default()
        }
        .check(),
        Err(UpdaterError::Invalid(direx_core::Invalid::Setting {
            name: "h",
            ..
        }))
    ));
}
