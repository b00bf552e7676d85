//! The `direx` command line: fit and roll out DMPs, and run the demo learner.

use clap::{Args, Parser, Subcommand};
use direx::io::{InputError, read_demo_csv, write_plan_csv};
use direx_policies::{Dmp, FitOptions, Sampling, fit};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "direx",
    version,
    about = "Policy search on DMPs with ILC-directed exploration"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fit or roll out a dynamic movement primitive.
    #[command(subcommand)]
    Dmp(DmpCommand),
    /// Learn a 2-DOF via-point DMP (Gaussian exploration + reward-weighted regression) and
    /// print the mean ± std learning curve over independent series.
    Demo(DemoArgs),
    /// Run a paper experiment as a Monte Carlo study and plot its learning curves.
    #[command(subcommand)]
    Run(RunCommand),
    /// Evaluate θ vectors (JSON arrays, one per line on stdin) on a task; one JSON line out
    /// per θ.
    #[command(subcommand)]
    Eval(EvalCommand),
    /// The model-based reference optimum of a task's cost (Levenberg–Marquardt from θ₁ on
    /// the task's own model): the yardstick learners are measured against. One JSON line.
    #[command(subcommand)]
    Optimum(OptimumCommand),
}

#[derive(Subcommand)]
enum OptimumCommand {
    /// The 10-DOF via-point task.
    Viapoint(OptimumArgs),
}

#[derive(Args)]
struct OptimumArgs {
    /// K_u, the weight of the parameter cost.
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    ku: f64,
    /// Require the motion to end at rest at the goal (a penalty of this weight on the final
    /// joint miss and τ × speed; 1e8 makes it nearly exact).
    #[arg(long)]
    finish: Option<f64>,
}

#[derive(Subcommand)]
enum RunCommand {
    /// The 10-DOF via-point task (paper §4.1, Fig. 1).
    Viapoint(RunViaPointArgs),
}

#[derive(Subcommand)]
enum EvalCommand {
    /// The 10-DOF via-point task: prints total, acceleration, parameter and via_point.
    Viapoint(EvalArgs),
}

#[derive(Args)]
struct RunViaPointArgs {
    /// Independent series.
    #[arg(long, default_value_t = 15)]
    series: usize,
    /// Trials per series.
    #[arg(long, default_value_t = 100)]
    iterations: usize,
    /// Master seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// One learner (ilc-pi2, pi2, pi2-batch, pi-bb, power, rwr).
    #[arg(long)]
    learner: Option<String>,
    /// Several learners, comma-separated (default: ilc-pi2,pi2).
    #[arg(long, value_delimiter = ',')]
    compare: Vec<String>,
    /// K_u, the weight of the parameter cost (0.5 in the paper).
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    ku: f64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Override the Gaussian exploration σ of every learner.
    #[arg(long)]
    sigma: Option<f64>,
    /// Override the eliteness h of every learner.
    #[arg(long)]
    h: Option<f64>,
    /// Override N_b (the best trials an update uses) of every learner.
    #[arg(long)]
    n_best: Option<usize>,
    /// Override the ILC learning gain η (eq. 15; the paper's 0.4).
    #[arg(long)]
    eta: Option<f64>,
    /// Override the per-trial decay γ of the Gaussian σ (σ_i = γ^(i−1) σ).
    #[arg(long)]
    decay: Option<f64>,
    /// Override σ of the ILC error weighting exp(−(t − 0.3)²/σ), eq. (21).
    #[arg(long)]
    ilc_sigma: Option<f64>,
    /// How ILC's corrected path becomes θ: norm-optimal (default) or refit (the paper's
    /// IK + least-squares refit).
    #[arg(long, value_parser = parse_ilc_map)]
    ilc_map: Option<direx_tasks::IlcMap>,
    /// Output directory for results.json and the figures.
    #[arg(long, default_value = "out/viapoint")]
    out: PathBuf,
}

#[derive(Args)]
struct EvalArgs {
    /// K_u, the weight of the parameter cost.
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    ku: f64,
}

#[derive(Subcommand)]
enum DmpCommand {
    /// Fit a DMP (eqs. 2–6) to a demonstration CSV by least squares (eq. 8).
    Fit(FitArgs),
    /// Integrate a DMP JSON file and write its trajectory as CSV.
    Rollout(RolloutArgs),
}

