//! `direx session …`: a robot loop over a session directory (see `direx::session`).

use super::{ConfigArgs, OverrideArgs, is_pose_json, read_text, report};
use clap::{Args, Subcommand};
use direx::io::{
    AnyDemo, NumberTable, Staged, parse_numbers_csv, read_any_demo_csv, write_plan_csv,
    write_pose_plan_csv,
};
use direx::session::{Session, SessionSpec};
use direx_core::validate::Num;
use direx_core::{Outcome, Proposal, Signal, signal};
use direx_policies::{DmpFile, FitOptions, PoseDmp, PoseDmpFile, fit, fit_pose};
use direx_tasks::experiment::{ExperimentError, LearnerKind, Registry, Results, RunRecord};
use nalgebra::DMatrix;
use std::path::{Path, PathBuf};

#[derive(Subcommand)]
pub(crate) enum SessionCommand {
    /// Create a session: `direx session new DIR --task viapoint|pendulum|cup|demo|external`.
    New(Box<NewArgs>),
    /// Print the pending proposal (a new one if none is pending): its id and the plan.
    Ask(AskArgs),
    /// Record a proposal's outcome: per-step costs, terminal cost, measured signals.
    Tell(TellArgs),
    /// Give up the pending proposal (the trial failed); the next ask proposes afresh.
    Abandon(AbandonArgs),
    /// Where the session stands: trials, iteration, best cost, switch, pending id.
    Status(StatusArgs),
    /// What the session learns: its learner and settings, and what `direx describe`
    /// prints for its task (θ₁, θ's layout, signals, every configuration key).
    Describe(DescribeArgs),
    /// The learning curve so far: `convergence.png` and `convergence.svg` in `--out`.
    Plot(PlotArgs),
    /// Drive the simulated task through the store for N more trials (a rehearsal of the
    /// robot loop; registered tasks only).
    Run(RunArgs),
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub(crate) struct NewArgs {
    /// The session directory (created; must not hold a session yet).
    dir: PathBuf,
    /// A registered task (`direx tasks`), or `external` for the user's robot.
    #[arg(long)]
    task: String,
    /// The learner (default: ilc-pi2 when the task has a directed explorer, else pi2).
    #[arg(long)]
    learner: Option<String>,
    /// A task setting, `key=value` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// A JSON file with task settings (applied before `--set`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Master seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The series index (a coordinate of every random stream; series 0 is the first series
    /// of `direx run`).
    #[arg(long, default_value_t = 0)]
    series: u64,
    #[command(flatten)]
    learner_flags: OverrideArgs,
    /// external: the DMP to learn from (JSON, as `direx dmp fit` writes it).
    #[arg(long, value_name = "FILE")]
    dmp: Option<PathBuf>,
    /// external: a demonstration CSV to fit the DMP to (with `--basis`).
    #[arg(long, value_name = "FILE", conflicts_with = "dmp")]
    demo: Option<PathBuf>,
    /// external: kernels per DOF of the fit to `--demo`.
    #[arg(long, default_value_t = 20)]
    basis: usize,
    /// external: learn a speed profile of M kernels instead of the shape.
    #[arg(long, value_name = "M")]
    speed: Option<usize>,
    /// external: Euler step of the plans, s (an alias of `--set dt=…`; default 0.001).
    #[arg(long)]
    dt: Option<f64>,
    /// external: a plan sample every this many Euler steps (an alias of `--set every=…`;
    /// default 10).
    #[arg(long)]
    every: Option<usize>,
}

#[derive(Args)]
pub(crate) struct AskArgs {
    /// The session directory.
    dir: PathBuf,
    /// `json` (one object: id, iteration, slot, attempt, exploration, theta, plan) or `csv`
    /// (a `# proposal ID, iteration I` line, then `t,y1..,yd1..,ydd1..` per sample).
    #[arg(long, default_value = "json")]
    format: String,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub(crate) struct TellArgs {
    /// The session directory.
    dir: PathBuf,
    /// The proposal's id, as `ask` printed it.
    #[arg(long)]
    id: u64,
    /// The per-step costs, one per plan sample (the t = 0 sample included): one number per
    /// line (an optional header line) or one row; `-` reads standard input.
    #[arg(
        long,
        value_name = "FILE",
        required_unless_present = "json",
        conflicts_with = "json"
    )]
    costs: Option<PathBuf>,
    /// Read the whole outcome as one JSON document from standard input instead:
    /// `{"costs": [...], "terminal": 0.0, "signals": {"ilc.error": [[e1, e2], ...]}}`, each
    /// signal one row per plan sample (`terminal` and `signals` optional).
    #[arg(long, conflicts_with_all = ["signals", "terminal"])]
    json: bool,
    /// The terminal cost r(N+1).
    #[arg(long, default_value_t = 0.0)]
    terminal: f64,
    /// A measured signal, `NAME=file.csv` (repeatable; `NAME=-` reads standard input): one
    /// row per plan sample, the columns `status` lists; a first column headed `t` or `x`
    /// gives the stamps instead.
    #[arg(long = "signal", value_name = "NAME=FILE")]
    signals: Vec<String>,
}

