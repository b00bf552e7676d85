//! ILC convergence on a linear plant, the schedule's switch, and seeding.

use direx_core::*;
use direx_explorers::*;
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

const N: usize = 20;

/// θ is the control signal u(0..N) itself.
struct Direct;

impl Policy for Direct {
    fn n_params(&self) -> usize {
        N
    }
    fn plan(&self, theta: &Params) -> Result<Plan> {
        let time: Vec<f64> = (0..N).map(|k| k as f64).collect();
        Ok(Plan {
            phase: time.iter().map(|t| 1.0 - t / N as f64).collect(),
            position: DMatrix::from_column_slice(N, 1, theta.as_slice()),
            velocity: DMatrix::zeros(N, 1),
            acceleration: DMatrix::zeros(N, 1),
            time,
        })
    }
}

/// y(0) = 0, y(k+1) = gain · u(k): first Markov parameter CB = gain. e(k) = r(k) − y(k).
struct Plant {
    gain: f64,
}

fn reference(k: usize) -> f64 {
    if k == 0 {
        0.0
    } else {
        (k as f64 * 0.3).sin() + 0.5
    }
}

impl Task for Plant {
    fn run(&self, plan: &Plan, theta: &Params, _rng: &mut StreamRng) -> Result<Outcome> {
        let y: Vec<f64> = (0..N)
            .map(|k| {
                if k == 0 {
                    0.0
                } else {
                    self.gain * theta[k - 1]
                }
            })
            .collect();
        let e: Vec<f64> = (0..N).map(|k| reference(k) - y[k]).collect();
        let stamps = plan.time.clone();
        Ok(Outcome::new(e.iter().map(|v| v * v).collect(), 0.0)
            .with_phase(plan.phase.clone())
            .with_signal(
                signal::ILC_ERROR,
                Signal::new(stamps.clone(), DMatrix::from_column_slice(N, 1, &e)),
            )
            .with_signal(
                signal::ILC_CONTROL,
                Signal::new(stamps, DMatrix::from_column_slice(N, 1, theta.as_slice())),
            ))
    }
}

/// u maps to θ one to one.
struct Identity;

impl IlcModel for Identity {
    fn to_params(&self, u: &Signal, _trial: &Trial) -> Result<Params> {
        Ok(DVector::from_column_slice(u.values.as_slice()))
    }
}

/// Keeps θ_i: these tests look at the explorers alone.
struct Keep;

impl Updater for Keep {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<Params> {
        Ok(ctx.theta.clone())
    }
}

fn error_norms(gain: f64, eta: f64, iterations: usize) -> Vec<f64> {
    let ilc = Ilc::new(
        IlcConfig::new(1.0, eta).check().unwrap(),
        Arc::new(Identity),
    )
    .unwrap();
    let mut l = Learner::builder()
        .policy(Direct)
        .explorer(ilc)
        .updater(Keep)
        .task(Plant { gain })
        .theta_1(DVector::zeros(N))
        .build()
        .unwrap();
    for _ in 0..iterations {
        l.step().unwrap();
    }
    l.history()
        .trials()
        .iter()
        .map(|t| t.total.sqrt())
        .collect()
}

#[test]
fn ilc_converges_geometrically_inside_the_stability_region() {
    // |1 − η CB| = |1 − 0.4 · 2| = 0.2.
    let e = error_norms(2.0, 0.4, 12);
    for w in e.windows(2).filter(|w| w[0] > 1e-9) {
        let ratio = w[1] / w[0];
        assert!((ratio - 0.2).abs() < 1e-6, "ratio {ratio}");
    }
    assert!(e[11] < 1e-7 * e[0]);
}

#[test]
fn ilc_diverges_outside_the_stability_region() {
    // |1 − 1.2 · 2| = 1.4 > 1.
    let e = error_norms(2.0, 1.2, 12);
    for w in e.windows(2) {
        assert!((w[1] / w[0] - 1.4).abs() < 1e-9, "ratio {}", w[1] / w[0]);
    }
    assert!(e[11] > 10.0 * e[0]);
}

