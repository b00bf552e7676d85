//! What an adversarial user tried against the binary, each case a test: settings that size
//! memory or work, endless or special input files, outputs that cannot be replaced,
//! planted staging links, foreign stores, edited shard parts and tells that would wedge a
//! session. Every command must end within a time limit with exit 0 or 2 (never a panic or
//! an abort) and, when it fails, one line naming the problem.

use std::time::Duration;
mod common;
use common::direx_within;

const LIMIT: Duration = Duration::from_secs(60);

fn scratch(name: &str) -> std::path::PathBuf {
    common::scratch("adv", name)
}

/// `direx args` (with `stdin`) fails with exit 2 and one line containing `expected`.
fn fails_with_input(args: &[&str], stdin: &str, expected: &str) {
    let (code, _, err) = direx_within(args, stdin, LIMIT);
    assert_eq!(code, 2, "direx {args:?} should fail: {err}");
    assert_eq!(err.lines().count(), 1, "direx {args:?}: {err}");
    assert!(err.contains(expected), "direx {args:?}: {err}");
}

fn fails_with(args: &[&str], expected: &str) {
    fails_with_input(args, "", expected);
}

/// The names in `dir`, sorted.
fn names(dir: &std::path::Path) -> Vec<String> {
    let mut n: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    n.sort();
    n
}