#[derive(Args)]
pub(crate) struct AbandonArgs {
    /// The session directory.
    dir: PathBuf,
    /// The pending proposal's id.
    #[arg(long)]
    id: u64,
    /// Why (recorded with the session).
    #[arg(long, default_value = "abandoned")]
    reason: String,
}

#[derive(Args)]
pub(crate) struct DescribeArgs {
    /// The session directory.
    dir: PathBuf,
}

#[derive(Args)]
pub(crate) struct StatusArgs {
    /// The session directory.
    dir: PathBuf,
    /// `text` or `json`.
    #[arg(long, default_value = "text")]
    format: String,
}

#[derive(Args)]
pub(crate) struct PlotArgs {
    /// The session directory.
    dir: PathBuf,
    /// Where the figures go (default: the session directory).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args)]
pub(crate) struct RunArgs {
    /// The session directory.
    dir: PathBuf,
    /// Trials to run.
    #[arg(long)]
    trials: usize,
}

pub(crate) fn session(registry: &Registry, command: &SessionCommand) -> Result<(), String> {
    match command {
        SessionCommand::New(a) => new(registry, a),
        SessionCommand::Ask(a) => ask(registry, a),
        SessionCommand::Tell(a) => tell(registry, a),
        SessionCommand::Abandon(a) => {
            let mut s = open(registry, &a.dir)?;
            s.abandon(a.id, &a.reason).map_err(|e| e.to_string())?;
            report(&format!("abandoned {}\n", a.id))
        }
        SessionCommand::Status(a) => status(registry, a),
        SessionCommand::Describe(a) => {
            let s = open(registry, &a.dir)?;
            let spec = s.spec();
            let entry = registry.get(&spec.task).map_err(|e| e.to_string())?;
            let description = direx_tasks::experiment::describe(entry, spec.config.clone());
            let document = serde_json::json!({
                "learner": spec.learner,
                "settings": spec.settings,
                "seed": spec.seed,
                "series": spec.series,
                "task": description,
            });
            let text = serde_json::to_string_pretty(&document).map_err(|e| e.to_string())?;
            report(&format!("{text}\n"))
        }
        SessionCommand::Plot(a) => plot(registry, a),
        SessionCommand::Run(a) => {
            let mut s = open(registry, &a.dir)?;
            s.run(a.trials, |_| {}).map_err(|e| e.to_string())?;
            status(
                registry,
                &StatusArgs {
                    dir: a.dir.clone(),
                    format: "text".into(),
                },
            )
        }
    }
}

fn open(registry: &Registry, dir: &Path) -> Result<Session, String> {
    Session::open_with(dir, registry).map_err(|e| e.to_string())
}

fn new(registry: &Registry, a: &NewArgs) -> Result<(), String> {
    let overrides = a.learner_flags.overrides();
    let mut sets: Vec<String> = Vec::new();
    // The policy flags are aliases of task settings, applied before `--set`: `dmp` (from
    // --dmp or --demo), `speed`, `dt` and `every`. A task without such a key refuses them
    // by name, as it refuses an unknown --set.
    let (dmp, pose): (Option<DmpFile>, Option<PoseDmpFile>) = match (&a.dmp, &a.demo) {
        (Some(path), _) => {
            let text = read_text(path)?;
            let named = |e: direx_policies::PolicyError| format!("{}: {e}", path.display());
            if is_pose_json(&text) {
                (None, Some(PoseDmp::from_json(&text).map_err(named)?.into()))
            } else {
                (
                    Some(direx_policies::Dmp::from_json(&text).map_err(named)?.into()),
                    None,
                )
            }
        }
        (None, Some(path)) => {
            let demo = read_any_demo_csv(path).map_err(|e| e.to_string())?;
            let options = FitOptions::with_kernels(a.basis)
                .map_err(|e| format!("--basis {}: {e}", a.basis))?;
            let named = |e: direx_policies::PolicyError| format!("{}: {e}", path.display());
            match demo {
                AnyDemo::Joint(d) => (Some(fit(&d, &options).map_err(named)?.into()), None),
                AnyDemo::Pose(d) => (None, Some(fit_pose(&d, &options).map_err(named)?.into())),
            }
        }
        (None, None) => (None, None),
    };
    if let Some(dmp) = dmp {
        let json = serde_json::to_string(&dmp).map_err(|e| e.to_string())?;
        sets.push(format!("dmp={json}"));
    }
    if let Some(pose) = pose {
        let json = serde_json::to_string(&pose).map_err(|e| e.to_string())?;
        sets.push(format!("pose={json}"));
    }
    if let Some(m) = a.speed {
        sets.push(format!("speed={m}"));
    }
    if let Some(dt) = a.dt {
        sets.push(format!("dt={dt}"));
    }
    if let Some(every) = a.every {
        sets.push(format!("every={every}"));
    }
    sets.extend(a.set.iter().cloned());
    let args = ConfigArgs {
        task: a.task.clone(),
        set: sets,
        config: a.config.clone(),
        ku: None,
    };
    let experiment = super::experiment(registry, &args, &[])?;
    let config = experiment.config_json();
    // The learner and its preset come from the experiment itself.
    let learner: LearnerKind = match &a.learner {
        Some(name) => name.parse().map_err(|e: ExperimentError| e.to_string())?,
        None if experiment
            .directed(&experiment.preset(LearnerKind::IlcPi2))
            .is_some() =>
        {
            LearnerKind::IlcPi2
        }
        None => LearnerKind::Pi2,
    };
    let spec = SessionSpec {
        task: a.task.clone(),
        config,
        external: None,
        learner,
        settings: experiment.preset(learner).with(&overrides),
        seed: a.seed,
        series: a.series,
    };
    let mut s = Session::create_from(&a.dir, spec, experiment).map_err(|e| e.to_string())?;
    let st = s.status().map_err(|e| e.to_string())?;
    let mut text = format!(
        "session {}: task {}, learner {}, seed {}\n",
        a.dir.display(),
        st.task,
        st.learner,
        a.seed
    );
    for n in &st.signals {
        text.push_str(&format!(
            "tell takes --signal {}=FILE: {} column(s), {}\n",
            n.name, n.columns, n.meaning
        ));
    }
    report(&text)
}

/// The rows of `m`, as JSON arrays.
fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|k| m.row(k).iter().copied().collect())
        .collect()
}

