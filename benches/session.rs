//! Robot sessions on their SQLite store: one trial through the store (ask, the simulated
//! via-point rollout, tell with its transaction and the policy's evaluation; target: the
//! store's ask + tell round trip ≤ 2 ms) beside the same trial in memory, and opening a
//! session of 10,000 trials (target ≤ 200 ms).

use criterion::{Criterion, criterion_group, criterion_main};
use direx::session::{Session, SessionSpec};
use direx_tasks::experiment::{Instance, LearnerKind, Registry, assemble};
use std::hint::black_box;
use std::path::PathBuf;

fn spec() -> (SessionSpec, Instance) {
    let e = Registry::builtin()
        .get("viapoint")
        .unwrap()
        .build(serde_json::json!({}))
        .unwrap();
    let spec = SessionSpec {
        task: "viapoint".into(),
        config: e.config_json(),
        external: None,
        learner: LearnerKind::IlcPi2,
        settings: e.preset(LearnerKind::IlcPi2),
        seed: 1,
        series: 0,
    };
    (spec, e)
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("direx-bench-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn trial(c: &mut Criterion) {
    let (spec, e) = spec();
    let dir = scratch("trial");
    let mut session = Session::create(&dir, spec.clone()).unwrap();
    session.run(100, |_| {}).unwrap();
    c.bench_function(
        "session trial viapoint (ask + rollout + tell + evaluation, stored)",
        |b| b.iter(|| session.run(black_box(1), |_| {}).unwrap()),
    );
    let mut learner = assemble(&e, spec.learner, &spec.settings, 1, 0).unwrap();
    for _ in 0..100 {
        learner.run_trial().unwrap();
    }
    c.bench_function(
        "session trial viapoint, in memory (run_trial + evaluation)",
        |b| {
            b.iter(|| {
                learner.run_trial().unwrap();
                black_box(learner.evaluate().unwrap())
            })
        },
    );
    drop(session);
    let _ = std::fs::remove_dir_all(&dir);
}

fn open(c: &mut Criterion) {
    let (spec, _) = spec();
    let dir = scratch("open");
    let mut session = Session::create(&dir, spec).unwrap();
    session.run(10_000, |_| {}).unwrap();
    drop(session);
    let mut group = c.benchmark_group("session open");
    group.sample_size(10);
    group.bench_function("10000 trials viapoint", |b| {
        b.iter(|| Session::open(black_box(&dir)).unwrap())
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(session_benches, trial, open);
criterion_main!(session_benches);
