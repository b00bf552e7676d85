//! The cup task beside its code: the path and the demonstration against their derivatives,
//! the slosh mode's frequency and elevation by their formulas, the sensor and the cost of
//! eq. (22) window by window, and both directed explorers' steps worked out from a trial.

use direx_core::{
    Exploration, ExploreContext, Explorer, History, IlcModel, Params, Plan, ProposalId, Trial,
};
use direx_policies::quadratic_program;
use direx_tasks::cup::{
    Cup, CupConfig, LEVEL, LevelIlc, Liquid, ModelIlc, Screened, XI, demonstration, path,
};
use nalgebra::DMatrix;
use std::sync::Arc;

fn cup_with(change: impl FnOnce(&mut CupConfig)) -> Cup {
    let mut c = CupConfig::default();
    change(&mut c);
    Cup::new(c.check().unwrap()).unwrap()
}

fn trial_of(cup: &Cup, theta: &Params) -> Trial {
    let outcome = cup.evaluate(theta).unwrap().outcome;
    Trial {
        id: ProposalId {
            series: 0,
            index: 3,
        },
        iteration: 1,
        theta: theta.clone(),
        base: theta.clone(),
        exploration: Exploration::Directed,
        total: outcome.total(),
        outcome,
    }
}

/// A still plan of `n` steps of 1 ms whose phase falls linearly from 1 to 0.005, with the
/// accelerations `accel(step)`.
fn plan(n: usize, accel: impl Fn(usize) -> [f64; 3]) -> Plan {
    Plan {
        time: (0..n).map(|k| k as f64 * 0.001).collect(),
        phase: (0..n)
            .map(|k| 1.0 - 0.995 * k as f64 / (n - 1) as f64)
            .collect(),
        position: DMatrix::zeros(n, 3),
        velocity: DMatrix::zeros(n, 3),
        acceleration: DMatrix::from_fn(n, 3, |k, a| accel(k)[a]),
    }
}

#[test]
fn the_path_is_its_formula_and_its_derivatives_are_the_differences() {
    let [start, _, _] = path(0.0);
    let [end, _, _] = path(1.0);
    let close = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol;
    assert!(start.iter().all(|v| v.abs() < 1e-15));
    assert!(close(end[0], 0.6, 1e-15) && close(end[1], 0.2, 1e-15) && close(end[2], 0.0, 1e-15));
    let [mid, _, _] = path(0.5);
    assert!(close(mid[1], 0.1, 1e-15) && close(mid[2], 0.1, 1e-15));
    let h = 1e-6;
    for s in [0.1, 0.37, 0.8] {
        let [_, dp, ddp] = path(s);
        let ([pp, dpp, _], [pm, dpm, _]) = (path(s + h), path(s - h));
        for j in 0..3 {
            assert!(
                close(dp[j], (pp[j] - pm[j]) / (2.0 * h), 1e-8),
                "dp/ds at {s}"
            );
            assert!(
                close(ddp[j], (dpp[j] - dpm[j]) / (2.0 * h), 1e-7),
                "d²p/ds² at {s}"
            );
        }
        // s is the normalised arc length: |p'(s)| is the same everywhere.
        let speed = dp.iter().map(|v| v * v).sum::<f64>().sqrt();
        let speed0 = path(0.0)[1].iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(close(speed, speed0, 1e-14));
    }
}

