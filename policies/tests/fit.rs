//! The fit of eq. (8) and its inputs against values worked out by hand: the finite
//! differences, the regression targets and phases, the errors that name a bad sample.

use direx_policies::*;
use nalgebra::DMatrix;

#[test]
fn second_order_differences_are_exact_for_quadratics_on_an_uneven_grid() {
    // y = 3t² − 2t + 1 and y = −t² + 4: the three-point formulas (interior and both
    // one-sided ends) differentiate any quadratic exactly, whatever the spacing.
    let t = vec![0.5, 0.6, 0.75, 0.8, 1.1, 1.15, 1.5];
    let y = DMatrix::from_fn(t.len(), 2, |i, c| {
        let s = t[i];
        if c == 0 {
            3.0 * s * s - 2.0 * s + 1.0
        } else {
            -s * s + 4.0
        }
    });
    let d = derivative(&t, &y);
    for (i, s) in t.iter().enumerate() {
        for (c, expect) in [6.0 * s - 2.0, -2.0 * s].iter().enumerate() {
            assert!(
                (d[(i, c)] - expect).abs() < 1e-12,
                "sample {i}, column {c}: {} vs {expect}",
                d[(i, c)]
            );
        }
    }
    // Two samples: the plain difference at both.
    let two = derivative(&[1.0, 1.5], &DMatrix::from_column_slice(2, 1, &[2.0, 3.0]));
    assert_eq!(two.as_slice(), &[2.0, 2.0]);
    // One sample: no slope.
    let one = derivative(&[1.0], &DMatrix::from_column_slice(1, 1, &[2.0]));
    assert_eq!(one.as_slice(), &[0.0]);
}

#[test]
fn sample_times_must_be_finite_strictly_increasing_and_at_least_two() {
    assert!(check_time(&[0.0, 0.1, 0.3]).is_ok());
    assert!(matches!(
        check_time(&[]),
        Err(PolicyError::TooFewSamples { samples: 0, .. })
    ));
    assert!(matches!(check_time(&[0.5]), Err(PolicyError::ZeroDuration)));
    // A repeated stamp is not an increase; a step back names both stamps.
    assert!(matches!(
        check_time(&[0.0, 0.1, 0.1, 0.2]),
        Err(PolicyError::NonIncreasingTime { index: 2, .. })
    ));
    match check_time(&[0.0, 0.2, 0.1]) {
        Err(PolicyError::NonIncreasingTime {
            index,
            previous,
            value,
        }) => assert_eq!((index, previous, value), (2, 0.2, 0.1)),
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        check_time(&[0.0, f64::NAN]),
        Err(PolicyError::Invalid(direx_core::Invalid::NotFinite {
            what: "t",
            ..
        }))
    ));
}

#[test]
fn a_non_finite_demo_value_is_named_by_sample_and_dof() {
    // 5 samples × 2 DOFs, NaN at sample 3, DOF 1: row-major index 3·2 + 1 = 7.
    let t = vec![0.0, 0.1, 0.2, 0.3, 0.4];
    let mut y = DMatrix::from_element(5, 2, 0.5);
    y[(3, 1)] = f64::NAN;
    match Demo::from_positions(t.clone(), y) {
        Err(PolicyError::Invalid(direx_core::Invalid::NotFinite { what, index, .. })) => {
            assert_eq!((what, index), ("demo.y", 7))
        }
        other => panic!("{other:?}"),
    }
    let y = DMatrix::from_element(5, 2, 0.5);
    let mut ydd = DMatrix::zeros(5, 2);
    ydd[(4, 0)] = f64::INFINITY;
    match Demo::new(t.clone(), y.clone(), DMatrix::zeros(5, 2), ydd) {
        Err(PolicyError::Invalid(direx_core::Invalid::NotFinite { what, index, .. })) => {
            assert_eq!((what, index), ("demo.ydd", 8))
        }
        other => panic!("{other:?}"),
    }
    // Shapes: no DOF, rows or columns that do not match the times.
    assert!(matches!(
        Demo::new(
            t.clone(),
            DMatrix::zeros(5, 0),
            DMatrix::zeros(5, 0),
            DMatrix::zeros(5, 0)
        ),
        Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "dof",
            ..
        }))
    ));
    assert!(matches!(
        Demo::new(
            t.clone(),
            y.clone(),
            DMatrix::zeros(4, 2),
            DMatrix::zeros(5, 2)
        ),
        Err(PolicyError::Invalid(direx_core::Invalid::Length {
            what: "demo.yd",
            ..
        }))
    ));
    assert!(matches!(
        Demo::new(t, y, DMatrix::zeros(5, 2), DMatrix::zeros(5, 1)),
        Err(PolicyError::Invalid(direx_core::Invalid::Length { .. }))
    ));
}

