//! Merge beside its code: parts of runs that differ in any one field of the run's
//! description are refused, each field on its own; parts of one run merge to the unsharded
//! run's record; a changed series, shard or count is refused by the checks that guard it.

use direx_tasks::experiment::{
    Instance, LearnerKind, Partial, Registry, RunDescription, RunSpec, Shard, ShardError, merge,
    run, run_shard,
};

fn demo(k_via: f64) -> Instance {
    let registry = Registry::builtin();
    let entry = registry.get("demo").unwrap();
    let mut config = entry.default_config();
    config["k_via"] = k_via.into();
    entry.build(config).unwrap()
}

fn spec(experiment: &Instance) -> RunSpec {
    let mut s = RunSpec::defaults_for(experiment);
    s.series = 3;
    s.iterations = 6;
    s
}

fn part(experiment: &Instance, spec: &RunSpec, index: usize) -> Partial {
    let d = RunDescription::of(experiment, spec).unwrap();
    run_shard(experiment, &d, Shard::new(index, 2).unwrap(), 1, &()).unwrap()
}

fn names() -> [String; 2] {
    ["p0".to_owned(), "p1".to_owned()]
}

#[test]
fn run_hashes_are_fnv_1a_of_the_description_and_stay_as_published() {
    // FNV-1a 64 of "hello" is a430d84680aabd0b (the algorithm's published test vector
    // family); a run hash is that of the description's JSON, so a stored part's hash
    // reproduces.
    let e = demo(1000.0);
    let d = RunDescription::of(&e, &spec(&e)).unwrap();
    let json = serde_json::to_string(&d).unwrap();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in json.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    assert_eq!(d.hash(), format!("{h:016x}"));
    let mut hello: u64 = 0xcbf2_9ce4_8422_2325;
    for b in "hello".bytes() {
        hello ^= u64::from(b);
        hello = hello.wrapping_mul(0x0000_0100_0000_01b3);
    }
    assert_eq!(format!("{hello:016x}"), "a430d84680aabd0b");
}

#[test]
fn parts_of_one_run_merge_to_the_unsharded_record() {
    let e = demo(1000.0);
    let s = spec(&e);
    let merged = merge(&[part(&e, &s, 1), part(&e, &s, 0)], &names()).unwrap();
    let whole = run(&e, &s, &()).unwrap();
    assert_eq!(merged.runs.len(), whole.runs.len());
    for (a, b) in merged.runs.iter().zip(&whole.runs) {
        assert_eq!(a.costs, b.costs);
        assert_eq!(a.policy_costs, b.policy_costs);
        assert_eq!(a.mean, b.mean);
    }
}

#[test]
fn parts_of_runs_that_differ_in_one_field_are_refused() {
    let e = demo(1000.0);
    let base = spec(&e);
    let first = part(&e, &base, 0);
    type Change = fn(&mut RunSpec);
    let changes: [(&str, Change); 6] = [
        ("trials", |s| s.iterations = 7),
        ("seed", |s| s.seed = 2),
        ("series", |s| s.series = 4),
        ("learners", |s| s.learners = vec![LearnerKind::Pi2]),
        ("settings", |s| s.overrides.sigma = Some(3.0)),
        ("grid", |s| {
            s.grid = vec![Default::default(), Default::default()]
        }),
    ];
    for (field, change) in changes {
        let mut other = base.clone();
        change(&mut other);
        let second = part(&e, &other, 1);
        let err = merge(&[first.clone(), second], &names()).unwrap_err();
        assert!(
            matches!(
                err,
                direx_tasks::experiment::ExperimentError::Shard(ShardError::OtherRun { .. })
            ),
            "{field}: {err}"
        );
    }
    // The task's configuration is part of the run too.
    let other_task = demo(999.0);
    let second = part(&other_task, &spec(&other_task), 1);
    let err = merge(&[first.clone(), second], &names()).unwrap_err();
    assert!(err.to_string().contains("another run"), "{err}");
}

#[test]
fn a_part_whose_description_or_results_were_edited_is_refused() {
    let e = demo(1000.0);
    let s = spec(&e);
    let (a, b) = (part(&e, &s, 0), part(&e, &s, 1));
    let mut edited = a.clone();
    edited.description.iterations = 5;
    let err = merge(&[edited, b.clone()], &names()).unwrap_err();
    assert!(matches!(
        err,
        direx_tasks::experiment::ExperimentError::Shard(ShardError::Tampered { .. })
    ));
    let mut edited = a.clone();
    edited.series[1].costs[0] += 1.0;
    let err = merge(&[edited, b.clone()], &names()).unwrap_err();
    assert!(matches!(
        err,
        direx_tasks::experiment::ExperimentError::Shard(ShardError::Edited { .. })
    ));
    // A shard given twice, and one missing.
    let err = merge(&[a.clone(), a.clone()], &names()).unwrap_err();
    assert!(err.to_string().contains("given twice"), "{err}");
    let err = merge(std::slice::from_ref(&a), &names()).unwrap_err();
    assert!(err.to_string().contains("shards missing: 1/2"), "{err}");
}

#[test]
fn a_forged_part_whose_digest_was_recomputed_fails_the_field_checks() {
    let e = demo(1000.0);
    let s = spec(&e);
    let (a, b) = (part(&e, &s, 0), part(&e, &s, 1));
    type Edit = fn(&mut Partial);
    let edits: [(Edit, &str); 14] = [
        (
            |p| p.series[0].switch_iteration = Some(7),
            "switch at trial 7",
        ),
        (|p| p.wall_s = -1.0, "wall_s -1"),
        (|p| p.wall_s = 1e13, "wall_s 10000000000000"),
        (|p| p.wall_s = 1e12, "wall_s 1000000000000"),
        (|p| p.threads = (1 << 20) + 1, "threads 1048577"),
        (|p| p.shard.index = 7, "need 0 <= index < count"),
        (|p| p.shard.count = 0, "need 0 <= index < count"),
        (
            |p| p.series[0].policy_costs.truncate(2),
            "2 values of `policy_costs`, expected 6",
        ),
        (|p| p.series[1].costs.push(1.0), "7 values of `costs`"),
        (|p| p.series.truncate(1), "1 series for 2 jobs"),
        (|p| p.series[0].series = 2, "holds series 2, expected 0"),
        (
            |p| p.series[0].switch_iteration = Some(0),
            "switch at trial 0",
        ),
        (|p| p.wall_s = f64::INFINITY, "wall_s inf"),
        (|p| p.threads = 0, "threads 0"),
    ];
    for (edit, expected) in edits {
        let mut forged = a.clone();
        edit(&mut forged);
        forged.digest = forged.content_digest();
        let err = merge(&[forged, b.clone()], &names()).unwrap_err();
        assert!(
            matches!(
                err,
                direx_tasks::experiment::ExperimentError::Shard(ShardError::Field { .. })
            ),
            "{expected}: {err}"
        );
        assert!(err.to_string().contains(expected), "{expected}: {err}");
    }
    // The limits themselves are allowed: a switch at the last trial, 2^20 threads.
    type Keep = fn(&mut Partial);
    let allowed: [Keep; 2] = [
        |p| p.series[0].switch_iteration = Some(6),
        |p| p.threads = 1 << 20,
    ];
    for edit in allowed {
        let mut forged = a.clone();
        edit(&mut forged);
        forged.digest = forged.content_digest();
        merge(&[forged, b.clone()], &names()).unwrap();
    }
}
