//! Speed-profile ILC (eqs. 16–18) on a real speed policy: it speeds up where the task
//! constraint is slack (b < 0), slows down where it is violated (b > 0), and reads the
//! error at the phase shifted by eq. (18).

use direx::prelude::*;
use direx_core::{
    Exploration, ExploreContext, IlcModel, ProposalId, Purpose, Signal, StreamId, signal,
};
use direx_explorers::{SpeedIlc, SpeedIlcConfig, phase_shift};
use direx_policies::{Gains, Kernels};
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

fn speed_policy() -> SpeedPolicy {
    let run = direx::tasks::demo::demonstration();
    let dmp = fit(&run, &FitOptions::with_kernels(8).unwrap()).unwrap();
    let kernels = Kernels::spaced(12, Gains::default().alpha_x).unwrap();
    SpeedPolicy::new(
        dmp,
        kernels,
        0.05,
        Sampling {
            every: 10,
            include_start: false,
            ..Sampling::every_step(0.001)
        },
    )
    .unwrap()
}

/// A trial of the speed policy at v = `theta` whose deviation signal is `b(x)`.
fn trial(policy: &SpeedPolicy, theta: Params, b: impl Fn(f64) -> f64) -> Trial {
    let plan = policy.plan(&theta).unwrap();
    let n = plan.len();
    let dev = DMatrix::from_iterator(n, 1, plan.phase.iter().map(|&x| b(x)));
    let outcome = Outcome::new(vec![1.0; n], 0.0)
        .with_phase(plan.phase.clone())
        .with_signal(signal::ILC_DEVIATION, Signal::new(plan.phase.clone(), dev));
    Trial {
        id: ProposalId {
            series: 0,
            index: 0,
        },
        iteration: 1,
        base: theta.clone(),
        theta,
        exploration: Exploration::Directed,
        total: outcome.total(),
        outcome,
    }
}

fn config(xi_nu: f64) -> SpeedIlcConfig {
    SpeedIlcConfig {
        kappa: 1.0,
        eta: 0.1,
        xi_nu,
        xi_d: 1.0,
        nu_max: 2.0,
        delta_t: 0.02,
        alpha_x: Gains::default().alpha_x,
        tau: 0.5,
    }
}

#[test]
fn speeds_up_where_b_is_negative_and_slows_where_positive() {
    let policy = Arc::new(speed_policy());
    // "Spilling" early in the movement (x > 0.3), slack later.
    let last = trial(
        &policy,
        Params::zeros(12),
        |x| if x > 0.3 { 1.0 } else { -1.0 },
    );
    let model: Arc<dyn IlcModel> = policy.clone();
    let mut ilc = SpeedIlc::new(config(0.0).check().unwrap(), model);
    let mut history = History::new();
    history.push(last.clone());
    let theta = Params::zeros(12);
    let ctx = ExploreContext {
        theta: &theta,
        history: &history,
        policy: policy.as_ref(),
        iteration: 2,
        slot: 0,
        sampling_factor: None,
    };
    let mut rng = StreamId {
        seed: 0,
        series: 0,
        iteration: 2,
        slot: 0,
    }
    .rng(Purpose::Explore);
    let next = ilc.propose(&ctx, &mut rng).unwrap();
    assert_eq!(next.kind, Exploration::Directed);
    let profile = policy.dmp_with(&next.theta).unwrap();
    let nu = profile.speed().unwrap();
    for x in [0.9, 0.7, 0.5] {
        assert!(nu.nu(x) < 0.95, "slower where b > 0: ν({x}) = {}", nu.nu(x));
    }
    for x in [0.15, 0.08, 0.03] {
        assert!(nu.nu(x) > 1.05, "faster where b < 0: ν({x}) = {}", nu.nu(x));
    }
    // The next movement is slower overall at first, faster at the end: its duration changes.
    let plan = policy.plan(&next.theta).unwrap();
    assert_ne!(plan.len(), policy.plan(&Params::zeros(12)).unwrap().len());
}

#[test]
fn error_is_read_at_the_phase_shifted_by_eq_18() {
    let policy = Arc::new(speed_policy());
    // b(x) = x and ξ_ν = 0: e(x) = −x, so ν_{j+1}(x_n) = ν_j(x_n) − η (x_n + δx_n).
    let v = DVector::from_fn(12, |j, _| 0.3 * ((j as f64) * 0.7).sin());
    let last = trial(&policy, v.clone(), |x| x);
    let model: Arc<dyn IlcModel> = policy.clone();
    let ilc = SpeedIlc::new(config(0.0).check().unwrap(), model.clone());
    let next = ilc.corrected(&last).unwrap();
    let nu_j = model.control(&last).unwrap();
    let c = config(0.0);
    let xs = &last.outcome.phase;
    for (n, &x) in xs.iter().enumerate().take(xs.len() - 3) {
        let dx = (nu_j.values[(n, 0)] - next.values[(n, 0)]) / c.eta - x;
        let expect = phase_shift(c.alpha_x, nu_j.values[(n, 0)], c.tau, x, c.delta_t);
        assert!((dx - expect).abs() < 1e-9, "n {n}: {dx} vs {expect}");
        assert!(
            expect < 0.0,
            "the prediction looks ahead in time, i.e. to smaller phase"
        );
    }
}

#[test]
fn missing_deviation_signal_is_a_typed_error() {
    let policy = Arc::new(speed_policy());
    let mut last = trial(&policy, Params::zeros(12), |_| 0.0);
    last.outcome.signals.clear();
    let ilc = SpeedIlc::new(config(1.0).check().unwrap(), policy.clone());
    assert!(matches!(
        ilc.corrected(&last),
        Err(direx_core::Error::MissingSignal {
            name: "ilc.deviation",
            ..
        })
    ));
}
