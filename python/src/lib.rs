//! Python bindings of direx (`import direx`): tasks and their `eval`, Monte Carlo runs,
//! DMPs, learners with ask/tell, robot sessions, and tasks written in Python.
//!
//! This is the compiled module `direx._direx`; `direx/__init__.py` wraps it, checks every
//! array's shape and dtype, and turns settings into the JSON the library reads. Every
//! Rust error becomes a `direx.DirexError` carrying the CLI's one-line message; work that
//! does not touch Python objects (eval, runs, simulated steps) runs with the GIL released.

use direx::session::{Session, SessionSpec};
use direx_core::{Learner, Outcome, Params, Plan, Signal, StreamRng, Task};
use direx_policies::file::DmpFile;
use direx_policies::{
    Demo, Dmp, DmpPolicy, FitOptions, PhaseModel, PoseDemo, PoseDmp, Quat, Sampling, fit, fit_pose,
};
use direx_tasks::experiment::{
    Experiment, Instance, LearnerKind, LearnerSettings, Overrides, Registry, RunSpec, Setup,
    assemble, describe, evaluate, resolve_config, run,
};
use nalgebra::DMatrix;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::{Arc, Mutex};

pyo3::create_exception!(
    _direx,
    DirexError,
    PyException,
    "An error reported by direx (the same one-line message as the command line's)."
);

/// A Rust error as a `DirexError`.
fn err(e: impl std::fmt::Display) -> PyErr {
    DirexError::new_err(e.to_string())
}

/// The rows of a matrix as a (rows, columns) float64 array.
fn matrix<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

/// A (rows, columns) array as a matrix.
fn from_array(a: &PyReadonlyArray2<'_, f64>) -> DMatrix<f64> {
    let view = a.as_array();
    DMatrix::from_fn(view.nrows(), view.ncols(), |i, j| view[(i, j)])
}

/// A plan as a dict of arrays: t, phase, y, yd, ydd.
fn plan_dict<'py>(py: Python<'py>, plan: &Plan) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("t", PyArray1::from_slice(py, &plan.time))?;
    d.set_item("phase", PyArray1::from_slice(py, &plan.phase))?;
    d.set_item("y", matrix(py, &plan.position))?;
    d.set_item("yd", matrix(py, &plan.velocity))?;
    d.set_item("ydd", matrix(py, &plan.acceleration))?;
    Ok(d)
}

/// A proposal as a dict: id, iteration, slot, attempt, exploration, theta, plan.
fn proposal_dict<'py>(py: Python<'py>, p: &direx_core::Proposal) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("id", p.id.index)?;
    d.set_item("iteration", p.iteration)?;
    d.set_item("slot", p.slot)?;
    d.set_item("attempt", p.attempt)?;
    d.set_item("exploration", p.exploration.name())?;
    d.set_item("theta", PyArray1::from_slice(py, p.theta.as_slice()))?;
    d.set_item("plan", plan_dict(py, &p.plan)?)?;
    Ok(d)
}

/// An outcome from costs (phase-stamped when there is one per plan sample), a terminal cost
/// and signals (name → (samples, columns) array, stamped with the plan's times;
/// `ilc.deviation` with its phase).
fn outcome(
    costs: Vec<f64>,
    terminal: f64,
    signals: Vec<(String, DMatrix<f64>)>,
    plan: &Plan,
) -> Outcome {
    let mut o = Outcome::new(costs, terminal);
    // One cost per plan sample: stamp each with its phase, as a robot session does.
    if o.costs.len() == plan.len() {
        o.phase = plan.phase.clone();
    }
    for (name, values) in signals {
        let stamps = if name == direx_core::signal::ILC_DEVIATION {
            plan.phase.clone()
        } else {
            plan.time.clone()
        };
        o.signals.insert(name, Signal::new(stamps, values));
    }
    o
}

/// Totals (m,) and parts (parts, m) of a scored batch.
type Scored<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);