#[test]
fn ilc_end_rule_and_gain_validation() {
    let model: Arc<dyn IlcModel> = Arc::new(Identity);
    assert!(matches!(
        IlcConfig::new(0.0, 0.4).check(),
        Err(ExplorerError::Invalid(direx_core::Invalid::Setting {
            name: "kappa",
            ..
        }))
    ));
    assert!(matches!(
        IlcConfig::new(1.5, 0.4).check(),
        Err(ExplorerError::Invalid(direx_core::Invalid::Setting {
            name: "kappa",
            ..
        }))
    ));
    assert!(matches!(
        IlcConfig::new(1.0, f64::NAN).check(),
        Err(ExplorerError::Invalid(direx_core::Invalid::Setting {
            name: "eta",
            ..
        }))
    ));
    // Hold vs zero past the end: with shift 3 the last three samples differ.
    let mut l = Learner::builder()
        .policy(Direct)
        .explorer(Keep2)
        .updater(Keep)
        .task(Plant { gain: 1.0 })
        .theta_1(DVector::zeros(N))
        .build()
        .unwrap();
    l.step().unwrap();
    let last = &l.history().trials()[0];
    let zero = IlcConfig {
        shift: 3,
        ..IlcConfig::new(1.0, 1.0)
    }
    .check()
    .map(|c| Ilc::new(c, model.clone()))
    .unwrap()
    .unwrap()
    .corrected(last)
    .unwrap();
    let hold = IlcConfig {
        shift: 3,
        end: EndRule::Hold,
        ..IlcConfig::new(1.0, 1.0)
    }
    .check()
    .map(|c| Ilc::new(c, model))
    .unwrap()
    .unwrap()
    .corrected(last)
    .unwrap();
    let e = last.signal(signal::ILC_ERROR).unwrap();
    for k in 0..N {
        let expect_zero = if k + 3 < N { e.values[(k + 3, 0)] } else { 0.0 };
        let expect_hold = if k + 3 < N {
            e.values[(k + 3, 0)]
        } else {
            e.values[(N - 1, 0)]
        };
        assert_eq!(zero.values[(k, 0)], expect_zero);
        assert_eq!(hold.values[(k, 0)], expect_hold);
    }
}

/// Proposes θ_i (exploit) — a neutral explorer for the end-rule check.
struct Keep2;

impl Explorer for Keep2 {
    fn propose(&mut self, ctx: &ExploreContext<'_>, _rng: &mut StreamRng) -> Result<Explored> {
        Ok(Explored {
            theta: ctx.theta.clone(),
            kind: Exploration::Exploit,
        })
    }
}

/// Directed proposals whose cost (θ₀², via `Square`) follows a fixed script.
struct Scripted {
    costs: Vec<f64>,
}

impl Explorer for Scripted {
    fn propose(&mut self, ctx: &ExploreContext<'_>, _rng: &mut StreamRng) -> Result<Explored> {
        let c = self.costs[(ctx.iteration - 1).min(self.costs.len() - 1)];
        let mut theta = DVector::zeros(N);
        theta[0] = c.sqrt();
        Ok(Explored {
            theta,
            kind: Exploration::Directed,
        })
    }
}

/// Cost θ₀².
struct Square;

impl Task for Square {
    fn run(&self, _plan: &Plan, theta: &Params, _rng: &mut StreamRng) -> Result<Outcome> {
        Ok(Outcome::new(vec![theta[0] * theta[0]], 0.0))
    }
}

fn switch_iteration(rule: SwitchRule) -> (Option<usize>, Vec<Exploration>) {
    switch_on(
        rule,
        &[5.0, 4.0, 3.0, 3.5, 2.0, 2.2, 2.1, 1.0, 0.5, 0.4, 0.3, 0.2],
    )
}

/// The iteration the schedule switches at and the kinds of the 12 trials, for directed
/// trials whose costs follow `costs` (the last one repeated).
fn switch_on(rule: SwitchRule, costs: &[f64]) -> (Option<usize>, Vec<Exploration>) {
    let script = Scripted {
        costs: costs.to_vec(),
    };
    let random = GaussianConfig::isotropic(N, 10.0).check().unwrap();
    let mut l = Learner::builder()
        .policy(Direct)
        .explorer(Scheduled::new(script, random, rule).unwrap())
        .updater(Keep)
        .task(Square)
        .theta_1(DVector::zeros(N))
        .n_best(100)
        .build()
        .unwrap();
    for _ in 0..12 {
        l.step().unwrap();
    }
    (
        l.history().switch_iteration(),
        l.history().trials().iter().map(|t| t.exploration).collect(),
    )
}

