//! A task defined in this file alone — a 1-D quadratic tracking problem with an ILC model —
//! registered beside the built-in ones and run through the same runner, `eval` path and
//! results record as the paper's experiments.

use direx_core::validate::{Check, Valid, at_least, finite, positive};
use direx_core::{
    Explorer, IlcModel, LinearBasis, Observer, Outcome, Params, Plan, Policy, Signal, StreamRng,
    Task, Trial, signal,
};
use direx_explorers::IlcConfig;
use direx_tasks::experiment::{
    Experiment, Instance, LearnerKind, LearnerSettings, Overrides, Registry, RunSpec, Setup,
    TaskDef, TrialLog, resolve_config, run, score_line, trajectory_ilc,
};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::sync::{Arc, Mutex};

/// θ is the command at n samples; the plant reproduces it; the target is a constant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct QuadraticConfig {
    samples: usize,
    target: f64,
    weight: f64,
}

impl Default for QuadraticConfig {
    fn default() -> Self {
        Self {
            samples: 6,
            target: 1.0,
            weight: 1.0,
        }
    }
}

impl Check for QuadraticConfig {
    type Error = direx_core::Invalid;
    fn validate(&self) -> Result<(), direx_core::Invalid> {
        at_least("samples", self.samples, 1)?;
        finite("target", &[self.target])?;
        positive("weight", self.weight)?;
        Ok(())
    }
}

/// The identity policy: sample k is θ_k, with a one-hot basis so PI² can project.
#[derive(Debug)]
struct Identity {
    n: usize,
}

impl Identity {
    fn phase(&self, k: usize) -> f64 {
        1.0 - k as f64 / self.n as f64
    }
}

impl LinearBasis for Identity {
    fn blocks(&self) -> usize {
        1
    }
    fn per_block(&self) -> usize {
        self.n
    }
    fn activations_into(&self, phase: f64, out: &mut [f64]) {
        let k = ((1.0 - phase) * self.n as f64).round() as usize;
        for (j, o) in out.iter_mut().enumerate() {
            *o = if j == k { 1.0 } else { 0.0 };
        }
    }
}

impl Policy for Identity {
    fn n_params(&self) -> usize {
        self.n
    }
    fn plan(&self, theta: &Params) -> direx_core::Result<Plan> {
        let n = self.n;
        Ok(Plan {
            time: (0..n).map(|k| k as f64 + 1.0).collect(),
            phase: (0..n).map(|k| self.phase(k)).collect(),
            position: DMatrix::from_column_slice(n, 1, theta.as_slice()),
            velocity: DMatrix::zeros(n, 1),
            acceleration: DMatrix::zeros(n, 1),
        })
    }
    fn basis(&self) -> Option<&dyn LinearBasis> {
        Some(self)
    }
}

/// r(k) = w (y(k) − target)², e(k) = target − y(k), u = y.
#[derive(Debug)]
struct Plant {
    config: QuadraticConfig,
}

impl Task for Plant {
    fn run(&self, plan: &Plan, _: &Params, _: &mut StreamRng) -> direx_core::Result<Outcome> {
        let y: Vec<f64> = plan.position.column(0).iter().copied().collect();
        let c = &self.config;
        let costs: Vec<f64> = y
            .iter()
            .map(|v| c.weight * (v - c.target).powi(2))
            .collect();
        let worst = costs.iter().copied().fold(0.0, f64::max);
        let n = y.len();
        let error = DMatrix::from_iterator(n, 1, y.iter().map(|v| c.target - v));
        Ok(Outcome::new(costs, 0.0)
            .with_phase(plan.phase.clone())
            .with_part("worst", worst)
            .with_signal(signal::ILC_ERROR, Signal::new(plan.time.clone(), error))
            .with_signal(
                signal::ILC_CONTROL,
                Signal::new(plan.time.clone(), plan.position.clone()),
            ))
    }
}

impl IlcModel for Plant {
    fn to_params(&self, u: &Signal, _trial: &Trial) -> direx_core::Result<Params> {
        Ok(Params::from_iterator(u.len(), u.values.iter().copied()))
    }
    fn required_shift(&self) -> Option<usize> {
        Some(0)
    }
}

struct Quadratic {
    policy: Arc<Identity>,
    plant: Arc<Plant>,
}