/// The registered tasks.
#[pyfunction]
fn tasks() -> Vec<&'static str> {
    Registry::builtin().names()
}

/// A registered task in a configuration resolved from its defaults, `config` (a JSON
/// object) and `settings` (a JSON object of key → value, applied as `--set`).
#[pyclass(module = "direx._direx", frozen)]
struct TaskHandle {
    instance: Instance,
    description: String,
}

fn build_task(name: &str, config: &str, settings: &str) -> PyResult<(Instance, String)> {
    let registry = Registry::builtin();
    let entry = registry.get(name).map_err(err)?;
    let file: serde_json::Value = serde_json::from_str(config).map_err(err)?;
    let sets: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(settings).map_err(err)?;
    let sets: Vec<String> = sets.into_iter().map(|(k, v)| format!("{k}={v}")).collect();
    let file = if file.as_object().is_some_and(|o| o.is_empty()) {
        None
    } else {
        Some(file)
    };
    let resolved = resolve_config(entry, file, &sets).map_err(err)?;
    let description = serde_json::to_string(&describe(entry, resolved.clone())).map_err(err)?;
    let instance = entry.build(resolved).map_err(err)?;
    Ok((instance, description))
}

#[pymethods]
impl TaskHandle {
    #[new]
    fn new(name: &str, config: &str, settings: &str) -> PyResult<Self> {
        let (instance, description) = build_task(name, config, settings)?;
        Ok(Self {
            instance,
            description,
        })
    }

    /// The registry name.
    #[getter]
    fn name(&self) -> &'static str {
        self.instance.name()
    }

    /// What `direx describe` prints, as JSON text.
    fn describe_json(&self) -> &str {
        &self.description
    }

    /// θ₁.
    #[getter]
    fn theta_1<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.instance.setup().theta_1.as_slice())
    }

    /// The cost parts `eval` reports, in order.
    #[getter]
    fn cost_parts(&self) -> Vec<&'static str> {
        self.instance.cost_parts().to_vec()
    }

    /// Scores the rows of `thetas` (m, n) as `direx eval` does, in parallel on `threads`
    /// threads with the GIL released: (totals (m,), parts (len(cost_parts), m)).
    fn eval_batch<'py>(
        &self,
        py: Python<'py>,
        thetas: PyReadonlyArray2<'py, f64>,
        threads: usize,
    ) -> PyResult<Scored<'py>> {
        let rows = from_array(&thetas);
        let parts = self.instance.cost_parts();
        let instance = &self.instance;
        let scored: Result<Vec<(f64, Vec<f64>)>, String> = py.detach(|| {
            let score = |i: usize| -> Result<(f64, Vec<f64>), String> {
                let theta = Params::from_iterator(rows.ncols(), rows.row(i).iter().copied());
                let o = evaluate(instance, &theta).map_err(|e| format!("row {i}: {e}"))?;
                let named = parts
                    .iter()
                    .map(|p| o.part(p).unwrap_or(f64::NAN))
                    .collect();
                Ok((o.total(), named))
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads.max(1))
                .build()
                .map_err(|e| e.to_string())?;
            pool.install(|| {
                use rayon::prelude::*;
                (0..rows.nrows()).into_par_iter().map(score).collect()
            })
        });
        let scored = scored.map_err(err)?;
        let totals: Vec<f64> = scored.iter().map(|(t, _)| *t).collect();
        let named = Array2::from_shape_fn((parts.len(), scored.len()), |(p, i)| scored[i].1[p]);
        Ok((PyArray1::from_vec(py, totals), named.into_pyarray(py)))
    }

    /// The plan θ renders (the trajectory a robot would execute).
    fn plan<'py>(
        &self,
        py: Python<'py>,
        theta: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let theta = Params::from_column_slice(theta.as_slice()?);
        let plan = self.instance.policy().plan(&theta).map_err(err)?;
        plan_dict(py, &plan)
    }
}

