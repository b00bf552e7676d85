//! Bad input of every kind gets a clear error, never a panic, hang, abort or silent garbage:
//! property tests over the readers and `eval`'s line parser, and one CLI check per class of
//! failure that adversarial use found, each under a time limit.

use direx::io::parse_demo_csv;
use direx_policies::{Dmp, Sampling};
use direx_tasks::demo::DemoTask;
use direx_tasks::experiment::{Instance, score_line};
use proptest::prelude::*;
use std::time::Duration;
mod common;
use common::direx_within;

const GOOD_CSV: &str = "t,y1,y2\n0,0,1\n0.25,0.1,0.9\n0.5,0.5,0.6\n0.75,0.9,0.2\n1,1,0\n";

fn good_json() -> String {
    let demo = parse_demo_csv(GOOD_CSV, "good.csv").unwrap();
    let options = direx_policies::FitOptions::with_kernels(3).unwrap();
    direx_policies::fit(&demo, &options).unwrap().to_json()
}

/// Replaces, inserts or deletes characters of `text` at the given positions.
fn mutate(text: &str, edits: &[(usize, u8, char)]) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    for &(at, kind, c) in edits {
        if chars.is_empty() {
            chars.push(c);
            continue;
        }
        let i = at % chars.len();
        match kind % 3 {
            0 => chars[i] = c,
            1 => chars.insert(i, c),
            _ => {
                chars.remove(i);
            }
        }
    }
    chars.into_iter().collect()
}

fn edits() -> impl Strategy<Value = Vec<(usize, u8, char)>> {
    let c = prop_oneof![
        Just(','),
        Just('\n'),
        Just('-'),
        Just('e'),
        Just('9'),
        Just('.'),
        Just('"'),
        Just('['),
        Just('}'),
        any::<char>()
    ];
    proptest::collection::vec((any::<usize>(), any::<u8>(), c), 1..8)
}

