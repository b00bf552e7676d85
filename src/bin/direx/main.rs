//! The `direx` command line: every registered task through one path (`tasks`, `run`,
//! `eval`, `optimum`), and fitting and rolling out DMPs.

use clap::{Args, Parser, Subcommand};
use direx::io::{
    AnyDemo, InputError, Staged, read_any_demo_csv, read_input, write_atomic, write_plan_csv,
    write_pose_plan_csv,
};
use direx_core::validate::Num;
use direx_core::{Observer, TrialEvent};
use direx_policies::limits::MAX_FILE_BYTES;
use direx_policies::{Dmp, FitOptions, PoseDmp, Sampling, fit, fit_pose};
use direx_tasks::experiment::{
    Instance, Learned, LearnerKind, Overrides, Partial, Registry, RunDescription, RunSpec, Shard,
    SweepSpec, SweepTable, TrialLog, expand_grid, merge, parse_grid, resolve_config,
    run_description, run_shard, score_line,
};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod plot;
mod session_cli;
mod text;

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
    /// List the registered tasks, one line each.
    Tasks,
    /// Run a task's Monte Carlo experiment: every learner × series, the learning curves
    /// (mean ± std) and the task's figure, all in `--out`.
    Run(Box<RunArgs>),
    /// Score θ vectors (JSON arrays, one per line on stdin) on a task; one JSON line out
    /// per θ with `total` and the task's named cost parts. θ's length, its layout and θ₁
    /// (a valid first line) are what `direx describe TASK` prints.
    Eval(EvalArgs),
    /// The model-based reference optimum of a task's cost (the yardstick learners are
    /// measured against); one JSON line.
    Optimum(OptimumArgs),
    /// Run a grid of learner settings (`--grid sigma=1,2,5 --grid n_best=3,5`) as one run:
    /// `sweep.csv`, `sweep.json` and `sweep.png` in `--out`; shardable like `run`.
    Sweep(Box<SweepArgs>),
    /// Merge the partial results of a sharded run or sweep into what the unsharded one
    /// writes: `direx merge OUT_DIR PARTS…` (each part a shard's `--out` directory or its
    /// `partial.json`).
    Merge(MergeArgs),
    /// Trials to within a fraction of a reference cost: for each learner of a run's
    /// `results.json`, the first trial from which its mean policy cost stays at or below
    /// (1 + p) × the reference (e.g. `direx optimum`'s total), as a Markdown table.
    Within(WithinArgs),
    /// What a task is: θ₁ as a JSON array, what θ's entries are (blocks, meaning, units),
    /// the cost's parts, the signals a robot tell needs, and every configuration key with
    /// its value, default and description (`session describe DIR` for a session's).
    Describe(DescribeArgs),
    /// Fit or roll out a dynamic movement primitive.
    #[command(subcommand)]
    Dmp(DmpCommand),
    /// A robot session that never loses a trial: `new`, then `ask` / `tell` per trial
    /// (`status`, `plot`, `abandon`), all in an SQLite store in DIR; `run` rehearses the
    /// loop on a simulated task.
    #[command(subcommand)]
    Session(session_cli::SessionCommand),
}

