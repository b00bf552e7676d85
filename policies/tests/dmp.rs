//! Properties of the DMP, its speed profile and its fits.

use direx_core::{Params, Plan, Policy};
use direx_policies::*;
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

/// A smooth random demonstration: minimum-jerk from start to goal plus a bump that vanishes
/// with its derivatives at both ends, sampled every 1 ms over τ.
fn smooth_demo(start: &[f64], goal: &[f64], bump: &[f64], tau: f64) -> Demo {
    let n = (tau / 0.001).round() as usize;
    let t: Vec<f64> = (0..=n).map(|k| k as f64 * 0.001).collect();
    let d = start.len();
    let y = DMatrix::from_fn(n + 1, d, |k, j| {
        let s = t[k] / tau;
        let mj = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        let b = (s * (1.0 - s)).powi(3) * 64.0 * (1.0 + (3.0 * s).sin());
        start[j] + (goal[j] - start[j]) * mj + bump[j] * b
    });
    Demo::from_positions(t, y).unwrap()
}

/// RMS difference at the demo's samples, integrating at 0.1 ms so that explicit Euler's own
/// error (≈ 0.4 % at 1 ms with α_z = 25) does not hide the fit's.
fn rms_error(dmp: &Dmp, demo: &Demo) -> f64 {
    let fine = Sampling {
        every: 10,
        ..Sampling::every_step(0.0001)
    };
    let plan = dmp.rollout(&fine).unwrap();
    let y = demo.positions();
    assert_eq!(plan.len(), y.nrows());
    ((&plan.position - y).map(|e| e * e).sum() / y.len() as f64).sqrt()
}

fn fit_n(demo: &Demo, n: usize) -> Dmp {
    fit(demo, &FitOptions::with_kernels(n).unwrap()).unwrap()
}

fn vec3() -> impl Strategy<Value = Vec<f64>> {
    proptest::collection::vec(-1.0..1.0f64, 2)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn fit_reproduces_demos_better_with_more_kernels(
        start in vec3(), goal in vec3(), bump in vec3(), tau in 0.5..2.0f64
    ) {
        let demo = smooth_demo(&start, &goal, &bump, tau);
        let errs: Vec<f64> = [4, 10, 30].iter().map(|&n| rms_error(&fit_n(&demo, n), &demo)).collect();
        let scale = start.iter().chain(&goal).chain(&bump).fold(0.1f64, |a, v| a.max(v.abs()));
        prop_assert!(errs[1] < errs[0] && errs[2] < errs[1], "rms {errs:?}");
        prop_assert!(errs[2] < 5e-3 * scale, "rms with 30 kernels {} (scale {scale})", errs[2]);
    }

    #[test]
    fn zero_weights_give_critically_damped_convergence(y0 in -2.0..2.0f64, g in -2.0..2.0f64, tau in 0.3..3.0f64) {
        let k = Kernels::spaced(5, Gains::default().alpha_x).unwrap();
        let dmp = Dmp::zero(tau, Gains::default(), k, DVector::from_vec(vec![y0]), DVector::from_vec(vec![g])).unwrap();
        let plan = dmp.rollout(&Sampling { duration: Some(4.0 * tau), ..Sampling::every_step(tau / 1000.0) }).unwrap();
        let y: Vec<f64> = plan.position.column(0).iter().copied().collect();
        // Converges to g, never overshoots, and approaches monotonically.
        prop_assert!((y[y.len() - 1] - g).abs() <= 1e-6 * (1.0 + (g - y0).abs()));
        for w in y.windows(2) {
            prop_assert!((w[1] - w[0]) * (g - y0) >= -1e-15);
            prop_assert!((w[1] - g) * (y0 - g) >= -1e-12);
        }
    }

    #[test]
    fn tau_rescales_time_and_keeps_the_path(scale in 0.25..4.0f64, bump in vec3()) {
        let dmp = fit_n(&smooth_demo(&[0.0, 0.5], &[1.0, -0.5], &bump, 1.0), 10);
        let mut slow = dmp.clone();
        slow.set_tau(scale).unwrap();
        let a = dmp.rollout(&Sampling::every_step(0.001)).unwrap();
        let b = slow.rollout(&Sampling::every_step(0.001 * scale)).unwrap();
        prop_assert_eq!(a.len(), b.len());
        prop_assert!((&a.position - &b.position).amax() < 1e-9);
        prop_assert!((b.duration() - scale * a.duration()).abs() < 1e-9);
        prop_assert!((&a.velocity - &b.velocity * scale).amax() < 1e-7);
    }

    #[test]
    fn constant_nu_traverses_the_same_path_c_times_faster(c in 0.5..3.0f64, bump in vec3()) {
        let dmp = fit_n(&smooth_demo(&[0.0, 0.5], &[1.0, -0.5], &bump, 1.0), 8);
        let m = Kernels::spaced(6, dmp.gains().alpha_x).unwrap();
        // ν(x) = 1 + (c − 1) Σ Ψ̄ = c for every x.
        let fast = dmp.clone().with_speed(SpeedProfile::new(m, vec![c - 1.0; 6]).unwrap());
        let dt = 0.0005;
        let a = fast.rollout(&Sampling::every_step(dt)).unwrap();
        let b = dmp.rollout(&Sampling::every_step(dt * c)).unwrap();
        let n = a.len().min(b.len());
        prop_assert!(n + 3 >= b.len() && a.len() <= b.len() + 3, "{} vs {}", a.len(), b.len());
        let rows = |p: &direx_core::Plan| p.position.rows(0, n).into_owned();
        prop_assert!((rows(&a) - rows(&b)).amax() < 1e-8);
        // Euler's phase recurrence (1 − ν α_x dt/τ)^n ends within a relative α_x ν dt/τ of
        // the exact duration 1/c.
        let tol = dmp.gains().alpha_x * dt * c.max(1.0) / c + 2.0 * dt;
        prop_assert!((a.duration() - 1.0 / c).abs() < tol, "duration {}", a.duration());
    }
}