/// What a run is asked for: the learners (empty: the task's), series and trials (None: the
/// task's), seed, threads (None: every core) and the learner overrides.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RunOptions {
    learners: Vec<String>,
    series: Option<usize>,
    iterations: Option<usize>,
    seed: u64,
    threads: Option<usize>,
    overrides: Overrides,
}

/// A Monte Carlo run as `direx run` does it, options as JSON ([`RunOptions`]); returns
/// results.json's text.
#[pyfunction]
#[pyo3(signature = (task, options, callback=None))]
fn run_json(
    py: Python<'_>,
    task: &TaskHandle,
    options: &str,
    callback: Option<Py<PyAny>>,
) -> PyResult<String> {
    run_instance(py, &task.instance, options, None, callback)
}

/// Calls a Python function with a dict per trial (job, series, trial, iteration,
/// exploration, total, policy_cost); an exception it raises stops the run.
struct PyObserver {
    callback: Py<PyAny>,
}

impl direx_core::Observer for PyObserver {
    fn trial(&self, event: &direx_core::TrialEvent<'_>) -> direx_core::Result<()> {
        Python::attach(|py| -> PyResult<()> {
            let d = PyDict::new(py);
            d.set_item("job", event.job)?;
            d.set_item("series", event.series)?;
            d.set_item("trial", event.trial)?;
            d.set_item("iteration", event.iteration)?;
            d.set_item("exploration", event.exploration.name())?;
            d.set_item("total", event.total)?;
            d.set_item("policy_cost", event.policy.total())?;
            self.callback.bind(py).call1((d,))?;
            Ok(())
        })
        .map_err(|e| {
            direx_core::Error::component(
                direx_core::Component::Observer,
                std::io::Error::other(format!("the callback raised {e}")),
            )
        })
    }
}

/// [`run_json`] on `instance`, on `force_threads` threads when given, reporting every trial
/// to `callback` when given.
fn run_instance(
    py: Python<'_>,
    instance: &Instance,
    options: &str,
    force_threads: Option<usize>,
    callback: Option<Py<PyAny>>,
) -> PyResult<String> {
    let options: RunOptions = serde_json::from_str(options).map_err(err)?;
    let mut spec = RunSpec::defaults_for(instance);
    if !options.learners.is_empty() {
        spec.learners = options
            .learners
            .iter()
            .map(|l| l.parse::<LearnerKind>().map_err(err))
            .collect::<PyResult<_>>()?;
    }
    spec.series = options.series.unwrap_or(spec.series);
    spec.iterations = options.iterations.unwrap_or(spec.iterations);
    spec.seed = options.seed;
    let jobs = spec.learners.len() * spec.series;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = force_threads.or(options.threads).unwrap_or(cores);
    spec.threads = threads.clamp(1, jobs.max(1));
    spec.overrides = options.overrides;
    let observer = callback.map(|callback| PyObserver { callback });
    let results = py.detach(|| match &observer {
        Some(o) => run(instance, &spec, o),
        None => run(instance, &spec, &()),
    });
    let results = results.map_err(err)?;
    serde_json::to_string(&results).map_err(err)
}

/// A DMP (the paper's eqs. 2–6; the CLI's JSON format).
#[pyclass(module = "direx._direx", frozen)]
struct DmpHandle {
    dmp: Dmp,
}