#[test]
fn the_demonstration_runs_the_path_with_minimum_jerk_timing() {
    let demo = demonstration(3.0, 0.001).unwrap();
    let (t, y, yd, ydd) = (
        demo.time(),
        demo.positions(),
        demo.velocities(),
        demo.accelerations(),
    );
    assert_eq!(t.len(), 3001);
    assert_eq!(t[0], 0.0);
    assert_eq!(t[3000], 3.0);
    // Minimum jerk: s(T/2) = 1/2, at rest at both ends.
    let half = path(0.5)[0];
    for j in 0..3 {
        assert!((y[(1500, j)] - half[j]).abs() < 1e-12);
        assert!(yd[(0, j)].abs() < 1e-15 && yd[(3000, j)].abs() < 1e-12);
        assert!(ydd[(0, j)].abs() < 1e-15 && ydd[(3000, j)].abs() < 1e-12);
    }
    // The derivative columns are the positions' and velocities' central differences.
    for k in [200, 1100, 2700] {
        for j in 0..3 {
            let v = (y[(k + 1, j)] - y[(k - 1, j)]) / 0.002;
            let a = (yd[(k + 1, j)] - yd[(k - 1, j)]) / 0.002;
            assert!((yd[(k, j)] - v).abs() < 1e-6, "velocity {k} {j}");
            assert!((ydd[(k, j)] - a).abs() < 1e-5, "acceleration {k} {j}");
        }
    }
    assert_eq!(demonstration(2.0, 0.01).unwrap().time().len(), 201);
}

#[test]
fn the_slosh_mode_has_the_tanks_frequency_and_wall_elevation() {
    let l = Liquid::default();
    let g = 9.81;
    let want = (g * 1.841184 / 0.035 * (1.841184 * 0.09 / 0.035_f64).tanh()).sqrt();
    assert!((l.omega(g) - want).abs() < 1e-12);
    assert!((l.elevation_per_radian() - 2.0 / (XI * XI - 1.0) * 0.035).abs() < 1e-15);
    // A shallower fill is slower; the cup's ω is its plant's.
    let shallow = Liquid { fill: 0.02, ..l };
    assert!(shallow.omega(g) < l.omega(g));
    let c = CupConfig {
        plant: shallow,
        ..CupConfig::default()
    };
    assert_eq!(c.omega(), shallow.omega(9.81));
}

#[test]
fn the_sensor_reads_the_resultant_tilt_of_both_axes_from_rest() {
    let cup = cup_with(|_| ());
    let n = 400;
    let x = cup.levels(&plan(n, |k| [if k == 10 { 50.0 } else { 0.0 }, 0.0, 0.0]));
    let y = cup.levels(&plan(n, |k| [0.0, if k == 10 { 80.0 } else { 0.0 }, 0.0]));
    let both = cup.levels(&plan(
        n,
        |k| {
            if k == 10 { [50.0, 80.0, 0.0] } else { [0.0; 3] }
        },
    ));
    let vertical = cup.levels(&plan(n, |k| [0.0, 0.0, if k == 10 { 80.0 } else { 0.0 }]));
    assert_eq!(x.len(), n);
    // Under a held acceleration a the liquid settles at φ = −a/g: the wall stands
    // k R a/g above rest, k = 2/(ξ² − 1).
    let damped = cup_with(|c| c.plant.zeta = 0.9);
    let held = damped.levels(&plan(3000, |_| [0.5, 0.0, 0.0]));
    let want = 2.0 / (XI * XI - 1.0) * 0.035 * 0.5 / 9.81;
    assert!(
        (held[2999] - want).abs() < 1e-9 * want,
        "{} vs {want}",
        held[2999]
    );
    // Reading k is taken before step k's acceleration acts.
    assert!(x[..=10].iter().all(|&v| v == 0.0));
    assert!(x[11] > 0.0);
    for k in 0..n {
        let r = x[k].hypot(y[k]);
        assert!((both[k] - r).abs() <= 1e-12 * r.max(1e-300), "reading {k}");
        assert_eq!(vertical[k], 0.0, "the lift does not tilt the liquid");
    }
}

