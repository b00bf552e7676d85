//! Every task's named cost parts against its per-sample costs, with the samples at the
//! boundaries on both sides, and the cup's windows and settle against cases worked out by
//! hand.

use direx_core::Plan;
use direx_tasks::cup::{Cup, CupConfig};
use direx_tasks::pendulum::{Pendulum, PendulumConfig};
use direx_tasks::viapoint::{ViaPoint, ViaPointConfig};
use nalgebra::DMatrix;

fn part(outcome: &direx_core::Outcome, name: &str) -> f64 {
    outcome
        .parts
        .iter()
        .find(|p| p.name == name)
        .unwrap_or_else(|| panic!("no part `{name}`"))
        .value
}

#[test]
fn the_pendulums_square_and_hold_split_its_samples_at_two_seconds() {
    let p = Pendulum::new(PendulumConfig::default().check().unwrap()).unwrap();
    let command = p.policy().command(p.theta_1());
    let o = p.outcome(&command).unwrap();
    // The square takes 4 × 0.3 m at 0.6 m/s = 2 s; t = 200 × 0.01 s is exactly 2.0 and is
    // the hold's first sample.
    let t: Vec<f64> = o.phase.clone();
    assert_eq!(t[200], 2.0);
    assert!(t[199] < 2.0);
    let square: f64 = (0..200).map(|k| o.costs[k]).sum();
    let hold: f64 = (200..o.costs.len()).map(|k| o.costs[k]).sum();
    assert!(o.costs[200] > 1e-6, "the boundary sample must weigh");
    assert_eq!(part(&o, "square"), square);
    assert_eq!(part(&o, "hold"), hold);
    let worst = o.costs.iter().copied().fold(0.0, f64::max);
    assert_eq!(part(&o, "max_error"), worst);
    let total: f64 = o.costs.iter().sum();
    assert!((square + hold - total).abs() <= 1e-12 * total);
}

#[test]
fn the_via_point_parts_add_up_to_the_total_and_the_via_term_sits_at_t_vp() {
    let v = ViaPoint::new(ViaPointConfig::default().check().unwrap()).unwrap();
    let theta = v.theta_1().clone();
    let plan = direx_core::Policy::plan(v.policy().as_ref(), &theta).unwrap();
    let mut rng = direx_core::StreamId::ORIGIN.rng(direx_core::Purpose::Task);
    let o = direx_core::Task::run(&v, &plan, &theta, &mut rng).unwrap();
    let parts = part(&o, "acceleration") + part(&o, "parameter") + part(&o, "via_point");
    assert!(
        (parts - o.total()).abs() <= 1e-9 * o.total(),
        "{parts} vs {}",
        o.total()
    );
    // t_vp = 0.3 s is sample 29 (samples every 10 ms from 10 ms): the via-point term is in
    // that sample's cost and in no other.
    assert!((plan.time[29] - 0.3).abs() < 1e-12);
    let without: Vec<f64> = o.costs.clone();
    let others = (without[28] + without[30]) / 2.0;
    assert!(without[29] - others > 0.5 * part(&o, "via_point"));
}

/// A hand-made plan of `n` steps of 1 ms: the phase falls linearly from 1 to `end` at the
/// last step, the cup does not move except for one acceleration `kick` m/s² along the path's
/// first axis at step `at`.
fn plan(n: usize, end: f64, at: usize, kick: f64) -> Plan {
    let time: Vec<f64> = (0..n).map(|k| k as f64 * 0.001).collect();
    let phase: Vec<f64> = (0..n)
        .map(|k| 1.0 - (1.0 - end) * k as f64 / (n - 1) as f64)
        .collect();
    let mut acceleration = DMatrix::zeros(n, 3);
    acceleration[(at, 0)] = kick;
    Plan {
        time,
        phase,
        position: DMatrix::zeros(n, 3),
        velocity: DMatrix::zeros(n, 3),
        acceleration,
    }
}

fn cup() -> Cup {
    Cup::new(CupConfig::default().check().unwrap()).unwrap()
}

#[test]
fn a_spill_only_in_the_last_shorter_window_is_counted() {
    let cup = cup();
    // 203 readings: 20 windows of 10 and a last one of 3 (readings 200..=202). A kick at
    // reading 200 raises the level from reading 201 on: only the last window sees it.
    let run = cup.score(&plan(203, 0.005, 200, 2e5)).unwrap();
    let o = &run.outcome;
    assert_eq!(o.costs.len(), 21);
    assert_eq!(run.spill_windows, 1);
    assert!(o.costs[..20].iter().all(|&c| c == 0.0));
    assert_eq!(o.costs[20], 10.0, "γ = 10 for the spilled window");
    assert_eq!(part(o, "spill_windows"), 1.0);
    // Each window is stamped with the phase of its first reading.
    assert_eq!(o.phase[20], plan(203, 0.005, 200, 2e5).phase[200]);
}

#[test]
fn a_spill_during_the_settle_after_the_crossing_counts() {
    let cup = cup();
    // The phase reaches end_phase = 0.01 at about reading 100; the kick at reading 150 is
    // in the settle.
    let mut p = plan(203, 0.0, 150, 2e5);
    for (k, x) in p.phase.iter_mut().enumerate() {
        *x = (1.0 - k as f64 / 100.0).max(0.001);
    }
    let crossing = p.phase.iter().position(|&x| x <= 0.01).unwrap();
    assert!(crossing < 150);
    let run = cup.score(&p).unwrap();
    // Nothing before the kick's window; the liquid keeps ringing above the ring after it.
    assert!(run.outcome.costs[..15].iter().all(|&c| c == 0.0));
    assert_eq!(run.outcome.costs[15], 10.0);
    assert!(run.spill_windows >= 1);
    assert!(run.duration < 0.150);
    let expected = 10.0 * run.spill_windows as f64 + 50.0 * run.duration;
    assert!((run.outcome.total() - expected).abs() < 1e-12);
}

#[test]
fn the_cups_rollout_runs_the_settle_past_the_crossing() {
    let cup = cup();
    let run = cup.evaluate(cup.theta_1()).unwrap();
    let plan = direx_core::Policy::plan(cup.policy().as_ref(), cup.theta_1()).unwrap();
    let last = *plan.time.last().unwrap();
    // settle = 0.5 s after the crossing, to within a step.
    assert!(
        (last - run.duration - 0.5).abs() <= 0.0011,
        "the plan ends {} s after the crossing",
        last - run.duration
    );
    // The cost windows cover every reading: ⌈readings / 10⌉ of them.
    assert_eq!(run.outcome.costs.len(), plan.len().div_ceil(10));
}