#[test]
fn zero_speed_weights_change_nothing_bit_for_bit() {
    let dmp = fit_n(
        &smooth_demo(&[0.0, 0.5], &[1.0, -0.5], &[0.3, -0.2], 0.8),
        7,
    );
    let m = Kernels::spaced(4, dmp.gains().alpha_x).unwrap();
    let with = dmp.clone().with_speed(SpeedProfile::neutral(m.clone()));
    for s in [
        Sampling::every_step(0.001),
        Sampling {
            every: 10,
            include_start: false,
            ..Sampling::every_step(0.001)
        },
    ] {
        assert_eq!(dmp.rollout(&s).unwrap(), with.rollout(&s).unwrap());
        // The cached shape policy and the speed policy at v = 0 render the same plan too.
        let shape = DmpPolicy::new(dmp.clone(), s).unwrap();
        assert_eq!(shape.plan(&dmp.theta()).unwrap(), dmp.rollout(&s).unwrap());
        let speed = SpeedPolicy::new(dmp.clone(), m.clone(), DEFAULT_NU_MIN, s).unwrap();
        assert_eq!(
            speed.plan(&Params::zeros(4)).unwrap(),
            dmp.rollout(&s).unwrap()
        );
    }
}

#[test]
fn rollouts_are_deterministic_and_step_matches_rollout() {
    let dmp = fit_n(
        &smooth_demo(&[0.0, 0.5], &[1.0, -0.5], &[0.3, -0.2], 0.8),
        7,
    );
    let s = Sampling::every_step(0.001);
    let a = dmp.rollout(&s).unwrap();
    assert_eq!(a, dmp.rollout(&s).unwrap());
    let mut state = dmp.initial_state();
    for k in 1..a.len() {
        dmp.step(&mut state, 0.001);
        assert_eq!(state.y[0], a.position[(k, 0)], "step {k}");
        assert_eq!(state.y[1], a.position[(k, 1)]);
        assert_eq!(state.x, a.phase[k]);
    }
}

#[test]
fn speed_profile_changes_duration_and_slows_where_nu_is_small() {
    let dmp = fit_n(&smooth_demo(&[0.0], &[1.0], &[0.2], 1.0), 8);
    let m = Kernels::spaced(5, dmp.gains().alpha_x).unwrap();
    let slow = dmp
        .clone()
        .with_speed(SpeedProfile::new(m, vec![-0.5; 5]).unwrap());
    let plan = slow.rollout(&Sampling::every_step(0.001)).unwrap();
    assert!(
        (plan.duration() - 2.0).abs() < 0.01,
        "ν = 0.5 doubles τ: {}",
        plan.duration()
    );
    // The fitted inverse map recovers v from sampled ν.
    let k = Kernels::spaced(5, 4.6).unwrap();
    let truth = SpeedProfile::new(k.clone(), vec![0.3, -0.2, 0.5, 0.0, -0.4]).unwrap();
    let x: Vec<f64> = (0..200).map(|i| (-4.6 * i as f64 / 199.0).exp()).collect();
    let nu: Vec<f64> = x.iter().map(|&x| truth.nu(x)).collect();
    let back = SpeedProfile::fit(k, &x, &nu).unwrap();
    for (a, b) in back.weights().iter().zip(truth.weights()) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }
}

#[test]
fn speed_profile_acceleration_is_the_derivative_of_velocity() {
    let dmp = fit_n(&smooth_demo(&[0.0], &[1.0], &[0.2], 1.0), 8);
    let m = Kernels::spaced(5, dmp.gains().alpha_x).unwrap();
    let varied = dmp.with_speed(SpeedProfile::new(m, vec![0.8, -0.3, 0.4, -0.2, 0.1]).unwrap());
    let p = varied.rollout(&Sampling::every_step(0.0001)).unwrap();
    for k in (100..p.len() - 100).step_by(500) {
        let fd = (p.velocity[(k + 1, 0)] - p.velocity[(k - 1, 0)]) / 0.0002;
        assert!(
            (fd - p.acceleration[(k, 0)]).abs() < 1e-2 * (1.0 + fd.abs()),
            "k {k}: {fd} vs {}",
            p.acceleration[(k, 0)]
        );
    }
}

#[test]
fn faer_and_clarabel_agree_and_constraints_bind() {
    let demo = smooth_demo(&[0.0, 0.5], &[1.0, -0.5], &[0.3, -0.2], 1.0);
    let mut opts = FitOptions::with_kernels(10).unwrap();
    opts.solver = Solver::Direct;
    let direct = fit(&demo, &opts).unwrap().theta();
    opts.solver = Solver::Qp;
    let qp = fit(&demo, &opts).unwrap().theta();
    let rel = (&direct - &qp).norm() / direct.norm();
    assert!(rel < 1e-8, "relative difference {rel}");

    // Box bounds bind: every weight within them, some at them.
    let (lo, hi) = (-50.0, 50.0);
    assert!(
        direct.amax() > hi,
        "test needs a fit that exceeds the bounds"
    );
    opts.constraints = Constraints::none().with_bounds(lo, hi);
    let boxed = fit(&demo, &opts).unwrap().theta();
    assert!(boxed.iter().all(|w| *w >= lo - 1e-6 && *w <= hi + 1e-6));
    assert!(
        boxed
            .iter()
            .any(|w| (w - hi).abs() < 1e-4 || (w - lo).abs() < 1e-4)
    );

    // Zero forcing at the end of the movement holds for every DOF.
    let k = opts.kernels.clone();
    let x_end = (-opts.gains.alpha_x).exp();
    opts.constraints = Constraints::none().zero_forcing_at(&k, x_end);
    let dmp = fit(&demo, &opts).unwrap();
    let g = {
        let mut g = vec![0.0; 10];
        k.forcing_into(x_end, &mut g);
        g
    };
    for d in 0..2 {
        let f: f64 = dmp
            .weights()
            .row(d)
            .iter()
            .zip(&g)
            .map(|(w, g)| w * g)
            .sum();
        assert!(f.abs() < 1e-6, "f(x_end) = {f} for DOF {d}");
    }
}