#[test]
fn each_window_costs_gamma_when_its_highest_reading_reaches_the_ring() {
    let cup = cup_with(|_| ());
    let p = plan(250, |k| [if k == 55 { 300.0 } else { 0.0 }, 0.0, 0.0]);
    let levels = cup.levels(&p);
    let run = cup.score(&p).unwrap();
    let o = &run.outcome;
    let peaks: Vec<f64> = levels
        .chunks(10)
        .map(|w| w.iter().copied().fold(0.0, f64::max))
        .collect();
    assert_eq!(o.signals[LEVEL].values.as_slice(), peaks.as_slice());
    let deviation = &o.signals[direx_core::signal::ILC_DEVIATION].values;
    let mut spills = 0;
    for (w, &peak) in peaks.iter().enumerate() {
        let spilled = peak >= 0.012;
        spills += usize::from(spilled);
        assert_eq!(o.costs[w], if spilled { 10.0 } else { 0.0 }, "window {w}");
        // b = U − U₀ with U = 9 V on a spill, 0 V otherwise.
        assert_eq!(deviation[w], if spilled { 4.0 } else { -5.0 });
        assert_eq!(o.phase[w], p.phase[10 * w]);
    }
    assert!(
        spills >= 2,
        "the kick must spill for the test to mean something"
    );
    assert_eq!(run.spill_windows, spills);
    let (step, peak) = levels
        .iter()
        .copied()
        .enumerate()
        .fold((0, 0.0), |b, (k, l)| if l > b.1 { (k, l) } else { b });
    assert_eq!((run.peak_step, run.peak_level), (step, peak));
    assert!(step > 55);
    let part = |name: &str| o.parts.iter().find(|p| p.name == name).unwrap().value;
    assert_eq!(part("peak_level"), peak);
    assert_eq!(part("spill_windows"), spills as f64);
    assert_eq!(part("duration"), run.duration);
    assert_eq!(o.terminal, 50.0 * run.duration);
    // The ring met exactly counts as a spill: a ring at the peak reading spills its window.
    let at_peak = cup_with(|c| c.ring = peak);
    let run = at_peak.score(&p).unwrap();
    assert_eq!(run.spill_windows, 1);
    assert_eq!(run.outcome.costs[step / 10], 10.0);
    // Other weights, sensor and threshold: the cost and the deviation follow them.
    let other = cup_with(|c| {
        c.gamma = 3.0;
        c.sensor_high = 7.0;
        c.u0 = 2.0;
        c.duration_weight = 20.0;
        c.window = 25;
    });
    let run = other.score(&p).unwrap();
    assert_eq!(run.outcome.costs.len(), 10);
    assert!(run.outcome.costs.iter().all(|&c| c == 0.0 || c == 3.0));
    let dev = &run.outcome.signals[direx_core::signal::ILC_DEVIATION].values;
    assert!(dev.iter().all(|&d| d == 5.0 || d == -2.0));
    assert!(dev.iter().any(|&d| d == 5.0));
    assert_eq!(run.outcome.terminal, 20.0 * run.duration);
}

#[test]
fn the_motions_end_is_where_the_phase_crosses_and_a_plan_that_never_does_is_refused() {
    let cup = cup_with(|_| ());
    let p = plan(250, |_| [0.0; 3]);
    // The phase falls by 0.995/249 a step and crosses 0.01 between steps 247 and 248.
    let run = cup.score(&p).unwrap();
    let per = 0.995 / 249.0;
    let crossing = (1.0 - 0.01) / per * 0.001;
    assert!(
        (run.duration - crossing).abs() < 1e-9,
        "{} vs {crossing}",
        run.duration
    );
    assert_eq!(run.spill_windows, 0);
    // A still cup never tilts: its peak is the first reading.
    assert_eq!((run.peak_step, run.peak_level), (0, 0.0));
    // The task's run is the score's outcome.
    let mut rng = direx_core::StreamId::ORIGIN.rng(direx_core::Purpose::Task);
    let moving = plan(250, |k| [if k == 30 { 200.0 } else { 0.0 }, 0.0, 0.0]);
    let outcome = direx_core::Task::run(&cup, &moving, &Params::zeros(10), &mut rng).unwrap();
    assert_eq!(outcome, cup.score(&moving).unwrap().outcome);
    let mut never = p.clone();
    never.phase.iter_mut().for_each(|x| *x = x.max(0.5));
    assert!(cup.score(&never).is_err());
    let wild = plan(250, |k| [if k == 3 { 1e300 } else { 0.0 }, 1e300, 0.0]);
    let err = cup.score(&wild).unwrap_err().to_string();
    assert!(err.contains("peak level"), "{err}");
}

