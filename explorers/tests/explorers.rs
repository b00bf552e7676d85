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
        Err(ExplorerError::InvalidSetting { name: "kappa", .. })
    ));
    assert!(matches!(
        IlcConfig::new(1.5, 0.4).check(),
        Err(ExplorerError::InvalidSetting { name: "kappa", .. })
    ));
    assert!(matches!(
        IlcConfig::new(1.0, f64::NAN).check(),
        Err(ExplorerError::InvalidSetting { name: "eta", .. })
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
    let script = Scripted {
        costs: vec![5.0, 4.0, 3.0, 3.5, 2.0, 2.2, 2.1, 1.0, 0.5, 0.4, 0.3, 0.2],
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
