"""direx from Python: policy search on dynamic movement primitives with ILC-directed
exploration (Nemec et al., "Enhanced policy adaptation through directed explorative
learning").

The distribution is ``direx-rl`` (``pip install direx-rl``); the import is ``direx``.
Every array goes in and out as float64 NumPy arrays; a wrong shape, dtype or a NaN raises
``ValueError`` naming the argument, and an error inside direx raises ``DirexError`` with the
command line's one-line message.

- ``tasks()``, ``task(name, **settings)``: the registered tasks; ``Task.eval`` scores θ
  (one (n,) array or a batch (m, n)) exactly as ``direx eval`` does, in parallel.
- ``run(task, ...)``: a Monte Carlo run, the same numbers as ``direx run``'s results.json.
- ``Dmp.fit``, ``Dmp.rollout``, ``Dmp.from_json``/``to_json``: DMPs in the CLI's format.
- ``Learner``: any learner the CLI offers, with ``ask``/``tell`` or ``step``.
- ``Session``: a robot session in a directory, interoperable with ``direx session``.
- ``PythonTask``: a task written in Python (``run(plan) -> dict``), for learners and runs.

The DMP formulation is the paper's (eqs. 2-6): τ²ÿ = α(β(g − y) − τẏ) + f(x) with the
forcing term f(x) = Σψᵢwᵢ x / Σψᵢ not scaled by (g − y₀), integrated by explicit Euler.
"""

from __future__ import annotations

import json
import os
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Union

import numpy as np

from . import _direx
from ._direx import DirexError

__all__ = [
    "DirexError",
    "Dmp",
    "Learner",
    "PoseDmp",
    "PythonTask",
    "Session",
    "Task",
    "run",
    "task",
    "tasks",
]