#[test]
fn the_model_levels_are_the_nominal_liquids_window_peaks() {
    let p = plan(300, |k| [if k == 20 { 100.0 } else { 0.0 }, 0.0, 0.0]);
    let same = cup_with(|_| ());
    let levels = same.levels(&p);
    let peaks: Vec<f64> = levels
        .chunks(10)
        .map(|w| w.iter().copied().fold(0.0, f64::max))
        .collect();
    assert_eq!(same.model_window_levels(&p), peaks);
    // A deeper nominal liquid is a different mode: the model no longer reads the plant.
    let deeper = cup_with(|c| c.model.radius = 0.05);
    assert_ne!(deeper.model_window_levels(&p), peaks);
    assert_eq!(deeper.levels(&p), levels, "the plant is unchanged");
}

#[test]
fn the_speed_ilc_controls_nu_at_the_windows_and_fits_it_back_to_v() {
    let cup = cup_with(|_| ());
    let theta = Params::from_fn(10, |i, _| 0.3 * (i as f64 * 0.9).sin());
    let trial = trial_of(&cup, &theta);
    let u = cup.control(&trial).unwrap();
    assert_eq!(u.stamps, trial.outcome.phase);
    for (x, v) in u.stamps.iter().zip(u.values.iter()) {
        assert_eq!(*v, cup.policy().nu(&theta, *x));
    }
    let back = cup.to_params(&u, &trial).unwrap();
    assert!(
        (&back - &theta).amax() < 1e-6,
        "{}",
        (&back - &theta).amax()
    );
}

#[test]
fn the_level_ilc_scales_the_whole_profile_by_the_measured_peak() {
    let cup = Arc::new(cup_with(|_| ()));
    let theta = Params::zeros(10);
    let trial = trial_of(&cup, &theta);
    let peak = trial.signal(LEVEL).unwrap().values.max();
    assert!(peak > 0.0 && peak < 0.0114);
    let (kappa, eta) = (0.9, 0.5);
    let next = LevelIlc::new(cup.clone(), kappa, eta)
        .corrected(&trial)
        .unwrap();
    let nu = cup.control(&trial).unwrap();
    // ln ν' = κ ln ν + η ln(0.95 · 12 mm / peak), the step within ±ln 1.5, ν' ≤ 8.
    let step = (eta * (0.95 * 0.012 / peak).ln()).clamp(-1.5f64.ln(), 1.5f64.ln());
    assert!(step > 0.0);
    for (got, nu) in next.values.iter().zip(nu.values.iter()) {
        let want = (kappa * nu.ln() + step).exp().min(8.0);
        assert!((got - want).abs() <= 1e-12 * want, "{got} vs {want}");
    }
    assert_eq!(next.stamps, nu.stamps);
    // A dry trial with no elevation at all steps by the largest factor, capped.
    let mut flat = trial.clone();
    let level = flat.outcome.signals.get_mut(LEVEL).unwrap();
    level.values.fill(0.0);
    let capped = cup_with(|c| c.ilc_nu_cap = 1.2);
    let next = LevelIlc::new(Arc::new(capped), 1.0, 0.5)
        .corrected(&flat)
        .unwrap();
    for (got, nu) in next.values.iter().zip(nu.values.iter()) {
        assert!((got - (nu * 1.5).min(1.2)).abs() <= 1e-12);
    }
    // A peak just under the target takes the unclipped step η ln(target / peak).
    let mut near = trial.clone();
    near.outcome
        .signals
        .get_mut(LEVEL)
        .unwrap()
        .values
        .fill(0.9 * 0.95 * 0.012);
    let next = LevelIlc::new(cup.clone(), 1.0, 0.5)
        .corrected(&near)
        .unwrap();
    for (got, nu) in next.values.iter().zip(nu.values.iter()) {
        let want = nu * (0.5 * (1.0f64 / 0.9).ln()).exp();
        assert!((got - want).abs() <= 1e-12 * want, "{got} vs {want}");
    }
    // A spilled trial slows down by at most the factor.
    let mut wet = trial.clone();
    wet.outcome.signals.get_mut(LEVEL).unwrap().values.fill(1.0);
    let next = LevelIlc::new(cup.clone(), 1.0, 0.5)
        .corrected(&wet)
        .unwrap();
    for (got, nu) in next.values.iter().zip(nu.values.iter()) {
        assert!((got - nu / 1.5).abs() <= 1e-12);
    }
    let mut bare = trial.clone();
    bare.outcome.signals.remove(LEVEL);
    assert!(LevelIlc::new(cup, 1.0, 0.5).corrected(&bare).is_err());
}

