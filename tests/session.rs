//! Robot sessions through the library: a session continues bit for bit across reopenings
//! (pending proposals, batches, abandons), migrates an older store, refuses bad input and
//! broken databases with one clear error and nothing written, serialises concurrent
//! writers, and drives an external robot loop from the user's DMP.

use direx::session::{ExternalConfig, SCHEMA_VERSION, Session, SessionError, SessionSpec};
use direx_core::{Outcome, Signal, run_series, signal};
use direx_tasks::experiment::{Instance, LearnerKind, Registry, assemble};
use nalgebra::DMatrix;
use std::path::PathBuf;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("direx-session-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn viapoint() -> Instance {
    Registry::builtin()
        .get("viapoint")
        .unwrap()
        .build(serde_json::json!({}))
        .unwrap()
}

fn spec(learner: LearnerKind, seed: u64) -> SessionSpec {
    let e = viapoint();
    SessionSpec {
        task: "viapoint".into(),
        config: e.config_json(),
        external: None,
        learner,
        settings: e.preset(learner),
        seed,
        series: 0,
    }
}

/// The trial costs and policy costs of an uninterrupted in-memory run of `trials` trials.
fn uninterrupted(spec: &SessionSpec, trials: usize) -> (Vec<f64>, Vec<f64>) {
    let e = viapoint();
    let mut l = assemble(&e, spec.learner, &spec.settings, spec.seed, spec.series).unwrap();
    let s = run_series(&mut l, trials, 0, &()).unwrap();
    (s.costs, s.policy_costs)
}

fn recorded(s: &Session) -> (Vec<f64>, Vec<f64>) {
    let r = s.records().unwrap();
    (
        r.iter().map(|r| r.total).collect(),
        r.iter().map(|r| r.policy_cost.unwrap()).collect(),
    )
}

/// Runs one trial by hand: ask, the simulated task, tell.
fn by_hand(s: &mut Session) -> direx::session::Told {
    let p = s.ask().unwrap();
    let outcome = simulate(s, &p);
    s.tell(p.id.index, outcome).unwrap()
}

fn simulate(s: &Session, p: &direx_core::Proposal) -> Outcome {
    viapoint()
        .task()
        .run(&p.plan, &p.theta, &mut s.learner().task_rng(p))
        .unwrap()
}