#[test]
fn scheduled_switches_exactly_once_where_its_rule_says() {
    // Costs 5, 4, 3, 3.5 (not below 3: switch), …
    for (rule, expect) in [
        (SwitchRule::FirstNonDecrease, 5),
        (SwitchRule::Patience(1), 5),
        // Stale at 3.5, reset at 2.0, stale at 2.2 and 2.1 → after trial 7.
        (SwitchRule::Patience(2), 8),
        // 4 > (1 − 0.3)·5 = 3.5 → after trial 2.
        (SwitchRule::RelativeImprovement(0.3), 3),
    ] {
        let (switch, kinds) = switch_iteration(rule);
        assert_eq!(switch, Some(expect), "{rule:?}");
        let transitions = kinds.windows(2).filter(|w| w[0] != w[1]).count();
        assert_eq!(transitions, 1, "{rule:?}: {kinds:?}");
        assert!(
            kinds[..expect - 1]
                .iter()
                .all(|k| *k == Exploration::Directed)
        );
        assert!(
            kinds[expect - 1..]
                .iter()
                .all(|k| *k == Exploration::Random)
        );
    }
    assert!(Scheduled::new(Keep2, Keep2, SwitchRule::Patience(0)).is_err());
    assert!(Scheduled::new(Keep2, Keep2, SwitchRule::RelativeImprovement(1.0)).is_err());
}

#[test]
fn a_tie_with_the_best_cost_is_no_improvement() {
    // 4 after 4: not below the best, so the first rule switches after trial 3.
    let ties = [5.0, 4.0, 4.0, 3.0, 3.0, 3.0, 1.0];
    assert_eq!(switch_on(SwitchRule::FirstNonDecrease, &ties).0, Some(4));
    // Patience 2: stale at trial 3, reset at 4, stale at 5 and 6 → after trial 6.
    assert_eq!(switch_on(SwitchRule::Patience(2), &ties).0, Some(7));
    // Patience 3: the repeated 1.0 after trial 7 is stale at 8, 9 and 10.
    assert_eq!(switch_on(SwitchRule::Patience(3), &ties).0, Some(11));
}

#[test]
fn the_relative_rule_holds_while_each_trial_reaches_the_threshold() {
    // Each trial is exactly (1 − 0.75)·best (powers of two, exact through the θ₀² cost):
    // not above it, so no switch, until 0.05 after 0.0625 (above 0.015625) switches after
    // trial 6.
    let quartering = [16.0, 4.0, 1.0, 0.25, 0.0625, 0.05];
    assert_eq!(
        switch_on(SwitchRule::RelativeImprovement(0.75), &quartering).0,
        Some(7)
    );
    // With r = 0 a strict improvement or a tie keeps ILC on: the repeated 0.05 is a tie.
    assert_eq!(
        switch_on(SwitchRule::RelativeImprovement(0.0), &quartering).0,
        None
    );
    // A threshold the first step misses (4 > 0.2·16) switches at once.
    assert_eq!(
        switch_on(SwitchRule::RelativeImprovement(0.8), &quartering).0,
        Some(3)
    );
}

#[test]
fn only_directed_trials_can_end_the_first_phase() {
    // The first explorer exploits (θ_i, cost 0 every time: never an improvement), so a
    // switch would follow at once if its trials counted.
    let mut l = Learner::builder()
        .policy(Direct)
        .explorer(
            Scheduled::new(
                Keep2,
                GaussianConfig::isotropic(N, 1.0).check().unwrap(),
                SwitchRule::FirstNonDecrease,
            )
            .unwrap(),
        )
        .updater(Keep)
        .task(Square)
        .theta_1(DVector::zeros(N))
        .build()
        .unwrap();
    for _ in 0..4 {
        l.step().unwrap();
    }
    assert!(
        l.history()
            .trials()
            .iter()
            .all(|t| t.exploration == Exploration::Exploit)
    );
    assert_eq!(l.history().switch_iteration(), None);
}

