//! A fuzz harness for the inputs a user hands direx, fed to the library in-process, six
//! kinds in turn: demonstration CSVs (mutated, or raw bytes), DMP JSON files, `eval` lines,
//! task settings (`--set key=value` for every key of every built-in task, with random
//! magnitudes, signs and types, then the task built), shard parts for `merge` (mutated
//! text, or a field set to a random value with the digest recomputed so the range checks
//! are reached) and tells (random costs, stamps and signals told to a PI² learner, whose
//! next ask must then work).
//!
//! Every input must give a typed error or a finite result. A panic, an input slower than a
//! second (a hang; a minute for building a task, whose tables may legitimately approach
//! the limits, and builds over 5 s are counted apart) or a tell accepted that leaves the
//! learner unable to ask (a wedge) is counted and the first few are printed. An abort (an allocation failure) would end the run: the summary line
//! is printed only when none happened.
//!
//! `cargo run --release --example fuzz -- [INPUTS] [SEED]` (defaults 100000 and 1).

use direx::io::parse_demo_csv;
use direx_core::{Check, Learner, Outcome, Signal};
use direx_policies::{Dmp, FitOptions, Sampling, fit};
use direx_tasks::demo::{DemoTask, ViaPoint2};
use direx_tasks::experiment::{
    Instance, LearnerKind, Partial, Registry, RunDescription, RunSpec, Shard, assemble, merge,
    resolve_config, run_shard, score_line,
};
use nalgebra::DMatrix;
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

/// A random number of any magnitude: ±10^U(−330, 330), a small integer, or a special.
fn magnitude(rng: &mut impl Rng) -> f64 {
    match rng.random_range(0..10) {
        0 => rng.random_range(0..5) as f64,
        1 => [f64::NAN, f64::INFINITY, -0.0, f64::MIN_POSITIVE, f64::MAX][rng.random_range(0..5)],
        2 => 2f64.powi(rng.random_range(0..70)),
        _ => {
            let m = 10f64.powf(rng.random_range(-330.0..330.0));
            if rng.random_bool(0.2) { -m } else { m }
        }
    }
}

/// A `--set` value for a setting whose default is `default`: a number of random magnitude,
/// an integer, a nested field changed, a string, or the default's text mutated.
fn setting_value(default: &serde_json::Value, rng: &mut impl Rng) -> String {
    match (rng.random_range(0..6), default) {
        (0 | 1, _) => {
            let v = magnitude(rng);
            if v.is_finite() {
                format!("{v:e}")
            } else {
                format!("{v}")
            }
        }
        (2, _) => rng
            .random::<u64>()
            .checked_shr(rng.random_range(0..64))
            .unwrap_or(0)
            .to_string(),
        (3, serde_json::Value::Object(map)) if !map.is_empty() => {
            let mut map = map.clone();
            let key = map
                .keys()
                .nth(rng.random_range(0..map.len()))
                .cloned()
                .unwrap();
            let v = magnitude(rng);
            map.insert(
                key,
                serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, Into::into),
            );
            serde_json::Value::Object(map).to_string()
        }
        (3, serde_json::Value::Array(items)) => {
            let n = if rng.random_bool(0.5) {
                items.len()
            } else {
                rng.random_range(0..5)
            };
            let values: Vec<String> = (0..n).map(|_| format!("{:e}", magnitude(rng))).collect();
            format!("[{}]", values.join(","))
        }
        (4, _) => [
            "null",
            "true",
            "\"x\"",
            "[]",
            "{}",
            "1e999",
            "-1",
            "\u{feff}1",
        ][rng.random_range(0..8)]
        .to_owned(),
        _ => mutate(&default.to_string(), rng),
    }
}

/// Two shards of a small demo run, as `partial.json` holds them.
fn demo_parts(registry: &Registry) -> (Partial, Partial) {
    let entry = registry.get("demo").unwrap();
    let experiment = entry.build(entry.default_config()).unwrap();
    let mut spec = RunSpec::defaults_for(&experiment);
    spec.series = 3;
    spec.iterations = 5;
    let description = RunDescription::of(&experiment, &spec).unwrap();
    let part = |i| run_shard(&experiment, &description, Shard::new(i, 2).unwrap(), 1, &()).unwrap();
    (part(0), part(1))
}