/// How a task's configuration is given.
#[derive(Args)]
struct ConfigArgs {
    /// The task, as `direx tasks` lists it.
    task: String,
    /// A task setting, `key=value` (repeatable; JSON values, or plain strings).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// A JSON file with task settings (applied before `--set`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// K_u, the weight of the parameter cost: an alias of `--set k_u=K`.
    #[arg(long, value_name = "K")]
    ku: Option<f64>,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
struct DescribeArgs {
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
struct RunArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Independent series per learner (default: the task's).
    #[arg(long)]
    series: Option<usize>,
    /// Trials per series (default: the task's).
    #[arg(long)]
    iterations: Option<usize>,
    /// Master seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// One learner (ilc-pi2, pi2, pi2-batch, pi-bb, power, rwr, cma-es, ilc-cma-es).
    #[arg(long)]
    learner: Option<String>,
    /// Several learners, comma-separated (default: the task's).
    #[arg(long, value_delimiter = ',')]
    compare: Vec<String>,
    /// Worker threads (default: all cores; never more than there are jobs).
    #[arg(long)]
    threads: Option<usize>,
    /// Output directory for results.json and the figures (default: out/<task>).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    learner_flags: OverrideArgs,
    /// Write one JSON line per trial to this file.
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Print the resolved task configuration as JSON and exit.
    #[arg(long)]
    print_config: bool,
    /// Run only shard i of n (0-based) of the (learner, setting, series) jobs and write
    /// `partial.json`; `auto` takes the shard from a Slurm job array or a Kubernetes
    /// Indexed Job. Merge the parts with `direx merge`.
    #[arg(long, value_name = "i/n|auto")]
    shard: Option<String>,
    /// The number of shards for `--shard auto` when the scheduler does not say it (a
    /// Kubernetes Indexed Job's completions).
    #[arg(long, value_name = "N")]
    shards: Option<usize>,
}

/// The learner overrides every learning command takes.
#[derive(Args)]
struct OverrideArgs {
    /// Override the Gaussian exploration σ of every learner (CMA-ES: its initial σ₀).
    #[arg(long)]
    sigma: Option<f64>,
    /// Override CMA-ES's λ, the trials per generation (default 4 + ⌊3 ln n⌋).
    #[arg(long)]
    lambda: Option<usize>,
    /// Override N_b (the best trials an update uses) of every learner.
    #[arg(long)]
    n_best: Option<usize>,
    /// Override the eliteness h of every learner.
    #[arg(long)]
    h: Option<f64>,
    /// Override the per-trial decay γ of the Gaussian σ (σ_i = γ^(i−1) σ).
    #[arg(long)]
    decay: Option<f64>,
    /// Override the ILC learning gain η (eq. 15 or 17).
    #[arg(long)]
    eta: Option<f64>,
    /// θ_{i+1} while fewer than N_b trials exist: `best` (the best trial so far, the
    /// default) or `theta1` (the paper's Algorithm 1).
    #[arg(long, value_name = "best|theta1")]
    before_n_best: Option<direx_core::BeforeNBest>,
    /// θ_{i+1} while ILC directs, from N_b trials on: `best` (the best trial so far, the
    /// default) or `update` (the updater's, the paper's Algorithm 1).
    #[arg(long, value_name = "best|update")]
    while_directed: Option<direx_core::WhileDirected>,
}

impl OverrideArgs {
    fn overrides(&self) -> Overrides {
        Overrides {
            sigma: self.sigma,
            h: self.h,
            n_best: self.n_best,
            eta: self.eta,
            decay: self.decay,
            lambda: self.lambda,
            before_n_best: self.before_n_best,
            while_directed: self.while_directed,
        }
    }
}

#[derive(Args)]
struct SweepArgs {
    #[command(flatten)]
    run: RunArgs,
    /// A setting and its values, `key=v1,v2,…` (repeatable; keys sigma, n_best, h, eta,
    /// decay, lambda); every combination runs.
    #[arg(long = "grid", value_name = "KEY=VALUES", required = true)]
    grid: Vec<String>,
    /// The trials at which the table shows mean ± std, comma-separated (default: the last).
    #[arg(long, value_delimiter = ',')]
    at: Vec<usize>,
    /// Also count the trials until the mean policy cost is at most this.
    #[arg(long, value_name = "COST")]
    threshold: Option<f64>,
}

#[derive(Args)]
struct MergeArgs {
    /// Where the merged results and figures go.
    out: PathBuf,
    /// The parts: shard `--out` directories or their `partial.json` files.
    #[arg(required = true)]
    parts: Vec<PathBuf>,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
struct WithinArgs {
    /// A run's `results.json`, or the `--out` directory that holds it.
    results: PathBuf,
    /// The reference cost, > 0.
    #[arg(long, value_name = "COST")]
    reference: f64,
    /// The margins in per cent, comma-separated.
    #[arg(long, value_name = "P,…", value_delimiter = ',', default_values_t = [10.0, 5.0, 2.0, 1.0])]
    percent: Vec<f64>,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
struct EvalArgs {
    #[command(flatten)]
    config: ConfigArgs,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
struct OptimumArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Require the motion to end at rest at the goal with this penalty weight: an alias of
    /// `--set optimum_finish=W` (1e8 makes it nearly exact).
    #[arg(long, value_name = "W")]
    finish: Option<f64>,
}

#[derive(Subcommand)]
enum DmpCommand {
    /// Fit a DMP (eqs. 2–6) to a demonstration CSV by least squares (eq. 8); a pose
    /// demonstration (header t,x,y,z,qw,qx,qy,qz) gives a pose DMP (position and
    /// quaternion orientation on one phase).
    Fit(FitArgs),
    /// Integrate a DMP or pose DMP JSON file and write its trajectory as CSV.
    Rollout(RolloutArgs),
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
struct FitArgs {
    /// Demonstration CSV with header t,y1..yD[,yd1..ydD[,ydd1..yddD]], or a pose
    /// demonstration t,x,y,z,qw,qx,qy,qz[,vx,vy,vz,wx,wy,wz[,ax,ay,az,dwx,dwy,dwz]].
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
#[command(allow_negative_numbers = true)]
struct RolloutArgs {
    /// DMP or pose DMP JSON file (as written by `direx dmp fit`); a pose DMP writes
    /// t, position, quaternion, velocity, angular velocity and their derivatives.
    #[arg(long)]
    dmp: PathBuf,
    /// Euler integration step in seconds; every step is written.
    #[arg(long, default_value_t = 0.001)]
    dt: f64,
    /// Output CSV file (stdout when absent).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Writes `text` to `path`, or to stdout without one.
fn emit(
    path: Option<&Path>,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), String> {
    match path {
        Some(p) => Ok(write_atomic(p, write)?),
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
    let demo = read_any_demo_csv(&a.demo).map_err(|e: InputError| e.to_string())?;
    let options =
        FitOptions::with_kernels(a.basis).map_err(|e| format!("--basis {}: {e}", a.basis))?;
    let fitted = |e: direx_policies::PolicyError| format!("{}: {e}", a.demo.display());
    let json = match demo {
        AnyDemo::Joint(d) => fit(&d, &options).map_err(fitted)?.to_json(),
        AnyDemo::Pose(d) => fit_pose(&d, &options).map_err(fitted)?.to_json(),
    };
    emit(a.out.as_deref(), |w| writeln!(w, "{json}"))
}

fn dmp_rollout(a: &RolloutArgs) -> Result<(), String> {
    let name = a.dmp.display();
    let text = read_text(&a.dmp)?;
    let sampling = Sampling::every_step(a.dt);
    let at = |e: direx_policies::PolicyError| format!("{name} at --dt {}: {e}", Num(a.dt));
    if is_pose_json(&text) {
        let dmp = PoseDmp::from_json(&text).map_err(|e| format!("{name}: {e}"))?;
        let plan = dmp.rollout(&sampling).map_err(at)?;
        return emit(a.out.as_deref(), |w| write_pose_plan_csv(&plan, w));
    }
    let dmp = Dmp::from_json(&text).map_err(|e| format!("{name}: {e}"))?;
    let plan = dmp.rollout(&sampling).map_err(at)?;
    emit(a.out.as_deref(), |w| write_plan_csv(&plan, w))
}

/// Whether a DMP JSON text is a pose DMP's (an object with an `orientation` field).
pub(crate) fn is_pose_json(text: &str) -> bool {
    serde_json::from_str::<serde_json::Value>(text)
        .ok()
        .and_then(|v| v.get("orientation").cloned())
        .is_some()
}

fn list_tasks(registry: &Registry) -> Result<(), String> {
    let mut out = String::new();
    let width = registry.names().iter().map(|n| n.len()).max().unwrap_or(0);
    for e in registry.entries() {
        outln!(out, "{:<width$}  {}", e.name(), e.summary());
    }
    report(&out)
}

/// The experiment a command names, with its configuration resolved from the defaults,
/// `--config`, the aliases and `--set`, in that order.
fn experiment(
    registry: &Registry,
    a: &ConfigArgs,
    aliases: &[(&str, Option<f64>)],
) -> Result<Instance, String> {
    let (entry, config) = resolved(registry, a, aliases)?;
    entry.build(config).map_err(|e| e.to_string())
}

/// The task a command names and its configuration resolved from the defaults, `--config`,
/// the aliases and `--set`, in that order, not yet built.
fn resolved<'r>(
    registry: &'r Registry,
    a: &ConfigArgs,
    aliases: &[(&str, Option<f64>)],
) -> Result<
    (
        &'r dyn direx_tasks::experiment::TaskEntry,
        serde_json::Value,
    ),
    String,
> {
    let entry = registry.get(&a.task).map_err(|e| e.to_string())?;
    let file = match &a.config {
        None => None,
        Some(p) => {
            let text = read_text(p)?;
            Some(
                serde_json::from_str(&text)
                    .map_err(|e| format!("{}: not JSON: {e}", p.display()))?,
            )
        }
    };
    let mut sets: Vec<String> = Vec::new();
    for (key, value) in aliases {
        match value {
            Some(v) if !v.is_finite() => return Err(format!("{key} must be finite, got {v}")),
            Some(v) => sets.push(format!("{key}={v}")),
            None => {}
        }
    }
    sets.extend(a.set.iter().cloned());
    let config = resolve_config(entry, file, &sets).map_err(|e| e.to_string())?;
    Ok((entry, config))
}

/// `direx describe TASK`: θ₁, θ's layout, the cost parts, the signals and every
/// configuration key, as one JSON document.
fn describe_task(registry: &Registry, a: &DescribeArgs) -> Result<(), String> {
    let (entry, config) = resolved(registry, &a.config, &[("k_u", a.config.ku)])?;
    let description = direx_tasks::experiment::describe(entry, config);
    let text = serde_json::to_string_pretty(&description).map_err(|e| e.to_string())?;
    report(&format!("{text}\n"))
}

/// A progress bar over every trial of a run, drawn only on a terminal.
struct Progress(indicatif::ProgressBar);

impl Observer for Progress {
    fn trial(&self, _event: &TrialEvent<'_>) -> direx_core::Result<()> {
        self.0.inc(1);
        Ok(())
    }
}

fn learners(a: &RunArgs, experiment: &Instance) -> Result<Vec<LearnerKind>, String> {
    let names: Vec<String> = match (&a.learner, a.compare.is_empty()) {
        (Some(l), true) => vec![l.clone()],
        (None, false) => a.compare.clone(),
        (None, true) => return Ok(experiment.default_learners()),
        (Some(_), false) => return Err("give --learner or --compare, not both".into()),
    };
    names
        .iter()
        .map(|n| n.trim().parse::<LearnerKind>().map_err(|e| e.to_string()))
        .collect()
}

fn run_spec(a: &RunArgs, experiment: &Instance, grid: Vec<Overrides>) -> Result<RunSpec, String> {
    let defaults = RunSpec::defaults_for(experiment);
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    Ok(RunSpec {
        learners: learners(a, experiment)?,
        series: a.series.unwrap_or(defaults.series),
        iterations: a.iterations.unwrap_or(defaults.iterations),
        seed: a.seed,
        threads,
        overrides: a.learner_flags.overrides(),
        grid,
    })
}

/// The shard `--shard` names, if any (`auto`: from the scheduler's environment).
fn shard_of(a: &RunArgs) -> Result<Option<Shard>, String> {
    match a.shard.as_deref() {
        None if a.shards.is_some() => Err("--shards needs --shard auto".into()),
        None => Ok(None),
        Some("auto") => Shard::from_env(&|name| std::env::var(name).ok(), a.shards)
            .map(Some)
            .map_err(|e| e.to_string()),
        Some(text) => {
            if a.shards.is_some() {
                return Err("--shards goes with --shard auto only".into());
            }
            Shard::parse(text).map(Some).map_err(|e| e.to_string())
        }
    }
}

fn run_task(registry: &Registry, a: &RunArgs) -> Result<(), String> {
    let experiment = experiment(registry, &a.config, &[("k_u", a.config.ku)])?;
    if a.print_config {
        let text =
            serde_json::to_string_pretty(&experiment.config_json()).map_err(|e| e.to_string())?;
        return report(&format!("{text}\n"));
    }
    let spec = run_spec(a, &experiment, Vec::new())?;
    let description = RunDescription::of(&experiment, &spec).map_err(|e| e.to_string())?;
    let out_dir = a
        .out
        .clone()
        .unwrap_or_else(|| Path::new("out").join(experiment.name()));
    execute(&experiment, &description, a, spec.threads, &out_dir)
}

fn sweep_task(registry: &Registry, s: &SweepArgs) -> Result<(), String> {
    let a = &s.run;
    let experiment = experiment(registry, &a.config, &[("k_u", a.config.ku)])?;
    if a.print_config {
        let text =
            serde_json::to_string_pretty(&experiment.config_json()).map_err(|e| e.to_string())?;
        return report(&format!("{text}\n"));
    }
    let axes = parse_grid(&s.grid).map_err(|e| e.to_string())?;
    let spec = run_spec(a, &experiment, expand_grid(&axes))?;
    let mut description = RunDescription::of(&experiment, &spec).map_err(|e| e.to_string())?;
    let at = if s.at.is_empty() {
        vec![spec.iterations]
    } else {
        s.at.clone()
    };
    let sweep = SweepSpec {
        keys: axes.iter().map(|(k, _)| *k).collect(),
        at,
        threshold: s.threshold,
    };
    // Checked before the work, not after it.
    sweep.check(spec.iterations).map_err(|e| e.to_string())?;
    description.sweep = Some(sweep);
    let out_dir = a
        .out
        .clone()
        .unwrap_or_else(|| Path::new("out").join(format!("{}-sweep", experiment.name())));
    execute(&experiment, &description, a, spec.threads, &out_dir)
}

/// Runs `description` (all of it, or the shard `--shard` names) and writes its outputs.
fn execute(
    experiment: &Instance,
    description: &RunDescription,
    a: &RunArgs,
    threads: usize,
    out_dir: &Path,
) -> Result<(), String> {
    let shard = shard_of(a)?;
    // Writable before the work, not after it.
    let mut staged = Staged::new(out_dir)?;
    let all = description.jobs().map_err(|e| e.to_string())?;
    let jobs = shard.map_or(all, |s| s.jobs(all).len());
    let total = jobs as u64 * description.iterations as u64;
    let bar = if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        indicatif::ProgressBar::new(total)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let log = match &a.log {
        None => None,
        Some(path) => {
            let (staged_log, temp) = Staged::beside(path)?;
            let file = std::fs::OpenOptions::new()
                .write(true)
                .open(&temp)
                .map_err(|e| format!("{}: cannot create: {e}", path.display()))?;
            let names = description
                .variants
                .iter()
                .map(|v| v.learner.name().to_owned())
                .collect();
            let trials = TrialLog::new(
                Box::new(std::io::BufWriter::new(file)),
                names,
                description.series,
            );
            Some((trials, staged_log, path))
        }
    };
    let observer = (
        Progress(bar.clone()),
        log.as_ref().map(|(trials, ..)| trials),
    );
    let mut out = String::new();
    let written = match shard {
        Some(shard) => {
            let part = run_shard(experiment, description, shard, threads, &observer)
                .map_err(|e| e.to_string())?;
            bar.finish_and_clear();
            staged.write("partial.json", |w| {
                writeln!(
                    w,
                    "{}",
                    serde_json::to_string(&part).map_err(std::io::Error::other)?
                )
            })?;
            outln!(
                out,
                "{}, shard {shard}: {} of {all} jobs x {} trials, seed {}, {} thread(s), {:.2} s, run {}",
                experiment.title(),
                part.jobs.len(),
                description.iterations,
                description.seed,
                part.threads,
                part.wall_s,
                part.hash
            );
            vec!["partial.json".to_owned()]
        }
        None => {
            let results = run_description(experiment, description, threads, &observer)
                .map_err(|e| e.to_string())?;
            bar.finish_and_clear();
            let written = write_outputs(experiment, description, &results, &mut staged)?;
            summary(&mut out, experiment, description, &results)?;
            written
        }
    };
    let log_path = log.as_ref().map(|(_, _, path)| path.display().to_string());
    if let Some((trials, staged_log, _)) = log {
        // The run flushed the log (the observer's finish); dropping it closes the file.
        drop(trials);
        staged_log.commit()?;
    }
    staged.commit()?;
    outln!(
        out,
        "wrote {} in {}{}",
        written.join(", "),
        out_dir.display(),
        log_path.map_or(String::new(), |p| format!(", and {p}"))
    );
    report(&out)
}

/// Stages `results.json`, the figures, and for a sweep its table and figure.
fn write_outputs(
    experiment: &Instance,
    description: &RunDescription,
    results: &direx_tasks::experiment::Results,
    staged: &mut Staged,
) -> Result<Vec<String>, String> {
    let title = format!("{}: {} series", experiment.title(), results.series);
    let scene = experiment
        .scene(&Learned::of(results))
        .map_err(|e| e.to_string())?;
    staged.write("results.json", |w| {
        writeln!(
            w,
            "{}",
            serde_json::to_string(results).map_err(std::io::Error::other)?
        )
    })?;
    let mut written = vec!["results.json".to_owned()];
    // A sweep's curves are told apart by their settings, not only by the learner.
    let labelled;
    let plotted = match &description.sweep {
        None => results,
        Some(spec) => {
            let mut copy = results.clone();
            for r in &mut copy.runs {
                let point: Vec<String> = spec
                    .keys
                    .iter()
                    .map(|k| format!("{}={}", k.name(), Num(k.value(&r.settings))))
                    .collect();
                r.learner = format!("{} {}", r.learner, point.join(" "));
            }
            labelled = copy;
            &labelled
        }
    };
    written.extend(crate::plot::write_figures(
        staged,
        plotted,
        scene.as_ref(),
        &title,
        "policy cost (mean ± std over series)",
    )?);
    if let Some(spec) = &description.sweep {
        let table = SweepTable::of(results, spec).map_err(|e| e.to_string())?;
        staged.write("sweep.csv", |w| w.write_all(table.csv().as_bytes()))?;
        staged.write("sweep.json", |w| {
            writeln!(
                w,
                "{}",
                serde_json::to_string(&table).map_err(std::io::Error::other)?
            )
        })?;
        written.extend(["sweep.csv".to_owned(), "sweep.json".to_owned()]);
        written.push(crate::plot::write_scene(staged, &table.scene())?);
    }
    Ok(written)
}

/// The run's summary: mean policy cost per learner at a few trials, or a sweep's table.
fn summary(
    out: &mut String,
    experiment: &Instance,
    description: &RunDescription,
    results: &direx_tasks::experiment::Results,
) -> Result<(), String> {
    outln!(
        out,
        "{}, {} series x {} trials, seed {}, {} thread(s), {:.2} s",
        experiment.title(),
        results.series,
        results.iterations,
        results.seed,
        results.threads,
        results.wall_s
    );
    if let Some(spec) = &description.sweep {
        let table = SweepTable::of(results, spec).map_err(|e| e.to_string())?;
        for line in table.csv().lines() {
            outln!(out, "{}", line.replace(',', "  "));
        }
        return Ok(());
    }
    outp!(out, "{:>10}", "learner");
    let mut marks: Vec<usize> = [1, 6, 10, 50, 100, 200, 300, 500, 1000]
        .into_iter()
        .filter(|&i| i <= results.iterations)
        .collect();
    if marks.last() != Some(&results.iterations) {
        marks.push(results.iterations);
    }
    for i in &marks {
        outp!(out, "  {:>12}", format!("trial {i}"));
    }
    outln!(out, "  {:>8}", "switch");
    for r in &results.runs {
        outp!(out, "{:>10}", r.learner);
        for &i in &marks {
            outp!(out, "  {:>12.5e}", r.mean[i - 1]);
        }
        let mut s: Vec<usize> = r.switch_iteration.iter().flatten().copied().collect();
        s.sort_unstable();
        let median = s.get(s.len() / 2).map_or("-".to_owned(), |v| v.to_string());
        outln!(out, "  {median:>8}");
    }
    Ok(())
}

/// Reads a shard's `partial.json` (or the one in a shard's directory).
fn read_part(path: &Path) -> Result<Partial, String> {
    let file = if path.is_dir() {
        path.join("partial.json")
    } else {
        path.to_path_buf()
    };
    let name = file.display();
    let text = read_input(&file, MAX_PART_BYTES).map_err(|e| e.to_string())?;
    serde_json::from_str(&text).map_err(|e| format!("{name}: not a partial result: {e}"))
}

/// The largest `partial.json` merge reads.
const MAX_PART_BYTES: u64 = 4 << 30;

fn merge_task(registry: &Registry, m: &MergeArgs) -> Result<(), String> {
    let parts: Vec<Partial> = m
        .parts
        .iter()
        .map(|p| read_part(p))
        .collect::<Result<_, _>>()?;
    let names: Vec<String> = m.parts.iter().map(|p| p.display().to_string()).collect();
    let results = merge(&parts, &names).map_err(|e| e.to_string())?;
    let description = &parts[0].description;
    let entry = registry.get(&description.task).map_err(|e| e.to_string())?;
    let config = resolve_config(entry, Some(description.task_config.clone()), &[])
        .map_err(|e| e.to_string())?;
    let experiment = entry.build(config).map_err(|e| e.to_string())?;
    let mut staged = Staged::new(&m.out)?;
    let written = write_outputs(&experiment, description, &results, &mut staged)?;
    // Everything that can fail runs before the outputs are moved into place.
    let mut out = String::new();
    summary(&mut out, &experiment, description, &results)?;
    staged.commit()?;
    outln!(
        out,
        "merged {} parts of run {}; wrote {} in {}",
        parts.len(),
        parts[0].hash,
        written.join(", "),
        m.out.display()
    );
    report(&out)
}

fn within_task(w: &WithinArgs) -> Result<(), String> {
    if !(w.reference.is_finite() && w.reference > 0.0) {
        return Err(format!(
            "--reference must be a finite cost > 0, got {}",
            w.reference
        ));
    }
    if let Some(p) = w.percent.iter().find(|p| !(p.is_finite() && **p >= 0.0)) {
        return Err(format!("--percent must be finite and >= 0, got {p}"));
    }
    let file = if w.results.is_dir() {
        w.results.join("results.json")
    } else {
        w.results.clone()
    };
    let text = read_input(&file, MAX_PART_BYTES).map_err(|e| e.to_string())?;
    let results: direx_tasks::experiment::Results = serde_json::from_str(&text)
        .map_err(|e| format!("{}: not a run's results: {e}", file.display()))?;
    let mut out = String::new();
    let head: Vec<String> = w.percent.iter().map(|p| format!("{p} %")).collect();
    outln!(
        out,
        "| learner | {} | trial {} (× reference) |",
        head.join(" | "),
        results.iterations
    );
    outln!(out, "|---|{}---|", "---|".repeat(w.percent.len()));
    for r in &results.runs {
        let cells: Vec<String> = w
            .percent
            .iter()
            .map(|p| match r.trials_to_within(w.reference, p / 100.0) {
                Some(t) => t.to_string(),
                None => "–".into(),
            })
            .collect();
        let last = r.mean.last().copied().unwrap_or(f64::NAN);
        outln!(
            out,
            "| {} | {} | {:.4} ({:.3}×) |",
            r.learner,
            cells.join(" | "),
            last,
            last / w.reference
        );
    }
    report(&out)
}

fn eval_task(registry: &Registry, a: &EvalArgs) -> Result<(), String> {
    let experiment = experiment(registry, &a.config, &[("k_u", a.config.ku)])?;
    let stdin = std::io::stdin();
    let mut input = stdin.lock();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut bytes = Vec::new();
    let mut number = 0;
    loop {
        bytes.clear();
        let read = read_line_capped(&mut input, &mut bytes).map_err(|e| format!("stdin: {e}"))?;
        let Some(read) = read else {
            break;
        };
        number += 1;
        if !read {
            let error = format!("line longer than {MAX_LINE_BYTES} bytes");
            if write_line(
                &mut out,
                &serde_json::json!({ "line": number, "error": error }),
            )? {
                return Ok(());
            }
            continue;
        }
        let text = match std::str::from_utf8(&bytes) {
            Ok(t) => t,
            Err(_) => {
                let reply = serde_json::json!({ "line": number, "error": "not UTF-8 text" });
                if write_line(&mut out, &reply)? {
                    return Ok(());
                }
                continue;
            }
        };
        let text = if number == 1 {
            text.trim_start_matches('\u{feff}')
        } else {
            text
        };
        if text.trim().is_empty() {
            continue;
        }
        let reply = score_line(&experiment, text.trim())
            .unwrap_or_else(|e| serde_json::json!({ "line": number, "error": e.to_string() }));
        if write_line(&mut out, &reply)? {
            return Ok(());
        }
    }
    Ok(())
}

/// The longest `eval` input line (64 MiB); longer lines are reported, not read.
const MAX_LINE_BYTES: usize = 64 << 20;

/// Reads one line into `bytes`: `None` at the end of the input, `Some(false)` when the line
/// was longer than [`MAX_LINE_BYTES`] (the rest of it is skipped, not stored).
fn read_line_capped(
    input: &mut impl BufRead,
    bytes: &mut Vec<u8>,
) -> std::io::Result<Option<bool>> {
    let read =
        std::io::Read::take(&mut *input, MAX_LINE_BYTES as u64 + 1).read_until(b'\n', bytes)?;
    if read == 0 {
        return Ok(None);
    }
    if bytes.len() <= MAX_LINE_BYTES || bytes.ends_with(b"\n") {
        return Ok(Some(true));
    }
    // Skip to the end of the overlong line.
    loop {
        let chunk = input.fill_buf()?;
        if chunk.is_empty() {
            break;
        }
        if let Some(i) = chunk.iter().position(|&b| b == b'\n') {
            input.consume(i + 1);
            break;
        }
        let n = chunk.len();
        input.consume(n);
    }
    bytes.clear();
    Ok(Some(false))
}

/// Reads a text input of at most [`MAX_FILE_BYTES`] bytes ([`read_input`]: `-` is
/// standard input), naming it in errors.
fn read_text(path: &Path) -> Result<String, String> {
    read_input(path, MAX_FILE_BYTES).map_err(|e| e.to_string())
}

/// Writes one JSON line; `Ok(true)` when stdout was closed (the caller stops quietly).
fn write_line(out: &mut impl Write, value: &serde_json::Value) -> Result<bool, String> {
    match writeln!(out, "{value}").and_then(|()| out.flush()) {
        Ok(()) => Ok(false),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(true),
        Err(e) => Err(format!("stdout: {e}")),
    }
}

fn optimum_task(registry: &Registry, a: &OptimumArgs) -> Result<(), String> {
    let experiment = experiment(
        registry,
        &a.config,
        &[("k_u", a.config.ku), ("optimum_finish", a.finish)],
    )?;
    let o = experiment
        .optimum()
        .ok_or_else(|| format!("task `{}` has no reference optimum", experiment.name()))?
        .map_err(|e| e.to_string())?;
    let mut reply = serde_json::Map::new();
    reply.insert("total".into(), serde_json::json!(o.total));
    for p in o.parts.iter().chain(&o.extra) {
        reply.insert(p.name.clone(), serde_json::json!(p.value));
    }
    reply.insert("iterations".into(), serde_json::json!(o.iterations));
    reply.insert("theta".into(), serde_json::json!(o.theta.as_slice()));
    report(&format!("{}\n", serde_json::Value::Object(reply)))
}

/// A clap usage error as one line: its first line, with the indented names that follow it
/// (e.g. the missing required arguments) joined on.
/// An error message as the one line the command line prints: control characters escaped
/// (a newline in an echoed reason cannot cut the line), and every run of more than
/// [`MAX_ECHO_CHARS`](direx_policies::limits::MAX_ECHO_CHARS) characters without a space
/// (an echoed value, token or file name) cut with "…".
fn one_line(message: &str) -> String {
    let cap = direx_policies::limits::MAX_ECHO_CHARS;
    let mut out = String::with_capacity(message.len().min(1024));
    let mut run = 0;
    for c in message.chars() {
        if c == ' ' {
            run = 0;
            out.push(c);
            continue;
        }
        run += 1;
        if run == cap + 1 {
            out.push('…');
        }
        if run > cap {
            continue;
        }
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

fn usage_line(text: &str) -> String {
    let mut lines = text.lines();
    let mut line = lines
        .next()
        .unwrap_or("invalid arguments")
        .trim_start_matches("error: ")
        .trim_end_matches(':')
        .to_owned();
    let names: Vec<&str> = lines
        .take_while(|l| l.starts_with("  "))
        .map(str::trim)
        .collect();
    if !names.is_empty() {
        line = format!("{line}: {}", names.join(", "));
    }
    line
}

/// On SIGINT, SIGTERM or SIGHUP: remove the staging files of outputs not yet committed,
/// then exit 130 (the old outputs stay as they were; a session store rolls back its open
/// transaction). SIGXFSZ is ignored, so a write beyond `ulimit -f` is an error message, not
/// a silent death.
fn install_signal_handlers() {
    let _ = ctrlc::set_handler(|| {
        direx::io::remove_staging_files();
        eprintln!("direx: interrupted; outputs left as they were");
        std::process::exit(130);
    });
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to SIG_IGN before any other thread runs.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // Help and version go to stdout with exit 0; usage errors get the one-line form.
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            eprintln!("direx: {}", one_line(&usage_line(&e.to_string())));
            return ExitCode::from(2);
        }
    };
    install_signal_handlers();
    let registry = Registry::builtin();
    let result = match &cli.command {
        Command::Dmp(DmpCommand::Fit(a)) => dmp_fit(a),
        Command::Dmp(DmpCommand::Rollout(a)) => dmp_rollout(a),
        Command::Tasks => list_tasks(&registry),
        Command::Describe(a) => describe_task(&registry, a),
        Command::Run(a) => run_task(&registry, a),
        Command::Eval(a) => eval_task(&registry, a),
        Command::Optimum(a) => optimum_task(&registry, a),
        Command::Sweep(s) => sweep_task(&registry, s),
        Command::Merge(m) => merge_task(&registry, m),
        Command::Within(w) => within_task(w),
        Command::Session(s) => session_cli::session(&registry, s),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("direx: {}", one_line(&message));
            ExitCode::from(2)
        }
    }
}
