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
    // A rollout the plant cannot follow names the settings, not an internal proposal id.
    let out = dir.join("out");
    let (code, _, err) = direx_within(
        &[
            "run",
            "pendulum",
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
    assert_eq!(std::fs::read(out.join("results.json")).unwrap(), before);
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
    // Links under every name a predictable scheme would use for the next PIDs.
    let me = std::process::id();
    for pid in me..me + 300 {
        for name in ["results.json", "convergence.png", "convergence.svg"] {
            let link = out.join(format!(".tmp-{pid}-{name}"));
            std::os::unix::fs::symlink(&victim, link).unwrap();
        }
    }
    let dmp_out = out.join("dmp.json");
    let csv = dir.join("d.csv");
    std::fs::write(&csv, "t,y1\n0,0\n0.5,0.4\n1,1\n").unwrap();
    for pid in me..me + 300 {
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
    let _ = std::fs::remove_dir_all(&dir);
}