/// y = t² over [t0, t0 + τ] with its exact derivatives, 101 samples.
fn parabola(t0: f64, tau: f64) -> Demo {
    let t: Vec<f64> = (0..=100).map(|k| t0 + k as f64 * tau / 100.0).collect();
    let s: Vec<f64> = t.iter().map(|v| v - t0).collect();
    let n = t.len();
    Demo::new(
        t,
        DMatrix::from_fn(n, 1, |i, _| s[i] * s[i]),
        DMatrix::from_fn(n, 1, |i, _| 2.0 * s[i]),
        DMatrix::from_element(n, 1, 2.0),
    )
    .unwrap()
}

/// With one kernel the regressor is x itself (Ψ/ΣΨ = 1), so eq. (8) has the closed form
/// w = Σ x_k f_k / Σ x_k², f_k = τ²ÿ_k + α_z τ ẏ_k − α_z β_z (g − y_k).
fn one_kernel_weight(tau: f64, phase: impl Fn(f64) -> f64) -> f64 {
    let Gains {
        alpha_z, beta_z, ..
    } = Gains::default();
    let g = tau * tau;
    let (mut num, mut den) = (0.0, 0.0);
    for k in 0..=100 {
        let s = k as f64 * tau / 100.0;
        let f = tau * tau * 2.0 + alpha_z * tau * 2.0 * s - alpha_z * beta_z * (g - s * s);
        let x = phase(s);
        num += x * f;
        den += x * x;
    }
    num / den
}

#[test]
fn eq_8_with_one_kernel_is_the_closed_form_regression() {
    let gains = Gains::default();
    let options = |phase| FitOptions {
        kernels: Kernels::new(vec![0.5], vec![1.0]).unwrap(),
        phase,
        solver: Solver::Direct,
        ..FitOptions::with_kernels(1).unwrap()
    };
    // The demo starts at t = 2.5: τ, the phase and the weights count from its first sample.
    for tau in [1.0, 0.5] {
        let demo = parabola(2.5, tau);
        assert_eq!(demo.time()[0], 2.5);
        assert_eq!(demo.time().len(), 101);
        let dmp = fit(&demo, &options(PhaseModel::Analytic)).unwrap();
        assert!((dmp.tau() - tau).abs() < 1e-12);
        assert_eq!((dmp.start(), dmp.goal()[0]), (&[0.0][..], tau * tau));
        let analytic = one_kernel_weight(tau, |s| (-gains.alpha_x * s / tau).exp());
        let w = dmp.weights()[(0, 0)];
        assert!(
            (w - analytic).abs() < 1e-9 * analytic.abs(),
            "τ {tau}: {w} vs {analytic}"
        );
        // The Euler phase (1 − α_x dt/τ)^(t/dt).
        let dt = 0.001;
        let euler = fit(&demo, &options(PhaseModel::Euler { dt })).unwrap();
        let expect = one_kernel_weight(tau, |s| (1.0 - gains.alpha_x * dt / tau).powf(s / dt));
        let w = euler.weights()[(0, 0)];
        assert!(
            (w - expect).abs() < 1e-9 * expect.abs(),
            "τ {tau}: {w} vs {expect}"
        );
        assert!((expect - analytic).abs() > 1e-6 * analytic.abs());
    }
    // A step the phase cannot take is refused, down to a factor 1 − α_x dt/τ of exactly 0.
    let demo = parabola(2.5, 1.0);
    for bad in [0.0, -0.001, f64::NAN, 1.0] {
        assert!(
            matches!(
                fit(&demo, &options(PhaseModel::Euler { dt: bad })),
                Err(PolicyError::Invalid(direx_core::Invalid::Setting {
                    name: "dt",
                    ..
                }))
            ),
            "dt = {bad}"
        );
    }
    let quarter = FitOptions {
        gains: Gains {
            alpha_x: 4.0,
            ..Gains::default()
        },
        ..options(PhaseModel::Euler { dt: 0.25 })
    };
    assert!(matches!(
        fit(&demo, &quarter),
        Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "dt",
            ..
        }))
    ));
    assert!(
        fit(
            &demo,
            &FitOptions {
                phase: PhaseModel::Euler { dt: 0.2 },
                ..quarter
            }
        )
        .is_ok()
    );
}