#[test]
fn bad_input_gives_typed_errors() {
    let t: Vec<f64> = (0..50).map(|k| k as f64 * 0.01).collect();
    let y = DMatrix::from_fn(50, 2, |k, j| (k + j) as f64 * 0.01);
    let mut nan = y.clone();
    nan[(7, 1)] = f64::NAN;
    assert!(matches!(
        Demo::from_positions(t.clone(), nan),
        Err(PolicyError::Invalid(direx_core::Invalid::NotFinite {
            what: "demo.y",
            index: 15,
            ..
        }))
    ));
    let mut inf_t = t.clone();
    inf_t[3] = f64::INFINITY;
    assert!(matches!(
        Demo::from_positions(inf_t, y.clone()),
        Err(PolicyError::Invalid(direx_core::Invalid::NotFinite {
            what: "t",
            index: 3,
            ..
        }))
    ));
    let mut back = t.clone();
    back[10] = back[9];
    assert!(matches!(
        Demo::from_positions(back, y.clone()),
        Err(PolicyError::NonIncreasingTime { index: 10, .. })
    ));
    assert!(matches!(
        Demo::from_positions(t[..40].to_vec(), y.clone()),
        Err(PolicyError::Invalid(direx_core::Invalid::Length { .. }))
    ));
    assert!(matches!(
        Demo::from_positions(vec![0.0], DMatrix::zeros(1, 1)),
        Err(PolicyError::ZeroDuration)
    ));
    let demo = Demo::from_positions(t.clone(), y.clone()).unwrap();
    assert!(matches!(
        fit(&demo, &FitOptions::with_kernels(60).unwrap()),
        Err(PolicyError::TooFewSamples {
            samples: 50,
            kernels: 60
        })
    ));
    // Kernels no sample activates make the regression singular.
    let mut opts = FitOptions::with_kernels(3).unwrap();
    opts.kernels = Kernels::new(vec![1.0, 0.5, 1e-9], vec![50.0, 50.0, 1e9]).unwrap();
    let short = Demo::from_positions(t[..10].to_vec(), y.rows(0, 10).into_owned()).unwrap();
    assert!(
        matches!(fit(&short, &opts), Err(PolicyError::SingularFit { .. })),
        "{:?}",
        fit(&short, &opts)
    );
    // The same through the QP solver, and a QP fit with as many samples as kernels.
    let mut qp = FitOptions::with_kernels(60).unwrap();
    qp.solver = Solver::Qp;
    assert!(matches!(
        fit(&demo, &qp),
        Err(PolicyError::TooFewSamples {
            samples: 50,
            kernels: 60
        })
    ));
    let mut square = FitOptions::with_kernels(50).unwrap();
    square.solver = Solver::Qp;
    assert!(
        fit(&demo, &square).is_ok(),
        "{:?}",
        fit(&demo, &square).err()
    );
    // Infeasible constraints: all weights in [1, 2] yet summing to 0.
    let mut opts = FitOptions::with_kernels(5).unwrap();
    opts.constraints = Constraints::none()
        .with_bounds(1.0, 2.0)
        .with_equality(vec![1.0; 5], 0.0);
    match fit(&demo, &opts) {
        Err(PolicyError::SolverFailed { status, .. }) => {
            assert!(status.contains("Infeasible"), "{status}")
        }
        other => panic!("expected infeasible, got {other:?}"),
    }
    opts.constraints = Constraints::none().with_bounds(2.0, 1.0);
    assert!(matches!(
        fit(&demo, &opts),
        Err(PolicyError::InvalidConstraints(_))
    ));
    // Zero durations and wrong sizes elsewhere.
    let k = Kernels::spaced(3, 4.6).unwrap();
    assert!(matches!(
        Dmp::zero(
            0.0,
            Gains::default(),
            k.clone(),
            DVector::zeros(1),
            DVector::zeros(1)
        ),
        Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "tau",
            ..
        }))
    ));
    let dmp = Dmp::zero(
        1.0,
        Gains::default(),
        k,
        DVector::zeros(2),
        DVector::zeros(2),
    )
    .unwrap();
    assert!(matches!(
        dmp.rollout(&Sampling {
            duration: Some(0.0),
            ..Sampling::every_step(0.01)
        }),
        Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "duration",
            ..
        }))
    ));
    assert!(matches!(
        dmp.rollout(&Sampling::every_step(f64::NAN)),
        Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "dt",
            ..
        }))
    ));
    let policy = DmpPolicy::new(dmp, Sampling::every_step(0.01)).unwrap();
    assert!(matches!(
        policy.plan(&Params::zeros(5)),
        Err(direx_core::Error::DimensionMismatch {
            expected: 6,
            found: 5,
            ..
        })
    ));
}