fn proposal_json(p: &Proposal, reference: Option<&direx_core::Plan>) -> serde_json::Value {
    serde_json::json!({
        "id": p.id.index,
        "iteration": p.iteration,
        "slot": p.slot,
        "attempt": p.attempt,
        "exploration": p.exploration.name(),
        "theta": p.theta.as_slice(),
        "plan": {
            "time": p.plan.time,
            "phase": p.plan.phase,
            "position": rows(&p.plan.position),
            "velocity": rows(&p.plan.velocity),
            "acceleration": rows(&p.plan.acceleration),
        },
        "reference": reference.map(|r| serde_json::json!({
            "time": r.time,
            "position": rows(&r.position),
        })),
    })
}

fn ask(registry: &Registry, a: &AskArgs) -> Result<(), String> {
    if a.format != "json" && a.format != "csv" {
        return Err(format!("--format must be json or csv, got `{}`", a.format));
    }
    let mut s = open(registry, &a.dir)?;
    let p = s.ask().map_err(|e| e.to_string())?;
    if a.format == "json" {
        let reference = s.reference();
        return report(&format!("{}\n", proposal_json(&p, reference.as_ref())));
    }
    let mut out = format!("# proposal {}, iteration {}\n", p.id.index, p.iteration).into_bytes();
    let pose = s.spec().config.get("pose").is_some_and(|v| !v.is_null());
    if pose {
        write_pose_plan_csv(&p.plan, &mut out).map_err(|e| e.to_string())?;
    } else {
        write_plan_csv(&p.plan, &mut out).map_err(|e| e.to_string())?;
    }
    report(&String::from_utf8_lossy(&out))
}

