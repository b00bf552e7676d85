//! What the CLI tests share: running the `direx` binary.

use std::io::Write;
use std::process::{Command, Stdio};

/// Runs `direx args` with `stdin` as its input; returns the exit code, stdout and stderr.
#[allow(dead_code)]
pub fn direx(args: &[&str], stdin: &str) -> (i32, String, String) {
    let out = spawn(args, stdin)
        .wait_with_output()
        .expect("wait for direx");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// [`direx`] that fails the test if the command runs longer than `limit` (a hang), and
/// checks that it did not panic or abort: it must exit 0 or 2.
#[allow(dead_code)]
pub fn direx_within(
    args: &[&str],
    stdin: &str,
    limit: std::time::Duration,
) -> (i32, String, String) {
    let mut child = spawn(args, stdin);
    let started = std::time::Instant::now();
    loop {
        if child.try_wait().expect("poll direx").is_some() {
            break;
        }
        if started.elapsed() > limit {
            let _ = child.kill();
            panic!("direx {args:?} still running after {limit:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let out = child.wait_with_output().expect("wait for direx");
    let code = out.status.code().unwrap_or(-1);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        code == 0 || code == 2,
        "direx {args:?} exited with {code} (panic or abort): {stderr}"
    );
    (
        code,
        String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr,
    )
}

/// Starts `direx args` with `stdin` written to its input.
fn spawn(args: &[&str], stdin: &str) -> std::process::Child {
    let mut child = Command::new(env!("CARGO_BIN_EXE_direx"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run direx");
    // A command that does not read its input may close it early; that is not a failure.
    let _ = child
        .stdin
        .take()
        .expect("piped stdin")
        .write_all(stdin.as_bytes());
    child
}

/// A fresh, empty directory `direx-<suite>-<pid>-<name>` in the system's temp directory.
#[allow(dead_code)]
pub fn scratch(suite: &str, name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("direx-{suite}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// [`direx`] with no input that must succeed; returns its stdout.
#[allow(dead_code)]
pub fn ok(args: &[&str]) -> String {
    let (code, out, err) = direx(args, "");
    assert_eq!(code, 0, "direx {args:?}: {err}");
    out
}