#[test]
fn a_fit_needs_a_sample_per_kernel_and_a_table_within_the_limit() {
    let demo = |n: usize| {
        let t: Vec<f64> = (0..n).map(|k| k as f64 * 0.1).collect();
        let y = DMatrix::from_fn(n, 1, |i, _| (i as f64 * 0.3).sin());
        Demo::from_positions(t, y).unwrap()
    };
    let five = FitOptions::with_kernels(5).unwrap();
    assert!(fit(&demo(5), &five).is_ok());
    assert!(matches!(
        fit(&demo(4), &five),
        Err(PolicyError::TooFewSamples {
            samples: 4,
            kernels: 5
        })
    ));
    assert!(matches!(
        fit(&demo(2), &five),
        Err(PolicyError::TooFewSamples { samples: 2, .. })
    ));
    // 10⁴ samples × 10⁴ kernels is past the 5·10⁷ table limit: refused before allocating.
    let many = FitOptions::with_kernels(10_000).unwrap();
    match fit(&demo(10_000), &many) {
        Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "samples × kernels",
            value,
            ..
        })) => assert_eq!(value, 1e8),
        other => panic!("{:?}", other.map(|_| ())),
    }
}

#[test]
fn refit_reproduces_a_rollouts_weights_and_checks_its_trajectory() {
    let demo = parabola(0.0, 1.0);
    let dmp = fit(&demo, &FitOptions::with_kernels(6).unwrap()).unwrap();
    let dt = 0.001;
    let plan = dmp.rollout(&Sampling::every_step(dt)).unwrap();
    // The Euler phase regression on the rollout's own positions gives weights whose
    // rollout retraces them (the derivatives are finite differences, so not bit for bit).
    let theta = dmp
        .refit(&plan.time, &plan.position, PhaseModel::Euler { dt })
        .unwrap();
    let mut again = dmp.clone();
    again.set_theta(theta.as_slice()).unwrap();
    let retraced = again.rollout(&Sampling::every_step(dt)).unwrap();
    let gap = (&retraced.position - &plan.position).amax();
    assert!(gap < 1e-3, "refit rollout off by {gap}");
    // A different trajectory gives different weights.
    let shifted = plan.position.map(|v| v * 0.5);
    let other = dmp
        .refit(&plan.time, &shifted, PhaseModel::Euler { dt })
        .unwrap();
    assert!((&other - &theta).amax() > 1.0);
    assert!(matches!(
        dmp.refit(&plan.time[1..], &plan.position, PhaseModel::Analytic),
        Err(PolicyError::Invalid(direx_core::Invalid::Length { .. }))
    ));
    let mut bad = plan.position.clone();
    bad[(7, 0)] = f64::NAN;
    assert!(matches!(
        dmp.refit(&plan.time, &bad, PhaseModel::Analytic),
        Err(PolicyError::Invalid(direx_core::Invalid::NotFinite {
            what: "trajectory",
            index: 7,
            ..
        }))
    ));
}

