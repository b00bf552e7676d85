//! The via-point experiment end to end: reproducibility across thread counts, the paper's
//! qualitative result, and the `run` / `eval` commands.

use direx_tasks::experiment::{Instance, LearnerKind, Overrides, Results, RunSpec};
use direx_tasks::{IlcMap, IlcObjective, OptimumOptions, ViaPoint, ViaPointConfig};
mod common;
use common::direx;

fn config(k_u: f64, ilc_map: IlcMap) -> ViaPointConfig {
    ViaPointConfig {
        k_u,
        ilc_map,
        ..Default::default()
    }
}

/// The norm-optimal step's earlier objective, whose directed phase the geometric-descent
/// tests describe.
fn change(k_u: f64) -> ViaPointConfig {
    ViaPointConfig {
        ilc_objective: IlcObjective::Change,
        ..config(k_u, IlcMap::NormOptimal)
    }
}

fn run(threads: usize, k_u: f64, series: usize, iterations: usize) -> Results {
    run_with(
        threads,
        k_u,
        series,
        iterations,
        &[LearnerKind::IlcPi2, LearnerKind::Pi2],
        IlcMap::NormOptimal,
    )
}

fn run_with(
    threads: usize,
    k_u: f64,
    series: usize,
    iterations: usize,
    learners: &[LearnerKind],
    ilc_map: IlcMap,
) -> Results {
    run_config(threads, config(k_u, ilc_map), series, iterations, learners)
}

fn run_config(
    threads: usize,
    config: ViaPointConfig,
    series: usize,
    iterations: usize,
    learners: &[LearnerKind],
) -> Results {
    let experiment = Instance::build::<ViaPoint>(config.check().unwrap()).unwrap();
    let spec = RunSpec {
        learners: learners.to_vec(),
        series,
        iterations,
        seed: 7,
        threads,
        overrides: Overrides::default(),
        grid: Vec::new(),
    };
    direx_tasks::experiment::run(&experiment, &spec, &()).unwrap()
}

/// The reference optimum of the via-point cost with parameter weight `k_u`.
fn best_known(k_u: f64) -> f64 {
    let task = ViaPoint::new(config(k_u, IlcMap::NormOptimal).check().unwrap()).unwrap();
    task.reference_optimum(task.theta_1(), &OptimumOptions::default())
        .unwrap()
        .cost
        .total
}

#[test]
fn parallel_runs_are_bit_identical_to_serial() {
    let serial = run(1, 0.5, 3, 15).runs;
    let parallel = run(2, 0.5, 3, 15).runs;
    assert_eq!(serial, parallel);
    // With K_u = 0.5 the first norm-optimal ILC step pays off despite the parameter term.
    assert!(
        serial[0].costs.iter().all(|c| c[1] < 0.95 * c[0]),
        "{:?}",
        serial[0].costs
    );
    // Series differ from each other (their streams differ).
    assert_ne!(serial[1].costs[0], serial[1].costs[1]);
}

#[test]
fn ilc_directed_exploration_beats_pi2_alone_without_parameter_cost() {
    let records = run_config(
        2,
        change(0.0),
        4,
        30,
        &[LearnerKind::IlcPi2, LearnerKind::Pi2],
    )
    .runs;
    let (ilc, pi2) = (&records[0], &records[1]);
    assert_eq!(ilc.learner, "ilc-pi2");
    // ILC lowers the cost steeply in its first trials; at trials 10, 20 and 30 the mean
    // policy cost is far below PI² alone on the same seeds, and ILC has switched by 30.
    assert!(
        ilc.costs.iter().all(|c| c[2] < 0.6 * c[0]),
        "ILC's second step did not cut the cost"
    );
    // The ILC trials close in on the via-point geometrically: every one of the first five
    // steps at least halves the trial cost (which the via-point term dominates).
    for c in &ilc.costs {
        for k in 0..5 {
            assert!(
                c[k + 1] < 0.5 * c[k],
                "ILC step {}: {} -> {}",
                k + 1,
                c[k],
                c[k + 1]
            );
        }
    }
    for i in [9, 19, 29] {
        assert!(
            ilc.mean[i] < 0.2 * pi2.mean[i],
            "trial {}: {} vs {}",
            i + 1,
            ilc.mean[i],
            pi2.mean[i]
        );
    }
    assert!(ilc.switch_iteration.iter().all(|s| s.is_some()));
    assert!(pi2.switch_iteration.iter().all(|s| s.is_none()));
}