#[pymethods]
impl DmpHandle {
    /// Fits a DMP with `kernels` kernels per DOF to positions y (n, d) at times t (n,),
    /// with velocities and accelerations given or by finite differences (eq. 8).
    #[staticmethod]
    #[pyo3(signature = (t, y, yd=None, ydd=None, kernels=20))]
    fn fit(
        t: PyReadonlyArray1<'_, f64>,
        y: PyReadonlyArray2<'_, f64>,
        yd: Option<PyReadonlyArray2<'_, f64>>,
        ydd: Option<PyReadonlyArray2<'_, f64>>,
        kernels: usize,
    ) -> PyResult<Self> {
        let t = t.as_slice()?.to_vec();
        let y = from_array(&y);
        let demo = match (yd, ydd) {
            (Some(yd), Some(ydd)) => Demo::new(t, y, from_array(&yd), from_array(&ydd)),
            (None, None) => Demo::from_positions(t, y),
            _ => return Err(DirexError::new_err("give both yd and ydd, or neither")),
        }
        .map_err(err)?;
        let options = FitOptions::with_kernels(kernels).map_err(err)?;
        Ok(Self {
            dmp: fit(&demo, &options).map_err(err)?,
        })
    }

    /// A DMP from the CLI's JSON (`direx dmp fit`).
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        Ok(Self {
            dmp: Dmp::from_json(text).map_err(err)?,
        })
    }

    /// The CLI's JSON.
    fn to_json(&self) -> String {
        self.dmp.to_json()
    }

    /// Rolls out by explicit Euler at `dt`, a sample every `every` steps.
    #[pyo3(signature = (dt=0.001, every=1))]
    fn rollout<'py>(&self, py: Python<'py>, dt: f64, every: usize) -> PyResult<Bound<'py, PyDict>> {
        let sampling = Sampling {
            every,
            ..Sampling::every_step(dt)
        };
        let plan = py.detach(|| self.dmp.rollout(&sampling)).map_err(err)?;
        plan_dict(py, &plan)
    }

    /// The weights θ (DOF-major).
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.dmp.theta().as_slice())
    }

    /// DOFs.
    #[getter]
    fn dof(&self) -> usize {
        self.dmp.dof()
    }

    /// Kernels per DOF.
    #[getter]
    fn kernels(&self) -> usize {
        self.dmp.n_kernels()
    }

    /// τ, s.
    #[getter]
    fn tau(&self) -> f64 {
        self.dmp.tau()
    }

    /// The speed profile ν at phases `x` (1 without one).
    fn speed_at<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let xs = x.as_slice()?;
        let nu: Vec<f64> = match self.dmp.speed() {
            Some(s) => xs.iter().map(|&x| s.nu(x)).collect(),
            None => vec![1.0; xs.len()],
        };
        Ok(PyArray1::from_vec(py, nu))
    }
}

/// A pose DMP: position and unit-quaternion orientation on one phase (docs/pose.md; the
/// CLI's JSON format).
#[pyclass(module = "direx._direx", frozen)]
struct PoseDmpHandle {
    dmp: PoseDmp,
}

#[pymethods]
impl PoseDmpHandle {
    /// Fits a pose DMP with `kernels` kernels to positions (n, 3) and orientations (n, 4,
    /// `[w, x, y, z]`) at times t (n,); derivatives by finite differences, signs made
    /// continuous. `dt` (when given) fits the phase the rollout at that step will have.
    #[staticmethod]
    #[pyo3(signature = (t, position, orientation, kernels=20, dt=None))]
    fn fit(
        t: PyReadonlyArray1<'_, f64>,
        position: PyReadonlyArray2<'_, f64>,
        orientation: PyReadonlyArray2<'_, f64>,
        kernels: usize,
        dt: Option<f64>,
    ) -> PyResult<Self> {
        let t = t.as_slice()?.to_vec();
        let q = from_array(&orientation);
        if q.ncols() != 4 {
            return Err(DirexError::new_err(format!(
                "orientation must have 4 columns (w, x, y, z), got {}",
                q.ncols()
            )));
        }
        let quats: Vec<Quat> = (0..q.nrows())
            .map(|k| [q[(k, 0)], q[(k, 1)], q[(k, 2)], q[(k, 3)]])
            .collect();
        let demo = PoseDemo::from_poses(t, from_array(&position), &quats).map_err(err)?;
        let mut options = FitOptions::with_kernels(kernels).map_err(err)?;
        if let Some(dt) = dt {
            options.phase = PhaseModel::Euler { dt };
        }
        Ok(Self {
            dmp: fit_pose(&demo, &options).map_err(err)?,
        })
    }