#[test]
fn json_round_trips_exactly_with_the_papers_field_names() {
    let dmp = fit_n(
        &smooth_demo(&[0.1, 0.5], &[1.0, -0.5], &[0.3, -0.2], 0.8),
        7,
    );
    let m = Kernels::spaced(4, dmp.gains().alpha_x).unwrap();
    let dmp = dmp.with_speed(SpeedProfile::new(m, vec![0.1, -0.2, 1.0 / 3.0, 0.0]).unwrap());
    let text = dmp.to_json();
    for key in [
        "\"tau\"",
        "\"alpha_z\"",
        "\"beta_z\"",
        "\"alpha_x\"",
        "\"centers\"",
        "\"widths\"",
        "\"weights\"",
        "\"goal\"",
        "\"start\"",
        "\"speed\"",
    ] {
        assert!(text.contains(key), "{key} missing");
    }
    let back = Dmp::from_json(&text).unwrap();
    assert_eq!(back, dmp);
    assert!(matches!(
        Dmp::from_json("{\"tau\": 1}"),
        Err(PolicyError::Malformed(_))
    ));
    let ragged = text.replacen("\"weights\": [\n    [", "\"weights\": [\n    [1.0, ", 1);
    assert!(
        matches!(Dmp::from_json(&ragged), Err(PolicyError::Malformed(m)) if m.contains("row 0")),
        "{:?}",
        Dmp::from_json(&ragged)
    );
}

/// The rollout runs the DOFs in vector lanes of a width chosen from the DOF count (padded,
/// and in chunks past 12 DOFs): every width and the chunked path must still match
/// [`Dmp::step`] bit for bit, and the speed-profile instance at v = 0 the plain one.
#[test]
fn every_lane_width_matches_stepping_bit_for_bit() {
    for dof in [1usize, 3, 5, 8, 10, 12, 13, 21] {
        let start: Vec<f64> = (0..dof).map(|d| 0.1 * d as f64).collect();
        let goal: Vec<f64> = (0..dof).map(|d| 1.0 - 0.07 * d as f64).collect();
        let bump: Vec<f64> = (0..dof).map(|d| 0.3 * (d as f64).cos()).collect();
        let dmp = fit_n(&smooth_demo(&start, &goal, &bump, 0.3), 6);
        let s = Sampling::every_step(0.001);
        let plan = dmp.rollout(&s).unwrap();
        let mut state = dmp.initial_state();
        for k in 1..plan.len() {
            dmp.step(&mut state, 0.001);
            for d in 0..dof {
                assert_eq!(
                    state.y[d].to_bits(),
                    plan.position[(k, d)].to_bits(),
                    "dof {d} of {dof}, step {k}"
                );
            }
        }
        let m = Kernels::spaced(3, dmp.gains().alpha_x).unwrap();
        let with = dmp.clone().with_speed(SpeedProfile::neutral(m));
        let other = with.rollout(&s).unwrap();
        let bits = |m: &DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&plan.position), bits(&other.position), "{dof} DOF");
        assert_eq!(bits(&plan.velocity), bits(&other.velocity), "{dof} DOF");
        assert_eq!(
            bits(&plan.acceleration),
            bits(&other.acceleration),
            "{dof} DOF"
        );
    }
}

/// Every instruction set the CPU offers gives the baseline's bits, with and without a
/// speed profile, for every lane width and chunk boundary, recording every step or a
/// stride of them (so that the last block of recorded samples is partial); a set the CPU
/// lacks is an error, not a crash.
#[test]
fn every_instruction_set_gives_the_baseline_bits() {
    let bits = |m: &DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let available = Isa::available();
    assert_eq!(available[0], Isa::Baseline);
    assert!(available.contains(&Isa::best()));
    let samplings = [
        Sampling::every_step(0.001),
        Sampling {
            every: 3,
            include_start: false,
            ..Sampling::every_step(0.001)
        },
        Sampling {
            every: 7,
            duration: Some(0.8137),
            ..Sampling::every_step(0.001)
        },
    ];
    for dof in [1usize, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12, 13, 21, 25] {
        let start: Vec<f64> = (0..dof).map(|d| 0.1 * d as f64).collect();
        let goal: Vec<f64> = (0..dof).map(|d| 1.0 - 0.07 * d as f64).collect();
        let bump: Vec<f64> = (0..dof).map(|d| 0.3 * (d as f64).cos()).collect();
        let plain = fit_n(&smooth_demo(&start, &goal, &bump, 0.3), 6);
        let m = Kernels::spaced(3, plain.gains().alpha_x).unwrap();
        let speed = SpeedProfile::new(m, vec![0.4, -0.3, 0.2]).unwrap();
        for (dmp, s) in [plain.clone(), plain.with_speed(speed)]
            .into_iter()
            .flat_map(|d| samplings.iter().map(move |s| (d.clone(), s)))
        {
            let base = dmp.rollout_on(s, Isa::Baseline).unwrap();
            for &isa in &available {
                let plan = dmp.rollout_on(s, isa).unwrap();
                let what = format!("{isa:?}, {dof} DOF, every {}", s.every);
                assert_eq!(bits(&base.position), bits(&plan.position), "{what}");
                assert_eq!(bits(&base.velocity), bits(&plan.velocity), "{what}");
                assert_eq!(bits(&base.acceleration), bits(&plan.acceleration), "{what}");
                assert_eq!(base.time, plan.time, "{what}");
                assert_eq!(base.phase, plan.phase, "{what}");
            }
        }
    }
    for isa in [Isa::Avx2, Isa::Avx512] {
        if !isa.is_available() {
            let dmp = fit_n(&smooth_demo(&[0.0], &[1.0], &[0.2], 0.3), 6);
            let err = dmp
                .rollout_on(&Sampling::every_step(0.001), isa)
                .unwrap_err();
            assert!(err.to_string().contains("isa"), "{err}");
        }
    }
}