#[test]
fn ilc_pi2_gets_near_the_reference_optimum() {
    // The default whole-cost step: within 1 % of the best known cost by trial 30 with
    // K_u = 0.5, within 5 % by trial 30 and 1 % by trial 100 with K_u = 0 (mean policy
    // cost; the best known cost is recomputed here by the model-based reference optimiser).
    // The change objective stalls 18 % above it with K_u = 0.
    let ilc = [LearnerKind::IlcPi2];
    let r = &run_with(2, 0.5, 3, 30, &ilc, IlcMap::NormOptimal).runs[0];
    let best = best_known(0.5);
    assert!(
        r.mean[29] <= 1.01 * best,
        "K_u = 0.5: {} vs {best}",
        r.mean[29]
    );
    let r = &run_with(2, 0.0, 3, 100, &ilc, IlcMap::NormOptimal).runs[0];
    let best = best_known(0.0);
    assert!(
        r.mean[29] <= 1.05 * best,
        "K_u = 0: {} vs {best}",
        r.mean[29]
    );
    assert!(
        r.mean[99] <= 1.01 * best,
        "K_u = 0: {} vs {best}",
        r.mean[99]
    );
    let r = &run_config(2, change(0.0), 3, 100, &ilc).runs[0];
    assert!(
        r.mean[99] >= 1.1 * best,
        "change objective: {} vs {best}",
        r.mean[99]
    );
    assert!(
        r.mean[99] <= 2.0 * best,
        "change objective: {} vs {best}",
        r.mean[99]
    );
}

#[test]
fn the_papers_refit_map_still_converges_onto_the_via_point() {
    // With the IK + eq. (8) refit map and the window confined to 0.2–0.4 s (σ = 2 · 0.05²,
    // see `tasks::viapoint`) each of the first five ILC steps at least halves the cost.
    let results = run_with(2, 0.0, 2, 8, &[LearnerKind::IlcPi2], IlcMap::Refit);
    let r = &results.runs[0];
    for c in &r.costs {
        for k in 0..5 {
            assert!(
                c[k + 1] < 0.5 * c[k],
                "step {}: {} -> {}",
                k + 1,
                c[k],
                c[k + 1]
            );
        }
    }
    assert_eq!(results.task_config["ilc_map"], "refit");
}

#[test]
fn norm_optimal_ilc_rejects_the_wrong_prediction_shift() {
    use direx_explorers::{Ilc, IlcConfig};
    use std::sync::Arc;
    let gains = || IlcConfig::new(1.0, 0.4).check().unwrap();
    let task = Arc::new(ViaPoint::new(ViaPointConfig::default().check().unwrap()).unwrap());
    let e = Ilc::new(gains(), task.clone()).unwrap_err();
    assert!(e.to_string().contains("requires 0"), "{e}");
    let zero = IlcConfig {
        shift: task.ilc_shift(),
        ..IlcConfig::new(1.0, 0.4)
    };
    assert!(Ilc::new(zero.check().unwrap(), task).is_ok());
    let refit = Arc::new(ViaPoint::new(config(0.5, IlcMap::Refit).check().unwrap()).unwrap());
    assert!(Ilc::new(gains(), refit).is_ok());
}

#[test]
fn eval_scores_each_line_and_reports_bad_ones() {
    let task = ViaPoint::new(ViaPointConfig::default().check().unwrap()).unwrap();
    let theta: Vec<f64> = task.theta_1().iter().copied().collect();
    let good = serde_json::to_string(&theta).unwrap();
    let input = format!("{good}\n[1.0, 2.0]\n[1, \"x\"]\n{good}\n");
    let (code, out, err) = direx(&["eval", "viapoint"], &input);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4);
    // The independent implementation's figures, within the README's 0.005 % (total) and
    // 0.02 % (parts); the parts add up to the total.
    let total = lines[0]["total"].as_f64().unwrap();
    assert!((total - 7.3544e6).abs() < 5e-5 * 7.3544e6, "{total}");
    let mut sum = 0.0;
    for (key, expect) in [
        ("acceleration", 234.8),
        ("parameter", 1.3810e6),
        ("via_point", 5.9732e6),
    ] {
        let v = lines[0][key].as_f64().unwrap();
        assert!((v - expect).abs() < 2e-4 * expect, "{key}: {v}");
        sum += v;
    }
    assert!((sum - total).abs() <= 1e-9 * total, "{sum} vs {total}");
    assert_eq!(lines[1]["line"], 2);
    assert!(
        lines[1]["error"]
            .as_str()
            .unwrap()
            .contains("theta: expected length 50")
    );
    assert_eq!(lines[2]["line"], 3);
    assert!(
        lines[2]["error"]
            .as_str()
            .unwrap()
            .contains("not a JSON array")
    );
    assert_eq!(lines[3]["total"], lines[0]["total"]);
    let (_, out, _) = direx(&["eval", "viapoint", "--ku", "0"], &format!("{good}\n"));
    let free: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert!((free["total"].as_f64().unwrap() - 5.9734e6).abs() < 5e-5 * 5.9734e6);
    assert_eq!(free["parameter"], 0.0);
}

