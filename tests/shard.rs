//! Runs past one machine: shards run as separate processes and merged equal the unsharded
//! run bit for bit, sweeps shard the same way, and parts that do not belong together are
//! refused with an error naming them.

mod common;
use common::{direx, ok};
use std::path::{Path, PathBuf};

fn scratch(name: &str) -> PathBuf {
    common::scratch("shard", name)
}

/// results.json without the fields that say how it was computed (threads, wall clock).
fn costs_of(path: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("threads");
    o.remove("wall_s");
    v
}

const RUN: [&str; 6] = ["--series", "3", "--iterations", "12", "--seed", "5"];

#[test]
fn three_shards_merged_equal_the_unsharded_run() {
    let dir = scratch("run");
    let path = |p: &str| dir.join(p).to_str().unwrap().to_owned();
    let mut whole = vec!["run", "viapoint", "--compare", "ilc-pi2,pi2,cma-es"];
    whole.extend(RUN);
    let full = path("full");
    ok(&[whole.as_slice(), &["--out", &full, "--threads", "2"]].concat());
    let mut parts = Vec::new();
    for i in 0..3 {
        let out = path(&format!("s{i}"));
        let shard = format!("{i}/3");
        let text = ok(&[
            whole.as_slice(),
            &["--shard", &shard, "--out", &out, "--threads", "1"],
        ]
        .concat());
        assert!(
            text.contains(&format!("shard {i}/3: 3 of 9 jobs")),
            "{text}"
        );
        parts.push(out);
    }
    // A part may be named by its directory or its file.
    parts[1] = format!("{}/partial.json", parts[1]);
    let merged = path("merged");
    let mut args = vec!["merge", merged.as_str()];
    args.extend(parts.iter().map(String::as_str));
    let text = ok(&args);
    assert!(text.contains("merged 3 parts"), "{text}");
    assert_eq!(
        costs_of(&dir.join("merged/results.json")),
        costs_of(&dir.join("full/results.json"))
    );
    for f in ["convergence.png", "convergence.svg", "arm.png"] {
        assert!(dir.join("merged").join(f).exists(), "{f}");
    }

    // A missing shard, a duplicate, a part of another run: one clear line each, nothing
    // written.
    let bad = path("bad");
    let fail = |parts: &[&str]| {
        let mut args = vec!["merge", bad.as_str()];
        args.extend(parts);
        let (code, out, err) = direx(&args, "");
        assert_eq!(code, 2, "{out}");
        assert_eq!(err.lines().count(), 1, "{err}");
        err
    };
    let (s0, s1, s2) = (path("s0"), path("s1"), path("s2"));
    assert!(fail(&[&s0, &s2]).contains("shards missing: 1/3"));
    assert!(fail(&[&s0, &s1, &s1, &s2]).contains("shard 1/3 is given twice"));
    let other = path("other");
    let mut other_run = vec!["run", "viapoint", "--compare", "ilc-pi2,pi2,cma-es"];
    other_run.extend(["--series", "3", "--iterations", "12", "--seed", "6"]);
    ok(&[other_run.as_slice(), &["--shard", "2/3", "--out", &other]].concat());
    let err = fail(&[&s0, &s1, &other]);
    assert!(err.contains("belongs to another run"), "{err}");
    assert!(fail(&[&path("nowhere")]).contains("cannot read"));
    std::fs::write(dir.join("garbage.json"), "{\"schema\": 1}").unwrap();
    assert!(fail(&[&path("garbage.json")]).contains("not a partial result"));
    assert!(!dir.join("bad/results.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_sharded_sweep_gives_the_same_table() {
    let dir = scratch("sweep");
    let path = |p: &str| dir.join(p).to_str().unwrap().to_owned();
    let sweep = [
        "sweep",
        "viapoint",
        "--learner",
        "pi2",
        "--grid",
        "sigma=10,20",
        "--grid",
        "n_best=3,5",
        "--series",
        "3",
        "--iterations",
        "15",
        "--at",
        "5,15",
        "--threshold",
        "6.5e6",
    ];
    let whole = path("whole");
    let text = ok(&[sweep.as_slice(), &["--out", &whole]].concat());
    assert!(text.contains("sweep.csv"), "{text}");
    let mut args = vec!["merge".to_owned(), path("merged")];
    for i in 0..4 {
        let out = path(&format!("p{i}"));
        ok(&[
            sweep.as_slice(),
            &["--shard", &format!("{i}/4"), "--out", &out],
        ]
        .concat());
        args.push(out);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&args);
    let read = |p: &str| std::fs::read_to_string(dir.join(p)).unwrap();
    assert_eq!(read("whole/sweep.csv"), read("merged/sweep.csv"));
    assert_eq!(read("whole/sweep.json"), read("merged/sweep.json"));
    let csv = read("whole/sweep.csv");
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "learner,sigma,n_best,mean_5,std_5,mean_15,std_15,trials_to_threshold"
    );
    assert_eq!(lines.len(), 5);
    assert!(lines[1].starts_with("pi2,10,3,"), "{}", lines[1]);
    assert!(lines[4].starts_with("pi2,20,5,"), "{}", lines[4]);
    let table: serde_json::Value = serde_json::from_str(&read("whole/sweep.json")).unwrap();
    assert_eq!(table["rows"][3]["settings"]["sigma"], 20.0);
    assert_eq!(table["rows"][3]["settings"]["n_best"], 5);
    assert!(dir.join("whole/sweep.png").exists());
    // A grid point equals the plain run with the same settings.
    let single = path("single");
    ok(&[
        "run",
        "viapoint",
        "--learner",
        "pi2",
        "--sigma",
        "20",
        "--n-best",
        "5",
        "--series",
        "3",
        "--iterations",
        "15",
        "--out",
        &single,
    ]);
    let results = costs_of(&dir.join("single/results.json"));
    let swept = costs_of(&dir.join("whole/results.json"));
    assert_eq!(
        results["runs"][0]["policy_costs"],
        swept["runs"][3]["policy_costs"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_shards_and_grids_are_one_line_errors() {
    for (args, expected) in [
        (
            vec!["run", "demo", "--shard", "3/3"],
            "need 0 <= index < count",
        ),
        (vec!["run", "demo", "--shard", "x"], "expected i/n"),
        (
            vec!["run", "demo", "--shards", "3"],
            "--shards needs --shard auto",
        ),
        (
            vec!["sweep", "demo", "--grid", "tau=1,2"],
            "unknown key `tau`",
        ),
        (
            vec!["sweep", "demo", "--grid", "sigma=1", "--at", "0"],
            "--at 0",
        ),
    ] {
        let (code, _, err) = direx(&args, "");
        assert_eq!(code, 2, "{args:?}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(expected), "{args:?}: {err}");
    }
}