#[test]
fn a_schedule_directs_while_its_first_explorer_is_in_force() {
    let ilc = Ilc::new(
        IlcConfig::new(1.0, 0.5).check().unwrap(),
        Arc::new(Identity),
    )
    .unwrap();
    let random = GaussianConfig::isotropic(N, 1.0).check().unwrap();
    let mut s = Scheduled::new(ilc, random, SwitchRule::FirstNonDecrease).unwrap();
    assert!(s.directs() && !s.switched());
    let directed = |index: u64, total: f64| Trial {
        id: ProposalId { series: 0, index },
        iteration: index as usize + 1,
        theta: DVector::zeros(N),
        base: DVector::zeros(N),
        exploration: Exploration::Directed,
        total,
        outcome: Outcome::new(vec![total], 0.0),
    };
    let mut h = History::new();
    for (i, total) in [2.0, 1.0, 1.5].into_iter().enumerate() {
        let t = directed(i as u64, total);
        h.push(t.clone());
        s.observe(&t, &h).unwrap();
        assert_eq!(s.switched(), i == 2, "after trial {i}");
    }
    assert!(!s.directs());
}

#[test]
fn ilc_with_forgetting_and_a_nonzero_control_follows_eq_15_by_hand() {
    // u(k, j+1) = κ (u(k, j) + η e(k + shift, j)), two channels, κ = 0.8, η = 0.5.
    let stamps = vec![0.0, 0.1, 0.2, 0.3];
    let u = DMatrix::from_row_slice(4, 2, &[1.0, -1.0, 2.0, 0.0, 3.0, 1.0, 4.0, 2.0]);
    let e = DMatrix::from_row_slice(4, 2, &[0.5, 1.0, -1.0, 2.0, 2.0, -0.5, 0.25, 4.0]);
    let outcome = Outcome::new(vec![1.0; 4], 0.0)
        .with_signal(signal::ILC_ERROR, Signal::new(stamps.clone(), e))
        .with_signal(signal::ILC_CONTROL, Signal::new(stamps.clone(), u));
    let last = Trial {
        id: ProposalId {
            series: 0,
            index: 0,
        },
        iteration: 1,
        theta: DVector::zeros(8),
        base: DVector::zeros(8),
        exploration: Exploration::Directed,
        total: 4.0,
        outcome,
    };
    let corrected = |shift: usize, end: EndRule| {
        let config = IlcConfig {
            shift,
            end,
            ..IlcConfig::new(0.8, 0.5)
        };
        Ilc::new(config.check().unwrap(), Arc::new(Identity))
            .unwrap()
            .corrected(&last)
            .unwrap()
    };
    let check = |found: &Signal, rows: [[f64; 2]; 4]| {
        assert_eq!(found.stamps, stamps);
        for (k, row) in rows.iter().enumerate() {
            for (c, expect) in row.iter().enumerate() {
                let v = found.values[(k, c)];
                assert!(
                    (v - expect).abs() < 1e-12,
                    "u({k}, {c}) = {v}, expected {expect}"
                );
            }
        }
    };
    // k = 0: 0.8 (1 + 0.5·(−1)) = 0.4 and 0.8 (−1 + 0.5·2) = 0; … k = 3 has no e(4): 0.8 u.
    check(
        &corrected(1, EndRule::Zero),
        [[0.4, 0.0], [2.4, -0.2], [2.5, 2.4], [3.2, 1.6]],
    );
    // Hold: e(3) stands in for e(4): 0.8 (4 + 0.125) and 0.8 (2 + 2).
    check(
        &corrected(1, EndRule::Hold),
        [[0.4, 0.0], [2.4, -0.2], [2.5, 2.4], [3.3, 3.2]],
    );
    // Two samples ahead: k = 0 reads e(2): 0.8 (1 + 1) and 0.8 (−1 − 0.25).
    check(
        &corrected(2, EndRule::Zero),
        [[1.6, -1.0], [1.7, 1.6], [2.4, 0.8], [3.2, 1.6]],
    );
}