#[test]
fn optimum_prints_the_reference_and_its_theta_scores_the_same_in_eval() {
    let (code, out, err) = direx(&["optimum", "viapoint", "--ku", "0"], "");
    assert_eq!(code, 0, "{err}");
    let o: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let total = o["total"].as_f64().unwrap();
    assert!((total - 505.9).abs() < 2e-3 * 505.9, "{total}");
    assert!(o["end_miss"].as_f64().unwrap() > 0.1, "{o}");
    // The printed θ is the optimum: `eval` scores it the same.
    let theta = serde_json::to_string(&o["theta"]).unwrap();
    let (_, out, _) = direx(&["eval", "viapoint", "--ku", "0"], &format!("{theta}\n"));
    let scored: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(scored["total"].as_f64().unwrap(), total);

    let (code, out, err) = direx(&["optimum", "viapoint", "--ku", "0", "--finish", "1e8"], "");
    assert_eq!(code, 0, "{err}");
    let f: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert!(f["end_miss"].as_f64().unwrap() < 1e-3, "{f}");
    assert!(f["total"].as_f64().unwrap() > 1.5 * total, "{f}");

    let (code, _, err) = direx(&["optimum", "viapoint", "--finish", "nan"], "");
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("optimum_finish must be finite"), "{err}");
    let (code, _, err) = direx(&["optimum", "viapoint", "--finish", "-1"], "");
    assert_eq!(code, 2);
    assert!(
        err.contains("optimum_finish must be finite and > 0"),
        "{err}"
    );
    let (code, _, err) = direx(&["optimum", "demo"], "");
    assert_eq!(code, 2);
    assert!(
        err.contains("task `demo` has no reference optimum"),
        "{err}"
    );
}

#[test]
fn run_writes_results_and_figures() {
    let dir = std::env::temp_dir().join(format!("direx-run-{}", std::process::id()));
    let (code, out, err) = direx(
        &[
            "run",
            "viapoint",
            "--series",
            "2",
            "--iterations",
            "12",
            "--compare",
            "ilc-pi2,pi2,pi-bb",
            "--out",
            dir.to_str().unwrap(),
        ],
        "",
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("trial 10") && out.contains("pi-bb"), "{out}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    for key in [
        "schema",
        "task",
        "task_config",
        "seed",
        "series",
        "iterations",
        "runs",
        "threads",
        "wall_s",
    ] {
        assert!(!json[key].is_null(), "results.json lacks {key}");
    }
    assert_eq!(json["schema"], 1);
    assert_eq!(json["task"], "viapoint");
    assert_eq!(json["task_config"]["k_u"], 0.5);
    let runs = json["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3);
    assert_eq!(runs[2]["learner"], "pi-bb");
    for r in runs {
        assert_eq!(r["policy_costs"].as_array().unwrap().len(), 2);
        assert_eq!(r["mean"].as_array().unwrap().len(), 12);
        assert_eq!(r["policy_parts"]["via_point"].as_array().unwrap().len(), 2);
        assert!(!r["settings"]["sigma"].is_null());
    }
    assert!(
        json.get("learner").is_none(),
        "no duplicated first record at the top level"
    );
    for f in ["convergence.png", "convergence.svg", "arm.png"] {
        assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 1000, "{f}");
    }
    let (code, _, err) = direx(
        &[
            "run",
            "viapoint",
            "--learner",
            "sgd",
            "--out",
            dir.to_str().unwrap(),
        ],
        "",
    );
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1);
    assert!(err.contains("unknown learner `sgd`"), "{err}");
}