/// The explorer's first proposal is the policy itself; later ones step from the last trial.
fn proposals(explorer: &mut dyn Explorer, cup: &Cup, trial: &Trial) -> (Params, Params) {
    let theta = Params::from_fn(10, |i, _| 0.01 * i as f64);
    let mut history = History::new();
    let mut rng = direx_core::StreamId {
        seed: 1,
        series: 0,
        iteration: 1,
        slot: 0,
    }
    .rng(direx_core::Purpose::Explore);
    let mut propose = |history: &History| {
        let ctx = ExploreContext {
            theta: &theta,
            history,
            policy: cup.policy().as_ref(),
            iteration: 1,
            slot: 0,
            sampling_factor: None,
        };
        let e = explorer.propose(&ctx, &mut rng).unwrap();
        assert_eq!(e.kind, Exploration::Directed);
        e.theta
    };
    let first = propose(&history);
    history.push(trial.clone());
    (first, propose(&history))
}

#[test]
fn both_directed_explorers_start_at_the_policy_and_step_from_the_trials() {
    let cup = Arc::new(cup_with(|_| ()));
    let trial = trial_of(&cup, &Params::zeros(10));
    let mut level = LevelIlc::new(cup.clone(), 1.0, 0.5);
    assert!(level.directs());
    let (first, second) = proposals(&mut level, &cup, &trial);
    assert_eq!(first, Params::from_fn(10, |i, _| 0.01 * i as f64));
    let want = cup
        .to_params(&level.corrected(&trial).unwrap(), &trial)
        .unwrap();
    assert_eq!(second, want);
    let mut model = ModelIlc::new(cup.clone(), 1.0);
    assert!(model.directs());
    let (first, second) = proposals(&mut model, &cup, &trial);
    assert_eq!(first, Params::from_fn(10, |i, _| 0.01 * i as f64));
    assert_eq!(second, model.step(&trial, 2.0).unwrap());
}

/// The model ILC's adaptive rule replays the directed trials: it steps from the best one,
/// its trust length doubled after each trial that lowered the best cost (up to the cap) and
/// halved after each that did not; random trials do not count. The fixed rule steps from the
/// last trial with `ilc_trust`.
#[test]
fn the_model_ilcs_trust_length_follows_the_directed_trials() {
    let cup = Arc::new(cup_with(|c| c.ilc_trust_max = 8.0));
    let base = trial_of(&cup, &Params::zeros(10));
    let mut history = History::new();
    for (i, (total, kind)) in [
        (100.0, Exploration::Directed),
        (90.0, Exploration::Directed),
        (95.0, Exploration::Directed),
        (80.0, Exploration::Directed),
        (70.0, Exploration::Directed),
        (60.0, Exploration::Directed),
        (10.0, Exploration::Random),
        (65.0, Exploration::Directed),
    ]
    .into_iter()
    .enumerate()
    {
        let mut t = base.clone();
        t.iteration = i + 1;
        t.total = total;
        t.exploration = kind;
        history.push(t);
    }
    let model = ModelIlc::new(cup.clone(), 1.0);
    let (from, trust) = model.base(&history).unwrap();
    assert_eq!((from.iteration, from.total), (6, 60.0));
    // 2 → 4 (90) → 2 (95) → 4 (80) → 8 (70) → 8, capped (60) → 4 (65).
    assert_eq!(trust, 4.0);
    assert!(model.base(&History::new()).is_none());
    let fixed = ModelIlc::new(
        Arc::new(cup_with(|c| {
            c.ilc_trust_rule = direx_tasks::cup::CupTrustRule::Fixed;
            c.ilc_trust = 3.0;
        })),
        1.0,
    );
    let (from, trust) = fixed.base(&history).unwrap();
    assert_eq!((from.iteration, trust), (8, 3.0));
}