/// A rollout of an accepted DMP is finite or a typed error, within a bounded step count.
fn rollout_is_finite_or_an_error(dmp: &Dmp) {
    let dt = (dmp.tau() / 500.0).max(1e-6);
    if let Ok(plan) = dmp.rollout(&Sampling::every_step(dt)) {
        assert!(plan.position.iter().all(|v| v.is_finite()));
        assert!(plan.velocity.iter().all(|v| v.is_finite()));
        assert!(plan.acceleration.iter().all(|v| v.is_finite()));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn the_csv_reader_never_panics_on_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = parse_demo_csv(&text, "fuzz.csv");
    }

    #[test]
    fn mutated_csvs_give_finite_demos_or_errors(edits in edits()) {
        let text = mutate(GOOD_CSV, &edits);
        if let Ok(demo) = parse_demo_csv(&text, "fuzz.csv") {
            prop_assert!(demo.positions().iter().all(|v| v.is_finite()));
            let options = direx_policies::FitOptions::with_kernels(2).unwrap();
            if let Ok(dmp) = direx_policies::fit(&demo, &options) {
                rollout_is_finite_or_an_error(&dmp);
            }
        }
    }

    #[test]
    fn the_dmp_reader_never_panics_and_rollouts_are_finite(edits in edits()) {
        let text = mutate(&good_json(), &edits);
        if let Ok(dmp) = Dmp::from_json(&text) {
            rollout_is_finite_or_an_error(&dmp);
        }
    }

    #[test]
    fn eval_lines_score_finitely_or_name_the_problem(line in "[\\[\\]0-9eE+\\-., a-z{}\"]{0,60}") {
        let experiment = Instance::build::<DemoTask>(direx_core::Check::check(direx_tasks::demo::ViaPoint2::default()).unwrap()).unwrap();
        match score_line(&experiment, &line) {
            Ok(reply) => prop_assert!(reply["total"].as_f64().is_some_and(f64::is_finite), "{reply}"),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn eval_scores_any_theta_finitely_or_names_the_problem(theta in proptest::collection::vec(-1e12f64..1e12, 16)) {
        let experiment = Instance::build::<DemoTask>(direx_core::Check::check(direx_tasks::demo::ViaPoint2::default()).unwrap()).unwrap();
        prop_assert_eq!(experiment.policy().n_params(), 16);
        let line = serde_json::to_string(&theta).unwrap();
        if let Ok(reply) = score_line(&experiment, &line) {
            prop_assert!(reply["total"].as_f64().is_some_and(f64::is_finite), "{reply}");
        }
    }
}

fn scratch(name: &str) -> std::path::PathBuf {
    common::scratch("hard", name)
}

const LIMIT: Duration = Duration::from_secs(60);

fn fails_with(args: &[&str], expected: &str) {
    let (code, _, err) = direx_within(args, "", LIMIT);
    assert_eq!(code, 2, "direx {args:?} should fail");
    assert_eq!(err.lines().count(), 1, "direx {args:?}: {err}");
    assert!(err.contains(expected), "direx {args:?}: {err}");
}

#[test]
fn sizes_past_the_limits_are_errors_not_panics_or_aborts() {
    let dir = scratch("sizes");
    let csv = dir.join("demo.csv");
    std::fs::write(&csv, GOOD_CSV).unwrap();
    let csv = csv.to_str().unwrap();
    fails_with(
        &[
            "dmp",
            "fit",
            "--demo",
            csv,
            "--basis",
            "18446744073709551615",
        ],
        "MAX_KERNELS",
    );
    fails_with(
        &["dmp", "fit", "--demo", csv, "--basis", "1000000000"],
        "MAX_KERNELS",
    );
    fails_with(
        &[
            "run",
            "demo",
            "--series",
            "18446744073709551615",
            "--iterations",
            "1",
        ],
        "MAX_JOBS",
    );
    fails_with(
        &[
            "run",
            "viapoint",
            "--series",
            "1",
            "--iterations",
            "18446744073709551615",
        ],
        "MAX_ITERATIONS",
    );
    let json = dir.join("dmp.json");
    std::fs::write(&json, good_json()).unwrap();
    let json_s = json.to_str().unwrap();
    fails_with(
        &["dmp", "rollout", "--dmp", json_s, "--dt", "1e-8"],
        "MAX_STEPS",
    );
    let mut dmp: serde_json::Value = serde_json::from_str(&good_json()).unwrap();
    dmp["tau"] = serde_json::json!(1e6);
    let slow = dir.join("slow.json");
    std::fs::write(&slow, dmp.to_string()).unwrap();
    fails_with(
        &[
            "dmp",
            "rollout",
            "--dmp",
            slow.to_str().unwrap(),
            "--dt",
            "0.001",
        ],
        "MAX_STEPS",
    );
    let mut dmp: serde_json::Value = serde_json::from_str(&good_json()).unwrap();
    dmp["speed"] = serde_json::json!({"centers": [1.0, 0.01], "widths": [1.0, 1.0], "weights": [-5.0, -5.0], "nu_min": 1e-300});
    let crawl = dir.join("crawl.json");
    std::fs::write(&crawl, dmp.to_string()).unwrap();
    fails_with(
        &[
            "dmp",
            "rollout",
            "--dmp",
            crawl.to_str().unwrap(),
            "--dt",
            "0.001",
        ],
        "nu_min",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unstable_or_overflowing_rollouts_are_errors_not_garbage() {
    let dir = scratch("garbage");
    let json = dir.join("dmp.json");
    std::fs::write(&json, good_json()).unwrap();
    let json_s = json.to_str().unwrap();
    fails_with(
        &["dmp", "rollout", "--dmp", json_s, "--dt", "0.2"],
        "Euler step is stable",
    );
    fails_with(
        &["dmp", "rollout", "--dmp", json_s, "--dt", "-1"],
        "dt must be finite and > 0",
    );
    for (key, value, expected) in [
        ("beta_z", serde_json::json!(1e9), "Euler step is stable"),
        ("tau", serde_json::json!(0.002), "Euler step"),
        ("goal", serde_json::json!([1e308, 1e308]), "is not finite"),
    ] {
        let mut dmp: serde_json::Value = serde_json::from_str(&good_json()).unwrap();
        dmp[key] = value;
        let path = dir.join(format!("{key}.json"));
        std::fs::write(&path, dmp.to_string()).unwrap();
        fails_with(
            &[
                "dmp",
                "rollout",
                "--dmp",
                path.to_str().unwrap(),
                "--dt",
                "0.001",
            ],
            expected,
        );
    }
    // Infinite costs are refused, not written as null.
    let theta = format!("[{}]\n", vec!["1e300"; 50].join(","));
    let (code, out, _) = direx_within(&["eval", "viapoint"], &theta, LIMIT);
    assert_eq!(code, 0);
    assert!(
        out.contains("\"error\"") && out.contains("not finite") && !out.contains("null"),
        "{out}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn runs_that_overflow_or_ask_for_too_many_threads_end_quickly() {
    let dir = scratch("hangs");
    let out = dir.join("out");
    fails_with(
        &[
            "run",
            "viapoint",
            "--series",
            "2",
            "--iterations",
            "10",
            "--sigma",
            "1e80",
            "--out",
            out.to_str().unwrap(),
        ],
        "not finite",
    );
    assert!(!out.join("results.json").exists());
    let (code, _, err) = direx_within(
        &[
            "run",
            "demo",
            "--series",
            "2",
            "--iterations",
            "5",
            "--threads",
            "5000",
            "--out",
            out.to_str().unwrap(),
        ],
        "",
        Duration::from_secs(30),
    );
    assert_eq!(code, 0, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_failed_command_leaves_an_existing_output_untouched() {
    let dir = scratch("atomic");
    let out = dir.join("traj.csv");
    std::fs::write(&out, "the good old file\n").unwrap();
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\"tau\": 1}").unwrap();
    fails_with(
        &[
            "dmp",
            "rollout",
            "--dmp",
            bad.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        "malformed DMP JSON",
    );
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        "the good old file\n"
    );
    // No temporary files are left beside it.
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
    // --out on a regular file is refused before the work.
    fails_with(
        &["run", "viapoint", "--out", out.to_str().unwrap()],
        "traj.csv",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn messages_are_one_short_line_naming_the_problem() {
    let dir = scratch("messages");
    let csv = dir.join("long.csv");
    std::fs::write(&csv, format!("t,y1\n0,{}x\n1,1\n", "9".repeat(100_000))).unwrap();
    let (code, _, err) = direx_within(
        &[
            "dmp",
            "fit",
            "--demo",
            csv.to_str().unwrap(),
            "--basis",
            "1",
        ],
        "",
        LIMIT,
    );
    assert_eq!(code, 2);
    assert!(
        err.len() < 300 && err.contains("row 2") && err.contains('…'),
        "{err}"
    );
    let json = dir.join("dmp.json");
    std::fs::write(&json, good_json()).unwrap();
    let (_, _, err) = direx_within(
        &[
            "dmp",
            "rollout",
            "--dmp",
            json.to_str().unwrap(),
            "--dt",
            "1e300",
        ],
        "",
        LIMIT,
    );
    assert!(err.contains("1e300") && err.len() < 300, "{err}");
    let huge = dir.join("huge.csv");
    std::fs::write(&huge, "t,y1\n0,1e308\n1,-1e308\n2,1e308\n").unwrap();
    let (_, _, err) = direx_within(
        &[
            "dmp",
            "fit",
            "--demo",
            huge.to_str().unwrap(),
            "--basis",
            "1",
        ],
        "",
        LIMIT,
    );
    assert!(err.contains("row 2") && err.contains("derivative"), "{err}");
    let span = dir.join("span.csv");
    std::fs::write(&span, "t,y1\n-1e308,0\n1e308,1\n").unwrap();
    let (_, _, err) = direx_within(
        &[
            "dmp",
            "fit",
            "--demo",
            span.to_str().unwrap(),
            "--basis",
            "1",
        ],
        "",
        LIMIT,
    );
    assert!(
        err.contains("too large") && !err.contains("zero duration"),
        "{err}"
    );
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\"tau\": 1, \"alpha_z\": 25, \"beta_z\": 6.25, \"alpha_x\": 4.6, \"centers\": [1], \"widths\": [1], \"weights\": [[1, 2]], \"goal\": [1], \"start\": [0]}").unwrap();
    let (_, _, err) = direx_within(
        &["dmp", "rollout", "--dmp", bad.to_str().unwrap()],
        "",
        LIMIT,
    );
    assert_eq!(err.matches("malformed DMP JSON").count(), 1, "{err}");
    let (code, _, err) = direx_within(&["merge"], "", LIMIT);
    assert_eq!(code, 2);
    assert!(err.contains("<OUT>") && err.contains("<PARTS>"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