#[test]
fn invalid_gains_are_refused() {
    let k = Kernels::spaced(3, Gains::default().alpha_x).unwrap();
    for (name, gains) in [
        (
            "alpha_z",
            Gains {
                alpha_z: 0.0,
                ..Gains::default()
            },
        ),
        (
            "beta_z",
            Gains {
                beta_z: -1.0,
                ..Gains::default()
            },
        ),
        (
            "alpha_x",
            Gains {
                alpha_x: f64::NAN,
                ..Gains::default()
            },
        ),
    ] {
        let r = Dmp::zero(
            1.0,
            gains,
            k.clone(),
            nalgebra::DVector::from_vec(vec![0.0]),
            nalgebra::DVector::from_vec(vec![1.0]),
        );
        assert!(
            matches!(r, Err(PolicyError::Invalid(direx_core::Invalid::Setting { name: n, .. })) if n == name),
            "{name}: {r:?}"
        );
    }
}

/// A phase-ended speed policy records every step until `settle` after the phase crosses
/// its end, agrees with its exact (untabulated) rollout, and ends where the generic rollout
/// of the same speed profile passes the end phase.
#[test]
fn a_phase_ended_speed_policy_matches_its_exact_rollout_and_the_generic_one() {
    use direx_core::Policy;
    use direx_policies::{Kernels, PhaseEnd, Sampling, SpeedPolicy};
    let t: Vec<f64> = (0..=100).map(|k| k as f64 * 0.01).collect();
    let y = nalgebra::DMatrix::from_fn(101, 2, |k, j| {
        let s = t[k];
        (10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5)) * (j as f64 + 1.0)
    });
    let demo = direx_policies::Demo::from_positions(t, y).unwrap();
    let dmp = direx_policies::fit(
        &demo,
        &direx_policies::FitOptions::with_kernels(12).unwrap(),
    )
    .unwrap();
    let kernels = Kernels::spaced(6, dmp.gains().alpha_x).unwrap();
    let plain = SpeedPolicy::new(
        dmp.clone(),
        kernels.clone(),
        0.2,
        Sampling::every_step(0.001),
    )
    .unwrap();
    let end = PhaseEnd {
        end_phase: 0.01,
        settle: 0.2,
    };
    let ended = plain.clone().with_phase_end(end).unwrap();
    let theta = direx_core::Params::from_vec(vec![0.5, -0.2, 0.8, 0.1, 0.0, -0.3]);
    let fast = ended.plan(&theta).unwrap();
    let exact = ended.rollout_exact(&theta).unwrap();
    assert_eq!(fast.len(), exact.len());
    let worst = (&fast.position - &exact.position).abs().max();
    assert!(worst < 1e-6, "tabulated vs exact: {worst}");
    let te = ended.duration(&fast).unwrap();
    let last = *fast.time.last().unwrap();
    assert!(
        (last - (te + end.settle)).abs() <= 0.001 + 1e-9,
        "{last} vs {te}"
    );
    // The generic rollout of the same profile reaches the end phase at the same time.
    let generic = plain.plan(&theta).unwrap();
    let k = generic
        .phase
        .iter()
        .position(|&x| x <= end.end_phase)
        .unwrap();
    assert!(
        (generic.time[k] - te).abs() <= 0.002,
        "{} vs {te}",
        generic.time[k]
    );
    // Every step is recorded, so a sampling that skips steps is refused.
    let skipping = Sampling {
        every: 10,
        ..Sampling::every_step(0.001)
    };
    assert!(
        SpeedPolicy::new(dmp, kernels, 0.2, skipping)
            .unwrap()
            .with_phase_end(end)
            .is_err()
    );
}