#[derive(Args)]
struct FitArgs {
    /// Demonstration CSV with header t,y1..yD[,yd1..ydD[,ydd1..yddD]].
    #[arg(long)]
    demo: PathBuf,
    /// Number of kernels per DOF.
    #[arg(long)]
    basis: usize,
    /// Output JSON file (stdout when absent).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args)]
struct RolloutArgs {
    /// DMP JSON file (as written by `direx dmp fit`).
    #[arg(long)]
    dmp: PathBuf,
    /// Euler integration step in seconds; every step is written.
    #[arg(long, default_value_t = 0.001)]
    dt: f64,
    /// Output CSV file (stdout when absent).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args)]
struct DemoArgs {
    /// Independent series (Monte Carlo runs).
    #[arg(long, default_value_t = 10)]
    series: usize,
    /// Trials per series.
    #[arg(long, default_value_t = 200)]
    iterations: usize,
    /// Master seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also write the curve as CSV (iteration,mean,std).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Writes `text` to `path`, or to stdout without one.
fn emit(
    path: Option<&Path>,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), String> {
    match path {
        Some(p) => {
            let mut f = std::io::BufWriter::new(
                std::fs::File::create(p)
                    .map_err(|e| format!("{}: cannot create: {e}", p.display()))?,
            );
            write(&mut f)
                .and_then(|()| f.flush())
                .map_err(|e| format!("{}: cannot write: {e}", p.display()))
        }
        None => {
            let stdout = std::io::stdout();
            let mut lock = stdout.lock();
            match write(&mut lock).and_then(|()| lock.flush()) {
                // A closed pipe (e.g. `| head`) ends the output, not the program with an error.
                Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(format!("stdout: {e}")),
                _ => Ok(()),
            }
        }
    }
}

/// Appends a formatted line to a report string.
macro_rules! outln {
    ($out:ident, $($arg:tt)*) => {{
        use std::fmt::Write as _;
        let _ = writeln!($out, $($arg)*);
    }};
}

/// Appends formatted text to a report string.
macro_rules! outp {
    ($out:ident, $($arg:tt)*) => {{
        use std::fmt::Write as _;
        let _ = write!($out, $($arg)*);
    }};
}

/// Writes a finished report to stdout; a closed pipe (e.g. `| head`) is not an error.
fn report(text: &str) -> Result<(), String> {
    let mut stdout = std::io::stdout().lock();
    match stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
    {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(format!("stdout: {e}")),
        _ => Ok(()),
    }
}

fn dmp_fit(a: &FitArgs) -> Result<(), String> {
    let demo = read_demo_csv(&a.demo).map_err(|e: InputError| e.to_string())?;
    let options =
        FitOptions::with_kernels(a.basis).map_err(|e| format!("--basis {}: {e}", a.basis))?;
    let dmp = fit(&demo, &options).map_err(|e| format!("{}: {e}", a.demo.display()))?;
    emit(a.out.as_deref(), |w| writeln!(w, "{}", dmp.to_json()))
}

fn dmp_rollout(a: &RolloutArgs) -> Result<(), String> {
    let name = a.dmp.display();
    let text = std::fs::read_to_string(&a.dmp).map_err(|e| format!("{name}: cannot read: {e}"))?;
    let dmp = Dmp::from_json(&text).map_err(|e| format!("{name}: {e}"))?;
    let plan = dmp
        .rollout(&Sampling::every_step(a.dt))
        .map_err(|e| format!("--dt {}: {e}", a.dt))?;
    emit(a.out.as_deref(), |w| write_plan_csv(&plan, w))
}

fn demo(a: &DemoArgs) -> Result<(), String> {
    if a.series == 0 || a.iterations == 0 {
        return Err("--series and --iterations must be at least 1".into());
    }
    let run = direx::demo::run(a.series, a.iterations, a.seed).map_err(|e| e.to_string())?;
    let curve = run.mean_std();
    let mut out = String::new();
    outln!(
        out,
        "2-DOF via-point DMP, Gaussian + RWR, {} series x {} trials, seed {}",
        a.series,
        a.iterations,
        a.seed
    );
    outln!(out, "initial policy cost {:.4}", run.initial_cost);
    outln!(
        out,
        "{:>9}  {:>12}  {:>12}",
        "iteration",
        "mean cost",
        "std"
    );
    for i in [1, 10, 25, 50, 100, 200, 500, 1000] {
        if i <= curve.len() {
            outln!(
                out,
                "{i:>9}  {:>12.4}  {:>12.4}",
                curve[i - 1].0,
                curve[i - 1].1
            );
        }
    }
    if let Some(p) = &a.out {
        emit(Some(p), |w| {
            writeln!(w, "iteration,mean,std")?;
            for (i, (m, s)) in curve.iter().enumerate() {
                writeln!(w, "{},{m},{s}", i + 1)?;
            }
            Ok(())
        })?;
    }
    report(&out)?;
    Ok(())
}

fn run_viapoint(a: &RunViaPointArgs) -> Result<(), String> {
    use direx::experiment::{LearnerKind, ViaPointRun, run_viapoint};
    let names: Vec<String> = match (&a.learner, a.compare.is_empty()) {
        (Some(l), true) => vec![l.clone()],
        (None, false) => a.compare.clone(),
        (None, true) => vec!["ilc-pi2".into(), "pi2".into()],
        (Some(_), false) => return Err("give --learner or --compare, not both".into()),
    };
    let learners = names
        .iter()
        .map(|n| n.trim().parse::<LearnerKind>())
        .collect::<Result<Vec<_>, _>>()?;
    if !(a.ku.is_finite() && a.ku >= 0.0) {
        return Err(format!("--ku must be finite and >= 0, got {}", a.ku));
    }
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if threads == 0 {
        return Err("--threads must be at least 1".into());
    }
    let run = ViaPointRun {
        series: a.series,
        iterations: a.iterations,
        seed: a.seed,
        k_u: a.ku,
        threads,
        learners,
        sigma: a.sigma,
        h: a.h,
        n_best: a.n_best,
        eta: a.eta,
        decay: a.decay,
        ilc_sigma: a.ilc_sigma,
        ilc_map: a.ilc_map,
    };
    let total = (run.series * run.learners.len()) as u64;
    let bar = if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        indicatif::ProgressBar::new(total)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let started = std::time::Instant::now();
    let records = run_viapoint(&run, &|| bar.inc(1)).map_err(|e| e.to_string())?;
    bar.finish_and_clear();
    let elapsed = started.elapsed();
    std::fs::create_dir_all(&a.out)
        .map_err(|e| format!("{}: cannot create: {e}", a.out.display()))?;
    // The first learner's record at the top level, every learner's under `runs`.
    let mut json = serde_json::to_value(&records[0]).expect("serialisable");
    json["series"] = serde_json::json!(a.series);
    json["k_u"] = serde_json::json!(a.ku);
    json["threads"] = serde_json::json!(threads);
    json["runs"] = serde_json::to_value(&records).expect("serialisable");
    let path = a.out.join("results.json");
    emit(Some(&path), |w| {
        writeln!(w, "{}", serde_json::to_string(&json).expect("serialisable"))
    })?;
    let task = direx_tasks::ViaPoint::new(direx_tasks::ViaPointConfig {
        k_u: a.ku,
        ..Default::default()
    })
    .map_err(|e| e.to_string())?;
    let title = format!("via-point, K_u = {}: {} series", a.ku, a.series);
    direx::plot::write_viapoint_figures(&a.out, &records, &task, &title)?;
    let mut out = String::new();
    outln!(
        out,
        "via-point task (K_u = {}), {} series x {} trials, seed {}, {} thread(s), {:.2} s",
        a.ku,
        a.series,
        a.iterations,
        a.seed,
        threads,
        elapsed.as_secs_f64()
    );
    outp!(out, "{:>10}", "learner");
    let marks: Vec<usize> = [1, 6, 10, 50, 100]
        .into_iter()
        .filter(|&i| i <= a.iterations)
        .collect();
    for i in &marks {
        outp!(out, "  {:>12}", format!("trial {i}"));
    }
    outln!(out, "  {:>8}", "switch");
    for r in &records {
        outp!(out, "{:>10}", r.learner);
        for &i in &marks {
            outp!(out, "  {:>12.5e}", r.mean[i - 1]);
        }
        let mut s: Vec<usize> = r.switch_iteration.iter().flatten().copied().collect();
        s.sort_unstable();
        let median = s.get(s.len() / 2).map_or("-".to_owned(), |v| v.to_string());
        outln!(out, "  {median:>8}");
    }
    outln!(
        out,
        "wrote {}, convergence.png, convergence.svg, arm.png",
        path.display()
    );
    report(&out)?;
    Ok(())
}

/// The default via-point task with parameter weight `ku`, after checking it.
fn viapoint_task(ku: f64) -> Result<direx_tasks::ViaPoint, String> {
    if !(ku.is_finite() && ku >= 0.0) {
        return Err(format!("--ku must be finite and >= 0, got {ku}"));
    }
    direx_tasks::ViaPoint::new(direx_tasks::ViaPointConfig {
        k_u: ku,
        ..Default::default()
    })
    .map_err(|e| e.to_string())
}

fn eval_viapoint(a: &EvalArgs) -> Result<(), String> {
    use std::io::BufRead;
    let task = viapoint_task(a.ku)?;
    let n = task.theta_1().len();
    let stdin = std::io::stdin();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for (k, line) in stdin.lock().lines().enumerate() {
        let line = line.map_err(|e| format!("stdin: {e}"))?;
        if line.trim().is_empty() {
            continue;
        }
        let reply = match serde_json::from_str::<Vec<f64>>(&line) {
            Err(e) => {
                serde_json::json!({ "line": k + 1, "error": format!("not a JSON array of numbers: {e}") })
            }
            Ok(v) if v.len() != n => {
                serde_json::json!({ "line": k + 1, "error": format!("theta has {} entries, expected {n}", v.len()) })
            }
            Ok(v) => match task.cost(&direx::experiment::params(&v)) {
                Ok(c) => {
                    serde_json::json!({ "total": c.total, "acceleration": c.acceleration, "parameter": c.parameter, "via_point": c.via_point })
                }
                Err(e) => serde_json::json!({ "line": k + 1, "error": e.to_string() }),
            },
        };
        writeln!(out, "{reply}").map_err(|e| format!("stdout: {e}"))?;
    }
    Ok(())
}

fn parse_ilc_map(s: &str) -> Result<direx_tasks::IlcMap, String> {
    match s {
        "norm-optimal" => Ok(direx_tasks::IlcMap::NormOptimal),
        "refit" => Ok(direx_tasks::IlcMap::Refit),
        _ => Err(format!(
            "unknown ILC map `{s}` (expected norm-optimal or refit)"
        )),
    }
}

fn optimum_viapoint(a: &OptimumArgs) -> Result<(), String> {
    let task = viapoint_task(a.ku)?;
    let options = direx_tasks::OptimumOptions {
        finish: a.finish.map(|weight| direx_tasks::Finish { weight }),
        ..Default::default()
    };
    let o = task
        .reference_optimum(task.theta_1(), &options)
        .map_err(|e| e.to_string())?;
    let reply = serde_json::json!({
        "total": o.cost.total,
        "acceleration": o.cost.acceleration,
        "parameter": o.cost.parameter,
        "via_point": o.cost.via_point,
        "end_miss": o.end_miss,
        "end_speed": o.end_speed,
        "distance_from_theta_1": (&o.theta - task.theta_1()).norm(),
        "iterations": o.iterations,
        "theta": o.theta.as_slice(),
    });
    println!("{reply}");
    Ok(())
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // Help and version go to stdout with exit 0; usage errors get the one-line form.
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            let text = e.to_string();
            let line = text.lines().next().unwrap_or("invalid arguments");
            eprintln!("direx: {}", line.trim_start_matches("error: "));
            return ExitCode::from(2);
        }
    };
    let result = match &cli.command {
        Command::Dmp(DmpCommand::Fit(a)) => dmp_fit(a),
        Command::Dmp(DmpCommand::Rollout(a)) => dmp_rollout(a),
        Command::Demo(a) => demo(a),
        Command::Run(RunCommand::Viapoint(a)) => run_viapoint(a),
        Command::Eval(EvalCommand::Viapoint(a)) => eval_viapoint(a),
        Command::Optimum(OptimumCommand::Viapoint(a)) => optimum_viapoint(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            let line = message.lines().next().unwrap_or("error").to_owned();
            eprintln!("direx: {line}");
            ExitCode::from(2)
        }
    }
}
