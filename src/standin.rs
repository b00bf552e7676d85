//! Stand-in robots: simple joint models that execute a plan the way a real, imperfect robot
//! would (lagging, delayed, ringing, off by a gain or an offset), for trying a robot
//! session's loop without a robot and for the robot-loop benchmark
//! (`cargo run --release --example robot_loop`, reported in `docs/robot-loop.md`).
//!
//! Each joint is simulated independently with explicit Euler at a fine internal step,
//! commanded by the plan's positions interpolated linearly between samples, and starts at
//! rest where the first commanded position puts it. What a stand-in returns is the measured
//! position at every plan sample; the signed error a tell reports is then
//! e(k) = reference(k) − measured(k) ([`tracking_error`]).

use crate::session::{Session, SessionError};
use direx_core::{Exploration, Outcome, Plan, Signal, signal};
use direx_policies::quat::{self, Quat};
use nalgebra::DMatrix;

/// How one stand-in robot's joints respond to a commanded position u(t).
#[derive(Debug, Clone, PartialEq)]
pub enum StandIn {
    /// First-order lag T ẏ = g u + o − y per joint: time constant `tau` (s), and per joint
    /// a gain `gain[c]` and an offset `offset[c]` (e.g. a joint sagging under gravity).
    /// Joints beyond the vectors' length have gain 1 and offset 0.
    Lag {
        /// The time constant T, s.
        tau: f64,
        /// Per-joint static gain g.
        gain: Vec<f64>,
        /// Per-joint offset o, in the plan's units.
        offset: Vec<f64>,
    },
    /// A pure transport delay: y(t) = u(t − delay), u held at its first value before t = 0.
    Delay {
        /// The delay, s.
        delay: f64,
    },
    /// An underdamped second-order joint ÿ = ω² (u − y) − 2 ζ ω ẏ.
    SecondOrder {
        /// The natural frequency ω, rad/s.
        omega: f64,
        /// The damping ratio ζ (< 1 rings).
        zeta: f64,
    },
}

/// The internal simulation step, s.
const STEP: f64 = 1e-4;

impl StandIn {
    /// The benchmark's three robots: a first-order lag of 50 ms whose joint 1 has a 5 % gain
    /// error and whose joint 2 sags by 1 cm; a pure delay of 40 ms; and a joint ringing at
    /// 3 Hz with ζ = 0.3.
    pub fn benchmark() -> Vec<(&'static str, StandIn)> {
        vec![
            (
                "first-order lag 50 ms, gain +5 %, sag 1 cm",
                StandIn::Lag {
                    tau: 0.05,
                    gain: vec![1.05, 1.0],
                    offset: vec![0.0, -0.01],
                },
            ),
            ("pure delay 40 ms", StandIn::Delay { delay: 0.04 }),
            (
                "underdamped 3 Hz, ζ = 0.3",
                StandIn::SecondOrder {
                    omega: 2.0 * std::f64::consts::PI * 3.0,
                    zeta: 0.3,
                },
            ),
        ]
    }

    /// The measured positions at the sample times `t` (strictly increasing) when the robot
    /// is commanded `u` (one row per sample, one column per joint).
    pub fn execute(&self, t: &[f64], u: &DMatrix<f64>) -> DMatrix<f64> {
        let mut y = DMatrix::zeros(u.nrows(), u.ncols());
        for c in 0..u.ncols() {
            let command = |time: f64| interpolate(t, u, c, time);
            let column = self.joint(c, t, &command);
            for (k, v) in column.into_iter().enumerate() {
                y[(k, c)] = v;
            }
        }
        y
    }

    fn joint(&self, c: usize, t: &[f64], u: &dyn Fn(f64) -> f64) -> Vec<f64> {
        let t0 = t.first().copied().unwrap_or(0.0);
        match self {
            StandIn::Delay { delay } => t.iter().map(|&time| u(time - delay)).collect(),
            StandIn::Lag { tau, gain, offset } => {
                let g = gain.get(c).copied().unwrap_or(1.0);
                let o = offset.get(c).copied().unwrap_or(0.0);
                let mut y = g * u(t0) + o;
                integrate(t, y, |time| {
                    y += STEP * (g * u(time) + o - y) / tau;
                    y
                })
            }
            StandIn::SecondOrder { omega, zeta } => {
                let (mut y, mut v) = (u(t0), 0.0);
                integrate(t, y, |time| {
                    let a = omega * omega * (u(time) - y) - 2.0 * zeta * omega * v;
                    y += STEP * v;
                    v += STEP * a;
                    y
                })
            }
        }
    }
}