    /// A pose DMP from the CLI's JSON (`direx dmp fit` of a pose demonstration).
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        Ok(Self {
            dmp: PoseDmp::from_json(text).map_err(err)?,
        })
    }

    /// The CLI's JSON.
    fn to_json(&self) -> String {
        self.dmp.to_json()
    }

    /// Rolls out by explicit Euler at `dt`, a sample every `every` steps: t, phase,
    /// position, orientation, velocity, omega, acceleration, omega_dot.
    #[pyo3(signature = (dt=0.001, every=1))]
    fn rollout<'py>(&self, py: Python<'py>, dt: f64, every: usize) -> PyResult<Bound<'py, PyDict>> {
        let sampling = Sampling {
            every,
            ..Sampling::every_step(dt)
        };
        let plan = py.detach(|| self.dmp.rollout(&sampling)).map_err(err)?;
        let (_, omega, omega_dot) = direx_policies::pose::angular(&plan).map_err(err)?;
        let d = PyDict::new(py);
        d.set_item("t", PyArray1::from_slice(py, &plan.time))?;
        d.set_item("phase", PyArray1::from_slice(py, &plan.phase))?;
        let cols = |m: &DMatrix<f64>, first: usize, n: usize| m.columns(first, n).into_owned();
        d.set_item("position", matrix(py, &cols(&plan.position, 0, 3)))?;
        d.set_item("orientation", matrix(py, &cols(&plan.position, 3, 4)))?;
        d.set_item("velocity", matrix(py, &cols(&plan.velocity, 0, 3)))?;
        d.set_item("omega", matrix(py, &omega))?;
        d.set_item("acceleration", matrix(py, &cols(&plan.acceleration, 0, 3)))?;
        d.set_item("omega_dot", matrix(py, &omega_dot))?;
        Ok(d)
    }

    /// θ: the position weights (x, y, z blocks), then the orientation weights.
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.dmp.theta().as_slice())
    }

    /// Kernels per component.
    #[getter]
    fn kernels(&self) -> usize {
        self.dmp.n_kernels()
    }
}

/// A task written in Python: `obj.run(plan) -> dict(costs=..., terminal=..., signals=...)`.
struct PyTask {
    obj: Py<PyAny>,
}

fn task_error(msg: String) -> direx_core::Error {
    direx_core::Error::component(direx_core::Component::Task, std::io::Error::other(msg))
}

impl Task for PyTask {
    fn run(
        &self,
        plan: &Plan,
        _theta: &Params,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Outcome> {
        Python::attach(|py| -> PyResult<Outcome> {
            let d = plan_dict(py, plan)?;
            let reply = self.obj.bind(py).call_method1("run", (d,))?;
            let costs: Vec<f64> = reply.get_item("costs")?.extract()?;
            let terminal: f64 = match reply.get_item("terminal") {
                Ok(v) => v.extract()?,
                Err(_) => 0.0,
            };
            let mut signals = Vec::new();
            if let Ok(s) = reply.get_item("signals") {
                let s = s.cast_into::<PyDict>()?;
                for (k, v) in s.iter() {
                    let name: String = k.extract()?;
                    let rows: Vec<Vec<f64>> = v.extract()?;
                    let cols = rows.first().map_or(0, Vec::len);
                    if rows.iter().any(|r| r.len() != cols) {
                        return Err(DirexError::new_err(format!("signal `{name}`: ragged rows")));
                    }
                    signals.push((name, DMatrix::from_fn(rows.len(), cols, |i, j| rows[i][j])));
                }
            }
            Ok(outcome(costs, terminal, signals, plan))
        })
        .map_err(|e| task_error(format!("the Python task's run failed: {e}")))
    }
}

/// The experiment of a task written in Python: the user's DMP as the policy.
struct PyExperiment {
    policy: Arc<DmpPolicy>,
    theta_1: Params,
    task: Arc<PyTask>,
    sigma: f64,
}

impl Experiment for PyExperiment {
    fn setup(self: Arc<Self>) -> Setup {
        Setup {
            policy: self.policy.clone(),
            theta_1: self.theta_1.clone(),
            task: self.task.clone(),
        }
    }