/// PI² asks for the activations at the phase stamps of the plans; the policy copies them
/// from its phase cache there, and must give exactly what evaluating the kernels gives,
/// on the grid and off it.
#[test]
fn cached_activations_equal_evaluated_ones() {
    use direx_core::LinearBasis;
    let dmp = fit_n(
        &smooth_demo(&[0.0, 0.5], &[1.0, -0.5], &[0.3, -0.2], 0.8),
        7,
    );
    let sampling = Sampling {
        every: 10,
        include_start: false,
        ..Sampling::every_step(0.001)
    };
    let policy = DmpPolicy::new(dmp.clone(), sampling).unwrap();
    let plan = policy.plan(&dmp.theta()).unwrap();
    // The plan's own grid, then the same shifted off it, then out of order.
    let off_grid: Vec<f64> = plan.phase.iter().map(|x| x * (1.0 + 1e-9)).collect();
    let mixed = [plan.phase[3], 1.0, plan.phase[0], 0.5, plan.phase[40], 1e-9];
    for grid in [&plan.phase[..], &off_grid[..], &mixed[..]] {
        let mut cached = vec![0.0; grid.len() * 7];
        policy.activations_grid_into(grid, &mut cached);
        for (x, c) in grid.iter().zip(cached.chunks_exact(7)) {
            let mut direct = vec![0.0; 7];
            dmp.kernels().forcing_into(*x, &mut direct);
            assert_eq!(c, &direct[..], "phase {x}");
        }
    }
}

/// One step of [`reference_euler`]: t, x, y, ẏ, ÿ.
type Sample = (f64, f64, Vec<f64>, Vec<f64>, Vec<f64>);

/// Eqs. (2)–(6) and (9)–(11) integrated by explicit Euler, written out directly from the
/// module docs and independently of the library's integrator: (t, x, y, ẏ, ÿ) per step.
// Indices d (DOF), i (kernel), j (speed kernel) as in the equations.
#[allow(clippy::needless_range_loop)]
fn reference_euler(dmp: &Dmp, dt: f64, steps_at_nu_1: usize) -> Vec<Sample> {
    let Gains {
        alpha_z,
        beta_z,
        alpha_x,
    } = dmp.gains();
    let tau = dmp.tau();
    let (c, h) = (dmp.kernels().centers(), dmp.kernels().widths());
    let w = dmp.weights();
    // ν(x) = 1 + Σ v_j Ψ_j/ΣΨ and its slope by the quotient rule.
    let nu_of = |x: f64| -> (f64, f64) {
        let Some(s) = dmp.speed() else {
            return (1.0, 0.0);
        };
        let (sc, sh, v) = (s.kernels().centers(), s.kernels().widths(), s.weights());
        let psi: Vec<f64> = (0..sc.len())
            .map(|j| (-sh[j] * (x - sc[j]).powi(2)).exp())
            .collect();
        let dpsi: Vec<f64> = (0..sc.len())
            .map(|j| -2.0 * sh[j] * (x - sc[j]) * psi[j])
            .collect();
        let (s0, s1): (f64, f64) = (psi.iter().sum(), dpsi.iter().sum());
        let nu = 1.0 + (0..v.len()).map(|j| v[j] * psi[j] / s0).sum::<f64>();
        let slope = (0..v.len())
            .map(|j| v[j] * (dpsi[j] * s0 - psi[j] * s1) / (s0 * s0))
            .sum::<f64>();
        (nu, slope)
    };
    let mut x_end = 1.0;
    for _ in 0..steps_at_nu_1 {
        x_end += dt * (-alpha_x * x_end / tau);
    }
    let dof = dmp.dof();
    let (mut x, mut y, mut z) = (1.0f64, dmp.start().to_vec(), vec![0.0; dof]);
    let mut out = Vec::new();
    for n in 0.. {
        let (nu, slope) = nu_of(x);
        let xdot = -nu * alpha_x * x / tau;
        let psi: Vec<f64> = (0..c.len())
            .map(|i| (-h[i] * (x - c[i]).powi(2)).exp())
            .collect();
        let sum: f64 = psi.iter().sum();
        let mut zdot = vec![0.0; dof];
        let mut ydot = vec![0.0; dof];
        let mut ydd = vec![0.0; dof];
        for d in 0..dof {
            let f = (0..c.len()).map(|i| w[(d, i)] * psi[i]).sum::<f64>() / sum * x;
            zdot[d] = nu * (alpha_z * (beta_z * (dmp.goal()[d] - y[d]) - z[d]) + f) / tau;
            ydot[d] = nu * z[d] / tau;
            ydd[d] = (nu * zdot[d] + slope * xdot * z[d]) / tau;
        }
        out.push((n as f64 * dt, x, y.clone(), ydot.clone(), ydd));
        let last = match dmp.speed() {
            None => n == steps_at_nu_1,
            Some(_) => x <= x_end,
        };
        if last {
            break;
        }
        for d in 0..dof {
            y[d] += dt * ydot[d];
            z[d] += dt * zdot[d];
        }
        x += dt * xdot;
    }
    out
}