/// From the value `initial` at t[0], steps `advance(time)` (the state after the step
/// ending at `time`) at [`STEP`] and records the value at every sample time.
fn integrate(t: &[f64], initial: f64, mut advance: impl FnMut(f64) -> f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(t.len());
    let Some(&t0) = t.first() else {
        return out;
    };
    let mut current = initial;
    let mut step = 0u64;
    for &sample in t {
        while t0 + (step as f64 + 0.5) * STEP < sample {
            step += 1;
            current = advance(t0 + step as f64 * STEP);
        }
        out.push(current);
    }
    out
}

/// u(time) in column `c`, linear between samples and held beyond the ends.
fn interpolate(t: &[f64], u: &DMatrix<f64>, c: usize, time: f64) -> f64 {
    let n = t.len();
    if n == 0 {
        return 0.0;
    }
    if time <= t[0] {
        return u[(0, c)];
    }
    if time >= t[n - 1] {
        return u[(n - 1, c)];
    }
    let k = t
        .partition_point(|&s| s <= time)
        .saturating_sub(1)
        .min(n - 2);
    let w = (time - t[k]) / (t[k + 1] - t[k]);
    (1.0 - w) * u[(k, c)] + w * u[(k + 1, c)]
}

/// The signed tracking error e = reference − measured, sample by sample.
pub fn tracking_error(reference: &DMatrix<f64>, measured: &DMatrix<f64>) -> DMatrix<f64> {
    reference - measured
}

/// A stand-in arm tracking a pose plan (7 columns: x, y, z, q_w, q_x, q_y, q_z): its
/// position follows the command through a first-order lag of time constant `tau`, off
/// by `offset`; its orientation follows the command through the same lag on the sphere
/// (q̇ = ½ ω ⊗ q with ω = 2 log(q_target ⊗ q̄)/`tau`), turned by the fixed rotation `tilt`
/// (a rotation vector in rad: a tool mounted askew). It starts at rest where the first
/// command puts it.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseStandIn {
    /// The time constant T, s.
    pub tau: f64,
    /// A position offset, m.
    pub offset: [f64; 3],
    /// An orientation offset, as a rotation vector applied to every command, rad.
    pub tilt: [f64; 3],
}

impl PoseStandIn {
    /// The measured poses (7 columns, as the plan's) at the sample times `t` when the arm
    /// is commanded the poses `u` (samples × 7).
    pub fn execute(&self, t: &[f64], u: &DMatrix<f64>) -> DMatrix<f64> {
        let n = u.nrows();
        let mut y = DMatrix::zeros(n, 7);
        if n == 0 {
            return y;
        }
        let position = StandIn::Lag {
            tau: self.tau,
            gain: vec![1.0; 3],
            offset: self.offset.to_vec(),
        }
        .execute(t, &u.columns(0, 3).into_owned());
        y.columns_mut(0, 3).copy_from(&position);
        let q_at = |k: usize| [u[(k, 3)], u[(k, 4)], u[(k, 5)], u[(k, 6)]];
        // The command between samples: the rotation from one sample to the next, in part.
        let command = |time: f64| -> Quat {
            let k = t
                .partition_point(|&s| s <= time)
                .saturating_sub(1)
                .min(n - 1);
            let target = if k + 1 < n && time > t[k] {
                let w = ((time - t[k]) / (t[k + 1] - t[k])).min(1.0);
                let r = quat::difference(&q_at(k + 1), &q_at(k));
                quat::rotate(&[w * r[0], w * r[1], w * r[2]], &q_at(k))
            } else {
                q_at(k)
            };
            quat::rotate(&self.tilt, &target)
        };
        let mut q = command(t[0]);
        let mut step = 0u64;
        for (k, &sample) in t.iter().enumerate() {
            while t[0] + (step as f64 + 0.5) * STEP < sample {
                step += 1;
                let e = quat::difference(&command(t[0] + step as f64 * STEP), &q);
                let a = STEP / self.tau;
                q = quat::rotate(&[a * e[0], a * e[1], a * e[2]], &q);
            }
            for i in 0..4 {
                y[(k, 3 + i)] = q[i];
            }
        }
        y
    }
}

/// The signed pose error, sample by sample: reference − measured position (3 columns),
/// then the rotation vector 2 log(q_reference ⊗ q̄_measured) (3 columns, rad).
pub fn pose_tracking_error(reference: &DMatrix<f64>, measured: &DMatrix<f64>) -> DMatrix<f64> {
    let q = |m: &DMatrix<f64>, k: usize| [m[(k, 3)], m[(k, 4)], m[(k, 5)], m[(k, 6)]];
    DMatrix::from_fn(reference.nrows(), 6, |k, c| {
        if c < 3 {
            reference[(k, c)] - measured[(k, c)]
        } else {
            quat::difference(&q(reference, k), &q(measured, k))[c - 3]
        }
    })
}