    fn directed(
        self: Arc<Self>,
        _settings: &LearnerSettings,
    ) -> Option<direx_core::Result<Box<dyn direx_core::Explorer>>> {
        None
    }

    fn preset(&self, _kind: LearnerKind) -> LearnerSettings {
        LearnerSettings {
            sigma: self.sigma,
            ..LearnerSettings::default()
        }
    }

    fn cost_parts(&self) -> &'static [&'static str] {
        &[]
    }

    fn default_learners(&self) -> Vec<LearnerKind> {
        vec![LearnerKind::Pi2]
    }
}

/// A task written in Python on the user's DMP, usable by learners and runs (one thread).
#[pyclass(module = "direx._direx", frozen)]
struct PythonTask {
    instance: Instance,
}

#[pymethods]
impl PythonTask {
    #[new]
    #[pyo3(signature = (obj, dmp, dt=0.001, every=10, sigma=1.0))]
    fn new(obj: Py<PyAny>, dmp: &DmpHandle, dt: f64, every: usize, sigma: f64) -> PyResult<Self> {
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(DirexError::new_err(format!(
                "sigma must be positive, got {sigma}"
            )));
        }
        let sampling = Sampling {
            every,
            ..Sampling::every_step(dt)
        };
        let policy = Arc::new(DmpPolicy::new(dmp.dmp.clone(), sampling).map_err(err)?);
        let experiment = Arc::new(PyExperiment {
            theta_1: dmp.dmp.theta(),
            policy,
            task: Arc::new(PyTask { obj }),
            sigma,
        });
        let config =
            serde_json::json!({ "dmp": DmpFile::from(dmp.dmp.clone()), "dt": dt, "every": every });
        Ok(Self {
            instance: Instance::new("python", config, experiment),
        })
    }

    /// θ₁, the DMP's weights.
    #[getter]
    fn theta_1<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.instance.setup().theta_1.as_slice())
    }
}

/// A Monte Carlo run on a Python task, options as for [`run_json`]: serial, whatever
/// `threads` says (the task holds the GIL while it runs).
#[pyfunction]
#[pyo3(signature = (task, options, callback=None))]
fn run_python_json(
    py: Python<'_>,
    task: &PythonTask,
    options: &str,
    callback: Option<Py<PyAny>>,
) -> PyResult<String> {
    run_instance(py, &task.instance, options, Some(1), callback)
}

/// A learner (Algorithm 1's bookkeeping) on a task, driven by ask/tell or step.
#[pyclass(module = "direx._direx", frozen)]
struct LearnerHandle {
    learner: Mutex<Learner>,
}

fn lock(m: &Mutex<Learner>) -> std::sync::MutexGuard<'_, Learner> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn signals_from(signals: Vec<(String, PyReadonlyArray2<'_, f64>)>) -> Vec<(String, DMatrix<f64>)> {
    signals
        .into_iter()
        .map(|(n, a)| (n, from_array(&a)))
        .collect()
}

