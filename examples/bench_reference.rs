//! The Rust side of the Python package's benchmark (`python/bench.py`): the same work
//! through the Rust API, timed here, printed as one JSON line.
//!
//! ```text
//! cargo run --release --example bench_reference -- THETAS.json TRIALS
//! ```
//!
//! THETAS.json is a JSON array of via-point θ arrays; each is scored serially by
//! `direx::tasks::experiment::evaluate` (what `direx eval` and `Task.eval` call). Then
//! TRIALS ask/tell pairs of PI² on the `demo` task, told a zero cost per plan sample.

use direx::tasks::experiment::{LearnerKind, Registry, assemble, evaluate};
use direx_core::{Outcome, Params};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(path), Some(trials)) = (args.first(), args.get(1)) else {
        eprintln!("usage: bench_reference THETAS.json TRIALS");
        std::process::exit(2);
    };
    let trials: usize = trials.parse().expect("TRIALS is a number");
    let text = std::fs::read_to_string(path).expect("read THETAS.json");
    let thetas: Vec<Vec<f64>> = serde_json::from_str(&text).expect("a JSON array of arrays");
    let registry = Registry::builtin();
    let viapoint = registry
        .get("viapoint")
        .and_then(|e| e.build(e.default_config()))
        .expect("viapoint");
    let started = Instant::now();
    let mut sum = 0.0;
    for theta in &thetas {
        sum += evaluate(&viapoint, &Params::from_vec(theta.clone()))
            .expect("scores")
            .total();
    }
    let eval_s = started.elapsed().as_secs_f64();
    let demo = registry
        .get("demo")
        .and_then(|e| e.build(e.default_config()))
        .expect("demo");
    let settings = demo.preset(LearnerKind::Pi2);
    let mut learner = assemble(&demo, LearnerKind::Pi2, &settings, 1, 0).expect("learner");
    let started = Instant::now();
    for _ in 0..trials {
        let p = learner.ask().expect("ask");
        let n = p.plan.len();
        let mut outcome = Outcome::new(vec![0.0; n], 0.0);
        outcome.phase = p.plan.phase.clone();
        learner.tell(p.id, outcome).expect("tell");
    }
    let ask_tell_s = started.elapsed().as_secs_f64();
    println!(
        "{}",
        serde_json::json!({ "eval_s": eval_s, "eval_sum": sum, "ask_tell_s": ask_tell_s })
    );
}