#[allow(clippy::needless_range_loop)]
fn assert_matches_reference(dmp: &Dmp, dt: f64) {
    let plan = dmp.rollout(&Sampling::every_step(dt)).unwrap();
    let steps = (dmp.tau() / dt).round() as usize;
    let reference = reference_euler(dmp, dt, steps);
    assert_eq!(plan.len(), reference.len());
    let close = |a: f64, b: f64, what: &str, n: usize| {
        assert!(
            (a - b).abs() <= 1e-10 * (1.0 + b.abs()),
            "{what} at step {n}: {a} vs {b}"
        );
    };
    let mut state = dmp.initial_state();
    for (n, (t, x, y, yd, ydd)) in reference.iter().enumerate() {
        // Stepping by hand walks the same states.
        close(state.t, *t, "stepped t", n);
        close(state.x, *x, "stepped x", n);
        for d in 0..dmp.dof() {
            close(state.y[d], y[d], "stepped y", n);
        }
        dmp.step(&mut state, dt);
        close(plan.time[n], *t, "t", n);
        close(plan.phase[n], *x, "x", n);
        for d in 0..dmp.dof() {
            close(plan.position[(n, d)], y[d], "y", n);
            close(plan.velocity[(n, d)], yd[d], "ẏ", n);
            close(plan.acceleration[(n, d)], ydd[d], "ÿ", n);
        }
    }
}

#[test]
fn rollout_is_the_explicit_euler_integration_of_the_formulation() {
    let dmp = fit_n(
        &smooth_demo(
            &[0.0, 0.5, -0.25],
            &[1.0, -0.5, 0.75],
            &[0.3, -0.2, 0.5],
            0.8,
        ),
        9,
    );
    assert_matches_reference(&dmp, 0.002);
    // With a speed profile: ν, ν̇ in the acceleration, and the stop at the plain end phase.
    let m = Kernels::spaced(5, dmp.gains().alpha_x).unwrap();
    let varied = dmp.with_speed(SpeedProfile::new(m, vec![0.8, -0.3, 0.4, -0.2, 0.1]).unwrap());
    assert_matches_reference(&varied, 0.002);
    // Two DOFs (one full chunk of lanes) and gains other than the defaults.
    let gains = Gains {
        alpha_z: 16.0,
        beta_z: 3.0,
        alpha_x: 3.0,
    };
    let options = FitOptions {
        gains,
        kernels: Kernels::spaced(6, gains.alpha_x).unwrap(),
        ..FitOptions::with_kernels(6).unwrap()
    };
    let two = fit(
        &smooth_demo(&[0.2, -0.4], &[0.9, 0.1], &[0.25, -0.3], 1.2),
        &options,
    )
    .unwrap();
    assert_eq!(two.gains(), gains);
    assert_matches_reference(&two, 0.002);
}

#[test]
fn unforced_dmp_follows_the_critically_damped_closed_form_at_first_order() {
    // f = 0, β_z = α_z/4: τ²ÿ + α_z τ ẏ + α_z β_z (y − g) = 0, ẏ(0) = 0, so
    // y(t) = g + (y₀ − g)(1 + ω t) e^(−ω t) with ω = α_z/(2τ).
    let (tau, y0, g) = (1.5, 0.25, -1.0);
    let gains = Gains::default();
    let k = Kernels::spaced(4, gains.alpha_x).unwrap();
    let dmp = Dmp::zero(
        tau,
        gains,
        k,
        DVector::from_vec(vec![y0]),
        DVector::from_vec(vec![g]),
    )
    .unwrap();
    let omega = gains.alpha_z / (2.0 * tau);
    let max_error = |dt: f64| {
        let plan = dmp.rollout(&Sampling::every_step(dt)).unwrap();
        plan.time
            .iter()
            .zip(plan.position.column(0).iter())
            .map(|(t, y)| (y - (g + (y0 - g) * (1.0 + omega * t) * (-omega * t).exp())).abs())
            .fold(0.0, f64::max)
    };
    let (coarse, fine) = (max_error(4e-4), max_error(2e-4));
    // Explicit Euler's global error: small, and halved with the step.
    assert!(coarse < 2e-3 * (y0 - g).abs(), "error {coarse}");
    let ratio = coarse / fine;
    assert!(
        (ratio - 2.0).abs() < 0.05,
        "error ratio {ratio} ({coarse} / {fine})"
    );
}

#[test]
fn sparse_sampling_records_every_kth_step_of_the_same_integration() {
    let dmp = fit_n(
        &smooth_demo(&[0.0, 0.5], &[1.0, -0.5], &[0.3, -0.2], 0.8),
        7,
    );
    let dt = 0.001;
    let all = dmp.rollout(&Sampling::every_step(dt)).unwrap();
    for include_start in [false, true] {
        let sparse = dmp
            .rollout(&Sampling {
                every: 10,
                include_start,
                ..Sampling::every_step(dt)
            })
            .unwrap();
        let first = if include_start { 0 } else { 10 };
        assert_eq!(
            sparse.len(),
            (all.len() - 1) / 10 + usize::from(include_start)
        );
        for r in 0..sparse.len() {
            let n = first + 10 * r;
            assert_eq!(sparse.time[r], n as f64 * dt);
            assert_eq!(sparse.phase[r], all.phase[n]);
            assert_eq!(sparse.position.row(r), all.position.row(n), "row {r}");
            assert_eq!(
                sparse.acceleration.row(r),
                all.acceleration.row(n),
                "row {r}"
            );
        }
    }
}

#[test]
fn the_euler_stability_check_uses_dt_over_tau() {
    let k = Kernels::spaced(3, Gains::default().alpha_x).unwrap();
    let dmp = |tau: f64| {
        Dmp::zero(
            tau,
            Gains::default(),
            k.clone(),
            DVector::from_vec(vec![0.0]),
            DVector::from_vec(vec![1.0]),
        )
        .unwrap()
    };
    // α_z dt/τ = 25 · 0.005/0.1 = 1.25 > 1: refused; 25 · 0.05/10 = 0.125: fine.
    assert!(matches!(
        dmp(0.1).rollout(&Sampling::every_step(0.005)),
        Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "nu * dt / tau",
            ..
        }))
    ));
    assert!(dmp(10.0).rollout(&Sampling::every_step(0.05)).is_ok());
}

