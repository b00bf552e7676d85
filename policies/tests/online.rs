//! The step-by-step runner: it is the rollout when nothing couples in; a goal changed
//! mid-motion is reached without a jump; temporal coupling stops the phase while the error
//! is held large; obstacle avoidance turns the motion without braking it and keeps it off
//! the obstacle.

use direx_policies::quat::{self, Quat};
use direx_policies::*;
use nalgebra::DMatrix;

/// A 1 s three-DOF reach from (0, 0, 0) to (0.5, 0.2, 0.1) with a bump, fitted with 15
/// kernels, and a pose DMP on it that also turns by 0.6 rad.
fn dmps() -> (Dmp, PoseDmp) {
    let n = 201;
    let t: Vec<f64> = (0..n).map(|k| k as f64 * 0.005).collect();
    let mj = |s: f64| 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
    let b = [0.5, 0.2, 0.1];
    let y = DMatrix::from_fn(n, 3, |k, c| {
        let s = t[k];
        b[c] * mj(s) + 0.05 * (s * (1.0 - s)).powi(2) * 16.0
    });
    let q: Vec<Quat> = (0..n)
        .map(|k| quat::rotate(&[0.0, 0.36 * mj(t[k]), 0.48 * mj(t[k])], &quat::IDENTITY))
        .collect();
    let options = FitOptions::with_kernels(15).unwrap();
    let pose = fit_pose(
        &PoseDemo::from_poses(t.clone(), y.clone(), &q).unwrap(),
        &options,
    )
    .unwrap();
    let dmp = fit(&Demo::from_positions(t, y).unwrap(), &options).unwrap();
    (dmp, pose)
}

fn qrow(m: &DMatrix<f64>, k: usize) -> Quat {
    [m[(k, 3)], m[(k, 4)], m[(k, 5)], m[(k, 6)]]
}

#[test]
fn without_couplings_the_runner_is_the_rollout_bit_for_bit() {
    let (dmp, pose) = dmps();
    let dt = 0.001;
    let m = Kernels::spaced(4, dmp.gains().alpha_x).unwrap();
    let slow = dmp
        .clone()
        .with_speed(SpeedProfile::new(m, vec![-0.3, 0.2, 0.1, -0.2]).unwrap());
    for d in [dmp, slow] {
        let plan = d.rollout(&Sampling::every_step(dt)).unwrap();
        let mut r = Runner::new(&d);
        for k in 1..plan.len() {
            r.step(dt, &mut []);
            for j in 0..3 {
                assert_eq!(r.position()[j].to_bits(), plan.position[(k, j)].to_bits());
            }
            assert_eq!(r.phase().to_bits(), plan.phase[k].to_bits());
        }
    }
    let plan = pose.rollout(&Sampling::every_step(dt)).unwrap();
    let mut r = Runner::pose(&pose);
    for k in 1..plan.len() {
        r.step(dt, &mut []);
        assert_eq!(
            r.orientation().unwrap(),
            qrow(&plan.position, k),
            "step {k}"
        );
        assert_eq!(r.position()[0].to_bits(), plan.position[(k, 0)].to_bits());
    }
}

/// Steps `runner` for `steps` steps of 1 ms, switching the goals at step `switch`;
/// returns the positions (one row per step) and the orientations.
fn run_with_switch(
    mut r: Runner,
    steps: usize,
    switch: usize,
    goal: [f64; 3],
    q_goal: Quat,
) -> (Vec<[f64; 3]>, Vec<Quat>) {
    let (mut ys, mut qs) = (vec![], vec![]);
    for n in 0..steps {
        if n == switch {
            r.set_goal(&goal).unwrap();
            r.set_orientation_goal(q_goal).unwrap();
        }
        r.step(0.001, &mut []);
        let y = r.position();
        ys.push([y[0], y[1], y[2]]);
        qs.push(r.orientation().unwrap());
    }
    (ys, qs)
}