#[test]
fn the_model_ilc_shortens_the_motion_within_the_ring_and_its_trust_region() {
    let cup = Arc::new(cup_with(|_| ()));
    let theta = Params::zeros(10);
    let trial = trial_of(&cup, &theta);
    let before = cup.evaluate(&theta).unwrap();
    for (eta, trust) in [(1.0, 2.0), (0.5, 2.0), (1.0, 0.3)] {
        let c = cup_with(|c| c.ilc_trust = trust);
        let next = ModelIlc::new(Arc::new(c), eta).step(&trial, trust).unwrap();
        let len = (&next - &theta).norm();
        assert!(len > 1e-3, "η {eta}, trust {trust}: a step is taken");
        assert!(len <= eta * trust + 1e-12, "η {eta}, trust {trust}: {len}");
        let after = cup.evaluate(&next).unwrap();
        assert!(after.duration < before.duration, "η {eta}, trust {trust}");
        // The model is the plant here: the predicted levels stay under the margin.
        assert!(
            after.peak_level <= 0.95 * 0.012 + 1e-9,
            "{}",
            after.peak_level
        );
    }
    // A trial measured far above the ring is slowed down, not sped up.
    let mut wet = trial.clone();
    wet.outcome
        .signals
        .get_mut(LEVEL)
        .unwrap()
        .values
        .fill(0.02);
    let next = ModelIlc::new(cup.clone(), 1.0).step(&wet, 2.0).unwrap();
    assert!(cup.evaluate(&next).unwrap().duration > before.duration);
    let mut bare = trial.clone();
    bare.outcome.signals.remove(LEVEL);
    assert!(ModelIlc::new(cup, 1.0).step(&bare, 2.0).is_err());
}

/// The nominal model's window levels (as fractions of the ring) and duration at `theta`.
fn model_of(cup: &Cup, theta: &Params) -> (Vec<f64>, f64) {
    let plan = cup.policy().rollout(theta).unwrap();
    (
        cup.model_window_levels(&plan),
        cup.policy().duration(&plan).unwrap(),
    )
}