#[test]
fn at_the_speed_floor_the_run_lasts_tau_over_nu_min() {
    // ν = 1 − 0.9 = 0.1 everywhere, floored at ν_min = 0.5: twice as long, and the run still
    // reaches the plain DMP's end phase.
    let dmp = fit_n(&smooth_demo(&[0.0], &[1.0], &[0.2], 1.0), 6);
    let m = Kernels::spaced(4, dmp.gains().alpha_x).unwrap();
    let floored = dmp.clone().with_speed(
        SpeedProfile::new(m, vec![-0.9; 4])
            .unwrap()
            .with_nu_min(0.5)
            .unwrap(),
    );
    let dt = 0.001;
    let plain = dmp.rollout(&Sampling::every_step(dt)).unwrap();
    let slow = floored.rollout(&Sampling::every_step(dt)).unwrap();
    // Euler's phase at half speed needs a relative ≈ α_x dt/4 more steps than twice the
    // plain run's.
    let tol = dmp.gains().alpha_x * dt + 2.0 * dt;
    assert!((slow.duration() - 2.0).abs() <= tol, "{}", slow.duration());
    let end = plain.phase[plain.len() - 1];
    assert!(slow.phase[slow.len() - 1] <= end);
    assert!(slow.phase[slow.len() - 2] > end);
}

#[test]
fn the_euler_check_accepts_exactly_the_stable_resolved_steps() {
    use direx_policies::dmp::check_euler;
    let g = Gains::default();
    // Critically damped α_z = 25: b α_z = 1 (b = 0.04) is the largest step allowed, with
    // a double eigenvalue 1/2 of the step matrix; beyond it the step is refused.
    assert!(check_euler(0.04, g).is_ok());
    assert!(check_euler(0.0401, g).is_err());
    assert!(check_euler(f64::NAN, g).is_err());
    // The phase's own step: b α_x < 1, whatever the transformation system allows.
    let slow_z = Gains {
        alpha_z: 1.0,
        beta_z: 0.25,
        alpha_x: 10.0,
    };
    assert!(check_euler(0.099, slow_z).is_ok());
    let e = check_euler(0.1, slow_z).unwrap_err().to_string();
    assert!(e.contains("phase"), "{e}");
    // Under-damped α_z = 2, β_z = 4 at b = 0.25: det = 1 − b α_z + b² α_z β_z = 1, complex
    // eigenvalues on the unit circle: not stable. At b = 0.24 they are inside.
    let under = Gains {
        alpha_z: 2.0,
        beta_z: 4.0,
        alpha_x: 0.1,
    };
    let e = check_euler(0.25, under).unwrap_err().to_string();
    assert!(e.contains("stable"), "{e}");
    assert!(check_euler(0.24, under).is_ok());
    // Slow and stiff, α_z = 0.5, β_z = 4 at b = 0.59: det = 1.4012, complex eigenvalues of
    // modulus 1.18 (the discriminant is negative by a margin of 2.7).
    let stiff = Gains {
        alpha_z: 0.5,
        beta_z: 4.0,
        alpha_x: 0.1,
    };
    assert!(check_euler(0.59, stiff).is_err());
    // Over-damped α_z = 4, β_z = 0.1 at b α_z = 1: real eigenvalues inside the unit circle.
    assert!(
        check_euler(
            0.25,
            Gains {
                alpha_z: 4.0,
                beta_z: 0.1,
                alpha_x: 0.1
            }
        )
        .is_ok()
    );
}

#[test]
fn runs_are_bounded_before_integrating_and_an_overflow_is_named() {
    let k = Kernels::spaced(3, Gains::default().alpha_x).unwrap();
    let one = |w: f64| {
        Dmp::new(
            1.0,
            Gains::default(),
            k.clone(),
            DMatrix::from_element(1, 3, w),
            DVector::from_vec(vec![0.0]),
            DVector::from_vec(vec![1.0]),
        )
        .unwrap()
    };
    // A speed floor so low that the longest run would exceed the step limit.
    let m = Kernels::spaced(3, Gains::default().alpha_x).unwrap();
    let crawling = one(0.0).with_speed(
        SpeedProfile::new(m, vec![0.0; 3])
            .unwrap()
            .with_nu_min(1e-6)
            .unwrap(),
    );
    assert!(matches!(
        crawling.rollout(&Sampling::every_step(0.001)),
        Err(PolicyError::Invalid(direx_core::Invalid::Setting {
            name: "nu_min",
            ..
        }))
    ));
    // At the default floor ν_min = 0.05 a 10⁵-step run may last up to 2·10⁶ steps: inside
    // the 10⁷-step limit, so it runs.
    let m = Kernels::spaced(3, Gains::default().alpha_x).unwrap();
    let profiled = one(0.0).with_speed(SpeedProfile::new(m, vec![0.0; 3]).unwrap());
    let plan = profiled.rollout(&Sampling {
        every: 100,
        ..Sampling::every_step(1e-5)
    });
    assert_eq!(plan.map(|p| p.len()).ok(), Some(1001));
    // A million steps recorded every thousandth: well inside every table limit.
    let long = one(1.0)
        .rollout(&Sampling {
            every: 1000,
            ..Sampling::every_step(1e-6)
        })
        .unwrap();
    assert_eq!(long.len(), 1001);
    // A start and goal so far apart that the spring force overflows: an error naming the
    // sample.
    let far = Dmp::zero(
        1.0,
        Gains::default(),
        k.clone(),
        DVector::from_vec(vec![-1e308]),
        DVector::from_vec(vec![1e308]),
    )
    .unwrap();
    let e = far.rollout(&Sampling::every_step(0.001)).err();
    assert!(
        matches!(e, Some(PolicyError::NonFiniteRollout { .. })),
        "{:?}",
        e.map(|e| e.to_string())
    );
}