#[test]
fn ilc_rejects_mismatched_signals_and_a_shift_its_model_forbids() {
    struct NeedsTwo;
    impl IlcModel for NeedsTwo {
        fn to_params(&self, u: &Signal, _trial: &Trial) -> Result<Params> {
            Ok(DVector::from_column_slice(u.values.as_slice()))
        }
        fn required_shift(&self) -> Option<usize> {
            Some(2)
        }
    }
    let config = || IlcConfig::new(1.0, 0.5).check().unwrap();
    assert!(matches!(
        Ilc::new(config(), Arc::new(NeedsTwo)),
        Err(ExplorerError::ShiftMismatch {
            required: 2,
            configured: 1
        })
    ));
    let two = IlcConfig {
        shift: 2,
        ..IlcConfig::new(1.0, 0.5)
    };
    assert!(Ilc::new(two.check().unwrap(), Arc::new(NeedsTwo)).is_ok());
    let outcome = Outcome::new(vec![1.0; 3], 0.0)
        .with_signal(
            signal::ILC_ERROR,
            Signal::new(vec![0.0, 1.0, 2.0], DMatrix::zeros(3, 1)),
        )
        .with_signal(
            signal::ILC_CONTROL,
            Signal::new(vec![0.0, 1.0], DMatrix::zeros(2, 1)),
        );
    let last = Trial {
        id: ProposalId {
            series: 0,
            index: 0,
        },
        iteration: 1,
        theta: DVector::zeros(2),
        base: DVector::zeros(2),
        exploration: Exploration::Directed,
        total: 3.0,
        outcome,
    };
    let ilc = Ilc::new(config(), Arc::new(Identity)).unwrap();
    let err = ilc.corrected(&last).unwrap_err().to_string();
    assert!(err.contains("3×1") && err.contains("2×1"), "{err}");
}

#[test]
fn speed_ilc_follows_eqs_16_to_18_by_hand() {
    // ν_j at phases (1, 0.8, 0.6, 0.4) = (1, 1.5, 2, 1); b at phases (1, 0.7, 0.4) =
    // (0, 3, −3), so b at the ν phases = (0, 2, 1, −3) by linear interpolation.
    // ξ_ν = 2, ξ_d = 0.5, ν_max = 3: e = 2 (3 − ν) − 0.5 b = (4, 2, 1.5, 5.5)      (16)
    // α_x = 2, τ = 4, δt = 0.1: δx = −0.05 ν x = (−0.05, −0.06, −0.06, −0.02)      (18)
    // e at x + δx = (0.95, 0.74, 0.54, 0.38) = (3.5, 1.85, 2.7, 5.5 held)
    // κ = 0.9, η = 0.5: ν_{j+1} = 0.9 ν + 0.5 e = (2.65, 2.275, 3.15, 3.65)          (17)
    let xs = vec![1.0, 0.8, 0.6, 0.4];
    let outcome = Outcome::new(vec![1.0; 4], 0.0)
        .with_signal(
            signal::ILC_CONTROL,
            Signal::new(
                xs.clone(),
                DMatrix::from_column_slice(4, 1, &[1.0, 1.5, 2.0, 1.0]),
            ),
        )
        .with_signal(
            signal::ILC_DEVIATION,
            Signal::new(
                vec![1.0, 0.7, 0.4],
                DMatrix::from_column_slice(3, 1, &[0.0, 3.0, -3.0]),
            ),
        );
    let last = Trial {
        id: ProposalId {
            series: 0,
            index: 0,
        },
        iteration: 1,
        theta: DVector::zeros(4),
        base: DVector::zeros(4),
        exploration: Exploration::Directed,
        total: 4.0,
        outcome,
    };
    let config = SpeedIlcConfig {
        kappa: 0.9,
        eta: 0.5,
        xi_nu: 2.0,
        xi_d: 0.5,
        nu_max: 3.0,
        delta_t: 0.1,
        alpha_x: 2.0,
        tau: 4.0,
    };
    let ilc = SpeedIlc::new(config.check().unwrap(), Arc::new(Identity));
    assert!(ilc.directs());
    let next = ilc.corrected(&last).unwrap();
    assert_eq!(next.stamps, xs);
    for (n, expect) in [2.65, 2.275, 3.15, 3.65].iter().enumerate() {
        let v = next.values[(n, 0)];
        assert!(
            (v - expect).abs() < 1e-12,
            "ν({n}) = {v}, expected {expect}"
        );
    }
    // ν and b are scalar per sample: a second column of either is refused.
    for name in [signal::ILC_CONTROL, signal::ILC_DEVIATION] {
        let mut wide = last.clone();
        let s = wide.outcome.signals.get(name).unwrap().clone();
        let n = s.values.nrows();
        let values = DMatrix::from_fn(n, 2, |r, _| s.values[(r, 0)]);
        wide.outcome = wide
            .outcome
            .with_signal(name, Signal::new(s.stamps.clone(), values));
        let err = ilc.corrected(&wide).unwrap_err().to_string();
        assert!(err.contains("scalar"), "{name}: {err}");
    }
    for bad in [
        SpeedIlcConfig {
            xi_nu: -1.0,
            ..config
        },
        SpeedIlcConfig {
            xi_d: -1.0,
            ..config
        },
        SpeedIlcConfig {
            nu_max: 0.0,
            ..config
        },
        SpeedIlcConfig {
            delta_t: 0.0,
            ..config
        },
        SpeedIlcConfig {
            alpha_x: 0.0,
            ..config
        },
        SpeedIlcConfig { tau: 0.0, ..config },
        SpeedIlcConfig {
            kappa: 0.0,
            ..config
        },
    ] {
        assert!(bad.check().is_err(), "{bad:?}");
    }
}

