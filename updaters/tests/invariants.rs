//! Property tests of the updaters' invariants (see the crate docs for which hold where).

use direx_core::*;
use direx_updaters::*;
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

/// A linear-in-parameters stand-in policy: `blocks` DOFs sharing `k` Gaussian kernels,
/// g_j(x) = x Ψ_j(x)/ΣΨ(x) as in eq. (4).
struct Rbf {
    blocks: usize,
    k: usize,
}

impl Policy for Rbf {
    fn n_params(&self) -> usize {
        self.blocks * self.k
    }
    fn plan(&self, _theta: &Params) -> Result<Plan> {
        Ok(Plan {
            time: vec![0.0],
            phase: vec![1.0],
            position: DMatrix::zeros(1, self.blocks),
            velocity: DMatrix::zeros(1, self.blocks),
            acceleration: DMatrix::zeros(1, self.blocks),
        })
    }
    fn basis(&self) -> Option<&dyn LinearBasis> {
        Some(self)
    }
}

impl LinearBasis for Rbf {
    fn blocks(&self) -> usize {
        self.blocks
    }
    fn per_block(&self) -> usize {
        self.k
    }
    fn activations_into(&self, x: f64, out: &mut [f64]) {
        let mut sum = 0.0;
        for (j, o) in out.iter_mut().enumerate() {
            let c = if self.k == 1 {
                0.5
            } else {
                (-3.0 * j as f64 / (self.k - 1) as f64).exp()
            };
            *o = (-20.0 * (x - c).powi(2)).exp() + 1e-12;
            sum += *o;
        }
        for o in out.iter_mut() {
            *o *= x / sum;
        }
    }
}

/// Everything one update sees.
#[derive(Debug, Clone)]
struct Case {
    blocks: usize,
    k: usize,
    theta: Params,
    thetas: Vec<Params>,
    costs: Vec<Vec<f64>>,
    terminal: Vec<f64>,
}

impl Case {
    fn grid(&self) -> Vec<f64> {
        let n = self.costs[0].len();
        (0..n)
            .map(|i| (-3.0 * (i + 1) as f64 / n as f64).exp())
            .collect()
    }

    fn history(&self, order: &[usize]) -> History {
        let mut h = History::new();
        for (pos, &i) in order.iter().enumerate() {
            let outcome =
                Outcome::new(self.costs[i].clone(), self.terminal[i]).with_phase(self.grid());
            h.push(Trial {
                id: ProposalId {
                    series: 0,
                    index: pos as u64,
                },
                iteration: pos + 1,
                theta: self.thetas[i].clone(),
                base: self.theta.clone(),
                exploration: Exploration::Random,
                total: outcome.total(),
                outcome,
            });
        }
        h
    }

    fn update_ordered(&self, which: &Which, order: &[usize]) -> Params {
        let policy = Rbf {
            blocks: self.blocks,
            k: self.k,
        };
        let history = self.history(order);
        let ctx = UpdateContext {
            theta: &self.theta,
            history: &history,
            policy: &policy,
            n_best: self.thetas.len(),
            iteration: self.thetas.len(),
        };
        which.build(self.thetas.len()).update(&ctx).unwrap()
    }

    fn update(&self, which: &Which) -> Params {
        self.update_ordered(which, &(0..self.thetas.len()).collect::<Vec<_>>())
    }

    fn map_costs(&self, f: impl Fn(f64) -> f64) -> Case {
        let mut c = self.clone();
        c.costs = c
            .costs
            .iter()
            .map(|r| r.iter().map(|v| f(*v)).collect())
            .collect();
        c.terminal = c.terminal.iter().map(|v| f(*v)).collect();
        c
    }

