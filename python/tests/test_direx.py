"""The Python package against the `direx` binary: bit-identical eval, runs, rollouts and
sessions continued across the two; every bad input a ValueError or DirexError, never a
crash; eval and run release the GIL; a task written in Python learns."""

import json
import os
import subprocess
import threading

import numpy as np
import pytest

import direx

BIN = os.environ.get("DIREX_BIN", "direx")


def cli(*args, stdin=""):
    out = subprocess.run([BIN, *args], input=stdin, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout


def min_jerk(n=101, duration=1.0):
    t = np.linspace(0.0, duration, n)
    s = t / duration
    m = 10 * s**3 - 15 * s**4 + 6 * s**5
    return t, np.column_stack([0.3 * m, 0.2 * m])


def test_tasks_and_what_theta_is():
    assert {"viapoint", "pendulum", "cup", "demo", "external"} <= set(direx.tasks())
    t = direx.task("viapoint")
    assert t.theta_1.shape == (50,) and t.theta_1.dtype == np.float64
    assert [b["entries"] for b in t.layout] == [5] * 10
    assert t.layout[0]["name"] == "joint 1"
    assert t.config["k_u"] == 0.5
    assert direx.task("viapoint", k_u=0).config["k_u"] == 0
    described = json.loads(cli("describe", "viapoint"))
    assert t.describe() == described


def test_eval_is_bit_identical_to_the_cli_one_theta_or_a_batch():
    t = direx.task("viapoint")
    rng = np.random.default_rng(3)
    batch = t.theta_1 + rng.normal(0, 5, size=(6, 50))
    lines = "".join(json.dumps(list(map(float, row))) + "\n" for row in batch)
    replies = [json.loads(l) for l in cli("eval", "viapoint", stdin=lines).splitlines()]
    scored = t.eval(batch, threads=2)
    assert scored["total"].shape == (6,)
    for k, reply in enumerate(replies):
        for name, value in reply.items():
            assert scored[name][k] == value, (k, name)
        one = t.eval(batch[k])
        assert one == reply
    assert np.array_equal(t.eval(batch, threads=1)["total"], scored["total"])


def test_bad_input_is_a_clear_exception():
    t = direx.task("viapoint")
    with pytest.raises(ValueError, match="expected 50 entries"):
        t.eval(np.zeros(49))
    with pytest.raises(ValueError, match=r"theta\[\(0, 3\)\] is not finite"):
        bad = t.theta_1.copy()
        bad[3] = np.nan
        t.eval(bad)
    with pytest.raises(ValueError, match="dtype"):
        t.eval(np.array(["a"] * 50))
    with pytest.raises(ValueError, match="2-D"):
        t.eval(np.zeros((2, 2, 50)))
    with pytest.raises(direx.DirexError, match="unknown task"):
        direx.task("viapont")
    with pytest.raises(direx.DirexError, match="direx describe viapoint"):
        direx.task("viapoint", k_uu=1)
    with pytest.raises(direx.DirexError):
        direx.task("viapoint", tau=-1)
    with pytest.raises(ValueError, match="unknown learner setting"):
        direx.Learner(t, sigmaa=3)
    with pytest.raises(direx.DirexError, match="unknown learner"):
        direx.Learner(t, "pi3")
    learner = direx.Learner(t, "pi2")
    with pytest.raises(direx.DirexError, match="not issued"):
        learner.tell(7, np.zeros(3))
    p = learner.ask()
    n = len(p["plan"]["t"])
    with pytest.raises(ValueError, match=r"costs\[2\] is not finite"):
        learner.tell(p["id"], [0.0, 0.0, np.inf] + [0.0] * (n - 3))
    with pytest.raises(ValueError, match="terminal is not finite"):
        learner.tell(p["id"], np.zeros(n), terminal=np.nan)
    with pytest.raises(ValueError, match="signal 'x'"):
        learner.tell(p["id"], np.zeros(n), signals={"x": np.zeros((2, 2, 2))})
    with pytest.raises(ValueError, match="1-D"):
        learner.tell(p["id"], np.zeros((n, 2)))
    with pytest.raises(ValueError, match="1-D"):
        t.plan(np.zeros((2, 50)))
    # Nothing above was recorded: the proposal is still pending and takes a good outcome.
    assert learner.tell(p["id"], np.zeros(n))["id"] == p["id"]


def test_run_is_bit_identical_to_direx_run(tmp_path):
    cli("run", "demo", "--series", "2", "--iterations", "12", "--threads", "2", "--out", str(tmp_path))
    with open(tmp_path / "results.json") as f:
        expected = json.load(f)
    got = direx.run(direx.task("demo"), series=2, iterations=12, threads=2)
    assert got["runs"][0]["learner"] == expected["runs"][0]["learner"]
    for ours, theirs in zip(got["runs"], expected["runs"]):
        assert np.array_equal(ours["mean"], np.asarray(theirs["mean"]))
        assert np.array_equal(ours["costs"], np.asarray(theirs["costs"]))
        assert ours["switch_iteration"] == theirs["switch_iteration"]
    serial = direx.run(direx.task("demo"), series=2, iterations=12, threads=1)
    assert np.array_equal(serial["runs"][0]["costs"], got["runs"][0]["costs"])


def test_a_learner_stepped_from_python_is_series_0_of_a_run():
    t = direx.task("viapoint")
    learner = direx.Learner(t, "ilc-pi2", seed=1, series=0)
    totals = [learner.step()["total"] for _ in range(8)]
    r = direx.run(t, ["ilc-pi2"], series=1, iterations=8, seed=1, threads=1)
    assert totals == list(r["runs"][0]["costs"][0])
    h = learner.history
    assert h["thetas"].shape == (8, 50) and h["exploration"][0] == "directed"


def test_ask_tell_by_hand_equals_step():
    t, y = min_jerk()
    dmp = direx.Dmp.fit(t, y, kernels=8)
    judge = Reach()
    stepped = direx.Learner(direx.PythonTask(judge, dmp, sigma=5.0), "pi2", n_best=5)
    by_hand = direx.Learner(direx.PythonTask(judge, dmp, sigma=5.0), "pi2", n_best=5)
    for _ in range(12):
        total = stepped.step()["total"]
        p = by_hand.ask()
        outcome = judge.run(p["plan"])
        assert by_hand.tell(p["id"], outcome["costs"])["total"] == total
    assert np.array_equal(stepped.theta, by_hand.theta)


def test_dmp_fit_rollout_and_json_match_the_cli(tmp_path):
    t, y = min_jerk()
    dmp = direx.Dmp.fit(t, y, kernels=12)
    assert dmp.dof == 2 and dmp.kernels == 12 and dmp.theta.shape == (24,)
    csv = tmp_path / "demo.csv"
    np.savetxt(csv, np.column_stack([t, y]), delimiter=",", header="t,y1,y2", comments="")
    assert json.loads(cli("dmp", "fit", "--demo", str(csv), "--basis", "12")) == json.loads(dmp.to_json())
    path = tmp_path / "dmp.json"
    dmp.save(path)
    again = direx.Dmp.load(path)
    assert np.array_equal(again.theta, dmp.theta)
    plan = dmp.rollout(dt=0.002)
    rows = np.loadtxt(cli("dmp", "rollout", "--dmp", str(path), "--dt", "0.002").splitlines()[1:], delimiter=",")
    assert np.array_equal(rows[:, 0], plan["t"])
    assert np.array_equal(rows[:, 1:3], plan["y"])
    assert np.array_equal(dmp.speed(np.array([0.5, 0.1])), np.ones(2))
    with pytest.raises(ValueError, match="not finite"):
        direx.Dmp.fit(t, np.full_like(y, np.nan))
    with pytest.raises(direx.DirexError):
        direx.Dmp.fit(t[::-1].copy(), y)


def test_a_session_continues_across_python_and_the_cli(tmp_path):
    t, y = min_jerk()
    dmp = direx.Dmp.fit(t, y, kernels=10)
    robot = direx.task("external", dmp=json.loads(dmp.to_json()))
    s = direx.Session.create(tmp_path / "s", robot)
    p = s.ask()
    n = len(p["plan"]["t"])
    assert p["exploration"] == "directed" and p["reference"]["y"].shape == (n, 2)
    error = p["reference"]["y"] - (p["plan"]["y"] - 0.01)
    with pytest.raises(direx.DirexError, match="ilc.error"):
        s.tell(p["id"], (error**2).sum(axis=1))
    s.tell(p["id"], (error**2).sum(axis=1), signals={"ilc.error": error})
    # The CLI picks up where Python left off, and the reverse.
    q = json.loads(cli("session", "ask", str(tmp_path / "s")))
    assert q["id"] == 1
    doc = {"costs": [0.0] * n, "signals": {"ilc.error": [[0.0, 0.0]] * n}}
    cli("session", "tell", str(tmp_path / "s"), "--id", "1", "--json", stdin=json.dumps(doc))
    again = direx.Session.open(tmp_path / "s")
    assert again.status()["trials"] == 2
    assert again.ask()["id"] == 2
    assert again.describe()["task"]["theta_length"] == 20


def test_a_tell_the_learner_could_not_use_is_refused_and_the_session_goes_on(tmp_path):
    s = direx.Session.create(tmp_path / "s", direx.task("viapoint"), "pi2")
    p = s.ask()
    n = len(p["plan"]["t"])
    # PI² reads every step's cost at its phase: one total cost would fail every later update.
    with pytest.raises((ValueError, direx.DirexError), match="phase stamp"):
        s.tell(p["id"], [1.0])
    assert s.status()["trials"] == 0
    s.tell(p["id"], np.ones(n))
    assert direx.Session.open(tmp_path / "s").ask()["id"] == 1


def runs_without_the_gil(work):
    """How often a Python loop ran while `work` was inside direx: holding the GIL, direx
    would let it run only in the microseconds before the call; released, all through it."""
    state = {"inside": False, "done": False}

    def worker():
        state["inside"] = True
        work()
        state["done"] = True

    thread = threading.Thread(target=worker)
    thread.start()
    count = 0
    while not state["done"]:
        if state["inside"]:
            count += 1
    thread.join()
    return count


def test_eval_and_run_release_the_gil():
    t = direx.task("viapoint")
    batch = np.tile(t.theta_1, (3000, 1))
    assert runs_without_the_gil(lambda: t.eval(batch, threads=1)) > 10000
    run = lambda: direx.run(t, ["pi2"], series=2, iterations=40, threads=1)  # noqa: E731
    assert runs_without_the_gil(run) > 10000


class Reach:
    """A task written in Python: reach (0.2, 0.1) at mid-motion with small accelerations."""

    def __init__(self):
        self.calls = 0

    def run(self, plan):
        self.calls += 1
        y, ydd = plan["y"], plan["ydd"]
        costs = 1e-6 * (ydd**2).sum(axis=1)
        mid = len(y) // 2
        costs[mid] += 1e3 * ((y[mid] - np.array([0.2, 0.1])) ** 2).sum()
        return {"costs": costs, "terminal": 0.0}


def test_a_task_written_in_python_learns():
    t, y = min_jerk()
    dmp = direx.Dmp.fit(t, y, kernels=8)
    reach = Reach()
    task = direx.PythonTask(reach, dmp, dt=0.001, every=10, sigma=5.0)
    learner = direx.Learner(task, "pi2", seed=2, n_best=5)
    first = learner.evaluate()
    for _ in range(60):
        learner.step()
    assert learner.evaluate() < 0.5 * first
    assert reach.calls > 60
    r = direx.run(task, ["pi2"], series=2, iterations=20, n_best=5)
    assert r["runs"][0]["mean"][-1] < r["runs"][0]["mean"][0]


class Broken:
    def run(self, plan):
        raise RuntimeError("the simulator fell over")


def test_a_failing_python_task_is_an_exception_not_a_crash():
    t, y = min_jerk()
    task = direx.PythonTask(Broken(), direx.Dmp.fit(t, y, kernels=8))
    with pytest.raises(direx.DirexError, match="the simulator fell over"):
        direx.Learner(task, "pi2").step()
    with pytest.raises(ValueError, match="run"):
        direx.PythonTask(object(), direx.Dmp.fit(t, y, kernels=8))


def test_the_readme_python_quickstart_runs_as_written():
    here = os.path.dirname(os.path.abspath(__file__))
    with open(os.path.join(here, "..", "..", "README.md"), encoding="utf-8") as f:
        text = f.read()
    section = text.split("## Quickstart: Python", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    exec(compile(code, "README.md", "exec"), {})


def test_a_run_reports_every_trial_to_its_callback_and_stops_when_it_raises():
    seen = []
    r = direx.run(direx.task("demo"), series=2, iterations=5, threads=2, callback=seen.append)
    assert len(seen) == 10
    by_series = {}
    for e in seen:
        by_series.setdefault(e["series"], []).append(e)
    for series, events in by_series.items():
        assert [e["trial"] for e in events] == [1, 2, 3, 4, 5]
        assert [e["total"] for e in events] == list(r["runs"][0]["costs"][series])

    def stop(event):
        if event["trial"] == 3:
            raise KeyboardInterrupt("enough")

    with pytest.raises(direx.DirexError, match="enough"):
        direx.run(direx.task("demo"), series=1, iterations=5, callback=stop)


def pose_demo():
    """A 1 s reach to (0.3, 0.2, 0.1) m turning 0.8 rad about z, every 5 ms; every fourth
    quaternion has its sign flipped (q and -q are one orientation)."""
    t = np.linspace(0.0, 1.0, 201)
    m = 10 * t**3 - 15 * t**4 + 6 * t**5
    position = np.column_stack([0.3 * m, 0.2 * m, 0.1 * m])
    half = 0.4 * m
    q = np.column_stack([np.cos(half), 0 * m, 0 * m, np.sin(half)])
    flipped = q.copy()
    flipped[3::4] *= -1
    return t, position, q, flipped


def test_a_pose_dmp_fits_rolls_out_and_learns_on_a_session(tmp_path):
    t, position, q, flipped = pose_demo()
    dmp = direx.PoseDmp.fit(t, position, q, kernels=15, dt=0.005)
    assert dmp.kernels == 15 and dmp.theta.shape == (90,)
    # Sign flips change nothing; the JSON is the CLI's.
    assert np.array_equal(direx.PoseDmp.fit(t, position, flipped, kernels=15, dt=0.005).theta, dmp.theta)
    assert np.array_equal(direx.PoseDmp.from_json(dmp.to_json()).theta, dmp.theta)
    plan = dmp.rollout(dt=0.005)
    assert plan["orientation"].shape == (201, 4) and plan["omega"].shape == (201, 3)
    assert np.allclose(np.linalg.norm(plan["orientation"], axis=1), 1.0, atol=1e-12)
    assert np.abs(plan["position"] - position).max() < 2e-3
    assert np.abs(plan["orientation"] - q).max() < 2e-3
    with pytest.raises(direx.DirexError, match="unit quaternion"):
        direx.PoseDmp.fit(t, position, 2 * q)
    with pytest.raises(direx.DirexError, match="4 columns"):
        direx.PoseDmp.fit(t, position, q[:, :3])
    # A pose session: six error columns; a directed step from a told tilt moves θ.
    robot = direx.task("external", pose=json.loads(dmp.to_json()))
    s = direx.Session.create(tmp_path / "s", robot)
    assert s.describe()["task"]["signals"][0]["columns"] == 6
    p = s.ask()
    n = len(p["plan"]["t"])
    assert p["plan"]["y"].shape == (n, 7)
    error = np.tile([0.0, 0.01, 0.0, 0.0, 0.0, 0.02], (n, 1))
    s.tell(p["id"], (error**2).sum(axis=1), signals={"ilc.error": error})
    assert not np.array_equal(s.ask()["theta"], p["theta"])
