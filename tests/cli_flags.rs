//! Every documented `direx run` flag changes the run as its help says, through the command
//! line: the learner overrides, the seed, the thread count; every updater learns on a task;
//! a demonstration's derivative columns are used when given.

mod common;

use common::{ok, scratch};
use serde_json::Value;

/// `direx run viapoint ARGS` into a fresh directory; its results.json.
fn run(name: &str, args: &[&str]) -> Value {
    let dir = scratch("flags", name);
    let mut all = vec!["run", "viapoint", "--out", dir.to_str().unwrap()];
    all.extend_from_slice(args);
    ok(&all);
    let text = std::fs::read_to_string(dir.join("results.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// The one learner's run of `results`.
fn only(results: &Value) -> &Value {
    assert_eq!(results["runs"].as_array().unwrap().len(), 1);
    &results["runs"][0]
}

/// `key` of series `s` as numbers (`costs` or `policy_costs`).
fn curve(run: &Value, key: &str, s: usize) -> Vec<f64> {
    run[key][s]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

const SHORT: [&str; 4] = ["--series", "2", "--iterations", "8"];

fn pi2(name: &str, extra: &[&str]) -> Value {
    let mut args = vec!["--learner", "pi2"];
    args.extend_from_slice(&SHORT);
    args.extend_from_slice(extra);
    run(name, &args)
}

#[test]
fn sigma_scales_the_first_random_trial_and_is_recorded() {
    let base = pi2("sigma-base", &[]);
    let wide = pi2("sigma-wide", &["--sigma", "5"]);
    assert_eq!(only(&wide)["settings"]["sigma"], 5.0);
    assert_ne!(only(&base)["settings"]["sigma"], 5.0);
    for s in 0..2 {
        assert_ne!(
            curve(only(&base), "costs", s)[0],
            curve(only(&wide), "costs", s)[0]
        );
    }
}

#[test]
fn decay_leaves_the_first_trial_and_shrinks_the_later_ones() {
    // σ_i = γ^(i−1) σ: trial 1 explores with σ itself, trial 2 with γ σ.
    let base = pi2("decay-base", &[]);
    let decayed = pi2("decay-half", &["--decay", "0.5"]);
    assert_eq!(only(&decayed)["settings"]["decay"], 0.5);
    for s in 0..2 {
        let (a, b) = (
            curve(only(&base), "costs", s),
            curve(only(&decayed), "costs", s),
        );
        assert_eq!(a[0], b[0], "series {s}");
        assert_ne!(a[1], b[1], "series {s}");
    }
}

#[test]
fn n_best_delays_the_first_update_until_that_many_trials_exist() {
    // θ_{i+1} = θ₁ while fewer than N_b trials exist (Algorithm 1): with N_b = 7 the policy
    // after trials 1–6 is θ₁, after trial 7 it is updated.
    let base = pi2("nbest-base", &[]);
    let late = pi2("nbest-7", &["--n-best", "7"]);
    assert_eq!(only(&late)["settings"]["n_best"], 7);
    let n_base = only(&base)["settings"]["n_best"].as_u64().unwrap() as usize;
    assert!(n_base < 7);
    for s in 0..2 {
        let p = curve(only(&late), "policy_costs", s);
        let theta_1 = p[0];
        assert!(p[..6].iter().all(|&c| c == theta_1), "{p:?}");
        assert_ne!(p[6], theta_1);
        let q = curve(only(&base), "policy_costs", s);
        assert_ne!(q[n_base - 1], theta_1, "{q:?}");
    }
}

#[test]
fn h_changes_the_updates_but_not_the_trials_before_them() {
    let base = pi2("h-base", &[]);
    let soft = pi2("h-3", &["--h", "3"]);
    assert_eq!(only(&soft)["settings"]["h"], 3.0);
    let n = only(&base)["settings"]["n_best"].as_u64().unwrap() as usize;
    for s in 0..2 {
        let (a, b) = (
            curve(only(&base), "costs", s),
            curve(only(&soft), "costs", s),
        );
        // Up to N_b trials explore around θ₁ with the same draws.
        assert_eq!(a[..n], b[..n], "series {s}");
        let (pa, pb) = (
            curve(only(&base), "policy_costs", s),
            curve(only(&soft), "policy_costs", s),
        );
        assert_ne!(pa[n - 1], pb[n - 1], "series {s}");
    }
}

#[test]
fn eta_changes_the_first_ilc_step() {
    // The change objective keeps the paper's η = 0.4 (the whole-cost step's preset is 1).
    let ilc = |name: &str, extra: &[&str]| {
        let mut args = vec!["--learner", "ilc-pi2", "--set", "ilc_objective=change"];
        args.extend_from_slice(&SHORT);
        args.extend_from_slice(extra);
        run(name, &args)
    };
    let base = ilc("eta-base", &[]);
    let slow = ilc("eta-0.2", &["--eta", "0.2"]);
    assert_eq!(only(&slow)["settings"]["eta"], 0.2);
    assert_eq!(only(&base)["settings"]["eta"], 0.4);
    let (a, b) = (
        curve(only(&base), "costs", 0),
        curve(only(&slow), "costs", 0),
    );
    // Trial 1 is θ₁ itself; trial 2 is the first ILC step, half as long.
    assert_eq!(a[0], b[0]);
    assert_ne!(a[1], b[1]);
}

#[test]
fn the_ilc_window_width_changes_the_refit_maps_step() {
    let refit = |name: &str, extra: &[&str]| {
        let mut args = vec!["--learner", "ilc-pi2", "--set", "ilc_map=refit"];
        args.extend_from_slice(&SHORT);
        args.extend_from_slice(extra);
        run(name, &args)
    };
    let base = refit("window-base", &[]);
    let literal = refit("window-literal", &["--set", "ilc_sigma=0.05"]);
    assert_eq!(literal["task_config"]["ilc_sigma"], 0.05);
    assert_ne!(base["task_config"]["ilc_sigma"], 0.05);
    let (a, b) = (
        curve(only(&base), "costs", 0),
        curve(only(&literal), "costs", 0),
    );
    assert_eq!(a[0], b[0]);
    assert_ne!(a[1], b[1]);
}

#[test]
fn the_seed_picks_the_draws_and_the_thread_count_changes_nothing() {
    let args = |threads: &'static str, seed: &'static str| {
        [
            "--compare",
            "ilc-pi2,pi2",
            "--series",
            "3",
            "--iterations",
            "12",
            "--threads",
            threads,
            "--seed",
            seed,
        ]
    };
    let mut one = run("threads-1", &args("1", "7"));
    let mut two = run("threads-2", &args("2", "7"));
    assert_eq!(
        (one["threads"].clone(), two["threads"].clone()),
        (1.into(), 2.into())
    );
    assert_eq!(one["seed"], 7);
    let other = run("seed-8", &args("2", "8"));
    // Apart from the thread count and the wall time, the results are identical.
    for r in [&mut one, &mut two] {
        let m = r.as_object_mut().unwrap();
        m.remove("threads");
        m.remove("wall_s");
    }
    assert_eq!(one, two);
    let pi2 = |r: &Value| curve(&r["runs"][1], "costs", 0);
    assert_ne!(pi2(&one), pi2(&other));
}

#[test]
fn every_updater_learns_on_the_via_point_task() {
    for learner in ["pi2-batch", "pi-bb", "power", "rwr"] {
        let r = run(
            &format!("learns-{learner}"),
            &["--learner", learner, "--series", "2", "--iterations", "50"],
        );
        let run = only(&r);
        assert_eq!(run["learner"], learner);
        for s in 0..2 {
            let p = curve(run, "policy_costs", s);
            assert!(p.iter().all(|c| c.is_finite()));
            assert!(
                p[49] < 0.85 * p[0],
                "{learner}, series {s}: {} after 50 trials from {}",
                p[49],
                p[0]
            );
        }
    }
    // PoWER's per-step weighting is not RWR's episodic one.
    let power = run(
        "power-vs-rwr-1",
        &["--learner", "power", "--series", "1", "--iterations", "30"],
    );
    let rwr = run(
        "power-vs-rwr-2",
        &["--learner", "rwr", "--series", "1", "--iterations", "30"],
    );
    assert_ne!(
        curve(only(&power), "policy_costs", 0),
        curve(only(&rwr), "policy_costs", 0)
    );
}

#[test]
fn demo_derivative_columns_are_used_when_given() {
    // Minimum-jerk over 1 s: positions only, positions with the exact derivatives, and
    // positions with a wrong acceleration column.
    let dir = scratch("flags", "demo");
    let write = |name: &str, derivatives: Option<f64>| {
        let mut text = String::from("t,y1");
        if derivatives.is_some() {
            text.push_str(",yd1,ydd1");
        }
        text.push('\n');
        for k in 0..=500 {
            let t = k as f64 * 0.002;
            let y = 10.0 * t.powi(3) - 15.0 * t.powi(4) + 6.0 * t.powi(5);
            text.push_str(&format!("{t},{y}"));
            if let Some(scale) = derivatives {
                let yd = 30.0 * t.powi(2) - 60.0 * t.powi(3) + 30.0 * t.powi(4);
                let ydd = 60.0 * t - 180.0 * t.powi(2) + 120.0 * t.powi(3);
                text.push_str(&format!(",{yd},{}", scale * ydd));
            }
            text.push('\n');
        }
        let path = dir.join(format!("{name}.csv"));
        std::fs::write(&path, text).unwrap();
        let out = dir.join(format!("{name}.json"));
        ok(&[
            "dmp",
            "fit",
            "--demo",
            path.to_str().unwrap(),
            "--basis",
            "10",
            "--out",
            out.to_str().unwrap(),
        ]);
        let dmp: Value = serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
        let weights: Vec<f64> = dmp["weights"]
            .as_array()
            .unwrap_or_else(|| panic!("no weights in {dmp}"))
            .iter()
            .flat_map(|row| match row {
                Value::Array(r) => r.iter().map(|v| v.as_f64().unwrap()).collect::<Vec<_>>(),
                v => vec![v.as_f64().unwrap()],
            })
            .collect();
        weights
    };
    let plain = write("plain", None);
    let exact = write("exact", Some(1.0));
    let wrong = write("wrong", Some(1.5));
    let gap = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    let scale = exact.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    // Finite differences are close to the exact derivatives, but not the same numbers.
    assert!(plain != exact);
    assert!(gap(&plain, &exact) < 0.02 * scale, "{plain:?} vs {exact:?}");
    // A 50 % larger acceleration column moves the weights far more than that.
    assert!(gap(&wrong, &exact) > 0.1 * scale, "{wrong:?} vs {exact:?}");
}

#[test]
fn while_directed_picks_the_policy_during_the_ilc_phase() {
    // The change objective, whose directed phase lasts past N_b trials within 8.
    let ilc = |name: &str, extra: &[&str]| {
        let mut args = vec![
            "--learner",
            "ilc-pi2",
            "--n-best",
            "3",
            "--set",
            "ilc_objective=change",
        ];
        args.extend_from_slice(&SHORT);
        args.extend_from_slice(extra);
        run(name, &args)
    };
    let best = ilc("directed-best", &[]);
    let update = ilc("directed-update", &["--while-directed", "update"]);
    assert_eq!(only(&best)["settings"]["while_directed"], "best");
    assert_eq!(only(&update)["settings"]["while_directed"], "update");
    let switch = only(&best)["switch_iteration"][0].as_u64().unwrap() as usize;
    assert!(switch > 4, "ILC directs past N_b: switch at {switch}");
    // The directed trials are the same (each ILC step starts from the last trial); the
    // policy evaluated after trial k ≥ N_b is the best trial so far, or PI²'s update.
    let trials = curve(only(&best), "costs", 0);
    assert_eq!(
        trials[..switch - 1],
        curve(only(&update), "costs", 0)[..switch - 1]
    );
    let (kept, updated) = (
        curve(only(&best), "policy_costs", 0),
        curve(only(&update), "policy_costs", 0),
    );
    let mut differ = 0;
    for k in 2..switch - 1 {
        let lowest = trials[..=k].iter().copied().fold(f64::INFINITY, f64::min);
        assert_eq!(kept[k], lowest, "trial {}", k + 1);
        differ += usize::from(updated[k] != lowest);
    }
    assert!(differ > 0, "the update is not the best trial");
}