/// The numbers of a CSV file ([`parse_numbers_csv`]); `-` reads standard input.
fn read_numbers(path: &Path) -> Result<NumberTable, String> {
    let text = read_text(path)?;
    let name = if path == Path::new("-") {
        "stdin".to_owned()
    } else {
        path.display().to_string()
    };
    parse_numbers_csv(&text, &name).map_err(|e| e.to_string())
}

/// One signal as a tell gives it: its name, where it came from (for messages), its stamps
/// when a first column `t` or `x` gave them, and its rows.
type GivenSignal = (String, String, Option<Vec<f64>>, Vec<Vec<f64>>);

/// What a tell gives: costs, terminal cost and signals.
struct Given {
    costs: Vec<f64>,
    terminal: f64,
    signals: Vec<GivenSignal>,
}

/// The outcome document of `tell --json`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct OutcomeDocument {
    costs: Vec<f64>,
    #[serde(default)]
    terminal: f64,
    #[serde(default)]
    signals: std::collections::BTreeMap<String, Vec<Vec<f64>>>,
}

/// The outcome as `--costs`, `--terminal` and `--signal` give it.
fn given_from_files(a: &TellArgs, costs: &Path) -> Result<Given, String> {
    if !a.terminal.is_finite() {
        return Err(format!(
            "--terminal must be finite, got {}",
            Num(a.terminal)
        ));
    }
    let from_stdin = std::iter::once(costs)
        .chain(
            a.signals
                .iter()
                .filter_map(|g| g.split_once('=').map(|(_, f)| Path::new(f))),
        )
        .filter(|p| *p == Path::new("-"))
        .count();
    if from_stdin > 1 {
        return Err(
            "only one of --costs and the --signal files can be `-` (standard input)".into(),
        );
    }
    let rows = read_numbers(costs)?.rows;
    let costs_read: Vec<f64> = if rows.len() == 1 {
        rows[0].clone()
    } else if rows.iter().all(|r| r.len() == 1) {
        rows.iter().map(|r| r[0]).collect()
    } else {
        return Err(format!(
            "{}: costs must be one column (one per line) or one row",
            costs.display()
        ));
    };
    let mut signals = Vec::new();
    for given in &a.signals {
        let Some((name, file)) = given.split_once('=') else {
            return Err(format!("--signal expects NAME=FILE, got `{given}`"));
        };
        let NumberTable { header, rows } = read_numbers(Path::new(file))?;
        let stamped = header
            .as_ref()
            .and_then(|h| h.first())
            .is_some_and(|h| h == "t" || h == "x");
        if stamped {
            let (stamps, values): (Vec<f64>, Vec<Vec<f64>>) =
                rows.iter().map(|r| (r[0], r[1..].to_vec())).unzip();
            signals.push((name.to_owned(), file.to_owned(), Some(stamps), values));
        } else {
            signals.push((name.to_owned(), file.to_owned(), None, rows));
        }
    }
    Ok(Given {
        costs: costs_read,
        terminal: a.terminal,
        signals,
    })
}

/// The outcome as `tell --json` reads it from standard input.
fn given_from_json() -> Result<Given, String> {
    let text = read_text(Path::new("-"))?;
    let doc: OutcomeDocument =
        serde_json::from_str(&text).map_err(|e| format!("stdin: not an outcome document: {e}"))?;
    if !doc.terminal.is_finite() {
        return Err(format!(
            "stdin: terminal must be finite, got {}",
            Num(doc.terminal)
        ));
    }
    Ok(Given {
        costs: doc.costs,
        terminal: doc.terminal,
        signals: doc
            .signals
            .into_iter()
            .map(|(name, rows)| (name.clone(), format!("stdin: signal `{name}`"), None, rows))
            .collect(),
    })
}

