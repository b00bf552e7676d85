//! The `direx` binary end to end: fit → rollout round trip, and one-line errors with exit 2.

use std::path::PathBuf;

mod common;

fn direx(args: &[&str]) -> (i32, String, String) {
    common::direx(args, "")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("direx-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn fit_then_rollout_reproduces_the_demo() {
    let demo = scratch("demo.csv");
    let mut text = String::from("t,y1,y2\n");
    for k in 0..=200 {
        let t = k as f64 * 0.005;
        let s = 10.0 * t.powi(3) - 15.0 * t.powi(4) + 6.0 * t.powi(5);
        text.push_str(&format!("{t},{},{}\n", s, 0.5 - s));
    }
    std::fs::write(&demo, text).unwrap();
    let json = scratch("dmp.json");
    let (code, _, err) = direx(&[
        "dmp",
        "fit",
        "--demo",
        demo.to_str().unwrap(),
        "--basis",
        "20",
        "--out",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, csv, err) = direx(&[
        "dmp",
        "rollout",
        "--dmp",
        json.to_str().unwrap(),
        "--dt",
        "0.005",
    ]);
    assert_eq!(code, 0, "{err}");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t,y1,y2,yd1,yd2,ydd1,ydd2"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 201);
    let last = &rows[200];
    assert!((last[0] - 1.0).abs() < 1e-9);
    // Explicit Euler at 5 ms: the end stays within a few mm of the demo's end.
    assert!(
        (last[1] - 1.0).abs() < 0.02 && (last[2] + 0.5).abs() < 0.02,
        "{last:?}"
    );
    let mid = &rows[100];
    assert!((mid[1] - 0.5).abs() < 0.02, "{mid:?}");
}

#[test]
fn malformed_inputs_exit_2_with_one_line() {
    let bad = scratch("bad.csv");
    std::fs::write(&bad, "t,y1\n0,0\n0.1,zz\n0.2,1\n").unwrap();
    let (code, _, err) = direx(&[
        "dmp",
        "fit",
        "--demo",
        bad.to_str().unwrap(),
        "--basis",
        "3",
    ]);
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("bad.csv: row 3, column y1: not a number"),
        "{err}"
    );

    let few = scratch("few.csv");
    std::fs::write(&few, "t,y1\n0,0\n0.1,0.5\n0.2,1\n").unwrap();
    let (code, _, err) = direx(&[
        "dmp",
        "fit",
        "--demo",
        few.to_str().unwrap(),
        "--basis",
        "5",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("3 samples cannot determine 5"), "{err}");

    let json = scratch("broken.json");
    std::fs::write(&json, "{\"tau\": 1.0, \"oops\": true}").unwrap();
    let (code, _, err) = direx(&["dmp", "rollout", "--dmp", json.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("broken.json: malformed DMP JSON"), "{err}");

    let (code, _, err) = direx(&["dmp", "rollout", "--dmp", "/nonexistent/x.json"]);
    assert_eq!(code, 2);
    assert!(err.contains("cannot read"), "{err}");

    // Argument errors are one line too, and a negative K_u reaches the range check.
    let (code, _, err) = direx(&["run", "viapoint", "--set", "ilc_map=foo"]);
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("bad value for `ilc_map`") && err.contains("`norm-optimal`"),
        "{err}"
    );
    let (code, _, err) = direx(&["eval", "viapoint", "--ku", "-1"]);
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("k_u must be finite and >= 0"), "{err}");
}

#[test]
fn demo_learns() {
    let dir = scratch("demo-run");
    let (code, out, err) = direx(&[
        "run",
        "demo",
        "--series",
        "2",
        "--iterations",
        "60",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("rwr"), "{out}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    assert_eq!(json["task"], "demo");
    let means: Vec<f64> = json["runs"][0]["mean"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(means.len(), 60);
    assert!(means[59] < 0.9 * means[0], "{} -> {}", means[0], means[59]);
    // Trials to within a margin of a reference: the last trial's mean as the reference is
    // reached within 0 % at the latest on the last trial, and within 1000 % from trial 1.
    let reference = means[59].to_string();
    let (code, table, err) = direx(&[
        "within",
        dir.to_str().unwrap(),
        "--reference",
        &reference,
        "--percent",
        "1000,0",
    ]);
    assert_eq!(code, 0, "{err}");
    let row = table.lines().find(|l| l.starts_with("| rwr |")).unwrap();
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    let last_above = means.iter().rposition(|m| *m > means[59]);
    let zero = last_above.map_or(1, |i| i + 2);
    assert_eq!(cells[2], "1", "{table}");
    assert_eq!(cells[3], zero.to_string(), "{table}");
    assert!(cells[4].ends_with("(1.000×)"), "{table}");
    for (args, what) in [
        (vec!["--reference", "0"], "--reference"),
        (vec!["--reference", "1", "--percent", "-1"], "--percent"),
    ] {
        let mut all = vec!["within", dir.to_str().unwrap()];
        all.extend(args);
        let (code, _, err) = direx(&all);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains(what) && err.lines().count() == 1, "{err}");
    }
    let missing = dir.join("nothing-here.json");
    let (code, _, err) = direx(&["within", missing.to_str().unwrap(), "--reference", "1"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("nothing-here.json"), "{err}");
}

#[test]
fn tasks_are_listed_and_reached_by_name() {
    let (code, out, err) = direx(&["tasks"]);
    assert_eq!(code, 0, "{err}");
    let names: Vec<&str> = out
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert_eq!(
        names,
        ["viapoint", "pendulum", "cup", "demo", "external"],
        "{out}"
    );
    let (code, _, err) = direx(&["run", "pendulum-x"]);
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains(
            "unknown task `pendulum-x` (registered: viapoint, pendulum, cup, demo, external)"
        ),
        "{err}"
    );
    let (code, _, err) = direx(&["run", "demo", "--learner", "ilc-pi2"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("task `demo` has no directed explorer"),
        "{err}"
    );
    let (code, _, err) = direx(&["run", "demo", "--learner", "ilc-cma-es"]);
    assert_eq!(code, 2);
    assert!(err.contains("has no directed explorer"), "{err}");
    // The robot's own task is registered, but only a session can drive it.
    let (code, _, err) = direx(&["run", "external"]);
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("needs a policy: --dmp FILE or --demo FILE"),
        "{err}"
    );
}

#[test]
fn cma_es_learners_run_from_the_command_line() {
    let out_dir = scratch("cma");
    let (code, out, err) = direx(&[
        "run",
        "viapoint",
        "--compare",
        "cma-es,ilc-cma-es",
        "--lambda",
        "6",
        "--series",
        "2",
        "--iterations",
        "30",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("cma-es") && out.contains("ilc-cma-es"),
        "{out}"
    );
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("results.json")).unwrap())
            .unwrap();
    let runs = results["runs"].as_array().unwrap();
    assert_eq!(runs[0]["learner"], "cma-es");
    assert_eq!(runs[0]["settings"]["lambda"], 6);
    // ILC+CMA-ES is far below CMA-ES alone after 30 trials.
    let last = |r: &serde_json::Value| r["mean"][29].as_f64().unwrap();
    assert!(last(&runs[1]) < 0.5 * last(&runs[0]), "{runs:?}");
    let (code, _, err) = direx(&["run", "viapoint", "--learner", "cma-es", "--lambda", "1"]);
    assert_eq!(code, 2);
    assert!(err.contains("lambda must be >= 2"), "{err}");
}

#[test]
fn settings_resolve_from_defaults_file_and_set() {
    let (code, out, err) = direx(&["run", "viapoint", "--print-config"]);
    assert_eq!(code, 0, "{err}");
    let defaults: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(defaults["k_u"], 0.5);
    assert_eq!(defaults["ilc_map"], "norm-optimal");

    let file = scratch("cfg.json");
    std::fs::write(&file, r#"{"k_u": 0.25, "ilc_map": "refit"}"#).unwrap();
    let (code, out, err) = direx(&[
        "run",
        "viapoint",
        "--config",
        file.to_str().unwrap(),
        "--set",
        "k_u=0",
        "--set",
        "via=[0.4,0.5]",
        "--print-config",
    ]);
    assert_eq!(code, 0, "{err}");
    let c: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(c["k_u"], 0.0, "--set applies after --config");
    assert_eq!(c["ilc_map"], "refit");
    assert_eq!(c["via"], serde_json::json!([0.4, 0.5]));
    // --ku is an alias of --set k_u=…
    let (_, out, _) = direx(&["run", "viapoint", "--ku", "0", "--print-config"]);
    let c: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(c["k_u"], 0.0);

    let never = scratch("never");
    for (args, want) in [
        (
            vec!["--set", "k_uu=1"],
            "unknown setting `k_uu` (valid keys: dof,",
        ),
        (vec!["--set", "dof=ten"], "bad value for `dof`"),
        (vec!["--set", "k_u"], "--set expects key=value"),
        (vec!["--sigma", "-1"], "standard deviation -1"),
    ] {
        let mut all = vec!["run", "viapoint", "--series", "1", "--iterations", "2"];
        all.extend(args);
        all.extend(["--out", never.to_str().unwrap()]);
        let (code, _, err) = direx(&all);
        assert_eq!(code, 2, "{all:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(want), "{all:?}: {err}");
    }
    let bad = scratch("bad-cfg.json");
    std::fs::write(&bad, r#"{"k_u": 1, "oops": 2}"#).unwrap();
    let (code, _, err) = direx(&["run", "viapoint", "--config", bad.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown setting `oops`"), "{err}");
}

#[test]
fn the_trial_log_has_one_line_per_trial() {
    let dir = scratch("logged");
    let log = scratch("trials.jsonl");
    let (code, out, err) = direx(&[
        "run",
        "viapoint",
        "--series",
        "2",
        "--iterations",
        "5",
        "--log",
        log.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("trials.jsonl"), "{out}");
    let text = std::fs::read_to_string(&log).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2 * 2 * 5);
    assert_eq!(lines[0]["learner"], "ilc-pi2");
    assert_eq!(lines[0]["exploration"], "directed");
    for key in ["series", "trial", "iteration", "total", "policy_total"] {
        assert!(lines[0][key].is_number(), "{key}: {}", lines[0]);
    }
    for key in ["acceleration", "parameter", "via_point"] {
        assert!(lines[0]["parts"][key].is_number(), "{key}");
    }
    assert_eq!(lines[19]["learner"], "pi2");
    assert_eq!(lines[19]["exploration"], "random");
    // Nothing is left behind but the outputs themselves.
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "arm.png",
            "convergence.png",
            "convergence.svg",
            "results.json"
        ]
    );
}

/// A pose demonstration (t,x,y,z,qw,qx,qy,qz, some rows with the sign flipped) fits a pose
/// DMP whose rollout writes position, quaternion, velocity and angular velocity columns
/// and ends at the demonstrated pose; a non-unit quaternion is a one-line error.
#[test]
fn a_pose_demonstration_fits_and_rolls_out_a_pose_dmp() {
    let demo = scratch("pose.csv");
    let mut text = String::from("t,x,y,z,qw,qx,qy,qz\n");
    for k in 0..=250 {
        let t = k as f64 * 0.004;
        let m = 10.0 * t.powi(3) - 15.0 * t.powi(4) + 6.0 * t.powi(5);
        let (c, s) = ((0.5 * m).cos(), (0.5 * m).sin());
        let sign = if k % 4 == 3 { -1.0 } else { 1.0 };
        let q = [c, 0.6 * s, 0.0, 0.8 * s].map(|v| sign * v);
        text.push_str(&format!(
            "{t},{},{},{},{},{},{},{}\n",
            0.4 * m,
            0.1 - 0.3 * m,
            0.2,
            q[0],
            q[1],
            q[2],
            q[3]
        ));
    }
    std::fs::write(&demo, text).unwrap();
    let json = scratch("pose.json");
    let (code, _, err) = direx(&[
        "dmp",
        "fit",
        "--demo",
        demo.to_str().unwrap(),
        "--basis",
        "20",
        "--out",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = direx(&[
        "dmp",
        "rollout",
        "--dmp",
        json.to_str().unwrap(),
        "--dt",
        "0.004",
    ]);
    assert_eq!(code, 0, "{err}");
    let mut lines = out.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,x,y,z,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz,ax,ay,az,dwx,dwy,dwz"
    );
    let last: Vec<f64> = out
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(last.len(), 20);
    let goal = [
        0.4,
        -0.2,
        0.2,
        0.5f64.cos(),
        0.6 * 0.5f64.sin(),
        0.0,
        0.8 * 0.5f64.sin(),
    ];
    for (j, g) in goal.iter().enumerate() {
        assert!(
            (last[1 + j] - g).abs() < 2e-3,
            "column {j}: {} vs {g}",
            last[1 + j]
        );
    }
    // The angular velocity has died out at the end, about the demonstrated axis on the way.
    assert!(
        last[11..14].iter().all(|w| w.abs() < 0.05),
        "{:?}",
        &last[11..14]
    );
    let bad = scratch("pose-bad.csv");
    std::fs::write(
        &bad,
        "t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n0.1,0,0,0,0.5,0,0,0\n",
    )
    .unwrap();
    let (code, _, err) = direx(&[
        "dmp",
        "fit",
        "--demo",
        bad.to_str().unwrap(),
        "--basis",
        "2",
    ]);
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("not a unit quaternion"), "{err}");
    let (code, _, err) = direx(&[
        "dmp",
        "fit",
        "--demo",
        demo.to_str()
            .unwrap()
            .replace("pose.csv", "nope.csv")
            .as_str(),
        "--basis",
        "2",
    ]);
    assert_eq!(code, 2, "{err}");
}