#[pymethods]
impl LearnerHandle {
    #[new]
    #[pyo3(signature = (task, learner, seed, series, overrides, python_task=None))]
    fn new(
        task: Option<&TaskHandle>,
        learner: &str,
        seed: u64,
        series: u64,
        overrides: &str,
        python_task: Option<&PythonTask>,
    ) -> PyResult<Self> {
        let instance = match (task, python_task) {
            (Some(t), None) => &t.instance,
            (None, Some(t)) => &t.instance,
            _ => return Err(DirexError::new_err("give a task or a Python task")),
        };
        let kind: LearnerKind = learner.parse().map_err(err)?;
        let overrides: Overrides = serde_json::from_str(overrides).map_err(err)?;
        let settings = instance.preset(kind).with(&overrides);
        let learner = assemble(instance, kind, &settings, seed, series).map_err(err)?;
        Ok(Self {
            learner: Mutex::new(learner),
        })
    }

    /// The next proposal (dict: id, iteration, slot, attempt, exploration, theta, plan).
    fn ask<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = lock(&self.learner).ask().map_err(err)?;
        proposal_dict(py, &p)
    }

    /// Records proposal `id`'s outcome; returns (total, iteration_done).
    #[pyo3(signature = (id, costs, terminal, signals))]
    fn tell(
        &self,
        id: u64,
        costs: Vec<f64>,
        terminal: f64,
        signals: Vec<(String, PyReadonlyArray2<'_, f64>)>,
    ) -> PyResult<(f64, bool)> {
        let mut learner = lock(&self.learner);
        let pid = direx_core::ProposalId {
            series: learner.series(),
            index: id,
        };
        let plan = learner
            .pending()
            .into_iter()
            .find(|p| p.id == pid)
            .map(|p| p.plan.clone());
        let Some(plan) = plan else {
            // Let the learner say why (told, abandoned, unknown).
            let e = learner.tell(pid, Outcome::new(costs, terminal)).err();
            return Err(err(e.map_or("not pending".to_owned(), |e| e.to_string())));
        };
        let o = outcome(costs, terminal, signals_from(signals), &plan);
        let told = learner.tell(pid, o).map_err(err)?;
        Ok((told.total, told.iteration_done))
    }

    /// One simulated trial (ask, run the task, tell); returns (total, exploration).
    fn step(&self, py: Python<'_>) -> PyResult<(f64, &'static str)> {
        let stepped = py.detach(|| lock(&self.learner).run_trial()).map_err(err)?;
        Ok((stepped.told.total, stepped.exploration.name()))
    }

    /// The noiseless cost of the current policy θ_i (simulated tasks).
    fn evaluate(&self, py: Python<'_>) -> PyResult<f64> {
        py.detach(|| lock(&self.learner).evaluate())
            .map(|o| o.total())
            .map_err(err)
    }

    /// θ_i.
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, lock(&self.learner).theta().as_slice())
    }

    /// The history: (totals (m,), thetas (m, n), explorations).
    fn history<'py>(
        &self,
        py: Python<'py>,
    ) -> (
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray2<f64>>,
        Vec<&'static str>,
    ) {
        let learner = lock(&self.learner);
        let trials = learner.history().trials();
        let n = learner.policy().n_params();
        let totals: Vec<f64> = trials.iter().map(|t| t.total).collect();
        let thetas = Array2::from_shape_fn((trials.len(), n), |(i, j)| trials[i].theta[j]);
        let kinds = trials.iter().map(|t| t.exploration.name()).collect();
        (
            PyArray1::from_vec(py, totals),
            thetas.into_pyarray(py),
            kinds,
        )
    }

    /// The iteration at which random exploration took over, if it has.
    #[getter]
    fn switch_iteration(&self) -> Option<usize> {
        lock(&self.learner).history().switch_iteration()
    }
}

/// A robot session in a directory (the CLI's store: `direx session …` continues it).
#[pyclass(module = "direx._direx", frozen)]
struct SessionHandle {
    session: Mutex<Session>,
}

fn lock_session(m: &Mutex<Session>) -> std::sync::MutexGuard<'_, Session> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

