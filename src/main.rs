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
            write(&mut lock).map_err(|e| format!("stdout: {e}"))
        }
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
    println!(
        "2-DOF via-point DMP, Gaussian + RWR, {} series x {} trials, seed {}",
        a.series, a.iterations, a.seed
    );
    println!("initial policy cost {:.4}", run.initial_cost);
    println!("{:>9}  {:>12}  {:>12}", "iteration", "mean cost", "std");
    for i in [1, 10, 25, 50, 100, 200, 500, 1000] {
        if i <= curve.len() {
            println!("{i:>9}  {:>12.4}  {:>12.4}", curve[i - 1].0, curve[i - 1].1);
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
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Dmp(DmpCommand::Fit(a)) => dmp_fit(a),
        Command::Dmp(DmpCommand::Rollout(a)) => dmp_rollout(a),
        Command::Demo(a) => demo(a),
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