impl TaskDef for Quadratic {
    const NAME: &'static str = "quadratic";
    const SUMMARY: &'static str = "1-D quadratic tracking, defined in a test";
    type Config = QuadraticConfig;
    fn from_config(config: Valid<QuadraticConfig>) -> direx_core::Result<Self> {
        let config = config.into_inner();
        Ok(Self {
            policy: Arc::new(Identity { n: config.samples }),
            plant: Arc::new(Plant { config }),
        })
    }
}

impl Experiment for Quadratic {
    fn setup(self: Arc<Self>) -> Setup {
        Setup {
            policy: self.policy.clone(),
            theta_1: Params::zeros(self.policy.n),
            task: self.plant.clone(),
        }
    }
    fn directed(
        self: Arc<Self>,
        s: &LearnerSettings,
    ) -> Option<direx_core::Result<Box<dyn Explorer>>> {
        let config = IlcConfig {
            shift: 0,
            ..IlcConfig::new(s.kappa, s.eta)
        };
        Some(trajectory_ilc(config, self.plant.clone()))
    }
    fn preset(&self, _kind: LearnerKind) -> LearnerSettings {
        LearnerSettings {
            n_best: 3,
            sigma: 0.2,
            eta: 0.5,
            ..LearnerSettings::default()
        }
    }
    fn cost_parts(&self) -> &'static [&'static str] {
        &["worst"]
    }
}

fn registry() -> Registry {
    Registry::builtin().with::<Quadratic>()
}

fn quadratic(sets: &[&str]) -> Instance {
    let registry = registry();
    let entry = registry.get("quadratic").unwrap();
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    entry
        .build(resolve_config(entry, None, &sets).unwrap())
        .unwrap()
}

/// A writer the test can read back after the log is finished.
#[derive(Clone, Default)]
struct Shared(Arc<Mutex<Vec<u8>>>);

impl Write for Shared {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn spec(threads: usize) -> RunSpec {
    RunSpec {
        learners: vec![LearnerKind::IlcPi2, LearnerKind::Pi2],
        series: 3,
        iterations: 20,
        seed: 5,
        threads,
        overrides: Overrides::default(),
        grid: Vec::new(),
    }
}

#[test]
fn a_task_of_ones_own_runs_through_the_same_path() {
    let registry = registry();
    assert!(registry.names().contains(&"quadratic"));
    assert!(registry.names().contains(&"viapoint"));
    let experiment = quadratic(&["target=2.0", "samples=4"]);
    assert_eq!(experiment.config_json()["target"], 2.0);

    let buffer = Shared::default();
    let log = TrialLog::new(
        Box::new(buffer.clone()),
        vec!["ilc-pi2".into(), "pi2".into()],
        3,
    );
    let results = run(&experiment, &spec(2), &log).unwrap();

    // The results record is the same one every task writes.
    let json = serde_json::to_value(&results).unwrap();
    assert_eq!(json["schema"], 1);
    assert_eq!(json["task"], "quadratic");
    assert_eq!(json["task_config"]["samples"], 4);
    assert_eq!(results.runs.len(), 2);
    let (ilc, pi2) = (&results.runs[0], &results.runs[1]);
    assert_eq!(ilc.learner, "ilc-pi2");
    // θ₁ = 0 costs 4 · 2² = 16. ILC with η = 0.5 and the exact model halves the error at
    // every step, so the directed trials cost 16, 4, 1, …; the switch comes once that
    // stops paying, and the policy ends far below random exploration alone.
    for c in &ilc.costs {
        assert_eq!(c[0], 16.0);
        assert!(
            (c[1] - 4.0).abs() < 1e-12 && (c[2] - 1.0).abs() < 1e-12,
            "{c:?}"
        );
    }
    assert!(
        ilc.mean[19] < 0.1 * pi2.mean[19],
        "{} vs {}",
        ilc.mean[19],
        pi2.mean[19]
    );
    assert_eq!(ilc.policy_parts["worst"].len(), 3);

    // One log line per trial, jobs in order, the same on one thread.
    let text = String::from_utf8(buffer.0.lock().unwrap().clone()).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2 * 3 * 20);
    assert_eq!(lines[0]["learner"], "ilc-pi2");
    assert_eq!(lines[0]["exploration"], "directed");
    assert_eq!(lines[0]["total"], 16.0);
    assert_eq!(lines[0]["parts"]["worst"], 4.0);
    assert_eq!(lines[119]["learner"], "pi2");
    assert_eq!(lines[119]["series"], 2);
    assert_eq!(lines[119]["trial"], 20);
    let serial_buffer = Shared::default();
    let serial_log = TrialLog::new(
        Box::new(serial_buffer.clone()),
        vec!["ilc-pi2".into(), "pi2".into()],
        3,
    );
    let serial = run(&experiment, &spec(1), &serial_log).unwrap();
    assert_eq!(serial.runs, results.runs);
    assert_eq!(*serial_buffer.0.lock().unwrap(), *buffer.0.lock().unwrap());