#[test]
fn schedule_state_survives_a_snapshot() {
    let build = || {
        let script = Scripted {
            costs: vec![5.0, 4.0, 3.0, 3.5, 2.0, 1.0],
        };
        Learner::builder()
            .policy(Direct)
            .explorer(
                Scheduled::new(
                    script,
                    GaussianConfig::isotropic(N, 1.0).check().unwrap(),
                    SwitchRule::FirstNonDecrease,
                )
                .unwrap(),
            )
            .updater(Keep)
            .task(Square)
            .theta_1(DVector::zeros(N))
            .n_best(100)
    };
    let mut a = build().build().unwrap();
    for _ in 0..5 {
        a.step().unwrap();
    }
    let mut b = build().restore(a.snapshot()).build().unwrap();
    a.step().unwrap();
    b.step().unwrap();
    assert_eq!(a.history(), b.history());
    assert_eq!(b.history().trials()[5].exploration, Exploration::Random);
}

#[test]
fn gaussian_proposals_follow_the_seed_and_series() {
    let proposals = |seed: u64, series: u64| {
        let mut l = Learner::builder()
            .policy(Direct)
            .explorer(GaussianConfig::isotropic(N, 1.0).check().unwrap())
            .updater(Keep)
            .task(Square)
            .theta_1(DVector::zeros(N))
            .seed(seed)
            .series(series)
            .build()
            .unwrap();
        (0..5)
            .map(|_| {
                let p = l.ask().unwrap();
                l.tell(p.id, Outcome::new(vec![1.0], 0.0)).unwrap();
                p.theta
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(proposals(3, 1), proposals(3, 1));
    assert_ne!(proposals(3, 1), proposals(3, 2));
    assert_ne!(proposals(3, 1), proposals(4, 1));
}

#[test]
fn gaussian_follows_an_adapted_covariance() {
    // An updater that adapts Σ to a tiny value at its first update: later proposals must
    // shrink accordingly.
    struct Shrink(bool);
    impl Updater for Shrink {
        fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<Params> {
            self.0 = true;
            Ok(ctx.theta.clone())
        }
        fn covariance(&self) -> Option<DMatrix<f64>> {
            self.0.then(|| DMatrix::identity(N, N) * 1e-8)
        }
    }
    let mut l = Learner::builder()
        .policy(Direct)
        .explorer(GaussianConfig::isotropic(N, 1.0).check().unwrap())
        .updater(Shrink(false))
        .task(Square)
        .theta_1(DVector::zeros(N))
        .n_best(1)
        .build()
        .unwrap();
    l.step().unwrap();
    let first = l.history().trials()[0].theta.amax();
    l.step().unwrap();
    let second = l.history().trials()[1].theta.amax();
    assert!(first > 0.1 && second < 1e-3, "{first} then {second}");
}