#[test]
fn the_model_ilc_step_is_the_ring_constrained_qp_on_the_models_differences() {
    // (η, the plant's fill, the speed weights' level): the measured plant differs from the
    // model in its fill; at speed level 0 no window comes near the ring, at 1.5 and more
    // the ring constrains the step.
    let mut branches = [0, 0];
    let mut near = vec![];
    for (eta, fill, level) in [
        (1.0, 0.09, 0.0),
        (0.6, 0.06, 0.0),
        (1.0, 0.09, 1.5),
        (0.6, 0.09, 2.0),
        (1.0, 0.06, 2.5),
    ] {
        let label = format!("η {eta}, fill {fill}, level {level}");
        let measured_cup = cup_with(|c| c.plant.fill = fill);
        let cup = Arc::new(cup_with(|_| ()));
        let theta = Params::from_fn(10, |i, _| level + 0.1 * (i as f64 * 0.8).cos());
        let trial = trial_of(&measured_cup, &theta);
        let c = cup.config().clone();
        let measured: Vec<f64> = trial
            .signal(LEVEL)
            .unwrap()
            .values
            .iter()
            .map(|l| l / c.ring)
            .collect();
        // J = ∂η/∂v and g = ∂(50 T)/∂v of the nominal model by forward differences of 1e-3.
        let (base, t0) = model_of(&cup, &theta);
        let h = 1e-3;
        let mut columns = vec![];
        let mut g = [0.0; 10];
        for i in 0..10 {
            let mut t = theta.clone();
            t[i] += h;
            let (levels, duration) = model_of(&cup, &t);
            g[i] = 50.0 * (duration - t0) / h;
            columns.push(levels);
        }
        let rows = columns
            .iter()
            .map(Vec::len)
            .chain([base.len(), measured.len()])
            .min()
            .unwrap();
        let jac = DMatrix::from_fn(rows, 10, |n, i| (columns[i][n] - base[n]) / (h * c.ring));
        // The QP's unconstrained minimiser, −ρ⁻¹g with ρ = ‖g‖/trust: the whole trust step
        // down the gradient. Where it keeps every window under the margin it is the QP's
        // solution.
        let gnorm = g.iter().map(|v| v * v).sum::<f64>().sqrt();
        let d: Vec<f64> = g.iter().map(|v| -c.ilc_trust * v / gnorm).collect();
        let dnorm = c.ilc_trust;
        let predicted = &jac * DMatrix::from_column_slice(10, 1, &d);
        let binding = (0..rows)
            .filter(|&n| measured[n] + predicted[n] > c.ilc_margin)
            .count();
        let got = ModelIlc::new(cup.clone(), eta).step(&trial, 2.0).unwrap() - &theta;
        let len = got.norm();
        assert!(len <= eta * c.ilc_trust + 1e-9, "{label}: step {len}");
        // The backtracking's rule on the nonlinear model: shorter, and no window above the
        // target (or above the trial's own worst, when that was higher already).
        let worst = |levels: &[f64]| {
            (0..rows.min(levels.len()))
                .map(|n| measured[n] + (levels[n] - base[n]) / c.ring)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let allowed = c.ilc_margin.max(worst(&base));
        let accepts = |step: &Params| {
            let (levels, duration) = model_of(&cup, &(&theta + step));
            duration < t0 && worst(&levels) <= allowed
        };
        branches[usize::from(binding > 0)] += 1;
        if binding == 0 {
            // Far from the ring the explorer takes η 2⁻ᵏ of it for the first k ≤ 5 the
            // nonlinear model accepts.
            let along: f64 = got.iter().zip(&d).map(|(a, b)| a * b).sum::<f64>() / (dnorm * dnorm);
            let k = (eta / along).log2().round();
            assert!((0.0..=5.0).contains(&k), "{label}: factor {along}");
            let f = eta * 0.5f64.powi(k as i32);
            for (a, b) in got.iter().zip(&d) {
                assert!(
                    (a - f * b).abs() <= 1e-4 * dnorm,
                    "{label}: {a} vs {}",
                    f * b
                );
            }
            for j in 0..=k as i32 {
                let f = eta * 0.5f64.powi(j);
                let step = Params::from_iterator(10, d.iter().map(|v| f * v));
                assert_eq!(accepts(&step), j == k as i32, "{label}, halving {j}");
            }
        } else {
            // Near the ring: the hard-constrained QP solved here on its own (the explorer
            // solves an elastic form of it), cut to the trust length, scaled by η and
            // halved to the first k ≤ 5 the nonlinear model accepts, else 2⁻⁶ of it.
            let p: Vec<f64> = (0..100)
                .map(|k| {
                    if k / 10 == k % 10 {
                        gnorm / c.ilc_trust
                    } else {
                        0.0
                    }
                })
                .collect();
            // Each window's row scaled to unit length (the same constraint); windows no
            // weight moves constrain nothing.
            let windows: Vec<(Vec<f64>, f64)> = (0..rows)
                .filter_map(|n| {
                    let norm = jac.row(n).norm();
                    (norm > 0.0).then(|| {
                        let row = jac.row(n).iter().map(|v| v / norm).collect();
                        (row, (c.ilc_margin - measured[n]) / norm)
                    })
                })
                .collect();
            let mut qp = quadratic_program(&p, &g, &[], &windows).expect("a feasible QP");
            let norm = qp.iter().map(|v| v * v).sum::<f64>().sqrt();
            let cut = eta * (c.ilc_trust / norm).min(1.0);
            qp.iter_mut().for_each(|v| *v *= cut);
            let k = (0..6)
                .find(|&k| {
                    let f = 0.5f64.powi(k);
                    accepts(&Params::from_iterator(10, qp.iter().map(|v| f * v)))
                })
                .unwrap_or(6);
            let f = 0.5f64.powi(k);
            for (a, b) in got.iter().zip(&qp) {
                assert!((a - f * b).abs() <= 1e-5, "{label}: {a} vs {}", f * b);
            }
            near.push(k);
        }
    }
    assert_eq!(branches, [2, 3], "far from the ring, near it");
    assert!(
        near.iter().any(|&k| k < 6),
        "halvings near the ring: {near:?}"
    );
}

/// Proposes a fixed θ as a random draw.
struct Draw(Params);

impl Explorer for Draw {
    fn propose(
        &mut self,
        _ctx: &ExploreContext<'_>,
        _rng: &mut direx_core::StreamRng,
    ) -> direx_core::Result<direx_core::Explored> {
        Ok(direx_core::Explored {
            theta: self.0.clone(),
            kind: Exploration::Random,
        })
    }
}

/// A draw the nominal model predicts to spill is moved back towards the policy until the
/// model predicts it under the screen (here the model is the plant, so it does not spill);
/// a draw predicted under the screen is executed as drawn.
#[test]
fn the_screened_random_phase_pulls_spilling_draws_back_and_keeps_dry_ones() {
    let cup = Arc::new(cup_with(|_| ()));
    let centre = Params::zeros(10);
    let history = History::new();
    let mut rng = direx_core::StreamId {
        seed: 1,
        series: 0,
        iteration: 5,
        slot: 0,
    }
    .rng(direx_core::Purpose::Explore);
    let ctx = ExploreContext {
        theta: &centre,
        history: &history,
        policy: cup.policy().as_ref(),
        iteration: 5,
        slot: 0,
        sampling_factor: None,
    };
    let wet = Params::from_element(10, 2.5);
    assert!(cup.evaluate(&wet).unwrap().spill_windows > 0);
    let mut screened = Screened::new(Box::new(Draw(wet.clone())), cup.clone(), 0.95);
    let got = screened.propose(&ctx, &mut rng).unwrap();
    assert_eq!(got.kind, Exploration::Random);
    let scale = got.theta[0] / wet[0];
    assert!(
        [0.5, 0.25, 0.125, 0.0625, 0.03125, 0.015625].contains(&scale),
        "{scale}"
    );
    assert_eq!(got.theta, &wet * scale);
    let run = cup.evaluate(&got.theta).unwrap();
    assert_eq!(run.spill_windows, 0);
    assert!(run.peak_level <= 0.95 * 0.012 + 1e-12, "{}", run.peak_level);
    // The last halving that passed: twice the step would have been above the screen.
    let before = cup.evaluate(&(&wet * (2.0 * scale))).unwrap();
    assert!(before.peak_level > 0.95 * 0.012, "{}", before.peak_level);
    let dry = Params::from_element(10, 0.5);
    let mut screened = Screened::new(Box::new(Draw(dry.clone())), cup.clone(), 0.95);
    assert_eq!(screened.propose(&ctx, &mut rng).unwrap().theta, dry);
}