/// Sets one random numeric leaf of `value` to `to`; true when there was one.
fn set_random_leaf(value: &mut serde_json::Value, to: f64, rng: &mut impl Rng) -> bool {
    match value {
        serde_json::Value::Number(_) => {
            *value = serde_json::Number::from_f64(to).map_or(serde_json::Value::Null, Into::into);
            true
        }
        serde_json::Value::Array(items) if !items.is_empty() => {
            let i = rng.random_range(0..items.len());
            set_random_leaf(&mut items[i], to, rng)
        }
        serde_json::Value::Object(map) if !map.is_empty() => {
            let i = rng.random_range(0..map.len());
            let key = map.keys().nth(i).cloned().unwrap();
            set_random_leaf(map.get_mut(&key).unwrap(), to, rng)
        }
        _ => false,
    }
}

/// A random outcome for a plan of `samples` samples with phase stamps `phase`.
fn random_outcome(samples: usize, phase: &[f64], rng: &mut impl Rng) -> Outcome {
    let n = match rng.random_range(0..5) {
        0 => samples,
        1 => 1,
        2 => 0,
        3 => samples + 1,
        _ => rng.random_range(0..5000),
    };
    let value = |rng: &mut rand_chacha::ChaCha8Rng| {
        if rng.random_bool(0.95) {
            rng.random_range(0.0..10.0)
        } else {
            magnitude(rng)
        }
    };
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(rng.random());
    let costs: Vec<f64> = (0..n).map(|_| value(&mut r)).collect();
    let mut outcome = Outcome::new(
        costs,
        if r.random_bool(0.9) {
            0.0
        } else {
            magnitude(&mut r)
        },
    );
    outcome.phase = match r.random_range(0..4) {
        0 | 1 if n == samples => phase.to_vec(),
        2 => (0..n).map(|k| k as f64).collect(),
        3 => (0..r.random_range(0..10)).map(|_| value(&mut r)).collect(),
        _ => Vec::new(),
    };
    if r.random_bool(0.3) {
        let rows = if r.random_bool(0.5) {
            samples
        } else {
            r.random_range(0..300)
        };
        let stamps: Vec<f64> = (0..if r.random_bool(0.8) {
            rows
        } else {
            r.random_range(0..300)
        })
            .map(|k| k as f64)
            .collect();
        let cols = r.random_range(1..4);
        let values = DMatrix::from_fn(rows, cols, |_, _| value(&mut r));
        outcome
            .signals
            .insert("ilc.error".into(), Signal::new(stamps, values));
    }
    outcome
}