def _array(x: Any, name: str, ndim: int) -> np.ndarray:
    """``x`` as a C-contiguous float64 array of ``ndim`` dimensions, all finite."""
    a = np.asarray(x)
    if a.dtype.kind not in "fiub":
        raise ValueError(f"{name}: expected numbers, got an array of dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim != ndim:
        shape = "(n,)" if ndim == 1 else "(rows, columns)"
        raise ValueError(f"{name}: expected a {ndim}-D array {shape}, got shape {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        index = np.unravel_index(bad[0], a.shape)
        where = index[0] if ndim == 1 else tuple(int(i) for i in index)
        raise ValueError(f"{name}[{where}] is not finite ({a[index]})")
    return a


def _signals(signals: Optional[Mapping[str, Any]]) -> List[tuple]:
    out = []
    for name, values in (signals or {}).items():
        a = np.asarray(values)
        if a.ndim == 1:
            a = a.reshape(-1, 1)
        out.append((str(name), _array(a, f"signal {name!r}", 2)))
    return out


def _tell(handle: Any, id: int, costs: Any, terminal: float, signals: Optional[Mapping[str, Any]]) -> Dict[str, Any]:
    """A checked tell of a learner's or a session's handle."""
    c = _array(costs, "costs", 1)
    if not np.isfinite(terminal):
        raise ValueError(f"terminal is not finite ({terminal})")
    total, done = handle.tell(int(id), c.tolist(), float(terminal), _signals(signals))
    return {"id": int(id), "total": total, "iteration_done": done}


def _overrides(overrides: Mapping[str, Any]) -> str:
    known = {"sigma", "h", "n_best", "eta", "decay", "lambda", "before_n_best", "while_directed"}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(
            f"unknown learner setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
        )
    return json.dumps({k: v for k, v in overrides.items() if v is not None})


def tasks() -> List[str]:
    """The registered tasks' names (``direx tasks``)."""
    return list(_direx.tasks())


class Task:
    """A registered task in a resolved configuration (see ``task``)."""

    def __init__(self, name: str, config: Optional[Mapping[str, Any]] = None, **settings: Any):
        self._handle = _direx.TaskHandle(name, json.dumps(dict(config or {})), json.dumps(settings))
        self._description = json.loads(self._handle.describe_json())

    @property
    def name(self) -> str:
        """The registry name."""
        return self._handle.name

    @property
    def theta_1(self) -> np.ndarray:
        """θ₁, the initial policy, shape (n,)."""
        return self._handle.theta_1

    @property
    def layout(self) -> List[Dict[str, Any]]:
        """What θ's entries are, block by block: name, entries, meaning, unit."""
        return self._description["theta_layout"]

    @property
    def config(self) -> Dict[str, Any]:
        """The resolved configuration."""
        return {k["key"]: k["value"] for k in self._description["keys"]}

    @property
    def cost_parts(self) -> List[str]:
        """The named parts of the cost, in the order ``eval`` reports them."""
        return list(self._handle.cost_parts)

    def describe(self) -> Dict[str, Any]:
        """What ``direx describe`` prints: θ₁, θ's layout, cost parts, signals, every key."""
        return json.loads(self._handle.describe_json())

    def eval(self, theta: Any, threads: Optional[int] = None) -> Dict[str, Any]:
        """Scores θ as ``direx eval`` does, bit for bit.

        ``theta`` is one (n,) array or a batch (m, n). Returns ``{"total": ..., part: ...}``
        with floats for one θ and (m,) arrays for a batch. The batch is scored in parallel
        on ``threads`` threads (default: all cores) with the GIL released.
        """
        a = np.asarray(theta)
        single = a.ndim == 1
        batch = _array(a.reshape(1, -1) if single else a, "theta", 2)
        n = self.theta_1.shape[0]
        if batch.shape[1] != n:
            raise ValueError(f"theta: expected {n} entries per row, got {batch.shape[1]}")
        totals, parts = self._handle.eval_batch(batch, threads or (os.cpu_count() or 1))
        out: Dict[str, Any] = {"total": totals}
        for k, name in enumerate(self.cost_parts):
            out[name] = parts[k]
        if single:
            return {k: float(v[0]) for k, v in out.items()}
        return out

    def plan(self, theta: Any) -> Dict[str, np.ndarray]:
        """The plan θ renders: t, phase, y, yd, ydd."""
        return self._handle.plan(_array(theta, "theta", 1))

    def __repr__(self) -> str:
        return f"direx.Task({self.name!r}, θ of {self.theta_1.shape[0]})"


def task(name: str, config: Optional[Mapping[str, Any]] = None, **settings: Any) -> Task:
    """The registered task ``name``; ``config`` (a dict) and ``settings`` set its keys as
    ``--config`` and ``--set`` do (``direx describe NAME`` lists them)."""
    return Task(name, config, **settings)


def _results(text: str) -> Dict[str, Any]:
    results = json.loads(text)
    for r in results["runs"]:
        for key in ("costs", "policy_costs", "mean", "std", "final_theta"):
            if key in r and r[key] is not None:
                r[key] = np.asarray(r[key], dtype=np.float64)
    return results


def run(
    task: Union[Task, "PythonTask"],
    learners: Optional[Sequence[str]] = None,
    series: Optional[int] = None,
    iterations: Optional[int] = None,
    seed: int = 1,
    threads: Optional[int] = None,
    callback: Optional[Callable[[Dict[str, Any]], Any]] = None,
    **overrides: Any,
) -> Dict[str, Any]:
    """A Monte Carlo run as ``direx run`` does it: the same dict as its results.json, with
    ``costs``/``policy_costs`` (series, trials), ``mean``/``std`` (trials,) as arrays and
    ``switch_iteration`` per series. ``overrides`` are the learner flags (sigma, h, n_best,
    eta, decay, lambda, before_n_best, while_directed). ``callback``, when given, is called with a dict
    per trial (job, series, trial, iteration, exploration, total, policy_cost), from the
    worker threads one at a time; an exception it raises stops the run. A ``PythonTask``
    runs on one thread."""
    options = json.dumps(
        {
            "learners": list(learners or []),
            "series": series,
            "iterations": iterations,
            "seed": int(seed),
            "threads": threads,
            "overrides": json.loads(_overrides(overrides)),
        }
    )
    if isinstance(task, PythonTask):
        return _results(_direx.run_python_json(task._handle, options, callback))
    return _results(_direx.run_json(task._handle, options, callback))


class Dmp:
    """A dynamic movement primitive in the paper's formulation (eqs. 2-6), in the CLI's
    JSON format (``direx dmp fit``)."""

    def __init__(self, handle: Any):
        self._handle = handle

    @staticmethod
    def fit(t: Any, y: Any, yd: Any = None, ydd: Any = None, kernels: int = 20) -> "Dmp":
        """Fits a DMP to positions ``y`` (samples, DOF) at times ``t`` (samples,), with
        velocities and accelerations given or taken by finite differences (eq. 8)."""
        t = _array(t, "t", 1)
        y = _array(np.asarray(y).reshape(len(t), -1) if np.ndim(y) == 1 else y, "y", 2)
        yd = None if yd is None else _array(yd, "yd", 2)
        ydd = None if ydd is None else _array(ydd, "ydd", 2)
        return Dmp(_direx.DmpHandle.fit(t, y, yd, ydd, kernels))

    @staticmethod
    def from_json(text: str) -> "Dmp":
        """A DMP from the CLI's JSON."""
        return Dmp(_direx.DmpHandle.from_json(text))

    @staticmethod
    def load(path: Union[str, os.PathLike]) -> "Dmp":
        """A DMP from a JSON file."""
        with open(path, encoding="utf-8") as f:
            return Dmp.from_json(f.read())

    def to_json(self) -> str:
        """The CLI's JSON."""
        return self._handle.to_json()

    def save(self, path: Union[str, os.PathLike]) -> None:
        """Writes the CLI's JSON to ``path`` (a temporary file beside it, then a rename)."""
        tmp = f"{os.fspath(path)}.tmp-{os.getpid()}"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(self.to_json() + "\n")
        os.replace(tmp, path)

    def rollout(self, dt: float = 0.001, every: int = 1) -> Dict[str, np.ndarray]:
        """Explicit Euler at ``dt``, a sample every ``every`` steps: t, phase, y, yd, ydd."""
        return self._handle.rollout(float(dt), int(every))

    def speed(self, x: Any) -> np.ndarray:
        """The speed profile ν(x) = 1 + vᵀΨ(x) at phases ``x`` (1 without a profile)."""
        return self._handle.speed_at(_array(x, "x", 1))

    @property
    def theta(self) -> np.ndarray:
        """The weights θ, DOF-major (DOF 1's kernels, then DOF 2's, …)."""
        return self._handle.theta

    @property
    def dof(self) -> int:
        return self._handle.dof

    @property
    def kernels(self) -> int:
        return self._handle.kernels

    @property
    def tau(self) -> float:
        return self._handle.tau


class PoseDmp:
    """A pose DMP: position and unit-quaternion orientation (``[w, x, y, z]``) on one phase,
    after Ude et al. 2014 (docs/pose.md), in the CLI's JSON format. An external session
    learns it with ``task("external", pose=json.loads(p.to_json()))``; its ``ilc.error``
    then has six columns (position error, then the rotation vector
    2 log(q_desired q̄_measured))."""

    def __init__(self, handle: Any):
        self._handle = handle

    @staticmethod
    def fit(t: Any, position: Any, orientation: Any, kernels: int = 20, dt: Optional[float] = None) -> "PoseDmp":
        """Fits a pose DMP to positions (samples, 3) and orientations (samples, 4) at
        times ``t``; derivatives by finite differences, quaternion signs made continuous.
        ``dt`` fits the phase a rollout at that step will have."""
        t = _array(t, "t", 1)
        return PoseDmp(
            _direx.PoseDmpHandle.fit(
                t, _array(position, "position", 2), _array(orientation, "orientation", 2), kernels, dt
            )
        )

    @staticmethod
    def from_json(text: str) -> "PoseDmp":
        """A pose DMP from the CLI's JSON."""
        return PoseDmp(_direx.PoseDmpHandle.from_json(text))

    def to_json(self) -> str:
        """The CLI's JSON."""
        return self._handle.to_json()

    def rollout(self, dt: float = 0.001, every: int = 1) -> Dict[str, np.ndarray]:
        """Explicit Euler at ``dt``: t, phase, position, orientation, velocity, omega,
        acceleration, omega_dot."""
        return self._handle.rollout(float(dt), int(every))

    @property
    def theta(self) -> np.ndarray:
        """θ: the position weights (x, y, z blocks), then the orientation weights."""
        return self._handle.theta

    @property
    def kernels(self) -> int:
        return self._handle.kernels


class PythonTask:
    """A task written in Python on your DMP: ``obj.run(plan)`` receives the plan (a dict of
    arrays t, phase, y, yd, ydd) and returns ``{"costs": (samples,) array, "terminal":
    float, "signals": {name: (samples, columns) array}}``. Learners and runs use it like
    any task (random-exploration learners; it has no ILC map). It runs on one thread,
    holding the GIL while ``run`` executes."""

    def __init__(self, obj: Any, dmp: Dmp, dt: float = 0.001, every: int = 10, sigma: float = 1.0):
        if not callable(getattr(obj, "run", None)):
            raise ValueError("a Python task needs a method run(plan) -> dict")
        self._handle = _direx.PythonTask(obj, dmp._handle, float(dt), int(every), float(sigma))

    @property
    def theta_1(self) -> np.ndarray:
        """θ₁, the DMP's weights."""
        return self._handle.theta_1


class Learner:
    """A learner (``ilc-pi2``, ``pi2``, ``cma-es``, …) on a task, as ``direx run`` assembles it,
    driven by ``ask``/``tell`` (a robot) or ``step`` (a simulated task)."""

    def __init__(
        self,
        task: Union[Task, PythonTask],
        learner: str = "ilc-pi2",
        seed: int = 1,
        series: int = 0,
        **overrides: Any,
    ):
        ov = _overrides(overrides)
        if isinstance(task, PythonTask):
            self._handle = _direx.LearnerHandle(None, learner, seed, series, ov, task._handle)
        else:
            self._handle = _direx.LearnerHandle(task._handle, learner, seed, series, ov)

    def ask(self) -> Dict[str, Any]:
        """The next proposal: id, iteration, slot, attempt, exploration ("directed" or
        "random"), theta (n,), plan (t, phase, y, yd, ydd)."""
        return self._handle.ask()

    def tell(
        self,
        id: int,
        costs: Any,
        terminal: float = 0.0,
        signals: Optional[Mapping[str, Any]] = None,
    ) -> Dict[str, Any]:
        """Records proposal ``id``'s outcome: per-step costs, terminal cost, and signals
        (e.g. ``{"ilc.error": (samples, DOF) array}``)."""
        return _tell(self._handle, id, costs, terminal, signals)

    def step(self) -> Dict[str, Any]:
        """One simulated trial (ask, run the task, tell): total and exploration."""
        total, kind = self._handle.step()
        return {"total": total, "exploration": kind}

    def evaluate(self) -> float:
        """The noiseless cost of the current policy θ_i (simulated tasks)."""
        return self._handle.evaluate()

    @property
    def theta(self) -> np.ndarray:
        """θ_i, the current policy."""
        return self._handle.theta

    @property
    def history(self) -> Dict[str, Any]:
        """Every trial: totals (m,), thetas (m, n), exploration (m names)."""
        totals, thetas, kinds = self._handle.history()
        return {"totals": totals, "thetas": thetas, "exploration": list(kinds)}

    @property
    def switch_iteration(self) -> Optional[int]:
        """The iteration at which random exploration took over, if it has."""
        return self._handle.switch_iteration


class Session:
    """A robot session in a directory: the same SQLite store as ``direx session``, so a
    session created here continues with ``direx session ask DIR`` and the reverse."""

    def __init__(self, handle: Any):
        self._handle = handle

    @staticmethod
    def create(
        dir: Union[str, os.PathLike],
        task: Task,
        learner: Optional[str] = None,
        seed: int = 1,
        series: int = 0,
        **overrides: Any,
    ) -> "Session":
        """Creates a session in ``dir`` (which must not hold one) for ``learner`` on
        ``task`` (e.g. ``direx.task("external", dmp=json.loads(dmp.to_json()))``)."""
        ov = _overrides(overrides)
        return Session(_direx.SessionHandle.create(os.fspath(dir), task._handle, learner, seed, series, ov))

    @staticmethod
    def open(dir: Union[str, os.PathLike]) -> "Session":
        """Opens the session in ``dir``."""
        return Session(_direx.SessionHandle.open(os.fspath(dir)))

    def ask(self) -> Dict[str, Any]:
        """The pending proposal, or a new one (see ``Learner.ask``), with ``reference``: the
        path an external session's error is measured against (None for other tasks)."""
        return self._handle.ask()

    def tell(
        self,
        id: int,
        costs: Any,
        terminal: float = 0.0,
        signals: Optional[Mapping[str, Any]] = None,
    ) -> Dict[str, Any]:
        """Records proposal ``id``'s outcome in one transaction; refused whole if it does
        not fit (one cost and one signal row per plan sample on a robot)."""
        return _tell(self._handle, id, costs, terminal, signals)

    def abandon(self, id: int, reason: str = "") -> None:
        """Gives up pending proposal ``id`` for good (the trial failed or was unsafe)."""
        self._handle.abandon(int(id), reason)

    def status(self) -> Dict[str, Any]:
        """``direx session status --format json``'s document."""
        return json.loads(self._handle.status_json())

    def describe(self) -> Dict[str, Any]:
        """``direx session describe``'s document."""
        return json.loads(self._handle.describe_json())