/// One trial of [`drive`]: how it was explored and how well the robot tracked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialReport {
    /// The trial, 1-based.
    pub trial: usize,
    /// How its θ was produced.
    pub exploration: Exploration,
    /// Root mean square of e over every sample and joint.
    pub rms: f64,
    /// The largest |e| over every sample and joint.
    pub peak: f64,
    /// The total cost told: Σ_k Σ_c e(k, c)².
    pub cost: f64,
}

/// Drives a shape-learning robot session for `trials` trials on `robot`, as a user's script
/// would: ask, execute the plan on the robot, measure e = reference − measured at every
/// plan sample, tell the per-sample costs Σ_c e(k, c)² and the signal `ilc.error`.
/// `reference` is the path the error is measured against (for an external session, θ₁'s
/// plan: [`Session::reference`]).
pub fn drive(
    session: &mut Session,
    robot: &StandIn,
    reference: &Plan,
    trials: usize,
) -> Result<Vec<TrialReport>, SessionError> {
    drive_with(session, trials, |plan| {
        let measured = robot.execute(&plan.time, &plan.position);
        tracking_error(&reference.position, &measured)
    })
}

/// [`drive`] for a pose session on a [`PoseStandIn`]: e is [`pose_tracking_error`]
/// against `reference` (θ₁'s pose plan), six columns.
pub fn drive_pose(
    session: &mut Session,
    robot: &PoseStandIn,
    reference: &Plan,
    trials: usize,
) -> Result<Vec<TrialReport>, SessionError> {
    drive_with(session, trials, |plan| {
        let measured = robot.execute(&plan.time, &plan.position);
        pose_tracking_error(&reference.position, &measured)
    })
}

/// The loop of [`drive`]: ask, measure the error of the plan with `error`, tell.
fn drive_with(
    session: &mut Session,
    trials: usize,
    error: impl Fn(&Plan) -> DMatrix<f64>,
) -> Result<Vec<TrialReport>, SessionError> {
    let mut reports = Vec::with_capacity(trials);
    for trial in 1..=trials {
        let proposal = session.ask()?;
        let plan = &proposal.plan;
        let e = error(plan);
        let costs: Vec<f64> = e.row_iter().map(|r| r.norm_squared()).collect();
        let cost = costs.iter().sum();
        let rms = (e.norm_squared() / e.len().max(1) as f64).sqrt();
        let peak = e.amax();
        let outcome = Outcome::new(costs, 0.0)
            .with_signal(signal::ILC_ERROR, Signal::new(plan.time.clone(), e));
        session.tell(proposal.id.index, outcome)?;
        reports.push(TrialReport {
            trial,
            exploration: proposal.exploration,
            rms,
            peak,
            cost,
        });
    }
    Ok(reports)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp() -> (Vec<f64>, DMatrix<f64>) {
        let t: Vec<f64> = (0..=100).map(|k| k as f64 * 0.01).collect();
        let u = DMatrix::from_fn(t.len(), 1, |k, _| t[k]);
        (t, u)
    }

    #[test]
    fn a_delay_shifts_the_command_by_its_delay() {
        let (t, u) = ramp();
        let y = StandIn::Delay { delay: 0.04 }.execute(&t, &u);
        assert_eq!(y[(0, 0)], 0.0);
        assert!((y[(50, 0)] - 0.46).abs() < 1e-12);
    }

    #[test]
    fn a_lag_trails_a_ramp_by_its_time_constant_and_settles_to_gain_and_offset() {
        let (t, u) = ramp();
        let lag = StandIn::Lag {
            tau: 0.05,
            gain: vec![1.0],
            offset: vec![0.0],
        };
        let y = lag.execute(&t, &u);
        // A first-order lag follows a unit ramp T behind once the transient has decayed.
        assert!((u[(100, 0)] - y[(100, 0)] - 0.05).abs() < 1e-3);
        let held = DMatrix::from_element(t.len(), 1, 1.0);
        let sag = StandIn::Lag {
            tau: 0.05,
            gain: vec![1.05],
            offset: vec![-0.01],
        };
        assert!((sag.execute(&t, &held)[(100, 0)] - 1.04).abs() < 1e-9);
    }

    #[test]
    fn an_underdamped_joint_overshoots_a_step() {
        let t: Vec<f64> = (0..=100).map(|k| k as f64 * 0.01).collect();
        let u = DMatrix::from_fn(t.len(), 1, |k, _| if k == 0 { 0.0 } else { 1.0 });
        let y = StandIn::SecondOrder {
            omega: 2.0 * std::f64::consts::PI * 3.0,
            zeta: 0.3,
        }
        .execute(&t, &u);
        let peak = y.column(0).max();
        assert!(
            peak > 1.3 && peak < 1.45,
            "overshoot of ζ = 0.3 is 37 %: {peak}"
        );
    }
}