/// A fresh PI² learner on the demo task.
fn demo_learner(demo: &Instance) -> Learner {
    let settings = demo.preset(LearnerKind::Pi2);
    assemble(demo, LearnerKind::Pi2, &settings, 1, 0).unwrap()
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
    let registry = Registry::builtin();
    let tasks = ["viapoint", "pendulum", "cup", "demo"];
    let defaults: Vec<serde_json::Value> = tasks
        .iter()
        .map(|t| registry.get(t).unwrap().default_config())
        .collect();
    let (part0, part1) = demo_parts(&registry);
    let part0_json = serde_json::to_string(&part0).unwrap();
    let demo = registry.get("demo").unwrap();
    let demo = demo.build(demo.default_config()).unwrap();
    let mut learner = demo_learner(&demo);
    let mut pending = learner.ask().unwrap();
    std::panic::set_hook(Box::new(|_| {}));
    let (mut panics, mut hangs, mut accepted, mut wedges) = (0usize, 0usize, 0usize, 0usize);
    let mut per_target = [0usize; 6];
    let (mut heavy, mut heaviest) = (0usize, 0.0f64);
    let started = Instant::now();
    for k in 0..inputs {
        let target = k % 6;
        let t0 = Instant::now();
        let (outcome, what) = if target >= 3 {
            let (outcome, what) = match target {
                3 => {
                    let t = rng.random_range(0..tasks.len());
                    let map = defaults[t].as_object().unwrap();
                    let key = map
                        .keys()
                        .nth(rng.random_range(0..map.len()))
                        .unwrap()
                        .clone();
                    let set = format!("{key}={}", setting_value(&map[&key], &mut rng));
                    let entry = registry.get(tasks[t]).unwrap();
                    let what = format!("{} --set {set}", tasks[t]);
                    let outcome = catch_unwind(AssertUnwindSafe(|| {
                        resolve_config(entry, None, &[set])
                            .and_then(|c| entry.build(c))
                            .ok()
                            .map(|_| ())
                    }));
                    (outcome, what)
                }
                4 => {
                    let forged = if rng.random_bool(0.5) {
                        let text = mutate(&part0_json, &mut rng);
                        serde_json::from_str::<Partial>(&text).ok()
                    } else {
                        let mut v = serde_json::to_value(&part0).unwrap();
                        let to = magnitude(&mut rng);
                        set_random_leaf(&mut v, to, &mut rng);
                        serde_json::from_value::<Partial>(v).ok().map(|mut p| {
                            p.digest = p.content_digest();
                            p
                        })
                    };
                    let what = "a merge part".to_owned();
                    let outcome = catch_unwind(AssertUnwindSafe(|| {
                        let p = forged?;
                        let names = ["a".to_owned(), "b".to_owned()];
                        merge(&[p, part1.clone()], &names).ok().map(|r| {
                            assert!(
                                r.runs
                                    .iter()
                                    .all(|run| run.mean.iter().all(|v| v.is_finite()))
                            );
                        })
                    }));
                    (outcome, what)
                }
                _ => {
                    if k % 1200 == 5 {
                        learner = demo_learner(&demo);
                        pending = learner.ask().unwrap();
                    }
                    let o = random_outcome(pending.plan.len(), &pending.plan.phase, &mut rng);
                    let what = format!(
                        "a tell of {} costs, {} stamps, {} signals",
                        o.costs.len(),
                        o.phase.len(),
                        o.signals.len()
                    );
                    let outcome = catch_unwind(AssertUnwindSafe(|| {
                        learner
                            .tell(pending.id, o)
                            .ok()
                            .map(|_| match learner.ask() {
                                Ok(p) => pending = p,
                                Err(e) => {
                                    wedges += 1;
                                    if wedges <= 5 {
                                        eprintln!("wedge after a tell: {e}");
                                    }
                                    learner = demo_learner(&demo);
                                    pending = learner.ask().unwrap();
                                }
                            })
                    }));
                    (outcome, what)
                }
            };
            (outcome, what)
        } else {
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
            (outcome, format!("target {target}: {input:?}"))
        };
        // Building a task may take seconds where its tables approach the limits (a 3600 s
        // via-point motion tabulated every ms): slow, but bounded by them.
        let took = t0.elapsed();
        if target == 3 && took > Duration::from_secs(5) {
            heavy += 1;
            heaviest = heaviest.max(took.as_secs_f64());
        }
        let limit = if target == 3 { 60 } else { 1 };
        match outcome {
            Err(_) => {
                panics += 1;
                if panics <= 5 {
                    eprintln!("panic on {what}");
                }
            }
            Ok(Some(())) => {
                accepted += 1;
                per_target[target] += 1;
            }
            Ok(None) => {}
        }
        if took > Duration::from_secs(limit) {
            hangs += 1;
            if hangs <= 5 {
                eprintln!("slow ({took:?}) on {what}");
            }
        }
    }
    println!(
        "{inputs} inputs (seed {seed}; CSV, DMP JSON, eval lines, settings, merge parts, tells in \
         turn): {accepted} accepted ({}), {} rejected with an error, panics {panics}, aborts 0, \
         hangs {hangs}, wedges {wedges}, {:.1} s; {heavy} task builds within the limits took \
         over 5 s (at most {heaviest:.1} s)",
        per_target.map(|n| n.to_string()).join("/"),
        inputs - accepted - panics,
        started.elapsed().as_secs_f64()
    );
    if panics + hangs + wedges > 0 {
        std::process::exit(1);
    }
}