#[pymethods]
impl SessionHandle {
    /// Creates a session in `dir` for `learner` (None: ilc-pi2 when the task has a directed
    /// explorer, else pi2) on `task`.
    #[staticmethod]
    #[pyo3(signature = (dir, task, learner, seed, series, overrides))]
    fn create(
        dir: std::path::PathBuf,
        task: &TaskHandle,
        learner: Option<&str>,
        seed: u64,
        series: u64,
        overrides: &str,
    ) -> PyResult<Self> {
        let instance = task.instance.clone();
        let kind = match learner {
            Some(l) => l.parse::<LearnerKind>().map_err(err)?,
            None if instance
                .directed(&instance.preset(LearnerKind::IlcPi2))
                .is_some() =>
            {
                LearnerKind::IlcPi2
            }
            None => LearnerKind::Pi2,
        };
        let overrides: Overrides = serde_json::from_str(overrides).map_err(err)?;
        let mut spec = SessionSpec::new(&instance, kind);
        spec.settings = spec.settings.with(&overrides);
        spec.seed = seed;
        spec.series = series;
        let session = Session::create_from(&dir, spec, instance).map_err(err)?;
        Ok(Self {
            session: Mutex::new(session),
        })
    }

    /// Opens the session in `dir`.
    #[staticmethod]
    fn open(dir: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self {
            session: Mutex::new(Session::open(&dir).map_err(err)?),
        })
    }

    /// The pending proposal, or a new one, with `reference` for an external session.
    fn ask<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let mut s = lock_session(&self.session);
        let p = s.ask().map_err(err)?;
        let d = proposal_dict(py, &p)?;
        match s.reference() {
            Some(r) => d.set_item("reference", plan_dict(py, &r)?)?,
            None => d.set_item("reference", py.None())?,
        }
        Ok(d)
    }

    /// Records proposal `id`'s outcome in one transaction; returns (total, iteration_done).
    fn tell(
        &self,
        id: u64,
        costs: Vec<f64>,
        terminal: f64,
        signals: Vec<(String, PyReadonlyArray2<'_, f64>)>,
    ) -> PyResult<(f64, bool)> {
        let mut s = lock_session(&self.session);
        let plan = s.pending_for(id).map_err(err)?.plan;
        let o = outcome(costs, terminal, signals_from(signals), &plan);
        let told = s.tell(id, o).map_err(err)?;
        Ok((told.total, told.iteration_done))
    }

    /// Gives up pending proposal `id` for good.
    fn abandon(&self, id: u64, reason: &str) -> PyResult<()> {
        lock_session(&self.session).abandon(id, reason).map_err(err)
    }

    /// `session status --format json`'s document.
    fn status_json(&self) -> PyResult<String> {
        let st = lock_session(&self.session).status().map_err(err)?;
        serde_json::to_string(&st).map_err(err)
    }

    /// What `direx session describe` prints for the session's task, as JSON text.
    fn describe_json(&self) -> PyResult<String> {
        let s = lock_session(&self.session);
        let spec = s.spec();
        let registry = Registry::builtin();
        let entry = registry.get(&spec.task).map_err(err)?;
        let document = serde_json::json!({
            "learner": spec.learner,
            "settings": spec.settings,
            "seed": spec.seed,
            "series": spec.series,
            "task": describe(entry, spec.config.clone()),
        });
        serde_json::to_string(&document).map_err(err)
    }
}

/// The compiled part of `direx`.
#[pymodule]
fn _direx(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("DirexError", m.py().get_type::<DirexError>())?;
    m.add_function(wrap_pyfunction!(tasks, m)?)?;
    m.add_function(wrap_pyfunction!(run_json, m)?)?;
    m.add_function(wrap_pyfunction!(run_python_json, m)?)?;
    m.add_class::<TaskHandle>()?;
    m.add_class::<DmpHandle>()?;
    m.add_class::<PoseDmpHandle>()?;
    m.add_class::<PythonTask>()?;
    m.add_class::<LearnerHandle>()?;
    m.add_class::<SessionHandle>()?;
    Ok(())
}