#[test]
fn reopened_sessions_continue_bit_for_bit_with_pending_proposals_and_batches() {
    for learner in [LearnerKind::IlcPi2, LearnerKind::CmaEs] {
        let dir = scratch(&format!("resume-{learner}"));
        let spec = spec(learner, 7);
        let mut s = Session::create(&dir, spec.clone()).unwrap();
        s.run(13, |_| {}).unwrap();
        // Asked, then the process goes away before telling.
        let asked = s.ask().unwrap();
        drop(s);
        let mut s = Session::open(&dir).unwrap();
        assert_eq!(s.status().unwrap().pending, Some(asked.id.index));
        let again = s.ask().unwrap();
        assert_eq!(
            again, asked,
            "{learner}: ask returns the pending proposal again"
        );
        let outcome = simulate(&s, &again);
        drop(s);
        let mut s = Session::open(&dir).unwrap();
        s.tell(asked.id.index, outcome).unwrap();
        for _ in 0..5 {
            drop(s);
            s = Session::open(&dir).unwrap();
            by_hand(&mut s);
        }
        s.run(11, |_| {}).unwrap();
        assert_eq!(recorded(&s), uninterrupted(&spec, 30), "{learner}");
        let status = s.status().unwrap();
        assert_eq!(status.trials, 30);
        assert_eq!(status.pending, None);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn an_abandoned_proposal_is_recorded_and_the_next_ask_is_a_fresh_draw() {
    let dir = scratch("abandon");
    let mut s = Session::create(&dir, spec(LearnerKind::Pi2, 3)).unwrap();
    s.run(12, |_| {}).unwrap();
    let p = s.ask().unwrap();
    s.abandon(p.id.index, "the gripper slipped").unwrap();
    let mut s = Session::open(&dir).unwrap();
    let q = s.ask().unwrap();
    assert_ne!(q.id, p.id);
    assert_ne!(q.theta, p.theta);
    assert_eq!((q.iteration, q.attempt), (p.iteration, 1));
    let outcome = simulate(&s, &p);
    match s.tell(p.id.index, outcome) {
        Err(SessionError::Abandoned { id, reason }) => {
            assert_eq!(id, p.id.index);
            assert_eq!(reason, "the gripper slipped");
        }
        other => panic!("telling an abandoned id: {other:?}"),
    }
    let st = s.status().unwrap();
    assert_eq!(
        (st.trials, st.abandoned, st.pending),
        (12, 1, Some(q.id.index))
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// What a refused step must leave unchanged: the store's revision (every committed step
/// bumps it), its row counts, and the told totals.
fn store_summary(dir: &std::path::Path) -> (i64, [i64; 3], Vec<f64>) {
    let c = rusqlite::Connection::open(dir.join("session.db")).unwrap();
    let count = |table: &str| -> i64 {
        c.query_row(&format!("SELECT count(*) FROM {table}"), [], |r| r.get(0))
            .unwrap()
    };
    let revision = c
        .query_row("SELECT revision FROM state", [], |r| r.get(0))
        .unwrap();
    let counts = [count("proposals"), count("trials"), count("signals")];
    (revision, counts, recorded(&Session::open(dir).unwrap()).0)
}

#[test]
fn bad_outcomes_are_refused_with_one_clear_error_and_nothing_written() {
    let dir = scratch("bad");
    let mut s = Session::create(&dir, spec(LearnerKind::IlcPi2, 1)).unwrap();
    s.run(3, |_| {}).unwrap();
    let p = s.ask().unwrap();
    let good = simulate(&s, &p);
    let before = store_summary(&dir);
    let mut nan = good.clone();
    nan.costs[2] = f64::NAN;
    let mut inf = good.clone();
    inf.terminal = f64::INFINITY;
    let mut unknown = good.clone();
    unknown.signals.insert(
        "camera".into(),
        Signal::new(vec![0.0], DMatrix::zeros(1, 1)),
    );
    let mut wide = good.clone();
    let e = wide.signals[signal::ILC_ERROR].clone();
    wide.signals.insert(
        signal::ILC_ERROR.into(),
        Signal::new(e.stamps.clone(), DMatrix::zeros(e.len(), 3)),
    );
    let cases: Vec<(u64, Outcome, &str)> = vec![
        (p.id.index + 1, good.clone(), "unknown proposal id"),
        (999, good.clone(), "unknown proposal id"),
        (p.id.index, nan, "costs[2] is not finite"),
        (p.id.index, inf, "terminal[0] is not finite"),
        (p.id.index, Outcome::new(vec![], 0.0), "no per-step costs"),
        (p.id.index, unknown, "unknown signal `camera`"),
        (p.id.index, wide, "has 3 columns, expected 2"),
        (0, good.clone(), "already told"),
    ];
    for (id, outcome, expected) in cases {
        let e = s.tell(id, outcome).unwrap_err().to_string();
        assert!(e.contains(expected), "{e:?} should contain {expected:?}");
        assert!(!e.contains('\n'));
        assert_eq!(store_summary(&dir), before, "after `{e}`");
    }
    s.tell(p.id.index, good.clone()).unwrap();
    let e = s.tell(p.id.index, good).unwrap_err().to_string();
    assert_eq!(e, format!("proposal {} was already told", p.id.index));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn broken_stores_and_foreign_directories_are_clear_errors() {
    let err = |dir: &std::path::Path| Session::open(dir).unwrap_err().to_string();
    let dir = scratch("broken");
    std::fs::create_dir_all(&dir).unwrap();
    assert!(err(&dir).contains("not a direx session"), "{}", err(&dir));
    // Garbage where the database should be.
    std::fs::write(dir.join("session.db"), vec![7u8; 10_000]).unwrap();
    assert!(
        err(&dir).contains("not an SQLite database"),
        "{}",
        err(&dir)
    );
    // A real session, truncated.
    let _ = std::fs::remove_dir_all(&dir);
    let mut s = Session::create(&dir, spec(LearnerKind::IlcPi2, 1)).unwrap();
    s.run(20, |_| {}).unwrap();
    drop(s);
    let db = dir.join("session.db");
    let bytes = std::fs::read(&db).unwrap();
    std::fs::write(&db, &bytes[..bytes.len() / 3]).unwrap();
    let e = err(&dir);
    assert!(
        e.contains("corrupted") || e.contains("not an SQLite database"),
        "{e}"
    );
    // Overwritten pages in the middle.
    let mut damaged = bytes.clone();
    for b in &mut damaged[8192..bytes.len() - 4096] {
        *b = 0x5a;
    }
    std::fs::write(&db, &damaged).unwrap();
    let e = err(&dir);
    assert!(
        e.contains("corrupted") || e.contains("not an SQLite database"),
        "{e}"
    );
    // A newer schema.
    std::fs::write(&db, &bytes).unwrap();
    let c = rusqlite::Connection::open(&db).unwrap();
    c.pragma_update(None, "user_version", SCHEMA_VERSION + 1)
        .unwrap();
    drop(c);
    assert_eq!(
        err(&dir),
        format!(
            "the session database has schema version {}, newer than this direx supports ({SCHEMA_VERSION}); upgrade direx",
            SCHEMA_VERSION + 1
        )
    );
    // Creating over an existing session is refused.
    let e = Session::create(&dir, spec(LearnerKind::IlcPi2, 1)).unwrap_err();
    assert!(e.to_string().contains("a session already exists"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_version_1_store_is_migrated_and_continues_identically() {
    let dir = scratch("migrate");
    let spec = spec(LearnerKind::IlcPi2, 5);
    let mut s = Session::create(&dir, spec.clone()).unwrap();
    s.run(8, |_| {}).unwrap();
    drop(s);
    // Take the store back to version 1: no policy cost column.
    let c = rusqlite::Connection::open(dir.join("session.db")).unwrap();
    c.execute_batch("ALTER TABLE trials DROP COLUMN policy_cost; PRAGMA user_version = 1;")
        .unwrap();
    drop(c);
    let mut s = Session::open(&dir).unwrap();
    let c = rusqlite::Connection::open(dir.join("session.db")).unwrap();
    let v: i64 = c
        .pragma_query_value(None, "user_version", |r| r.get(0))
        .unwrap();
    assert_eq!(v, SCHEMA_VERSION);
    s.run(7, |_| {}).unwrap();
    let r = s.records().unwrap();
    assert!(r[..8].iter().all(|r| r.policy_cost.is_none()));
    assert!(r[8..].iter().all(|r| r.policy_cost.is_some()));
    let (costs, policy) = uninterrupted(&spec, 15);
    let totals: Vec<f64> = r.iter().map(|r| r.total).collect();
    assert_eq!(totals, costs);
    let after: Vec<f64> = r[8..].iter().map(|r| r.policy_cost.unwrap()).collect();
    assert_eq!(after, policy[8..]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn three_writers_at_once_are_serialised_and_lose_nothing() {
    let dir = scratch("concurrent");
    let spec = spec(LearnerKind::IlcPi2, 2);
    drop(Session::create(&dir, spec.clone()).unwrap());
    let worker = |dir: PathBuf| {
        std::thread::spawn(move || {
            let mut s = Session::open(&dir).unwrap();
            let mut told = 0;
            let mut raced = 0;
            while told + raced < 40 {
                let p = s.ask().unwrap();
                let outcome = simulate(&s, &p);
                match s.tell(p.id.index, outcome) {
                    Ok(_) => told += 1,
                    // The other writer told the same pending proposal first.
                    Err(SessionError::AlreadyTold(id)) if id == p.id.index => raced += 1,
                    Err(e) => panic!("{e}"),
                }
            }
            told
        })
    };
    // A third writer drives the session with `run`, which goes on past a proposal another
    // writer told first.
    let runner = |dir: PathBuf| {
        std::thread::spawn(move || {
            let mut s = Session::open(&dir).unwrap();
            let mut told = 0;
            for _ in 0..40 {
                s.run(1, |_| told += 1).unwrap();
            }
            told
        })
    };
    let (a, b, c) = (
        worker(dir.clone()),
        worker(dir.clone()),
        runner(dir.clone()),
    );
    let told = a.join().unwrap() + b.join().unwrap() + c.join().unwrap();
    let s = Session::open(&dir).unwrap();
    let (costs, policy) = recorded(&s);
    assert_eq!(costs.len(), told);
    let (want_costs, want_policy) = uninterrupted(&spec, told);
    assert_eq!(costs, want_costs);
    assert_eq!(policy, want_policy);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A minimum-jerk demonstration from (0, 0) to (1, 0.5) over 1 s.
fn demo_dmp() -> direx_policies::DmpFile {
    let t: Vec<f64> = (0..=100).map(|k| k as f64 * 0.01).collect();
    let y = DMatrix::from_fn(101, 2, |k, j| {
        let s = t[k];
        let m = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        m * [1.0, 0.5][j]
    });
    let demo = direx_policies::Demo::from_positions(t, y).unwrap();
    direx_policies::fit(
        &demo,
        &direx_policies::FitOptions::with_kernels(15).unwrap(),
    )
    .unwrap()
    .into()
}

/// An external ILC+PI² session on `ext` with its preset, `eta` overriding η if given.
fn external_session(dir: &std::path::Path, ext: ExternalConfig, eta: Option<f64>) -> Session {
    let config = serde_json::to_value(&ext).unwrap();
    let preset = Registry::builtin()
        .get("external")
        .unwrap()
        .build(config.clone())
        .unwrap()
        .preset(LearnerKind::IlcPi2);
    let spec = SessionSpec {
        task: "external".into(),
        config,
        external: None,
        learner: LearnerKind::IlcPi2,
        settings: direx_tasks::experiment::LearnerSettings {
            eta: eta.unwrap_or(preset.eta),
            ..preset
        },
        seed: 1,
        series: 0,
    };
    Session::create(dir, spec).unwrap()
}

#[test]
fn an_external_robot_loop_learns_from_the_told_error() {
    let dir = scratch("external");
    let mut s = external_session(&dir, ExternalConfig::new(demo_dmp()), None);
    let needs = s.status().unwrap().signals;
    assert_eq!(needs.len(), 1);
    assert_eq!(
        (needs[0].name.as_str(), needs[0].columns),
        (signal::ILC_ERROR, 2)
    );
    // The "robot": the wrist sags 2 cm in y in the middle of the motion; the desired path is
    // the demonstration itself.
    let first = s.ask().unwrap();
    let desired = first.plan.position.clone();
    let mut costs = Vec::new();
    for trial in 0..8 {
        let p = s.ask().unwrap();
        let n = p.plan.len();
        assert_eq!(desired.nrows(), n);
        let e = DMatrix::from_fn(n, 2, |k, j| {
            let t = p.plan.time[k];
            let sag = if j == 1 {
                0.02 * (std::f64::consts::PI * t).sin()
            } else {
                0.0
            };
            desired[(k, j)] - (p.plan.position[(k, j)] - sag)
        });
        let per_step: Vec<f64> = (0..n).map(|k| e.row(k).norm_squared()).collect();
        costs.push(per_step.iter().sum::<f64>());
        let outcome = Outcome::new(per_step, 0.0)
            .with_signal(signal::ILC_ERROR, Signal::new(p.plan.time.clone(), e));
        s.tell(p.id.index, outcome).unwrap();
        if trial == 3 {
            drop(s);
            s = Session::open(&dir).unwrap();
        }
    }
    assert!(
        costs[4] < 0.2 * costs[0],
        "directed exploration from the told error: {costs:?}"
    );
    // Wrong lengths are refused.
    let p = s.ask().unwrap();
    let e = s
        .tell(p.id.index, Outcome::new(vec![0.0; 3], 0.0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("3 costs for a plan of"), "{e}");
    let n = p.plan.len();
    let short = Outcome::new(vec![0.0; n], 0.0).with_signal(
        signal::ILC_ERROR,
        Signal::new(vec![0.0, 0.1], DMatrix::zeros(2, 2)),
    );
    let e = s.tell(p.id.index, short).unwrap_err().to_string();
    assert!(
        e.contains(&format!("has 2 rows for a plan of {n} samples")),
        "{e}"
    );
    // An external session cannot be simulated.
    let e = s.run(1, |_| {}).unwrap_err().to_string();
    assert!(e.contains("user's robot"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_external_speed_session_speeds_up_within_a_told_velocity_limit() {
    let dir = scratch("speed");
    let ext = ExternalConfig {
        speed: Some(6),
        nu_max: 2.0,
        ..ExternalConfig::new(demo_dmp())
    };
    let mut s = external_session(&dir, ext, Some(0.3));
    let needs = s.status().unwrap().signals;
    assert_eq!(
        (needs[0].name.as_str(), needs[0].columns),
        (signal::ILC_DEVIATION, 1)
    );
    // The robot's limit: 3.5 m/s along the path; b = how far the speed exceeds it.
    let limit = 3.5;
    let mut durations = Vec::new();
    let mut peaks = Vec::new();
    for _ in 0..8 {
        let p = s.ask().unwrap();
        let n = p.plan.len();
        let speed: Vec<f64> = (0..n).map(|k| p.plan.velocity.row(k).norm()).collect();
        let b = DMatrix::from_fn(n, 1, |k, _| (speed[k] - limit).max(0.0));
        // Cost: time, plus a penalty on every violation.
        let costs: Vec<f64> = speed
            .iter()
            .map(|v| 0.01 + 10.0 * (v - limit).max(0.0))
            .collect();
        durations.push(p.plan.duration());
        peaks.push(speed.iter().copied().fold(0.0, f64::max));
        let outcome = Outcome::new(costs, 0.0)
            .with_signal(signal::ILC_DEVIATION, Signal::new(p.plan.phase.clone(), b));
        s.tell(p.id.index, outcome).unwrap();
    }
    assert!(
        durations[..4].windows(2).all(|w| w[1] < w[0]) && durations[3] < 0.8 * durations[0],
        "speed ILC shortens the motion trial by trial: {durations:?}"
    );
    // Once the limit is exceeded and the cost rises, the schedule switches to random
    // exploration.
    let st = s.status().unwrap();
    let first_violation = peaks.iter().position(|&p| p > limit).unwrap();
    assert_eq!(st.switch_iteration, Some(first_violation + 2), "{peaks:?}");
    assert!(
        peaks[0] < limit,
        "the demonstration respects the limit: {peaks:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Rewrites a session's stored description the way direx wrote it before the external task
/// was registered: the DMP and its settings under `external`, `null` under `config`.
fn store_legacy_spec(dir: &std::path::Path) {
    let c = rusqlite::Connection::open(dir.join("session.db")).unwrap();
    let text: String = c
        .query_row("SELECT spec FROM session WHERE id = 1", [], |r| r.get(0))
        .unwrap();
    let mut spec: serde_json::Value = serde_json::from_str(&text).unwrap();
    let config = spec["config"].take();
    if spec["task"] == "external" {
        spec["external"] = config;
    } else {
        spec["config"] = config;
        spec["external"] = serde_json::Value::Null;
    }
    c.execute(
        "UPDATE session SET spec = ?1 WHERE id = 1",
        [serde_json::to_string(&spec).unwrap()],
    )
    .unwrap();
}

#[test]
fn sessions_stored_before_external_was_a_task_still_open_and_go_on() {
    for task in ["external", "viapoint"] {
        let dir = scratch(&format!("legacy-{task}"));
        let mut s = if task == "external" {
            external_session(&dir, ExternalConfig::new(demo_dmp()), None)
        } else {
            Session::create(&dir, spec(LearnerKind::IlcPi2, 3)).unwrap()
        };
        let first = s.ask().unwrap();
        let e = first.plan.position.map(|_| 0.01);
        let costs: Vec<f64> = (0..e.nrows()).map(|k| e.row(k).norm_squared()).collect();
        let outcome = Outcome::new(costs, 0.0)
            .with_signal(signal::ILC_ERROR, Signal::new(first.plan.time.clone(), e));
        let outcome = if task == "external" {
            outcome
        } else {
            // A simulated task's own outcome, as `session run` tells it.
            let mut rng = s.learner().task_rng(&first);
            s.experiment()
                .task()
                .run(&first.plan, &first.theta, &mut rng)
                .unwrap()
        };
        s.tell(first.id.index, outcome).unwrap();
        let next = s.ask().unwrap();
        drop(s);
        store_legacy_spec(&dir);
        let mut reopened = Session::open(&dir).unwrap();
        assert_eq!(reopened.spec().task, task);
        assert!(reopened.spec().config.is_object(), "{task}");
        let again = reopened.ask().unwrap();
        assert_eq!(again.id, next.id, "{task}");
        assert_eq!(again.theta, next.theta, "{task}");
        assert_eq!(reopened.status().unwrap().trials, 1, "{task}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// The robot's outcome for proposal `p` of an external session: the sagging wrist's error,
/// with or without the error signal.
fn sagging(p: &direx_core::Proposal, desired: &DMatrix<f64>, with_signal: bool) -> Outcome {
    let n = p.plan.len();
    let e = DMatrix::from_fn(n, 2, |k, j| {
        let sag = if j == 1 { 0.02 } else { 0.0 };
        desired[(k, j)] - (p.plan.position[(k, j)] - sag)
    });
    let costs: Vec<f64> = (0..n).map(|k| e.row(k).norm_squared()).collect();
    let outcome = Outcome::new(costs, 0.0);
    if with_signal {
        outcome.with_signal(signal::ILC_ERROR, Signal::new(p.plan.time.clone(), e))
    } else {
        outcome
    }
}

#[test]
fn a_directed_tell_without_its_signal_is_refused_and_writes_nothing() {
    let dir = scratch("unsignalled");
    let mut s = external_session(&dir, ExternalConfig::new(demo_dmp()), None);
    let p = s.ask().unwrap();
    assert_eq!(p.exploration, direx_core::Exploration::Directed);
    let desired = p.plan.position.clone();
    let e = s
        .tell(p.id.index, sagging(&p, &desired, false))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("a directed trial needs signal `ilc.error`")
            && e.contains("--signal ilc.error=FILE"),
        "{e}"
    );
    // Nothing was written: the proposal is still pending and takes the full tell.
    assert_eq!(s.status().unwrap().trials, 0);
    assert_eq!(s.pending().unwrap().unwrap().id, p.id);
    s.tell(p.id.index, sagging(&p, &desired, true)).unwrap();
    let next = s.ask().unwrap();
    assert_ne!(next.theta, p.theta, "ILC learned from the told error");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_session_holding_a_trial_without_its_signal_opens_and_goes_on() {
    let dir = scratch("poisoned");
    let mut s = external_session(&dir, ExternalConfig::new(demo_dmp()), None);
    let first = s.ask().unwrap();
    let desired = first.plan.position.clone();
    s.tell(first.id.index, sagging(&first, &desired, true))
        .unwrap();
    let second = s.ask().unwrap();
    s.tell(second.id.index, sagging(&second, &desired, true))
        .unwrap();
    drop(s);
    // As an older direx let it happen: the last trial's signal is gone.
    let c = rusqlite::Connection::open(dir.join("session.db")).unwrap();
    c.execute(
        "DELETE FROM signals WHERE trial = ?1",
        [second.id.index as i64],
    )
    .unwrap();
    drop(c);
    let mut s = Session::open(&dir).unwrap();
    assert_eq!(s.status().unwrap().trials, 2);
    // ILC goes on from the last trial that has its signal (the first), so the next
    // directed proposal is the one the first trial's error gave.
    let next = s.ask().unwrap();
    assert_eq!(next.exploration, direx_core::Exploration::Directed);
    assert_eq!(next.theta, second.theta);
    s.tell(next.id.index, sagging(&next, &desired, true))
        .unwrap();
    assert_eq!(s.status().unwrap().trials, 3);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A step's rows and the learner's state are written in one transaction: with the state
/// write made to fail, neither a tell's trial row nor an ask's proposal row remains, and
/// the step succeeds once the state can be written again.
#[test]
fn a_step_writes_its_rows_and_the_state_in_one_transaction() {
    let dir = std::env::temp_dir().join(format!("direx-session-tx-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let registry = direx_tasks::experiment::Registry::builtin();
    let entry = registry.get("demo").unwrap();
    let experiment = entry.build(entry.default_config()).unwrap();
    let spec = SessionSpec::new(&experiment, LearnerKind::Pi2);
    let mut s = Session::create(&dir, spec).unwrap();
    let db = rusqlite::Connection::open(dir.join("session.db")).unwrap();
    let count = |table: &str| -> i64 {
        db.query_row(&format!("SELECT count(*) FROM {table}"), [], |r| r.get(0))
            .unwrap()
    };
    let block =
        "CREATE TRIGGER block BEFORE UPDATE ON state BEGIN SELECT RAISE(ABORT, 'blocked'); END;";
    db.execute_batch(block).unwrap();
    assert!(s.ask().is_err());
    assert_eq!(count("proposals"), 0, "the ask's proposal was rolled back");
    db.execute_batch("DROP TRIGGER block").unwrap();
    let p = s.ask().unwrap();
    assert_eq!(count("proposals"), 1);
    let mut outcome = Outcome::new(vec![1.0; p.plan.len()], 0.0);
    outcome.phase = p.plan.phase.clone();
    db.execute_batch(block).unwrap();
    assert!(s.tell(p.id.index, outcome.clone()).is_err());
    assert_eq!(count("trials"), 0, "the tell's trial row was rolled back");
    let status: String = db
        .query_row("SELECT status FROM proposals WHERE id = 0", [], |r| {
            r.get(0)
        })
        .unwrap();
    assert_eq!(status, "pending");
    db.execute_batch("DROP TRIGGER block").unwrap();
    s.tell(p.id.index, outcome).unwrap();
    assert_eq!(count("trials"), 1);
    drop(db);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Checking that the next ask would work changes nothing: a learner checked before every
/// ask proposes what an unchecked twin proposes, bit for bit, through the switch from
/// directed to random exploration.
#[test]
fn checking_the_next_ask_changes_nothing() {
    let e = viapoint();
    let spec = spec(LearnerKind::IlcPi2, 3);
    let mut checked = assemble(&e, spec.learner, &spec.settings, 3, 0).unwrap();
    let mut plain = assemble(&e, spec.learner, &spec.settings, 3, 0).unwrap();
    for _ in 0..30 {
        checked.check_next_ask().unwrap();
        let (a, b) = (checked.ask().unwrap(), plain.ask().unwrap());
        assert_eq!(a.theta, b.theta);
        assert_eq!(a.exploration, b.exploration);
        let task = e.task();
        let mut rng = checked.task_rng(&a);
        let outcome = task.run(&a.plan, &a.theta, &mut rng).unwrap();
        checked.tell(a.id, outcome.clone()).unwrap();
        plain.tell(b.id, outcome).unwrap();
    }
    assert!(
        checked.history().switch_iteration().is_some(),
        "the run switched"
    );
    assert_eq!(checked.theta(), plain.theta());
}

/// The revision stored with the learner's state.
fn stored_revision(dir: &std::path::Path) -> i64 {
    rusqlite::Connection::open(dir.join("session.db"))
        .unwrap()
        .query_row("SELECT revision FROM state", [], |r| r.get(0))
        .unwrap()
}

/// Every committed step adds one to the stored revision and the handle follows it, so a
/// second handle on the same session sees each step of the first: its ask returns the
/// other's pending proposal, its tell of a proposal the other told is refused, and after
/// the other's abandon it proposes afresh.
#[test]
fn each_step_moves_the_revision_and_another_handle_sees_it() {
    let dir = scratch("revision");
    let mut a = Session::create(&dir, spec(LearnerKind::Pi2, 4)).unwrap();
    let mut b = Session::open(&dir).unwrap();
    assert_eq!(
        (a.revision(), b.revision(), stored_revision(&dir)),
        (0, 0, 0)
    );
    let p = a.ask().unwrap();
    assert_eq!((a.revision(), stored_revision(&dir)), (1, 1));
    // The pending proposal is returned as it is: no step, no new revision.
    assert_eq!(a.ask().unwrap().id, p.id);
    assert_eq!(a.revision(), 1);
    let q = b.ask().unwrap();
    assert_eq!((q.id, b.revision()), (p.id, 1), "b reloaded a's ask");
    a.tell(p.id.index, simulate(&a, &p)).unwrap();
    assert_eq!((a.revision(), stored_revision(&dir)), (2, 2));
    match b.tell(q.id.index, simulate(&b, &q)) {
        Err(SessionError::AlreadyTold(id)) => assert_eq!(id, p.id.index),
        other => panic!("telling what the other handle told: {other:?}"),
    }
    let r = b.ask().unwrap();
    assert_ne!(r.id, p.id);
    assert_eq!((b.revision(), stored_revision(&dir)), (3, 3));
    a.abandon(r.id.index, "dropped").unwrap();
    assert_eq!((a.revision(), stored_revision(&dir)), (4, 4));
    let fresh = b.ask().unwrap();
    assert_ne!(fresh.id, r.id, "b saw the abandon");
    assert_eq!((b.revision(), stored_revision(&dir)), (5, 5));
    assert_eq!(b.status().unwrap().abandoned, 1);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A tell the learner cannot use (here: three costs and no phase stamps for a plan of
/// many samples) is refused, writes nothing and leaves the handle to reload: its next
/// steps are those of a session that was never told it.
#[test]
fn a_refused_tell_leaves_the_learner_as_the_store_has_it() {
    let dir = scratch("refused");
    let mut s = Session::create(&dir, spec(LearnerKind::IlcPi2, 5)).unwrap();
    let p = s.ask().unwrap();
    assert_eq!(s.revision(), 1);
    let mut stampless = simulate(&s, &p);
    stampless.costs.truncate(3);
    stampless.phase.clear();
    let mut short_error = simulate(&s, &p);
    let error = short_error.signals.get_mut(signal::ILC_ERROR).unwrap();
    *error = Signal::new(
        error.stamps[..5].to_vec(),
        error.values.rows(0, 5).into_owned(),
    );
    for (bad, says) in [
        (stampless, "without a phase stamp"),
        (short_error, "could not use it"),
    ] {
        let e = s.tell(p.id.index, bad).unwrap_err().to_string();
        assert!(e.contains(says), "{e}");
        assert_eq!(s.revision(), -1, "{says}: the next step reloads");
        assert_eq!(stored_revision(&dir), 1);
        assert_eq!(s.pending().unwrap().unwrap().id, p.id);
        assert_eq!(s.revision(), 1);
    }
    let told = s.tell(p.id.index, simulate(&s, &p)).unwrap();
    let mut twin_dir = dir.clone();
    twin_dir.set_extension("twin");
    let _ = std::fs::remove_dir_all(&twin_dir);
    let mut twin = Session::create(&twin_dir, spec(LearnerKind::IlcPi2, 5)).unwrap();
    let tp = twin.ask().unwrap();
    let twin_told = twin.tell(tp.id.index, simulate(&twin, &tp)).unwrap();
    assert_eq!(told.total, twin_told.total);
    assert_eq!(s.ask().unwrap().theta, twin.ask().unwrap().theta);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&twin_dir);
}

/// A spec whose task or configuration is not the instance's is refused.
#[test]
fn creating_from_an_instance_of_another_configuration_is_refused() {
    let dir = scratch("mismatch");
    let e = viapoint();
    let mut other = spec(LearnerKind::Pi2, 1);
    other.config["k_u"] = serde_json::json!(0.25);
    assert!(matches!(
        Session::create_from(&dir, other, e),
        Err(SessionError::Mismatch { .. })
    ));
    let mut renamed = spec(LearnerKind::Pi2, 1);
    renamed.task = "pendulum".into();
    assert!(matches!(
        Session::create_from(&dir, renamed, viapoint()),
        Err(SessionError::Mismatch { .. })
    ));
    assert!(!dir.join("session.db").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Creating a session removes the staging databases and journals that a killed `session
/// new` left behind (older than ten minutes) and nothing else: not a fresh staging file of
/// a creation under way, not another session's files, not an old file of another name.
#[test]
fn creating_a_session_removes_only_stale_staging_files() {
    let dir = scratch("stale");
    std::fs::create_dir_all(&dir).unwrap();
    let old = std::time::SystemTime::now() - std::time::Duration::from_secs(3600);
    let put = |name: &str, stale: bool| {
        let path = dir.join(name);
        let f = std::fs::File::create(&path).unwrap();
        if stale {
            f.set_modified(old).unwrap();
        }
        path
    };
    let removed = [
        put(".direx-AAAAAAAAAAAA-session.db", true),
        put(".direx-AAAAAAAAAAAA-session.db-journal", true),
        put(".direx-BBBBBBBBBBBB-session.db-wal", true),
        put(".direx-BBBBBBBBBBBB-session.db-shm", true),
    ];
    let kept = [
        put(".direx-CCCCCCCCCCCC-session.db", false),
        put(".direx-DDDDDDDDDDDD-results.json", true),
        put(".direx-EEEEEEEEEEEE-other-journal", true),
        put("session.db-journal.bak", true),
        put("x-session.db-journal", true),
        put("notes.txt", true),
    ];
    let old_dir = dir.join(".direx-FFFFFFFFFFFF-session.db-wal");
    std::fs::create_dir(&old_dir).unwrap();
    Session::create(&dir, spec(LearnerKind::Pi2, 1)).unwrap();
    for p in &removed {
        assert!(!p.exists(), "{} was left", p.display());
    }
    for p in kept.iter().chain([&old_dir]) {
        assert!(p.exists(), "{} was removed", p.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// An outcome's own phase stamps are kept (a robot's measured phase may differ from the
/// plan's); the plan's are filled in only when none are given and there is one cost per
/// plan sample.
#[test]
fn a_tells_own_phase_stamps_are_kept_and_missing_ones_come_from_the_plan() {
    let dir = scratch("phase");
    let mut s = Session::create(&dir, spec(LearnerKind::Pi2, 6)).unwrap();
    let p = s.ask().unwrap();
    let mut own = simulate(&s, &p);
    assert_eq!(own.costs.len(), p.plan.len());
    own.phase = p.plan.phase.iter().map(|x| 0.999 * x).collect();
    let stamps = own.phase.clone();
    s.tell(p.id.index, own).unwrap();
    let q = s.ask().unwrap();
    let mut bare = simulate(&s, &q);
    bare.phase.clear();
    s.tell(q.id.index, bare).unwrap();
    let s = Session::open(&dir).unwrap();
    let trials = s.learner().history().trials();
    assert_eq!(trials[0].outcome.phase, stamps);
    assert_eq!(trials[1].outcome.phase, q.plan.phase);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Stores a direx session would misread are refused with the reason, and left as they
/// are: another program's SQLite database, a `session` table without a schema version, a
/// schema version without the table, a directory where the database should be, rows that
/// contradict each other.
#[test]
fn foreign_half_made_unopenable_and_contradicting_stores_are_refused() {
    let err = |dir: &std::path::Path| Session::open(dir).unwrap_err().to_string();
    let dir = scratch("foreign-lib");
    std::fs::create_dir_all(&dir).unwrap();
    let db = dir.join("session.db");
    for setup in [
        "CREATE TABLE readings (t REAL, v REAL); INSERT INTO readings VALUES (0, 1);",
        "CREATE TABLE session (id INTEGER PRIMARY KEY, spec TEXT);",
        "CREATE TABLE readings (t REAL); PRAGMA user_version = 1;",
    ] {
        let _ = std::fs::remove_file(&db);
        rusqlite::Connection::open(&db)
            .unwrap()
            .execute_batch(setup)
            .unwrap();
        let before = std::fs::read(&db).unwrap();
        let e = err(&dir);
        assert!(e.contains("not a direx session store"), "{setup}: {e}");
        assert!(std::fs::read(&db).unwrap() == before, "{setup}: changed");
    }
    std::fs::remove_file(&db).unwrap();
    std::fs::create_dir(&db).unwrap();
    let e = err(&dir);
    assert!(e.contains("not a direx session (no session.db"), "{e}");
    std::fs::remove_dir(&db).unwrap();
    let mut s = Session::create(&dir, spec(LearnerKind::Pi2, 1)).unwrap();
    s.ask().unwrap();
    drop(s);
    rusqlite::Connection::open(&db)
        .unwrap()
        .execute("UPDATE proposals SET status = 'told' WHERE id = 0", [])
        .unwrap();
    let e = err(&dir);
    assert!(
        e.contains("inconsistent: proposal 0 is marked told but has no trial row"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A session another process keeps locked past the busy timeout (5 s) is a clear error,
/// and the step goes through once the lock is released.
#[test]
fn a_session_locked_past_the_busy_timeout_says_so() {
    let dir = scratch("busy");
    let mut s = Session::create(&dir, spec(LearnerKind::Pi2, 1)).unwrap();
    let holder = rusqlite::Connection::open(dir.join("session.db")).unwrap();
    holder.execute_batch("BEGIN EXCLUSIVE").unwrap();
    let e = s.ask().unwrap_err().to_string();
    assert!(e.contains("the session is busy"), "{e}");
    holder.execute_batch("COMMIT").unwrap();
    s.ask().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

/// Stored matrices and signals whose sizes do not fit (edited by hand or by a foreign
/// tool) are refused on opening with the item named, never read out of shape.
#[test]
fn stored_blobs_of_the_wrong_size_are_refused_naming_them() {
    let dir = scratch("blobs");
    let mut s = Session::create(&dir, spec(LearnerKind::IlcPi2, 1)).unwrap();
    by_hand(&mut s);
    s.ask().unwrap();
    drop(s);
    let db = dir.join("session.db");
    let pristine = std::fs::read(&db).unwrap();
    for (edit, says) in [
        (
            "UPDATE proposals SET plan_position = substr(plan_position, 1, length(plan_position) - 8) WHERE status = 'pending'",
            "plan positions",
        ),
        (
            "UPDATE signals SET cols = 0 WHERE name = 'ilc.error'",
            "ilc.error",
        ),
        (
            "UPDATE signals SET vals = substr(vals, 1, length(vals) - 8) WHERE name = 'ilc.error'",
            "ilc.error",
        ),
    ] {
        std::fs::write(&db, &pristine).unwrap();
        let _ = std::fs::remove_file(dir.join("session.db-wal"));
        let c = rusqlite::Connection::open(&db).unwrap();
        assert_eq!(c.execute(edit, []).unwrap(), 1, "{edit}");
        drop(c);
        let e = Session::open(&dir).unwrap_err().to_string();
        assert!(e.contains(says), "{edit}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `run` goes on past a proposal another process told first, but stops at any other
/// failure of a step (here the store refusing the state write), with that error.
#[test]
fn run_stops_at_a_failing_step_with_its_error() {
    let dir = scratch("run-fails");
    let mut s = Session::create(&dir, spec(LearnerKind::Pi2, 1)).unwrap();
    s.run(2, |_| {}).unwrap();
    // A pending proposal, so that run's first step writes nothing before its tell.
    let pending = s.ask().unwrap();
    let db = rusqlite::Connection::open(dir.join("session.db")).unwrap();
    db.execute_batch(
        "CREATE TRIGGER block BEFORE UPDATE ON state BEGIN SELECT RAISE(ABORT, 'blocked'); END;",
    )
    .unwrap();
    let e = s.run(3, |_| {}).unwrap_err().to_string();
    assert!(e.contains("blocked"), "{e}");
    assert_eq!(
        s.pending().unwrap().unwrap().id,
        pending.id,
        "the tell wrote nothing"
    );
    db.execute_batch("DROP TRIGGER block").unwrap();
    s.run(1, |_| {}).unwrap();
    assert_eq!(s.status().unwrap().trials, 3);
    let _ = std::fs::remove_dir_all(&dir);
}
