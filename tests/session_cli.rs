//! Robot sessions from the command line: `session run` gives what `direx run` gives, the
//! robot loop works by hand (new, ask, tell, status, plot), bad input is one line and
//! writes nothing, two processes at once lose nothing, and a session killed with SIGKILL
//! hundreds of times at random points ends bit for bit where an uninterrupted one does.

mod common;
use common::{direx, ok};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn scratch(name: &str) -> PathBuf {
    common::scratch("session-cli", name)
}

/// Exit 2 and a one-line message containing `expected`.
fn fails(args: &[&str], expected: &str) {
    let (code, out, err) = direx(args, "");
    assert_eq!(code, 2, "direx {args:?} should fail: {out}{err}");
    assert!(
        err.contains(expected),
        "direx {args:?}: {err:?} lacks {expected:?}"
    );
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err:?}");
}

/// (total, policy cost) of every told trial, read from the store itself.
fn stored(dir: &Path) -> Vec<(f64, Option<f64>)> {
    let c = rusqlite::Connection::open(dir.join("session.db")).unwrap();
    let mut stmt = c
        .prepare("SELECT total, policy_cost FROM trials ORDER BY id")
        .unwrap();
    stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
        .unwrap()
        .map(|r| r.unwrap())
        .collect()
}

/// The per-trial costs and policy costs of `direx run viapoint` for one series.
fn direx_run(learner: &str, seed: u64, iterations: usize, out: &Path) -> (Vec<f64>, Vec<f64>) {
    ok(&[
        "run",
        "viapoint",
        "--learner",
        learner,
        "--series",
        "1",
        "--iterations",
        &iterations.to_string(),
        "--seed",
        &seed.to_string(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let v =
        |key: &str| -> Vec<f64> { serde_json::from_value(r["runs"][0][key][0].clone()).unwrap() };
    (v("costs"), v("policy_costs"))
}

#[test]
fn session_run_gives_the_policy_costs_of_direx_run() {
    for learner in ["ilc-pi2", "pi2"] {
        let dir = scratch(&format!("equal-{learner}"));
        let s = dir.join("s");
        let s = s.to_str().unwrap();
        ok(&[
            "session",
            "new",
            s,
            "--task",
            "viapoint",
            "--learner",
            learner,
            "--seed",
            "4",
        ]);
        ok(&["session", "run", s, "--trials", "60"]);
        ok(&["session", "run", s, "--trials", "40"]);
        let (costs, policy) = direx_run(learner, 4, 100, &dir.join("run"));
        let got = stored(Path::new(s));
        assert_eq!(
            got.iter().map(|g| g.0).collect::<Vec<_>>(),
            costs,
            "{learner}"
        );
        assert_eq!(
            got.iter().map(|g| g.1.unwrap()).collect::<Vec<_>>(),
            policy,
            "{learner}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// A minimum-jerk demonstration CSV from (0, 0) to (1, 0.5) over 1 s.
fn demo_csv(path: &Path) {
    let mut text = "t,y1,y2\n".to_owned();
    for k in 0..=100 {
        let s = k as f64 * 0.01;
        let m = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        text.push_str(&format!("{s},{m},{}\n", 0.5 * m));
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn the_robot_loop_by_hand_new_ask_tell_status_plot() {
    let dir = scratch("loop");
    let demo = dir.join("demo.csv");
    demo_csv(&demo);
    let s = dir.join("s");
    let s = s.to_str().unwrap();
    let created = ok(&[
        "session",
        "new",
        s,
        "--task",
        "external",
        "--demo",
        demo.to_str().unwrap(),
        "--basis",
        "12",
    ]);
    assert!(
        created.contains("--signal ilc.error=FILE: 2 column(s)"),
        "{created}"
    );
    let mut desired: Option<Vec<Vec<f64>>> = None;
    let mut totals = vec![];
    for trial in 0..4 {
        let p: serde_json::Value = serde_json::from_str(&ok(&["session", "ask", s])).unwrap();
        // Asking again while one is pending returns the same proposal.
        assert_eq!(ok(&["session", "ask", s]), ok(&["session", "ask", s]));
        assert_eq!(p["iteration"], trial + 1);
        assert_eq!(p["theta"].as_array().unwrap().len(), 24);
        let time: Vec<f64> = serde_json::from_value(p["plan"]["time"].clone()).unwrap();
        let pos: Vec<Vec<f64>> = serde_json::from_value(p["plan"]["position"].clone()).unwrap();
        let want = desired.get_or_insert_with(|| pos.clone()).clone();
        // The robot sags 2 cm in y mid-motion.
        let (mut costs, mut error) = (String::from("cost\n"), String::from("ex,ey\n"));
        let mut total = 0.0;
        for (k, t) in time.iter().enumerate() {
            let sag = 0.02 * (std::f64::consts::PI * t).sin();
            let e = [want[k][0] - pos[k][0], want[k][1] - (pos[k][1] - sag)];
            let c = e[0] * e[0] + e[1] * e[1];
            total += c;
            costs.push_str(&format!("{c}\n"));
            error.push_str(&format!("{},{}\n", e[0], e[1]));
        }
        totals.push(total);
        std::fs::write(dir.join("costs.csv"), costs).unwrap();
        std::fs::write(dir.join("error.csv"), error).unwrap();
        let id = p["id"].to_string();
        // A directed trial told without its error is refused whole: ILC would have
        // nothing to learn from, and every later ask would fail.
        fails(
            &[
                "session",
                "tell",
                s,
                "--id",
                &id,
                "--costs",
                dir.join("costs.csv").to_str().unwrap(),
            ],
            "a directed trial needs signal `ilc.error`",
        );
        let signal = format!("ilc.error={}", dir.join("error.csv").display());
        let told: serde_json::Value = serde_json::from_str(&ok(&[
            "session",
            "tell",
            s,
            "--id",
            &id,
            "--costs",
            dir.join("costs.csv").to_str().unwrap(),
            "--signal",
            &signal,
        ]))
        .unwrap();
        assert_eq!(told["id"].to_string(), id);
        assert!(told["policy_cost"].is_null(), "no simulation of a robot");
        // Telling it twice is refused.
        fails(
            &[
                "session",
                "tell",
                s,
                "--id",
                &id,
                "--costs",
                dir.join("costs.csv").to_str().unwrap(),
            ],
            "was already told",
        );
    }
    assert!(
        totals[3] < 0.2 * totals[0],
        "ILC on the told error: {totals:?}"
    );
    let st: serde_json::Value =
        serde_json::from_str(&ok(&["session", "status", s, "--format", "json"])).unwrap();
    assert_eq!(st["trials"], 4);
    assert_eq!(st["iteration"], 5);
    assert!(st["pending"].is_null());
    assert!(st["switch_iteration"].is_null());
    let best = st["best_cost"].as_f64().unwrap();
    assert_eq!(best, totals.iter().copied().fold(f64::INFINITY, f64::min));
    let csv = ok(&["session", "ask", s, "--format", "csv"]);
    assert!(
        csv.starts_with("# proposal 4, iteration 5\nt,y1,y2,yd1,yd2,ydd1,ydd2\n"),
        "{csv}"
    );
    let st: serde_json::Value =
        serde_json::from_str(&ok(&["session", "status", s, "--format", "json"])).unwrap();
    assert_eq!(st["pending"], 4);
    ok(&["session", "abandon", s, "--id", "4", "--reason", "e-stop"]);
    let st: serde_json::Value =
        serde_json::from_str(&ok(&["session", "status", s, "--format", "json"])).unwrap();
    assert!(st["pending"].is_null());
    assert_eq!(st["abandoned"], 1);
    // Wrong ids get the reason: abandoned, already told, never issued.
    let costs = dir.join("costs.csv");
    let costs = costs.to_str().unwrap();
    fails(
        &["session", "tell", s, "--id", "4", "--costs", costs],
        "proposal 4 was abandoned (e-stop)",
    );
    fails(
        &["session", "tell", s, "--id", "1", "--costs", costs],
        "proposal 1 was already told",
    );
    fails(
        &["session", "tell", s, "--id", "99", "--costs", costs],
        "unknown proposal id 99",
    );
    // Costs and a signal both from standard input cannot be.
    fails(
        &[
            "session",
            "tell",
            s,
            "--id",
            "5",
            "--costs",
            "-",
            "--signal",
            "ilc.error=-",
        ],
        "only one of --costs and the --signal files can be `-`",
    );
    // The costs from standard input, the error from a file: the next proposal is told.
    let p: serde_json::Value = serde_json::from_str(&ok(&["session", "ask", s])).unwrap();
    let n = p["plan"]["time"].as_array().unwrap().len();
    let stdin_costs: String = (0..n).map(|_| "0.5\n").collect();
    let error: String = std::iter::once("ex,ey\n".to_owned())
        .chain((0..n).map(|_| "0.001,0.002\n".to_owned()))
        .collect();
    std::fs::write(dir.join("error.csv"), error).unwrap();
    let signal = format!("ilc.error={}", dir.join("error.csv").display());
    let id = p["id"].to_string();
    let (code, out, err) = direx(
        &[
            "session", "tell", s, "--id", &id, "--costs", "-", "--signal", &signal,
        ],
        &stdin_costs,
    );
    assert_eq!(code, 0, "{out}{err}");
    let told: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(told["total"].as_f64().unwrap(), 0.5 * n as f64);
    // Every cost in the text status has seven significant digits.
    let text = ok(&["session", "status", s]);
    let best = text
        .split("best cost ")
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap();
    let mantissa = best.split('e').next().unwrap();
    let digits = mantissa.chars().filter(char::is_ascii_digit).count();
    assert!(mantissa.contains('.') && digits == 7, "{text}");
    let wrote = ok(&["session", "plot", s]);
    for name in ["convergence.png", "convergence.svg"] {
        assert!(wrote.contains(name), "{wrote}");
        assert!(std::fs::metadata(Path::new(s).join(name)).unwrap().len() > 1000);
    }
    fails(&["session", "run", s, "--trials", "1"], "user's robot");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_is_one_line_and_writes_nothing() {
    let dir = scratch("bad");
    let s = dir.join("s");
    let s = s.to_str().unwrap();
    ok(&["session", "new", s, "--task", "viapoint"]);
    ok(&["session", "run", s, "--trials", "3"]);
    let p: serde_json::Value = serde_json::from_str(&ok(&["session", "ask", s])).unwrap();
    let id = p["id"].to_string();
    let n = p["plan"]["time"].as_array().unwrap().len();
    let before = ok(&["session", "status", s, "--format", "json"]);
    let file = |name: &str, text: &str| {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path.to_str().unwrap().to_owned()
    };
    let costs = file("costs.csv", &"1.0\n".repeat(n));
    let nan = file("nan.csv", "1.0\nNaN\n");
    let words = file("words.csv", "cost\n1.0\nabc\n");
    let wide = file("wide.csv", &"0,0,0\n".repeat(n));
    let tell = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = ["session", "tell", s, "--id"]
            .iter()
            .map(|x| x.to_string())
            .collect();
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    let cases: Vec<(Vec<String>, String)> = vec![
        (
            tell(&[&id, "--costs", "/nonexistent/costs.csv"]),
            "cannot read".into(),
        ),
        (
            tell(&["77", "--costs", &costs]),
            "unknown proposal id 77".into(),
        ),
        (
            tell(&["0", "--costs", &costs]),
            "proposal 0 was already told".into(),
        ),
        (
            tell(&[&id, "--costs", &nan]),
            "row 2, column 1: not finite".into(),
        ),
        (
            tell(&[&id, "--costs", &words]),
            "row 3, column 1: not a number".into(),
        ),
        (
            tell(&[&id, "--costs", &costs, "--terminal", "inf"]),
            "--terminal must be finite".into(),
        ),
        (
            tell(&[
                &id,
                "--costs",
                &costs,
                "--signal",
                &format!("camera={costs}"),
            ]),
            "unknown signal `camera`".into(),
        ),
        (
            tell(&[
                &id,
                "--costs",
                &costs,
                "--signal",
                &format!("ilc.error={wide}"),
            ]),
            "has 3 columns, expected 2".into(),
        ),
        (
            tell(&[&id, "--costs", &costs, "--signal", "ilc.error"]),
            "expects NAME=FILE".into(),
        ),
    ];
    for (args, expected) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        fails(&args, expected);
        assert_eq!(ok(&["session", "status", s, "--format", "json"]), before);
    }
    fails(
        &["session", "status", dir.to_str().unwrap()],
        "not a direx session",
    );
    fails(
        &["session", "new", s, "--task", "viapoint"],
        "a session already exists",
    );
    fails(
        &["session", "new", &format!("{s}2"), "--task", "nope"],
        "unknown task `nope`",
    );
    fails(
        &["session", "new", &format!("{s}3"), "--task", "external"],
        "needs a policy: --dmp FILE or --demo FILE",
    );
    fails(
        &["session", "ask", s, "--format", "xml"],
        "--format must be json or csv",
    );
    // A truncated store.
    let db = Path::new(s).join("session.db");
    let bytes = std::fs::read(&db).unwrap();
    std::fs::write(&db, &bytes[..bytes.len() / 2]).unwrap();
    fails(&["session", "status", s], "session database");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn two_processes_running_one_session_at_once_lose_nothing() {
    let dir = scratch("two");
    let s = dir.join("s");
    let s = s.to_str().unwrap();
    ok(&["session", "new", s, "--task", "viapoint", "--seed", "9"]);
    let spawn = || {
        Command::new(env!("CARGO_BIN_EXE_direx"))
            .args(["session", "run", s, "--trials", "30"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(), spawn());
    for child in [a, b] {
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let got = stored(Path::new(s));
    assert_eq!(got.len(), 60);
    let (costs, policy) = direx_run("ilc-pi2", 9, 60, &dir.join("run"));
    assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), costs);
    assert_eq!(got.iter().map(|g| g.1.unwrap()).collect::<Vec<_>>(), policy);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A small deterministic generator for the kill delays (xorshift64*).
struct Delays(u64);

impl Delays {
    fn next_ms(&mut self, lo: u64, hi: u64) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        lo + self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) % (hi - lo)
    }
}

#[test]
fn a_session_killed_200_times_ends_bit_for_bit_where_an_uninterrupted_one_does() {
    let dir = scratch("crash");
    let s = dir.join("s");
    let s = s.to_str().unwrap();
    ok(&["session", "new", s, "--task", "viapoint", "--seed", "13"]);
    let pending = |dir: &str| -> i64 {
        let c = rusqlite::Connection::open(Path::new(dir).join("session.db")).unwrap();
        c.query_row(
            "SELECT count(*) FROM proposals WHERE status = 'pending'",
            [],
            |r| r.get(0),
        )
        .unwrap()
    };
    let mut delays = Delays(0x9e37_79b9_7f4a_7c15);
    let (mut kills, mut between_ask_and_tell) = (0, 0);
    let started = std::time::Instant::now();
    while kills < 200 {
        let mut child = Command::new(env!("CARGO_BIN_EXE_direx"))
            .args(["session", "run", s, "--trials", "1000000"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delays.next_ms(15, 60)));
        let running = child.try_wait().unwrap().is_none();
        child.kill().unwrap(); // SIGKILL: no destructor, no flush, no rollback by the child
        let status = child.wait().unwrap();
        if running {
            kills += 1;
        } else {
            panic!("the child ended by itself: {status:?}");
        }
        // Whatever the kill interrupted, the store opens and is consistent.
        let st: serde_json::Value =
            serde_json::from_str(&ok(&["session", "status", s, "--format", "json"])).unwrap();
        let p = pending(s);
        assert!(p <= 1, "at most one pending proposal, found {p}");
        assert_eq!(st["pending"].is_null(), p == 0);
        between_ask_and_tell += p;
    }
    let told = stored(Path::new(s)).len();
    assert!(told > 200, "the children made progress: {told} trials");
    assert!(
        between_ask_and_tell >= 20,
        "kills must land between ask and tell too: {between_ask_and_tell} of {kills}"
    );
    // The proposal a kill left pending is told by the next run, so finish the last one off.
    ok(&["session", "run", s, "--trials", "1"]);
    let told = told + 1;
    eprintln!(
        "{kills} kills in {:.1} s, {between_ask_and_tell} between ask and tell, {told} trials",
        started.elapsed().as_secs_f64()
    );
    let got = stored(Path::new(s));
    assert_eq!(got.len(), told, "no told trial is missing");
    let (costs, policy) = direx_run("ilc-pi2", 13, told, &dir.join("run"));
    assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), costs);
    assert_eq!(got.iter().map(|g| g.1.unwrap()).collect::<Vec<_>>(), policy);
    // Every proposal was told, and ids run 0, 1, 2, … without a gap.
    let c = rusqlite::Connection::open(Path::new(s).join("session.db")).unwrap();
    let (n, max, told_rows): (i64, i64, i64) = c
        .query_row(
            "SELECT count(*), max(id), sum(status = 'told') FROM proposals",
            [],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
        )
        .unwrap();
    assert_eq!(
        (n, max + 1, told_rows),
        (told as i64, told as i64, told as i64)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `describe` prints θ₁ with its length and layout and every key with a description; an
/// external session takes its ILC settings by `--set`; `ask` hands out the reference the
/// error is measured against; `tell --json` reads a whole outcome from standard input.
#[test]
fn describe_ilc_settings_the_reference_and_tell_json_through_the_cli() {
    let described: serde_json::Value =
        serde_json::from_str(&ok(&["describe", "viapoint"])).unwrap();
    assert_eq!(described["theta_length"], 50);
    assert_eq!(described["theta_1"].as_array().unwrap().len(), 50);
    let blocks = described["theta_layout"].as_array().unwrap();
    assert_eq!(blocks.len(), 10);
    assert_eq!(blocks[0]["name"], "joint 1");
    assert_eq!(blocks[0]["entries"], 5);
    for key in described["keys"].as_array().unwrap() {
        assert!(!key["description"].as_str().unwrap().is_empty(), "{key}");
    }
    fails(
        &["describe", "viapoint", "--set", "k_uu=1"],
        "`direx describe viapoint` says what each sets",
    );

    let dir = scratch("describe-json");
    let demo = dir.join("demo.csv");
    demo_csv(&demo);
    let s = dir.join("s");
    let s = s.to_str().unwrap();
    let demo = demo.to_str().unwrap();
    fails(
        &[
            "session",
            "new",
            s,
            "--task",
            "external",
            "--demo",
            demo,
            "--set",
            "ilc_lead=soon",
        ],
        "ilc_lead must be",
    );
    fails(
        &[
            "session",
            "new",
            s,
            "--task",
            "external",
            "--demo",
            demo,
            "--set",
            "switch=never",
        ],
        "switch must be",
    );
    ok(&[
        "session",
        "new",
        s,
        "--task",
        "external",
        "--demo",
        demo,
        "--set",
        "ilc_lead=0.03s",
        "--set",
        "kappa=0.9",
        "--set",
        "switch=patience:2",
        "--set",
        "ilc_q_cutoff=5",
    ]);
    let session: serde_json::Value =
        serde_json::from_str(&ok(&["session", "describe", s])).unwrap();
    assert_eq!(session["settings"]["kappa"], 0.9);
    let config: Vec<(String, serde_json::Value)> = session["task"]["keys"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| (k["key"].as_str().unwrap().to_owned(), k["value"].clone()))
        .collect();
    assert!(
        config.contains(&("ilc_lead".into(), "0.03s".into())),
        "{config:?}"
    );
    assert!(
        config.contains(&("switch".into(), "patience:2".into())),
        "{config:?}"
    );
    assert_eq!(
        session["task"]["theta_length"], 40,
        "2 DOF × the default 20 kernels"
    );

    let p: serde_json::Value = serde_json::from_str(&ok(&["session", "ask", s])).unwrap();
    let n = p["plan"]["time"].as_array().unwrap().len();
    // The first proposal is θ₁, whose plan is the reference itself.
    assert_eq!(p["reference"]["position"], p["plan"]["position"]);
    let rows: Vec<Vec<f64>> = (0..n).map(|_| vec![0.01, -0.02]).collect();
    let doc = serde_json::json!({ "costs": vec![0.5; n], "signals": { "ilc.error": rows } });
    let (code, out, err) = direx(
        &["session", "tell", s, "--id", "0", "--json"],
        &doc.to_string(),
    );
    assert_eq!(code, 0, "{err}");
    let told: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!((told["total"].as_f64().unwrap() - 0.5 * n as f64).abs() < 1e-9);
    // A document without the signal the directed trial needs is refused, nothing written.
    ok(&["session", "ask", s]);
    let bare = serde_json::json!({ "costs": vec![0.5; n] });
    let (code, _, err) = direx(
        &["session", "tell", s, "--id", "1", "--json"],
        &bare.to_string(),
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("ilc.error"), "{err}");
    let (code, _, err) = direx(
        &["session", "tell", s, "--id", "1", "--json"],
        "{\"cost\": []}",
    );
    assert_eq!(code, 2);
    assert!(err.contains("not an outcome document"), "{err}");
    let status: serde_json::Value =
        serde_json::from_str(&ok(&["session", "status", s, "--format", "json"])).unwrap();
    assert_eq!(status["trials"], 1, "{status}");
}

/// A pose demonstration starts a pose session: six error columns are asked for, θ holds
/// six blocks, `ask --format csv` writes the pose columns, and a trial told with the
/// six-column error is taken.
#[test]
fn a_pose_demonstration_starts_a_pose_session() {
    let dir = scratch("pose");
    let demo = dir.join("pose.csv");
    let mut text = "t,x,y,z,qw,qx,qy,qz\n".to_owned();
    for k in 0..=100 {
        let s = k as f64 * 0.01;
        let m = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        let (c, n) = ((0.4 * m).cos(), (0.4 * m).sin());
        text.push_str(&format!("{s},{},{},0.3,{c},0,0,{n}\n", 0.2 * m, 0.1 * m));
    }
    std::fs::write(&demo, text).unwrap();
    let s = dir.join("s");
    let s = s.to_str().unwrap();
    let created = ok(&[
        "session",
        "new",
        s,
        "--task",
        "external",
        "--demo",
        demo.to_str().unwrap(),
        "--basis",
        "10",
    ]);
    assert!(
        created.contains("--signal ilc.error=FILE: 6 column(s)"),
        "{created}"
    );
    let csv = ok(&["session", "ask", s, "--format", "csv"]);
    assert!(
        csv.lines()
            .nth(1)
            .unwrap()
            .starts_with("t,x,y,z,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz"),
        "{csv}"
    );
    let p: serde_json::Value = serde_json::from_str(&ok(&["session", "ask", s])).unwrap();
    assert_eq!(p["theta"].as_array().unwrap().len(), 60);
    let rows = p["plan"]["time"].as_array().unwrap().len();
    let (mut costs, mut error) = (String::from("cost\n"), String::from("ex,ey,ez,rx,ry,rz\n"));
    for _ in 0..rows {
        costs.push_str("0.0001\n");
        error.push_str("0.01,0,0,0,0,0.01\n");
    }
    std::fs::write(dir.join("costs.csv"), costs).unwrap();
    std::fs::write(dir.join("error.csv"), error).unwrap();
    let signal = format!("ilc.error={}", dir.join("error.csv").display());
    let id = p["id"].to_string();
    ok(&[
        "session",
        "tell",
        s,
        "--id",
        &id,
        "--costs",
        dir.join("costs.csv").to_str().unwrap(),
        "--signal",
        &signal,
    ]);
    // The next directed proposal moves both the position and the orientation weights.
    let next: serde_json::Value = serde_json::from_str(&ok(&["session", "ask", s])).unwrap();
    let (a, b) = (
        p["theta"].as_array().unwrap(),
        next["theta"].as_array().unwrap(),
    );
    let moved = |r: std::ops::Range<usize>| r.into_iter().any(|i| a[i] != b[i]);
    assert!(moved(0..30) && moved(30..60), "both blocks learn");
}