    fn map_eps(&self, alpha: f64) -> Case {
        let mut c = self.clone();
        c.thetas = c
            .thetas
            .iter()
            .map(|t| &self.theta + (t - &self.theta) * alpha)
            .collect();
        c
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Which {
    Pi2,
    Pi2Fixed,
    Pi2Batch,
    PiBb,
    PowerEpisodic,
    PowerPerStep,
    Rwr,
}

const ALL: [Which; 7] = [
    Which::Pi2,
    Which::Pi2Fixed,
    Which::Pi2Batch,
    Which::PiBb,
    Which::PowerEpisodic,
    Which::PowerPerStep,
    Which::Rwr,
];

impl Which {
    fn build(self, n: usize) -> Box<dyn Updater> {
        match self {
            Which::Pi2 => Box::new(Pi2Config::default().check().unwrap()),
            Which::Pi2Fixed => Box::new(
                Pi2Config {
                    temperature: Temperature::Fixed(3.0),
                }
                .check()
                .unwrap(),
            ),
            Which::Pi2Batch => Box::new(
                Pi2BatchConfig {
                    rollouts: n,
                    n_reuse: 0,
                    ..Default::default()
                }
                .check()
                .unwrap(),
            ),
            Which::PiBb => Box::new(
                PiBbConfig {
                    rollouts: n,
                    ..Default::default()
                }
                .check()
                .unwrap(),
            ),
            Which::PowerEpisodic => Box::new(PowerConfig::default().check().unwrap()),
            Which::PowerPerStep => Box::new(
                PowerConfig {
                    form: PowerForm::PerStep,
                    ..Default::default()
                }
                .check()
                .unwrap(),
            ),
            Which::Rwr => Box::new(RwrConfig::default().check().unwrap()),
        }
    }

    fn scale_invariant(self) -> bool {
        self != Which::Pi2Fixed
    }

    fn convex(self) -> bool {
        matches!(self, Which::PiBb | Which::PowerEpisodic | Which::Rwr)
    }
}

fn case(max_k: usize) -> impl Strategy<Value = Case> {
    (1..=3usize, 1..=max_k, 2..=7usize, 0..=6usize).prop_flat_map(|(blocks, k, n, extra)| {
        // At least two steps per kernel keeps per-step PoWER's normal matrix well conditioned.
        let steps = (2 * k).max(4) + extra;
        let p = blocks * k;
        (
            proptest::collection::vec(-5.0..5.0f64, p),
            proptest::collection::vec(proptest::collection::vec(-5.0..5.0f64, p), n),
            proptest::collection::vec(proptest::collection::vec(0.0..10.0f64, steps), n),
            proptest::collection::vec(0.0..10.0f64, n),
        )
            .prop_map(move |(theta, eps, costs, terminal)| {
                let theta = DVector::from_vec(theta);
                let thetas = eps
                    .into_iter()
                    .map(|e| &theta + DVector::from_vec(e))
                    .collect();
                Case {
                    blocks,
                    k,
                    theta,
                    thetas,
                    costs,
                    terminal,
                }
            })
    })
}

fn close(a: &Params, b: &Params, tol: f64) -> bool {
    (a - b).amax() <= tol * (1.0 + a.amax().max(b.amax()))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn adding_a_constant_to_every_cost_changes_nothing(c in case(5), shift in -50.0..50.0f64) {
        for w in ALL {
            let (a, b) = (c.update(&w), c.map_costs(|v| v + shift).update(&w));
            prop_assert!(close(&a, &b, 1e-8), "{w:?}: {a} vs {b}");
        }
    }

    #[test]
    fn positive_scaling_changes_nothing_with_range_normalisation(c in case(5), s in 0.01..100.0f64) {
        for w in ALL.into_iter().filter(|w| w.scale_invariant()) {
            let (a, b) = (c.update(&w), c.map_costs(|v| v * s).update(&w));
            prop_assert!(close(&a, &b, 1e-8), "{w:?}: {a} vs {b}");
        }
    }

    #[test]
    fn reordering_the_trials_changes_nothing(c in case(5), seed in 0u64..1000) {
        let n = c.thetas.len();
        let mut order: Vec<usize> = (0..n).collect();
        // A deterministic shuffle from the seed.
        for i in (1..n).rev() {
            order.swap(i, (seed as usize * 7919 + i * 104729) % (i + 1));
        }
        for w in ALL {
            let (a, b) = (c.update(&w), c.update_ordered(&w, &order));
            prop_assert!(close(&a, &b, 1e-10), "{w:?}: {a} vs {b}");
        }
    }

    #[test]
    fn update_is_linear_in_the_exploration(c in case(5), alpha in -3.0..3.0f64) {
        for w in ALL {
            let base = c.update(&w) - &c.theta;
            let scaled = c.map_eps(alpha).update(&w) - &c.theta;
            prop_assert!(close(&(base * alpha), &scaled, 1e-8), "{w:?}");
        }
        let still = c.map_eps(0.0);
        for w in ALL {
            prop_assert_eq!(still.update(&w), c.theta.clone(), "{:?}", w);
        }
    }

    #[test]
    fn weighted_means_are_convex_and_follow_a_dominant_trial(c in case(5), best in 0usize..7) {
        let best = best % c.thetas.len();
        let lo = c.thetas.iter().fold(Params::from_element(c.theta.len(), f64::INFINITY), |a, t| a.zip_map(t, f64::min));
        let hi = c.thetas.iter().fold(Params::from_element(c.theta.len(), f64::NEG_INFINITY), |a, t| a.zip_map(t, f64::max));
        let mut dominant = c.map_costs(|v| 1000.0 + v);
        dominant.costs[best] = vec![0.0; dominant.costs[best].len()];
        dominant.terminal[best] = 0.0;
        for w in ALL.into_iter().filter(|w| w.convex()) {
            let t = c.update(&w);
            for i in 0..t.len() {
                prop_assert!(t[i] >= lo[i] - 1e-9 && t[i] <= hi[i] + 1e-9, "{w:?} param {i}: {} not in [{}, {}]", t[i], lo[i], hi[i]);
            }
            let onto = dominant.update(&w);
            let range = (&hi - &lo).amax();
            prop_assert!((&onto - &c.thetas[best]).amax() <= 1e-3 * range + 1e-12, "{w:?}: {onto} vs {}", c.thetas[best]);
        }
    }

    #[test]
    fn pi2_with_one_kernel_per_dof_is_convex(c in case(1)) {
        let lo = c.thetas.iter().fold(Params::from_element(c.theta.len(), f64::INFINITY), |a, t| a.zip_map(t, f64::min));
        let hi = c.thetas.iter().fold(Params::from_element(c.theta.len(), f64::NEG_INFINITY), |a, t| a.zip_map(t, f64::max));
        for w in [Which::Pi2, Which::Pi2Fixed, Which::Pi2Batch, Which::PowerPerStep] {
            let t = c.update(&w);
            for i in 0..t.len() {
                prop_assert!(t[i] >= lo[i] - 1e-9 && t[i] <= hi[i] + 1e-9, "{w:?} param {i}");
            }
        }
    }

    #[test]
    fn pi2_with_equal_costs_is_the_time_averaged_projection_of_the_mean(c in case(5)) {
        let equal = c.map_costs(|_| 2.0);
        let got = equal.update(&Which::Pi2);
        // Independent computation: ε̄ = mean exploration (P uniform), then per step the
        // projection g gᵀ ε̄ / gᵀg, then the (N − n) g_j weighted average over steps.
        let n = c.thetas.len() as f64;
        let mean = c.thetas.iter().fold(Params::zeros(c.theta.len()), |a, t| a + (t - &c.theta)) / n;
        let policy = Rbf { blocks: c.blocks, k: c.k };
        let grid = c.grid();
        let mut expect = Params::zeros(c.theta.len());
        for b in 0..c.blocks {
            let eb = mean.rows(b * c.k, c.k).into_owned();
            for j in 0..c.k {
                let (mut num, mut den) = (0.0, 0.0);
                for (s, &x) in grid.iter().enumerate() {
                    let g = policy.activations(x);
                    let projected = &g * (g.dot(&eb) / g.dot(&g));
                    let wt = (grid.len() - s) as f64;
                    num += wt * g[j] * projected[j];
                    den += wt * g[j];
                }
                expect[b * c.k + j] = c.theta[b * c.k + j] + num / den;
            }
        }
        prop_assert!(close(&got, &expect, 1e-10), "{got} vs {expect}");
    }

    #[test]
    fn degenerate_inputs_stay_finite(c in case(5)) {
        let cases = [c.map_costs(|_| 3.0), c.map_costs(|v| 1e300 * (1.0 + v / 10.0)), c.map_costs(|v| -1e300 * (1.0 + v))];
        for d in &cases {
            for w in ALL {
                prop_assert!(d.update(&w).iter().all(|v| v.is_finite()), "{w:?}");
            }
        }
        let mut single = c.clone();
        single.thetas.truncate(1);
        single.costs.truncate(1);
        single.terminal.truncate(1);
        for w in ALL {
            let t = single.update(&w);
            prop_assert!(t.iter().all(|v| v.is_finite()), "{w:?}");
            if w.convex() {
                prop_assert!(close(&t, &single.thetas[0], 1e-12), "{w:?}: one trial is the mean");
            }
        }
    }
}

#[test]
fn n_best_one_and_invalid_configs() {
    let policy = Rbf { blocks: 2, k: 3 };
    let theta = Params::zeros(6);
    let c = Case {
        blocks: 2,
        k: 3,
        theta: theta.clone(),
        thetas: vec![Params::from_element(6, 1.0), Params::from_element(6, -1.0)],
        costs: vec![vec![1.0; 5], vec![0.5; 5]],
        terminal: vec![0.0, 0.0],
    };
    let history = c.history(&[0, 1]);
    let ctx = UpdateContext {
        theta: &theta,
        history: &history,
        policy: &policy,
        n_best: 1,
        iteration: 2,
    };
    // N_b = 1: the best trial alone (cost 0.5, θ = −1) is the new mean.
    let rwr = RwrConfig::default().check().unwrap().update(&ctx).unwrap();
    assert_eq!(rwr, Params::from_element(6, -1.0));
    assert!(
        Pi2Config::default()
            .check()
            .unwrap()
            .update(&ctx)
            .unwrap()
            .iter()
            .all(|v| v.is_finite())
    );

    assert!(matches!(
        RwrConfig { h: 0.0 }.check(),
        Err(UpdaterError::Invalid(direx_core::Invalid::Setting {
            name: "h",
            ..
        }))
    ));
    assert!(matches!(
        Pi2Config {
            temperature: Temperature::Fixed(-1.0)
        }
        .check(),
        Err(UpdaterError::Invalid(direx_core::Invalid::Setting {
            name: "lambda",
            ..
        }))
    ));
    assert!(matches!(
        Pi2Config {
            temperature: Temperature::Spread(f64::NAN)
        }
        .check(),
        Err(UpdaterError::Invalid(direx_core::Invalid::Setting {
            name: "h",
            ..
        }))
    ));
    assert!(matches!(
        Pi2BatchConfig {
            rollouts: 0,
            ..Default::default()
        }
        .check(),
        Err(UpdaterError::Invalid(direx_core::Invalid::Setting {
            name: "rollouts",
            ..
        }))
    ));
    assert!(matches!(
        PiBbConfig {
            covariance: CovarianceUpdate::Adapt {
                sigma0: 1.0,
                blend: 0.5,
                floor: 0.0
            },
            ..Default::default()
        }
        .check(),
        Err(UpdaterError::Invalid(direx_core::Invalid::Setting {
            name: "floor",
            ..
        }))
    ));
    assert!(matches!(
        PiBbConfig {
            covariance: CovarianceUpdate::Decay {
                sigma0: 1.0,
                gamma: 1.5
            },
            ..Default::default()
        }
        .check(),
        Err(UpdaterError::Invalid(direx_core::Invalid::Setting {
            name: "gamma",
            ..
        }))
    ));
    assert!(matches!(
        PowerConfig {
            returns: Returns::Exponential(-2.0),
            ..Default::default()
        }
        .check(),
        Err(UpdaterError::Invalid(direx_core::Invalid::Setting {
            name: "h",
            ..
        }))
    ));
}

#[test]
fn pi_bb_adapts_and_decays_covariance() {
    let policy = Rbf { blocks: 1, k: 2 };
    let theta = Params::zeros(2);
    let c = Case {
        blocks: 1,
        k: 2,
        theta: theta.clone(),
        thetas: vec![
            DVector::from_vec(vec![1.0, 0.0]),
            DVector::from_vec(vec![-1.0, 0.0]),
            DVector::from_vec(vec![0.0, 0.1]),
        ],
        costs: vec![vec![1.0; 3], vec![1.0; 3], vec![1.0; 3]],
        terminal: vec![0.0; 3],
    };
    let history = c.history(&[0, 1, 2]);
    let ctx = UpdateContext {
        theta: &theta,
        history: &history,
        policy: &policy,
        n_best: 3,
        iteration: 1,
    };
    let mut decay = PiBbConfig {
        rollouts: 3,
        covariance: CovarianceUpdate::Decay {
            sigma0: 2.0,
            gamma: 0.5,
        },
        ..Default::default()
    }
    .check()
    .unwrap();
    decay.update(&ctx).unwrap();
    assert_eq!(decay.covariance().unwrap(), DMatrix::identity(2, 2) * 1.0);
    let mut adapt = PiBbConfig {
        rollouts: 3,
        covariance: CovarianceUpdate::Adapt {
            sigma0: 1.0,
            blend: 1.0,
            floor: 0.05,
        },
        ..Default::default()
    }
    .check()
    .unwrap();
    adapt.update(&ctx).unwrap();
    let s = adapt.covariance().unwrap();
    // Equal costs: uniform weights; Σ = mean of ε εᵀ = diag(2/3, 0.01/3) → floor lifts the second.
    assert!(
        (s[(0, 0)] - 2.0 / 3.0).abs() < 1e-12 && (s[(1, 1)] - 0.05).abs() < 1e-12,
        "{s}"
    );
    // The state survives a save/restore.
    let mut fresh = PiBbConfig {
        rollouts: 3,
        covariance: CovarianceUpdate::Adapt {
            sigma0: 1.0,
            blend: 1.0,
            floor: 0.05,
        },
        ..Default::default()
    }
    .check()
    .unwrap();
    fresh.restore_state(&adapt.save_state()).unwrap();
    assert_eq!(fresh.covariance(), adapt.covariance());
}

#[test]
fn pi2_aligns_trials_of_different_lengths_by_phase() {
    // A is best and sets the phase grid; B has the same costs at the grid phases. Refining B
    // (each step's cost split in two, the second half at a phase just after the first) leaves
    // B's cost-to-go at every grid phase, and so the update, unchanged.
    let policy = Rbf { blocks: 2, k: 3 };
    let theta = Params::zeros(6);
    let grid = vec![0.9, 0.7, 0.5, 0.3, 0.1];
    let trial = |index: u64, theta: Params, phase: Vec<f64>, costs: Vec<f64>| {
        let outcome = Outcome::new(costs, 0.5).with_phase(phase);
        Trial {
            id: ProposalId { series: 0, index },
            iteration: index as usize + 1,
            theta,
            base: Params::zeros(6),
            exploration: Exploration::Random,
            total: outcome.total(),
            outcome,
        }
    };
    let a = trial(
        0,
        DVector::from_vec(vec![1.0, 2.0, 3.0, -1.0, 0.0, 1.0]),
        grid.clone(),
        vec![0.1, 0.2, 0.1, 0.3, 0.1],
    );
    let b_costs = vec![1.0, 0.5, 2.0, 0.1, 0.7];
    let b_theta = DVector::from_vec(vec![-2.0, 0.0, 1.0, 2.0, 1.0, -1.0]);
    let b = trial(1, b_theta.clone(), grid.clone(), b_costs.clone());
    let (mut fine_phase, mut fine_costs) = (Vec::new(), Vec::new());
    for (x, r) in grid.iter().zip(&b_costs) {
        fine_phase.extend([*x, x - 0.05]);
        fine_costs.extend([r / 2.0, r / 2.0]);
    }
    let b_fine = trial(1, b_theta, fine_phase, fine_costs);
    let update = |trials: Vec<Trial>| {
        let mut h = History::new();
        trials.into_iter().for_each(|t| h.push(t));
        let ctx = UpdateContext {
            theta: &theta,
            history: &h,
            policy: &policy,
            n_best: 2,
            iteration: 2,
        };
        // A fixed λ, so that P_k(n) reflects the size of S_B(n) and not only its rank.
        Pi2Config {
            temperature: Temperature::Fixed(1.0),
        }
        .check()
        .unwrap()
        .update(&ctx)
        .unwrap()
    };
    let coarse = update(vec![a.clone(), b]);
    let fine = update(vec![a.clone(), b_fine]);
    assert!((&coarse - &fine).amax() < 1e-12, "{coarse} vs {fine}");
    // And the alignment matters: shifting B's costs to later phases changes the update.
    let late: Vec<f64> = grid.iter().map(|x| x * 0.75).collect();
    let shifted = update(vec![
        a,
        trial(
            1,
            DVector::from_vec(vec![-2.0, 0.0, 1.0, 2.0, 1.0, -1.0]),
            late,
            b_costs,
        ),
    ]);
    assert!(
        (&coarse - &shifted).amax() > 1e-6,
        "{coarse} {fine} {shifted}"
    );
}

/// Parameter vectors that disagree in length (a trial's θ, θ_i, the policy's basis) are a
/// typed error from PI², not a panic.
#[test]
fn pi2_rejects_mismatched_parameter_lengths() {
    let c = Case {
        blocks: 2,
        k: 3,
        theta: Params::zeros(6),
        thetas: vec![Params::from_element(6, 1.0), Params::from_element(5, -1.0)],
        costs: vec![vec![1.0; 5], vec![0.5; 5]],
        terminal: vec![0.0, 0.0],
    };
    let history = c.history(&[0, 1]);
    let mut pi2 = Pi2Config::default().check().unwrap();
    for (policy, theta, what) in [
        (Rbf { blocks: 2, k: 3 }, Params::zeros(6), "trial"),
        (Rbf { blocks: 3, k: 3 }, Params::zeros(6), "basis"),
    ] {
        let ctx = UpdateContext {
            theta: &theta,
            history: &history,
            policy: &policy,
            n_best: 2,
            iteration: 2,
        };
        let err = pi2.update(&ctx).unwrap_err().to_string();
        assert!(err.contains("expected length"), "{what}: {err}");
    }
}

/// Trials without cost steps carry no per-step information: PI² leaves θ_i unchanged and
/// per-step PoWER does not fail either (neither may panic).
#[test]
fn pi2_with_no_cost_steps_changes_nothing() {
    let c = Case {
        blocks: 2,
        k: 3,
        theta: Params::from_element(6, 0.5),
        thetas: vec![Params::from_element(6, 1.0), Params::from_element(6, -1.0)],
        costs: vec![vec![], vec![]],
        terminal: vec![1.0, 0.0],
    };
    let history = c.history(&[0, 1]);
    let policy = Rbf { blocks: 2, k: 3 };
    let ctx = UpdateContext {
        theta: &c.theta,
        history: &history,
        policy: &policy,
        n_best: 2,
        iteration: 2,
    };
    let next = Pi2Config::default().check().unwrap().update(&ctx).unwrap();
    assert_eq!(next, c.theta);
    let power = PowerConfig {
        form: PowerForm::PerStep,
        ..Default::default()
    };
    assert!(power.check().unwrap().update(&ctx).is_ok());
}