#[test]
fn the_speed_bound_is_one_plus_the_largest_weight_or_the_floor() {
    let k = Kernels::spaced(3, 4.6).unwrap();
    let profile = SpeedProfile::new(k.clone(), vec![0.3, -0.2, 0.5]).unwrap();
    assert_eq!(profile.nu_bound(), 1.5);
    // No phase exceeds it: the normalised kernels weigh the weights convexly.
    for i in 0..=1000 {
        let x = (-4.6 * i as f64 / 1000.0).exp();
        assert!(profile.nu(x) <= 1.5);
    }
    let slow = SpeedProfile::new(k.clone(), vec![-0.5, -0.9, -0.7]).unwrap();
    assert_eq!(slow.nu_bound(), 1.0);
    let floored = slow.with_nu_min(2.0).unwrap();
    assert_eq!(floored.nu_bound(), 2.0);
    assert_eq!(floored.nu(0.5), 2.0);
}

#[test]
fn a_stored_speed_profile_with_the_wrong_number_of_weights_is_refused_at_rollout() {
    let dmp = fit_n(&smooth_demo(&[0.0], &[1.0], &[0.2], 1.0), 8);
    let k = Kernels::spaced(3, dmp.gains().alpha_x).unwrap();
    let mut stored =
        serde_json::to_value(SpeedProfile::new(k, vec![0.1, 0.2, 0.3]).unwrap()).unwrap();
    stored["weights"].as_array_mut().unwrap().pop();
    let broken: SpeedProfile = serde_json::from_value(stored).unwrap();
    let err = dmp
        .with_speed(broken)
        .rollout(&Sampling::every_step(0.001))
        .unwrap_err()
        .to_string();
    assert!(err.contains("speed weights"), "{err}");
}

#[test]
fn one_sided_and_equal_bounds_are_constraints_the_default_solver_keeps() {
    let demo = smooth_demo(&[0.0, 0.5], &[1.0, -0.5], &[0.3, -0.2], 1.0);
    let mut opts = FitOptions::with_kernels(10).unwrap();
    assert_eq!(opts.solver, Solver::Auto);
    let free = fit(&demo, &opts).unwrap().theta();
    let (lo, hi) = (free.min(), free.max());
    let mid = 0.5 * (lo + hi);
    for (constraints, inside) in [
        (
            Constraints {
                lower: Some(mid),
                ..Constraints::none()
            },
            (|w: f64, b: f64| w >= b - 1e-6) as fn(f64, f64) -> bool,
        ),
        (
            Constraints {
                upper: Some(mid),
                ..Constraints::none()
            },
            |w: f64, b: f64| w <= b + 1e-6,
        ),
    ] {
        assert!(!constraints.is_empty());
        opts.constraints = constraints;
        let bounded = fit(&demo, &opts).unwrap().theta();
        assert!(bounded.iter().all(|w| inside(*w, mid)), "{bounded:?}");
        assert!(bounded.iter().any(|w| (w - mid).abs() < 1e-4));
    }
    // Equal bounds pin every weight.
    opts.constraints = Constraints::none().with_bounds(1.5, 1.5);
    let pinned = fit(&demo, &opts).unwrap().theta();
    assert!(pinned.iter().all(|w| (w - 1.5).abs() < 1e-6), "{pinned:?}");
    assert!(Constraints::none().is_empty());
    assert!(
        !Constraints::none()
            .with_equality(vec![0.0; 10], 0.0)
            .is_empty()
    );
}

/// A plan rendered into a reused plan is the allocated plan to the bit, whatever the reused
/// plan held before (larger, smaller, another policy's), and keeps the reused storage when
/// it is large enough; after an error it holds no samples.
#[test]
fn plan_into_reuses_storage_and_equals_plan() {
    let small = fit_n(&smooth_demo(&[0.0], &[1.0], &[0.2], 0.5), 5);
    let large = fit_n(
        &smooth_demo(&[0.0, 0.5, 1.0], &[1.0, -0.5, 2.0], &[0.3, -0.2, 0.1], 1.2),
        9,
    );
    let sampling = Sampling::every_step(0.001);
    let (ps, pl) = (
        DmpPolicy::new(small.clone(), sampling).unwrap(),
        DmpPolicy::new(large.clone(), sampling).unwrap(),
    );
    let mut reused = Plan::empty();
    for (policy, theta) in [
        (&pl, large.theta()),
        (&ps, small.theta()),
        (&pl, large.theta() * 1.5),
        (&ps, small.theta() * -0.5),
    ] {
        let before = reused.position.as_ptr();
        let had = reused.position.len();
        policy.plan_into(&theta, &mut reused).unwrap();
        assert_eq!(reused, policy.plan(&theta).unwrap());
        if had >= reused.position.len() {
            assert_eq!(reused.position.as_ptr(), before, "storage kept");
        }
    }
    assert!(pl.plan_into(&Params::zeros(3), &mut reused).is_err());
    assert!(reused.is_empty() && reused.position.is_empty());
    // A start and goal so far apart that the rollout overflows.
    pl.plan_into(&large.theta(), &mut reused).unwrap();
    let far = Dmp::zero(
        1.0,
        Gains::default(),
        large.kernels().clone(),
        DVector::from_vec(vec![-1e308; 3]),
        DVector::from_vec(vec![1e308; 3]),
    )
    .unwrap();
    let far = DmpPolicy::new(far, sampling).unwrap();
    assert!(far.plan_into(&large.theta(), &mut reused).is_err());
    assert!(reused.is_empty());
}