    // The eval path scores θ with the total and the task's named parts.
    let reply = score_line(&experiment, "[2, 2, 1, 0]").unwrap();
    assert_eq!(reply["total"], 5.0);
    assert_eq!(reply["worst"], 4.0);
    let short = score_line(&experiment, "[1]").unwrap_err().to_string();
    assert!(
        short.contains("theta: expected length 4, found 1"),
        "{short}"
    );
    assert!(experiment.optimum().is_none());
}

#[test]
fn its_settings_are_checked_by_name() {
    let registry = registry();
    let entry = registry.get("quadratic").unwrap();
    let e = resolve_config(entry, None, &["tagret=1".into()])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("unknown setting `tagret`") && e.contains("samples, target, weight"),
        "{e}"
    );
    let e = resolve_config(entry, None, &["samples=many".into()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad value for `samples`"), "{e}");
    let zero = resolve_config(entry, None, &["weight=0".into()]).unwrap();
    let e = entry.build(zero).err().unwrap().to_string();
    assert!(e.contains("weight must be finite and > 0"), "{e}");
    let e = registry.get("nope").err().unwrap().to_string();
    assert!(
        e.contains("unknown task `nope`") && e.contains("quadratic"),
        "{e}"
    );
}

/// An observer sees every trial once, from whichever thread ran it.
#[test]
fn observers_see_every_trial() {
    struct Count(Mutex<usize>, Mutex<usize>);
    impl Observer for Count {
        fn trial(&self, _e: &direx_core::TrialEvent<'_>) -> direx_core::Result<()> {
            *self.0.lock().unwrap() += 1;
            Ok(())
        }
        fn job_done(&self, _job: usize) -> direx_core::Result<()> {
            *self.1.lock().unwrap() += 1;
            Ok(())
        }
    }
    let count = Count(Mutex::new(0), Mutex::new(0));
    run(&quadratic(&[]), &spec(2), &count).unwrap();
    assert_eq!(*count.0.lock().unwrap(), 120);
    assert_eq!(*count.1.lock().unwrap(), 6);
}

/// A writer that accepts `room` bytes, then fails every write (a full disk).
struct Full {
    room: usize,
}

impl Write for Full {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if buf.len() > self.room {
            return Err(std::io::Error::other("no space left on device"));
        }
        self.room -= buf.len();
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// An observer that cannot record stops the run with its error, serially and in parallel.
#[test]
fn a_trial_log_that_cannot_write_stops_the_run() {
    let experiment = quadratic(&[]);
    for threads in [1, 2] {
        let log = TrialLog::new(
            Box::new(Full { room: 100 }),
            vec!["ilc-pi2".into(), "pi2".into()],
            3,
        );
        let err = run(&experiment, &spec(threads), &log).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("trial log") && text.contains("no space left on device"),
            "{text}"
        );
    }
    // With room for everything the same run succeeds.
    let log = TrialLog::new(
        Box::new(Full { room: usize::MAX }),
        vec!["ilc-pi2".into(), "pi2".into()],
        3,
    );
    run(&experiment, &spec(2), &log).unwrap();
}

/// The start and finish hooks frame the run: start sees the jobs and trials, finish comes
/// once after every job is done.
#[test]
fn observers_are_started_and_finished_around_the_jobs() {
    #[derive(Default)]
    struct Frame(Mutex<Vec<String>>);
    impl Observer for Frame {
        fn start(&self, jobs: usize, trials: usize) -> direx_core::Result<()> {
            self.0
                .lock()
                .unwrap()
                .push(format!("start {jobs} {trials}"));
            Ok(())
        }
        fn job_done(&self, _job: usize) -> direx_core::Result<()> {
            self.0.lock().unwrap().push("job".into());
            Ok(())
        }
        fn finish(&self) -> direx_core::Result<()> {
            self.0.lock().unwrap().push("finish".into());
            Ok(())
        }
    }
    let frame = Frame::default();
    run(&quadratic(&[]), &spec(2), &frame).unwrap();
    let events = frame.0.into_inner().unwrap();
    assert_eq!(events.first().unwrap(), "start 6 20");
    assert_eq!(events.last().unwrap(), "finish");
    assert_eq!(events.iter().filter(|e| *e == "job").count(), 6);
}