fn tell(registry: &Registry, a: &TellArgs) -> Result<(), String> {
    let given = match &a.costs {
        Some(costs) => given_from_files(a, costs)?,
        None => given_from_json()?,
    };
    let mut s = open(registry, &a.dir)?;
    // Already told, abandoned, unknown or not the pending one: say so before reading more.
    let plan = s.pending_for(a.id).map_err(|e| e.to_string())?.plan;
    let mut outcome = Outcome::new(given.costs, given.terminal);
    for (name, file, stamps, values) in given.signals {
        let stamps = match stamps {
            Some(stamps) => stamps,
            None => {
                if values.len() != plan.len() {
                    return Err(format!(
                        "{file}: {} rows for a plan of {} samples (give one per sample, or stamps in a first column t or x)",
                        values.len(),
                        plan.len()
                    ));
                }
                if name == signal::ILC_DEVIATION {
                    plan.phase.clone()
                } else {
                    plan.time.clone()
                }
            }
        };
        let cols = values.first().map_or(0, Vec::len);
        if cols == 0 {
            return Err(format!("{file}: no value columns"));
        }
        if let Some(k) = values.iter().position(|r| r.len() != cols) {
            return Err(format!(
                "{file}: row {} has {} values, the first has {cols}",
                k + 1,
                values[k].len()
            ));
        }
        let m = DMatrix::from_fn(values.len(), cols, |i, j| values[i][j]);
        outcome.signals.insert(name, Signal::new(stamps, m));
    }
    let told = s.tell(a.id, outcome).map_err(|e| e.to_string())?;
    let reply = serde_json::json!({
        "id": told.id,
        "total": told.total,
        "iteration_done": told.iteration_done,
        "policy_cost": told.policy_cost,
    });
    report(&format!("{reply}\n"))
}

/// A cost as `status` prints every one: seven significant digits, plain from 1e-3 to 1e7,
/// in exponent form beyond.
fn significant(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || !a.is_finite() {
        return format!("{v}");
    }
    if (1e-3..1e7).contains(&a) {
        let decimals = (6 - a.log10().floor() as i32).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.6e}")
    }
}

fn status(registry: &Registry, a: &StatusArgs) -> Result<(), String> {
    if a.format != "json" && a.format != "text" {
        return Err(format!("--format must be text or json, got `{}`", a.format));
    }
    let mut s = open(registry, &a.dir)?;
    let st = s.status().map_err(|e| e.to_string())?;
    if a.format == "json" {
        let text = serde_json::to_string(&st).map_err(|e| e.to_string())?;
        return report(&format!("{text}\n"));
    }
    let opt = |v: Option<f64>| v.map_or("-".to_owned(), significant);
    report(&format!(
        "{} ({}): {} trials told, iteration {}, best cost {}, policy cost {}, switch {}, pending {}, abandoned {}\n",
        st.task,
        st.learner,
        st.trials,
        st.iteration,
        opt(st.best_cost),
        opt(st.policy_cost),
        st.switch_iteration.map_or("-".into(), |i| i.to_string()),
        st.pending.map_or("-".into(), |i| i.to_string()),
        st.abandoned
    ))
}

fn plot(registry: &Registry, a: &PlotArgs) -> Result<(), String> {
    let mut s = open(registry, &a.dir)?;
    let st = s.status().map_err(|e| e.to_string())?;
    let records = s.records().map_err(|e| e.to_string())?;
    if records.is_empty() {
        return Err(format!("{}: no trials told yet", a.dir.display()));
    }
    let costs: Vec<f64> = records.iter().map(|r| r.total).collect();
    // The policy's noiseless cost where the task is simulated, else the trials' own costs.
    let (policy, simulated): (Vec<f64>, bool) = match records
        .iter()
        .map(|r| r.policy_cost)
        .collect::<Option<Vec<f64>>>()
    {
        Some(p) => (p, true),
        None => (costs.clone(), false),
    };
    let spec = s.spec().clone();
    let record = RunRecord {
        learner: spec.learner.name().into(),
        settings: spec.settings,
        costs: vec![costs],
        policy_costs: vec![policy.clone()],
        policy_parts: Default::default(),
        std: vec![0.0; policy.len()],
        mean: policy,
        switch_iteration: vec![st.switch_iteration],
        final_theta: vec![s.learner().theta().as_slice().to_vec()],
        directed_theta: vec![None],
    };
    let results = Results {
        schema: direx_tasks::experiment::RESULTS_SCHEMA,
        task: spec.task.clone(),
        task_config: spec.config.clone(),
        seed: spec.seed,
        series: 1,
        iterations: records.len(),
        runs: vec![record],
        threads: 1,
        wall_s: 0.0,
    };
    let out = a.out.clone().unwrap_or_else(|| a.dir.clone());
    let mut staged = Staged::new(&out)?;
    let title = format!("session {}: {} trials", spec.task, records.len());
    let y_desc = if simulated {
        "policy cost (noiseless, after each trial)"
    } else {
        "trial cost"
    };
    crate::plot::write_figures(&mut staged, &results, None, &title, y_desc)?;
    let written = staged.commit()?;
    let list: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    report(&format!("wrote {}\n", list.join(", ")))
}