#[test]
fn settings_that_size_memory_or_work_name_the_setting_and_the_limit() {
    let cases: &[(&str, &str, &str)] = &[
        (
            "viapoint",
            "dt=1e-300",
            "tau / dt must be 1 to 1e7 Euler steps",
        ),
        ("viapoint", "dt=1e-20", "tau / dt"),
        ("viapoint", "dt=1e-9", "tau / dt"),
        ("viapoint", "tau=1e300", "tau / dt"),
        ("viapoint", "tau=1e20", "tau / dt"),
        ("viapoint", "tau=1e5", "tau / dt"),
        ("viapoint", "dof=1000000000", "dof must be at most 1000"),
        ("pendulum", "sample_dt=1e-300", "kernel_width × sample_dt"),
        (
            "pendulum",
            "kernel_width=1e-300",
            "kernel_width × sample_dt",
        ),
        (
            "pendulum",
            "steps_per_sample=1000000000",
            "samples × steps_per_sample must be at most 1e7",
        ),
        ("pendulum", "samples=100000", "samples × samples"),
        ("cup", "nu_max=0.1", "nu_max must be >= nu_min"),
    ];
    for (task, set, expected) in cases {
        fails_with(&["run", task, "--set", set, "--print-config"], expected);
        fails_with(&["eval", task, "--set", set], expected);
    }
    fails_with(&["optimum", "viapoint", "--set", "dt=1e-300"], "tau / dt");
    fails_with(
        &[
            "sweep",
            "viapoint",
            "--set",
            "dt=1e-300",
            "--grid",
            "sigma=1,2",
        ],
        "tau / dt",
    );
    let dir = scratch("sizes");
    let s = dir.join("s");
    fails_with(
        &[
            "session",
            "new",
            s.to_str().unwrap(),
            "--task",
            "viapoint",
            "--set",
            "tau=1e6",
        ],
        "tau / dt",
    );
    assert!(!s.join("session.db").exists());
    // A rollout the plant cannot follow names the settings, not an internal proposal id
    // (the time-varying map's unbounded step drives the command there; the trust-region
    // map's bounded one does not).
    let out = dir.join("out");
    let (code, _, err) = direx_within(
        &[
            "run",
            "pendulum",
            "--set",
            "ilc_map=norm-optimal-tv",
            "--set",
            "sample_dt=1e-9",
            "--series",
            "1",
            "--iterations",
            "3",
            "--out",
            out.to_str().unwrap(),
        ],
        "",
        LIMIT,
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("sample_dt"), "{err}");
    assert!(!err.contains("18446744073709551615"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[test]
fn endless_and_special_files_are_refused_before_reading() {
    let dir = scratch("special");
    let fifo = dir.join("fifo");
    assert!(
        std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let fifo = fifo.to_str().unwrap();
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    let d = dir.to_str().unwrap();
    for special in ["/dev/zero", "/dev/urandom", fifo, d] {
        fails_with(&["run", "viapoint", "--config", special], "cannot read");
        fails_with(&["merge", out, special], "cannot read");
        fails_with(
            &[
                "dmp", "fit", "--demo", special, "--basis", "5", "--out", out,
            ],
            "cannot read",
        );
        fails_with(&["dmp", "rollout", "--dmp", special], "cannot read");
    }
    // The FIFO's name in the message says what it is.
    fails_with(&["run", "viapoint", "--config", fifo], "a FIFO");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_byte_order_mark_is_skipped_in_text_inputs() {
    let dir = scratch("bom");
    let config = dir.join("c.json");
    std::fs::write(&config, "\u{feff}{\"dt\": 0.002}").unwrap();
    let (code, out, err) = direx_within(
        &[
            "run",
            "viapoint",
            "--config",
            config.to_str().unwrap(),
            "--print-config",
        ],
        "",
        LIMIT,
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("\"dt\": 0.002"), "{out}");
    let demo = dir.join("d.csv");
    std::fs::write(&demo, "\u{feff}t,y1\n0,0\n0.5,0.4\n1,1\n").unwrap();
    let dmp = dir.join("d.json");
    let (code, _, err) = direx_within(
        &[
            "dmp",
            "fit",
            "--demo",
            demo.to_str().unwrap(),
            "--basis",
            "3",
            "--out",
            dmp.to_str().unwrap(),
        ],
        "",
        LIMIT,
    );
    assert_eq!(code, 0, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_output_that_cannot_be_replaced_leaves_every_output_as_it_was() {
    let dir = scratch("blocked");
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    let run = |iterations: &str| {
        direx_within(
            &[
                "run",
                "demo",
                "--series",
                "2",
                "--iterations",
                iterations,
                "--out",
                o,
            ],
            "",
            LIMIT,
        )
    };
    let (code, _, err) = run("3");
    assert_eq!(code, 0, "{err}");
    let before = std::fs::read(out.join("results.json")).unwrap();
    std::fs::remove_file(out.join("convergence.png")).unwrap();
    std::fs::create_dir(out.join("convergence.png")).unwrap();
    let (code, _, err) = run("4");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("convergence.png"), "{err}");
    let after = std::fs::read(out.join("results.json")).unwrap();
    assert!(after == before, "results.json was replaced");
    assert_eq!(
        names(&out),
        ["convergence.png", "convergence.svg", "results.json"],
        "no staging files are left behind"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[test]
fn planted_staging_links_are_never_written_through() {
    let dir = scratch("planted");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let victim = dir.join("victim.txt");
    std::fs::write(&victim, "precious\n").unwrap();
    // Links under every name a predictable scheme would use for the next PIDs (the tests
    // of this file run in parallel and start many processes).
    let me = std::process::id();
    for pid in me..me + 4000 {
        for name in ["results.json", "convergence.png", "convergence.svg"] {
            let link = out.join(format!(".tmp-{pid}-{name}"));
            std::os::unix::fs::symlink(&victim, link).unwrap();
        }
    }
    let dmp_out = out.join("dmp.json");
    let csv = dir.join("d.csv");
    std::fs::write(&csv, "t,y1\n0,0\n0.5,0.4\n1,1\n").unwrap();
    for pid in me..me + 4000 {
        std::os::unix::fs::symlink(&victim, out.join(format!(".tmp-{pid}-dmp.json"))).unwrap();
    }
    let (code, _, err) = direx_within(
        &[
            "run",
            "demo",
            "--series",
            "1",
            "--iterations",
            "2",
            "--out",
            out.to_str().unwrap(),
        ],
        "",
        LIMIT,
    );
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = direx_within(
        &[
            "dmp",
            "fit",
            "--demo",
            csv.to_str().unwrap(),
            "--basis",
            "3",
            "--out",
            dmp_out.to_str().unwrap(),
        ],
        "",
        LIMIT,
    );
    assert_eq!(code, 0, "{err}");
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious\n");
    for name in ["results.json", "convergence.png", "dmp.json"] {
        let meta = std::fs::symlink_metadata(out.join(name)).unwrap();
        assert!(meta.file_type().is_file(), "{name} is a regular file");
    }
    assert!(
        names(&out).iter().all(|n| !n.starts_with(".direx-")),
        "no staging files are left behind"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_foreign_or_empty_store_is_refused_and_left_unchanged() {
    let dir = scratch("foreign");
    let s = dir.join("s");
    std::fs::create_dir_all(&s).unwrap();
    let db = s.join("session.db");
    std::fs::write(&db, "").unwrap();
    let sd = s.to_str().unwrap();
    fails_with(&["session", "ask", sd], "not a direx session store");
    assert_eq!(std::fs::metadata(&db).unwrap().len(), 0);
    assert_eq!(names(&s), ["session.db"]);
    // Another program's SQLite database: refused, and not switched to WAL.
    std::fs::remove_file(&db).unwrap();
    let conn = rusqlite::Connection::open(&db).unwrap();
    conn.execute_batch(
        "CREATE TABLE readings (t REAL, v REAL); INSERT INTO readings VALUES (0, 1);",
    )
    .unwrap();
    drop(conn);
    let before = std::fs::read(&db).unwrap();
    fails_with(&["session", "status", sd], "not a direx session store");
    assert!(
        std::fs::read(&db).unwrap() == before,
        "the foreign database was changed"
    );
    assert_eq!(names(&s), ["session.db"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs the two shards of a small demo run into `dir/p0` and `dir/p1`.
fn two_parts(dir: &std::path::Path) -> [std::path::PathBuf; 2] {
    let parts = [dir.join("p0"), dir.join("p1")];
    for (i, p) in parts.iter().enumerate() {
        let shard = format!("{i}/2");
        let (code, _, err) = direx_within(
            &[
                "run",
                "demo",
                "--series",
                "3",
                "--iterations",
                "5",
                "--shard",
                &shard,
                "--out",
                p.to_str().unwrap(),
            ],
            "",
            LIMIT,
        );
        assert_eq!(code, 0, "{err}");
    }
    parts
}

#[test]
fn merge_checks_every_field_of_every_part_before_writing() {
    let dir = scratch("merge");
    let parts = two_parts(&dir);
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    let (p0, p1) = (parts[0].to_str().unwrap(), parts[1].to_str().unwrap());
    let (code, _, err) = direx_within(&["merge", o, p0, p1], "", LIMIT);
    assert_eq!(code, 0, "{err}");
    let good = std::fs::read(out.join("results.json")).unwrap();
    let file = parts[0].join("partial.json");
    let original: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    type Edit = fn(&mut serde_json::Value);
    let edits: &[(Edit, &str)] = &[
        (|v| v["series"][0]["costs"][2] = 1.0.into(), "digest"),
        (|v| v["wall_s"] = 1e308.into(), "digest"),
        (|v| v["shard"]["index"] = 7.into(), "digest"),
        (|v| v["shard"]["count"] = 0.into(), "digest"),
        (|v| v["shard"]["count"] = u64::MAX.into(), "digest"),
        (
            |v| {
                v["series"][0]["policy_costs"]
                    .as_array_mut()
                    .unwrap()
                    .truncate(2)
            },
            "digest",
        ),
        (|v| v["digest"] = "x".repeat(100_000).into(), "digest"),
    ];
    for (edit, expected) in edits {
        let mut v = original.clone();
        edit(&mut v);
        std::fs::write(&file, v.to_string()).unwrap();
        fails_with(&["merge", o, p0, p1], expected);
        let now = std::fs::read(out.join("results.json")).unwrap();
        assert!(now == good, "results.json was replaced");
        assert_eq!(
            names(&out),
            ["convergence.png", "convergence.svg", "results.json"]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn merge_range_checks_parts_whose_digest_was_recomputed() {
    use direx_tasks::experiment::{Partial, merge};
    let dir = scratch("forged");
    let parts = two_parts(&dir);
    let read = |p: &std::path::Path| -> Partial {
        serde_json::from_str(&std::fs::read_to_string(p.join("partial.json")).unwrap()).unwrap()
    };
    let (a, b) = (read(&parts[0]), read(&parts[1]));
    let names = ["a".to_owned(), "b".to_owned()];
    assert!(merge(&[a.clone(), b.clone()], &names).is_ok());
    type Edit = fn(&mut Partial);
    let edits: &[(Edit, &str)] = &[
        (|p| p.shard.index = 7, "need 0 <= index < count"),
        (|p| p.shard.count = 0, "need 0 <= index < count"),
        (|p| p.shard.count = usize::MAX, "need 0 <= index < count"),
        (
            |p| p.series[0].policy_costs.truncate(2),
            "2 values of `policy_costs`, expected 5",
        ),
        (|p| p.series[1].costs.push(1.0), "6 values of `costs`"),
        (
            |p| p.series.pop().map(|_| ()).unwrap(),
            "1 series for 2 jobs",
        ),
        (|p| p.series[0].series = 2, "holds series 2, expected 0"),
        (
            |p| p.series[0].switch_iteration = Some(99),
            "switch at trial 99",
        ),
        (|p| p.wall_s = 1e308, "wall_s 1e308"),
        (|p| p.threads = 0, "threads 0"),
        (
            |p| p.jobs = vec![0, 1],
            "its jobs are not those of shard 0/2",
        ),
        (
            |p| {
                p.series[1].policy_parts.clear();
            },
            "has the cost parts []",
        ),
    ];
    for (edit, expected) in edits {
        let mut forged = a.clone();
        edit(&mut forged);
        forged.digest = forged.content_digest();
        let e = merge(&[forged, b.clone()], &names).unwrap_err().to_string();
        assert!(e.starts_with("a: "), "{e}");
        assert!(e.contains(expected), "{expected}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `direx args` with no input that must succeed; returns its stdout.
fn ok(args: &[&str]) -> String {
    let (code, out, err) = direx_within(args, "", LIMIT);
    assert_eq!(code, 0, "direx {args:?}: {err}");
    out
}

/// The number of samples of the pending proposal's plan (`ask --format csv` rows).
fn plan_samples(session: &str) -> usize {
    ok(&["session", "ask", session, "--format", "csv"])
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with('t'))
        .count()
}

#[test]
fn a_tell_the_learner_could_not_use_is_refused_and_the_session_goes_on() {
    let dir = scratch("wedge");
    let s = dir.join("s");
    let sd = s.to_str().unwrap();
    ok(&[
        "session",
        "new",
        sd,
        "--task",
        "viapoint",
        "--learner",
        "pi2",
    ]);
    let n = plan_samples(sd);
    let costs = |count: usize| {
        let path = dir.join(format!("c{count}.csv"));
        std::fs::write(&path, "1\n".repeat(count)).unwrap();
        path
    };
    // PI² reads the cost of every plan step at its phase: one cost, or 5000 for a plan of
    // n samples, would fail every later update.
    for count in [1, 5000] {
        let c = costs(count);
        fails_with(
            &[
                "session",
                "tell",
                sd,
                "--id",
                "0",
                "--costs",
                c.to_str().unwrap(),
            ],
            "without a phase stamp",
        );
    }
    let c = costs(n);
    ok(&[
        "session",
        "tell",
        sd,
        "--id",
        "0",
        "--costs",
        c.to_str().unwrap(),
    ]);
    // Enough trials for a full PI² update over N_b of them: the session never wedges.
    ok(&["session", "run", sd, "--trials", "12"]);
    assert_eq!(plan_samples(sd), n);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_store_whose_rows_contradict_each_other_is_refused_not_spun_on() {
    let dir = scratch("inconsistent");
    let s = dir.join("s");
    let sd = s.to_str().unwrap();
    ok(&["session", "new", sd, "--task", "demo"]);
    ok(&["session", "ask", sd]);
    let conn = rusqlite::Connection::open(s.join("session.db")).unwrap();
    conn.execute("UPDATE proposals SET status = 'told' WHERE id = 0", [])
        .unwrap();
    drop(conn);
    fails_with(
        &["session", "run", sd, "--trials", "3"],
        "inconsistent: proposal 0 is marked told but has no trial row",
    );
    fails_with(&["session", "ask", sd], "inconsistent");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn echoed_input_is_cut_and_escaped_in_the_one_error_line() {
    let dir = scratch("echo");
    let s = dir.join("s");
    let sd = s.to_str().unwrap();
    ok(&["session", "new", sd, "--task", "demo"]);
    ok(&["session", "ask", sd]);
    let reason = "line one\nline two ".repeat(2000);
    ok(&["session", "abandon", sd, "--id", "0", "--reason", &reason]);
    let (code, _, err) = direx_within(&["session", "ask", sd], "", LIMIT);
    assert_eq!(code, 0, "{err}");
    let c = dir.join("c.csv");
    std::fs::write(&c, "1\n").unwrap();
    let (code, _, err) = direx_within(
        &[
            "session",
            "tell",
            sd,
            "--id",
            "0",
            "--costs",
            c.to_str().unwrap(),
        ],
        "",
        LIMIT,
    );
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("line one\\nline two"), "{err}");
    assert!(err.len() < 300, "{} bytes: {err}", err.len());
    let huge = "9".repeat(100_000);
    let string = format!("via=[\"{}\", 1]", "x".repeat(20_000));
    let kernels = format!("kernels={huge}");
    let grid = format!("sigma={huge}x");
    let cases: [&[&str]; 3] = [
        &["run", "viapoint", "--set", &kernels, "--print-config"],
        &["run", "viapoint", "--set", &string, "--print-config"],
        &["sweep", "viapoint", "--grid", &grid],
    ];
    for args in cases {
        let (code, _, err) = direx_within(args, "", LIMIT);
        assert_eq!(code, 2, "{err}");
        assert_eq!(err.lines().count(), 1);
        assert!(err.len() < 600, "{} bytes: {}", err.len(), &err[..200]);
        assert!(err.contains('…'), "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_eval_object_with_an_unknown_key_is_refused() {
    // eval answers every line, a bad one with its own error line.
    let (_, out, _) = direx_within(
        &["eval", "pendulum"],
        "{\"p_r\": [[0, 0]], \"x\": 1}\n",
        LIMIT,
    );
    assert!(out.contains("unknown key `x`"), "{out}");
}

#[cfg(unix)]
#[test]
fn a_file_size_limit_is_an_error_message_and_the_store_stays_consistent() {
    let dir = scratch("ulimit");
    let s = dir.join("s");
    let sd = s.to_str().unwrap();
    ok(&["session", "new", sd, "--task", "demo"]);
    let out = dir.join("out");
    for command in [
        format!(
            "{} run demo --series 2 --iterations 3 --out {}",
            env!("CARGO_BIN_EXE_direx"),
            out.display()
        ),
        format!(
            "{} session run {sd} --trials 100",
            env!("CARGO_BIN_EXE_direx")
        ),
    ] {
        let o = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!("ulimit -f 8; exec {command}"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{command}: {err}");
        assert!(err.starts_with("direx: "), "{err}");
    }
    assert!(names(&out).is_empty(), "{:?}", names(&out));
    let status = ok(&["session", "status", sd]);
    assert!(status.contains("demo (pi2)"), "{status}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[test]
fn an_interrupted_run_leaves_the_old_outputs_and_no_staging_files() {
    let dir = scratch("sigint");
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    ok(&[
        "run",
        "demo",
        "--series",
        "2",
        "--iterations",
        "3",
        "--out",
        o,
    ]);
    let before = std::fs::read(out.join("results.json")).unwrap();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_direx"))
        .args([
            "run",
            "viapoint",
            "--series",
            "200",
            "--iterations",
            "400",
            "--out",
            o,
        ])
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let pid = child.id().to_string();
    assert!(
        std::process::Command::new("kill")
            .args(["-INT", &pid])
            .status()
            .unwrap()
            .success()
    );
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    assert_eq!(std::fs::read(out.join("results.json")).unwrap(), before);
    assert_eq!(
        names(&out),
        ["convergence.png", "convergence.svg", "results.json"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

mod properties {
    //! Property tests over the configuration, merge parts, session tells and store rows:
    //! whatever the input, a typed error or a usable result, never a panic.
    use direx::session::{Session, SessionSpec};
    use direx_core::{Outcome, Signal};
    use direx_tasks::experiment::{
        LearnerKind, Partial, Registry, RunDescription, RunSpec, Shard, merge, resolve_config,
        run_shard,
    };
    use nalgebra::DMatrix;
    use proptest::prelude::*;
    use std::sync::OnceLock;

    /// A number of any magnitude and sign, or a special value.
    fn magnitude() -> impl Strategy<Value = f64> {
        prop_oneof![
            (-320.0f64..320.0, any::<bool>()).prop_map(|(e, neg)| {
                let m = 10f64.powf(e);
                if neg { -m } else { m }
            }),
            (0u32..70).prop_map(|k| 2f64.powi(k as i32)),
            Just(0.0),
            Just(f64::MAX),
            Just(f64::MIN_POSITIVE),
        ]
    }

    fn parts() -> &'static (Partial, Partial) {
        static PARTS: OnceLock<(Partial, Partial)> = OnceLock::new();
        PARTS.get_or_init(|| {
            let registry = Registry::builtin();
            let entry = registry.get("demo").unwrap();
            let experiment = entry.build(entry.default_config()).unwrap();
            let mut spec = RunSpec::defaults_for(&experiment);
            spec.series = 3;
            spec.iterations = 4;
            let d = RunDescription::of(&experiment, &spec).unwrap();
            let part = |i| run_shard(&experiment, &d, Shard::new(i, 2).unwrap(), 1, &()).unwrap();
            (part(0), part(1))
        })
    }

    /// Sets the `pick`-th numeric leaf (cyclically) of `value` to `to`.
    fn set_leaf(value: &mut serde_json::Value, pick: usize, to: f64) {
        fn count(v: &serde_json::Value) -> usize {
            match v {
                serde_json::Value::Number(_) => 1,
                serde_json::Value::Array(a) => a.iter().map(count).sum(),
                serde_json::Value::Object(m) => m.values().map(count).sum(),
                _ => 0,
            }
        }
        fn walk(v: &mut serde_json::Value, i: &mut usize, to: f64) -> bool {
            match v {
                serde_json::Value::Number(_) if *i == 0 => {
                    *v = serde_json::Number::from_f64(to)
                        .map_or(serde_json::Value::Null, Into::into);
                    true
                }
                serde_json::Value::Number(_) => {
                    *i -= 1;
                    false
                }
                serde_json::Value::Array(a) => a.iter_mut().any(|x| walk(x, i, to)),
                serde_json::Value::Object(m) => m.values_mut().any(|x| walk(x, i, to)),
                _ => false,
            }
        }
        let n = count(value);
        if n > 0 {
            walk(value, &mut (pick % n), to);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn any_setting_of_any_task_builds_or_names_the_problem(
            task in 0usize..4,
            pick in any::<usize>(),
            value in magnitude(),
            integer in any::<bool>(),
        ) {
            let registry = Registry::builtin();
            let name = ["viapoint", "pendulum", "cup", "demo"][task];
            let entry = registry.get(name).unwrap();
            let defaults = entry.default_config();
            let keys: Vec<&String> = defaults.as_object().unwrap().keys().collect();
            let key = keys[pick % keys.len()];
            let text = if integer { format!("{}", value.abs().min(1e19) as u64) } else { format!("{value:e}") };
            let set = format!("{key}={text}");
            match resolve_config(entry, None, std::slice::from_ref(&set)) {
                Err(e) => prop_assert!(!e.to_string().is_empty()),
                Ok(config) => {
                    if let Err(e) = entry.build(config) {
                        prop_assert!(!e.to_string().is_empty(), "{set}");
                    }
                }
            }
        }

        #[test]
        fn a_part_with_any_field_changed_merges_or_is_refused(pick in any::<usize>(), to in magnitude()) {
            let (a, b) = parts();
            let mut v = serde_json::to_value(a).unwrap();
            set_leaf(&mut v, pick, to);
            if let Ok(mut p) = serde_json::from_value::<Partial>(v) {
                p.digest = p.content_digest();
                let names = ["a".to_owned(), "b".to_owned()];
                if let Ok(r) = merge(&[p, b.clone()], &names) {
                    prop_assert!(r.runs.iter().all(|run| run.mean.len() == 4));
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// A session told anything either refuses the tell (nothing written) or accepts it
        /// and can ask again, in this process and after reopening the store.
        #[test]
        fn a_session_told_anything_refuses_or_goes_on(
            count in prop_oneof![Just(0usize), Just(1), Just(51), Just(52), 0usize..3000],
            stamps in 0usize..4,
            cost in magnitude(),
            signal_rows in prop_oneof![Just(None), Just(Some(51usize)), (0usize..100).prop_map(Some)],
            learner in prop_oneof![Just(LearnerKind::Pi2), Just(LearnerKind::IlcPi2), Just(LearnerKind::Rwr)],
        ) {
            let dir = super::scratch(&format!("prop-tell-{count}-{stamps}-{}", learner.name()));
            let registry = Registry::builtin();
            let entry = registry.get("viapoint").unwrap();
            let experiment = entry.build(entry.default_config()).unwrap();
            let spec = SessionSpec::new(&experiment, learner);
            let s = dir.join("s");
            let mut session = Session::create(&s, spec).unwrap();
            let p = session.ask().unwrap();
            let n = p.plan.len();
            let mut outcome = Outcome::new(vec![cost.abs().min(1e300); count], 0.0);
            outcome.phase = match stamps {
                0 => Vec::new(),
                1 if count == n => p.plan.phase.clone(),
                _ => (0..count).map(|k| k as f64).collect(),
            };
            if let Some(rows) = signal_rows {
                for name in ["ilc.error", "ilc.control"] {
                    let stamps: Vec<f64> = p.plan.time.iter().copied().cycle().take(rows).collect();
                    outcome.signals.insert(name.into(), Signal::new(stamps, DMatrix::from_element(rows, 2, 0.01)));
                }
            }
            if session.tell(p.id.index, outcome).is_ok() {
                prop_assert!(session.ask().is_ok());
                let mut reopened = Session::open(&s).unwrap();
                prop_assert!(reopened.ask().is_ok());
            } else {
                // Nothing was written: the same proposal is still pending.
                let mut reopened = Session::open(&s).unwrap();
                prop_assert_eq!(reopened.ask().unwrap().id, p.id);
            }
            let _ = std::fs::remove_dir_all(&dir);
        }
    }

    /// Store rows changed by hand: every change is refused with a message or read as it
    /// is, never a panic or an endless loop.
    #[test]
    fn store_rows_changed_by_hand_are_refused_or_read() {
        let edits = [
            "UPDATE proposals SET status = 'told' WHERE id = 0",
            "UPDATE proposals SET theta = x'00' WHERE id = 0",
            "UPDATE proposals SET plan_time = x'0102030405060708090a' WHERE id = 0",
            "UPDATE proposals SET exploration = 'sideways' WHERE id = 0",
            "UPDATE proposals SET iteration = 99 WHERE id = 0",
            "UPDATE proposals SET slot = -5 WHERE id = 0",
            "UPDATE state SET learner = '{' WHERE id = 1",
            "UPDATE state SET learner = '{}' WHERE id = 1",
            "UPDATE state SET revision = -1 WHERE id = 1",
            "UPDATE session SET spec = '[]' WHERE id = 1",
            "DELETE FROM state",
            "UPDATE trials SET costs = x'00' WHERE id = 0",
            "UPDATE trials SET phase = x'' WHERE id = 0",
            "UPDATE trials SET parts = 'x' WHERE id = 0",
            "DELETE FROM trials WHERE id = 0",
            "UPDATE signals SET cols = 1000000000",
            "UPDATE signals SET vals = x''",
            "PRAGMA user_version = 99",
        ];
        for (k, edit) in edits.iter().enumerate() {
            let dir = super::scratch(&format!("rows-{k}"));
            let s = dir.join("s");
            let registry = Registry::builtin();
            let entry = registry.get("demo").unwrap();
            let experiment = entry.build(entry.default_config()).unwrap();
            let mut session =
                Session::create(&s, SessionSpec::new(&experiment, LearnerKind::Pi2)).unwrap();
            session.run(2, |_| {}).unwrap();
            session.ask().unwrap();
            drop(session);
            let conn = rusqlite::Connection::open(s.join("session.db")).unwrap();
            conn.execute_batch(edit).unwrap();
            drop(conn);
            match Session::open(&s) {
                Err(e) => assert!(!e.to_string().is_empty(), "{edit}"),
                Ok(mut session) => {
                    let _ = session.status();
                    let _ = session.run(3, |_| {});
                }
            }
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
}

#[test]
fn staging_databases_a_killed_session_new_left_are_removed_once_stale() {
    let dir = scratch("stale");
    let s = dir.join("s");
    std::fs::create_dir_all(&s).unwrap();
    let plant = |name: &str, age: u64| {
        let f = std::fs::File::create(s.join(name)).unwrap();
        f.set_modified(std::time::SystemTime::now() - Duration::from_secs(age))
            .unwrap();
    };
    plant(".direx-Ab3dE5fG7hJ9-session.db", 3600);
    plant(".direx-Ab3dE5fG7hJ9-session.db-journal", 3600);
    plant(".direx-Zy8xW7vU6tS5-session.db", 1);
    plant("notes.txt", 3600);
    ok(&["session", "new", s.to_str().unwrap(), "--task", "demo"]);
    assert_eq!(
        names(&s),
        [".direx-Zy8xW7vU6tS5-session.db", "notes.txt", "session.db"],
        "only the stale staging files are removed"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