/// The largest change of acceleration from one step to the next, by finite differences.
fn largest_acceleration_step(ys: &[[f64; 3]]) -> f64 {
    let dt = 0.001;
    let acc: Vec<[f64; 3]> = ys
        .windows(3)
        .map(|w| [0, 1, 2].map(|j| (w[2][j] - 2.0 * w[1][j] + w[0][j]) / (dt * dt)))
        .collect();
    acc.windows(2)
        .map(|w| {
            (0..3)
                .map(|j| (w[1][j] - w[0][j]).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

#[test]
fn a_goal_changed_mid_motion_is_reached_without_a_jump() {
    let (_, pose) = dmps();
    let goal = [0.3, 0.5, -0.1];
    let q_goal = quat::rotate(&[0.3, -0.4, 0.2], &quat::IDENTITY);
    let (ys, qs) = run_with_switch(Runner::pose(&pose), 3000, 500, goal, q_goal);
    let (y, q) = (ys[ys.len() - 1], qs[qs.len() - 1]);
    for j in 0..3 {
        assert!(
            (y[j] - goal[j]).abs() < 1e-3,
            "position {j}: {} vs {}",
            y[j],
            goal[j]
        );
    }
    let e = quat::difference(&q_goal, &q);
    assert!(e.iter().all(|v| v.abs() < 1e-3), "orientation {e:?}");
    // Switching the goal in one step (a huge α_g) jumps the acceleration by about
    // α_z β_z Δg / τ²; filtered, the acceleration is continuous: its largest step-to-step
    // change is under 2 % of that jump.
    let smooth = largest_acceleration_step(&ys);
    let hard = Runner::pose(&pose).with_goal_gain(1000.0).unwrap();
    let (jumped, _) = run_with_switch(hard, 3000, 500, goal, q_goal);
    let jump = largest_acceleration_step(&jumped);
    // α_z β_z max |Δg| / τ² = 25 · 6.25 · 0.3.
    assert!(
        jump > 0.9 * 46.875,
        "the unfiltered switch jumps the acceleration: {jump}"
    );
    assert!(
        smooth < 0.02 * jump,
        "filtered {smooth} vs unfiltered {jump}"
    );
    // The velocity never jumps: no step changes it by more than 0.05 m/s (50 m/s² at
    // 1 ms, above any acceleration of this motion).
    for w in ys.windows(3) {
        for ((a, b), c) in w[0].iter().zip(&w[1]).zip(&w[2]) {
            let step = ((c - b) - (b - a)).abs() / 0.001;
            assert!(step < 0.05, "velocity step {step}");
        }
    }
    // Orientation goal changes are filtered on the sphere: the orientation stays unit.
    assert!(qs.iter().all(|q| (quat::norm(q) - 1.0).abs() < 1e-12));
}

#[test]
fn temporal_coupling_stops_the_phase_while_the_error_is_held_large() {
    let (dmp, _) = dmps();
    let mut free = Runner::new(&dmp);
    let mut held = Runner::new(&dmp);
    // The robot is held 10 cm off its command for the first 300 ms (ε ≥ 0.1 m, so
    // s ≤ 1/(1 + 10⁵ · 0.01) ≈ 0.001), then follows exactly.
    let mut coupling = TemporalCoupling {
        alpha_e: 1e5,
        measured: vec![-0.1, 0.0, 0.0],
    };
    for n in 0..1000 {
        free.step(0.001, &mut []);
        if n >= 300 {
            coupling.measured = held.position().to_vec();
        }
        held.step(0.001, &mut [&mut coupling]);
        if n == 299 {
            let moved_free = 1.0 - free.phase();
            let moved_held = 1.0 - held.phase();
            assert!(
                moved_held < 0.02 * moved_free,
                "phase moved {moved_held} vs {moved_free}"
            );
        }
    }
    // Released, the movement resumes.
    assert!(held.phase() < 0.2, "the phase resumed: {}", held.phase());
}

#[test]
fn obstacle_avoidance_turns_without_braking_and_keeps_off_the_obstacle() {
    let avoid = ObstacleAvoidance {
        obstacle: [0.25, 0.1, 0.05],
        gamma: 1000.0,
        beta: 20.0 / std::f64::consts::PI,
    };
    // C ⟂ ẏ everywhere: it turns the motion, it never speeds it up or slows it down.
    for i in 0..50 {
        let s = i as f64;
        let y = [0.1 * s.sin(), 0.2 * (1.3 * s).cos(), 0.05 * s];
        let yd = [(0.7 * s).cos(), 0.3 * s.sin(), -0.2];
        let c = avoid.acceleration(&y, &yd);
        let dot = c[0] * yd[0] + c[1] * yd[1] + c[2] * yd[2];
        let scale = (c.iter().map(|v| v * v).sum::<f64>()).sqrt() + 1e-300;
        assert!(dot.abs() <= 1e-12 * scale, "C·ẏ = {dot}");
    }
    // A straight reach with the obstacle on its path (no forcing: the straight line from
    // start to goal) keeps farther from the obstacle with the coupling and still arrives.
    let (dmp, _) = dmps();
    let zero = Dmp::zero(
        1.0,
        dmp.gains(),
        dmp.kernels().clone(),
        nalgebra::DVector::zeros(3),
        nalgebra::DVector::from_vec(vec![0.5, 0.2, 0.1]),
    )
    .unwrap();
    let closest = |with: bool| {
        let mut r = Runner::new(&zero);
        let mut a = avoid.clone();
        let mut best = f64::INFINITY;
        for _ in 0..3000 {
            if with {
                r.step(0.001, &mut [&mut a]);
            } else {
                r.step(0.001, &mut []);
            }
            let y = r.position();
            let d: f64 = (0..3)
                .map(|j| (y[j] - a.obstacle[j]).powi(2))
                .sum::<f64>()
                .sqrt();
            best = best.min(d);
        }
        (best, r.position().to_vec())
    };
    let (without, _) = closest(false);
    let (with, end) = closest(true);
    assert!(
        without < 1e-3,
        "the straight line passes through the obstacle: {without}"
    );
    assert!(with > 0.02, "the coupled motion keeps {with} m off");
    let goal = [0.5, 0.2, 0.1];
    assert!((0..3).all(|j| (end[j] - goal[j]).abs() < 0.01), "{end:?}");
}

#[test]
fn goals_are_checked() {
    let (dmp, _) = dmps();
    let mut r = Runner::new(&dmp);
    assert!(r.set_goal(&[1.0]).is_err());
    assert!(r.set_goal(&[f64::NAN, 0.0, 0.0]).is_err());
    assert!(r.set_orientation_goal(quat::IDENTITY).is_err());
    assert!(Runner::new(&dmp).with_goal_gain(0.0).is_err());
}
