//! A fuzz harness for the inputs a user hands direx: demonstration CSVs, DMP JSON files and
//! `eval` lines, mutated from valid ones (and raw bytes), fed to the library in-process.
//! Every input must give a typed error or a finite result: a panic or an input that takes
//! longer than a second (a hang) is counted and the first few are printed.
//!
//! `cargo run --release --example fuzz -- [INPUTS] [SEED]` (defaults 100000 and 1).

use direx::io::parse_demo_csv;
use direx_core::Check;
use direx_policies::{Dmp, FitOptions, Sampling, fit};
use direx_tasks::demo::{DemoTask, ViaPoint2};
use direx_tasks::experiment::{Instance, score_line};
use rand::{Rng, RngExt, SeedableRng};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::{Duration, Instant};

const GOOD_CSV: &str = "t,y1,y2\n0,0,1\n0.25,0.1,0.9\n0.5,0.5,0.6\n0.75,0.9,0.2\n1,1,0\n";
const PIECES: [&str; 16] = [
    ",", "\n", "-", "e", "e308", "9", ".", "\"", "[", "]", "{", "}", "NaN", "inf", "1e-300",
    "\u{feff}",
];

/// Replaces, inserts or deletes one to eight pieces of `text`.
fn mutate(text: &str, rng: &mut impl Rng) -> String {
    let mut s: Vec<char> = text.chars().collect();
    for _ in 0..rng.random_range(1..=8) {
        let piece: Vec<char> = if rng.random_bool(0.8) {
            PIECES[rng.random_range(0..PIECES.len())].chars().collect()
        } else {
            vec![char::from_u32(rng.random_range(0..0x3000)).unwrap_or('?')]
        };
        let i = if s.is_empty() {
            0
        } else {
            rng.random_range(0..s.len())
        };
        match rng.random_range(0..3) {
            0 if !s.is_empty() => {
                s.splice(i..(i + 1).min(s.len()), piece);
            }
            1 => {
                s.splice(i..i, piece);
            }
            _ if !s.is_empty() => {
                let end = (i + rng.random_range(1..4)).min(s.len());
                s.drain(i..end);
            }
            _ => s.extend(piece),
        }
    }
    s.into_iter().collect()
}

/// A rollout is finite or a typed error.
fn check_rollout(dmp: &Dmp) {
    let dt = (dmp.tau() / 500.0).max(1e-6);
    if let Ok(plan) = dmp.rollout(&Sampling::every_step(dt)) {
        assert!(
            plan.position
                .iter()
                .chain(plan.velocity.iter())
                .all(|v| v.is_finite())
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let inputs: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(100_000);
    let seed: u64 = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let demo = parse_demo_csv(GOOD_CSV, "good.csv").unwrap();
    let good_json = fit(&demo, &FitOptions::with_kernels(3).unwrap())
        .unwrap()
        .to_json();
    let experiment = Instance::build::<DemoTask>(ViaPoint2::default().check().unwrap()).unwrap();
    let theta = format!("[{}]", vec!["0"; 16].join(","));
    std::panic::set_hook(Box::new(|_| {}));
    let (mut panics, mut hangs, mut accepted) = (0usize, 0usize, 0usize);
    let started = Instant::now();
    for k in 0..inputs {
        let target = k % 3;
        let input = match target {
            0 if rng.random_bool(0.1) => {
                let bytes: Vec<u8> = (0..rng.random_range(0..200))
                    .map(|_| rng.random())
                    .collect();
                String::from_utf8_lossy(&bytes).into_owned()
            }
            0 => mutate(GOOD_CSV, &mut rng),
            1 => mutate(&good_json, &mut rng),
            _ => mutate(&theta, &mut rng),
        };
        let t0 = Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(|| match target {
            0 => parse_demo_csv(&input, "fuzz.csv").ok().map(|demo| {
                assert!(demo.positions().iter().all(|v| v.is_finite()));
                if let Ok(dmp) = fit(&demo, &FitOptions::with_kernels(2).unwrap()) {
                    check_rollout(&dmp);
                }
            }),
            1 => Dmp::from_json(&input).ok().map(|dmp| check_rollout(&dmp)),
            _ => score_line(&experiment, &input).ok().map(|reply| {
                assert!(reply["total"].as_f64().is_some_and(f64::is_finite));
            }),
        }));
        let slow = t0.elapsed() > Duration::from_secs(1);
        match outcome {
            Err(_) => {
                panics += 1;
                if panics <= 5 {
                    eprintln!("panic on target {target}: {input:?}");
                }
            }
            Ok(Some(())) => accepted += 1,
            Ok(None) => {}
        }
        if slow {
            hangs += 1;
            if hangs <= 5 {
                eprintln!("slow ({:?}) on target {target}: {input:?}", t0.elapsed());
            }
        }
    }
    println!(
        "{inputs} inputs (seed {seed}; CSV, DMP JSON, eval lines in turn): {accepted} accepted, \
         {} rejected with an error, panics {panics}, hangs (> 1 s) {hangs}, {:.1} s",
        inputs - accepted - panics,
        started.elapsed().as_secs_f64()
    );
    if panics + hangs > 0 {
        std::process::exit(1);
    }
}
