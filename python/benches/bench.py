"""The Python package's benchmark: each figure against the same work through the Rust API
or the CLI, measured in one run (ratios, not absolute times, are what carry over).

    python python/benches/bench.py   # after `pip install ./python` (a release build)

1. `Task.eval` of 1,000 via-point θ (one thread) against `evaluate` over the same θ in Rust
   (`cargo run --release --example bench_reference`).
2. ask + tell of PI² on the demo task from Python against the same loop in Rust: the
   overhead per trial.
3. A robot-session step (ask + tell, each one SQLite transaction) from Python against the
   same step as two `direx session` process starts.
"""

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import direx

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
N_THETA, TRIALS, STEPS = 1000, 2000, 30


def best_of(k, f):
    times = []
    for _ in range(k):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return min(times)


def main():
    task = direx.task("viapoint")
    thetas = task.theta_1 + np.random.default_rng(1).normal(0.0, 5.0, (N_THETA, 50))
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "thetas.json")
        with open(path, "w") as f:
            json.dump(thetas.tolist(), f)
        cargo = ["cargo", "run", "--quiet", "--release", "--example", "bench_reference", "--", path, str(TRIALS)]
        subprocess.run(cargo, cwd=ROOT, check=True, capture_output=True)  # build first
        rust = min((json.loads(subprocess.run(cargo, cwd=ROOT, check=True, capture_output=True, text=True).stdout) for _ in range(3)), key=lambda r: r["eval_s"])
        py_eval = best_of(3, lambda: task.eval(thetas, threads=1))
        assert abs(task.eval(thetas, threads=1)["total"].sum() - rust["eval_sum"]) <= 1e-9 * abs(rust["eval_sum"])

        demo = direx.task("demo")

        def ask_tell():
            learner = direx.Learner(demo, "pi2")
            zeros = None
            for _ in range(TRIALS):
                p = learner.ask()
                if zeros is None:
                    zeros = np.zeros(len(p["plan"]["t"]))
                learner.tell(p["id"], zeros)

        py_ask_tell = best_of(3, ask_tell)

        t = np.linspace(0.0, 1.0, 101)
        y = np.column_stack([t, 0.5 * t])
        dmp = direx.Dmp.fit(t, y, kernels=10)
        robot = direx.task("external", dmp=json.loads(dmp.to_json()))
        s = direx.Session.create(os.path.join(d, "py"), robot)
        start = time.perf_counter()
        for _ in range(STEPS):
            p = s.ask()
            n = len(p["plan"]["t"])
            s.tell(p["id"], np.zeros(n), signals={"ilc.error": np.zeros((n, 2))})
        py_step = (time.perf_counter() - start) / STEPS

        binary = os.path.join(ROOT, "target", "release", "direx")
        subprocess.run(["cargo", "build", "--quiet", "--release", "--bin", "direx"], cwd=ROOT, check=True)
        cli_dir = os.path.join(d, "cli")
        s2 = direx.Session.create(cli_dir, robot)
        del s2
        start = time.perf_counter()
        for _ in range(STEPS):
            p = json.loads(subprocess.run([binary, "session", "ask", cli_dir], check=True, capture_output=True, text=True).stdout)
            n = len(p["plan"]["time"])
            doc = json.dumps({"costs": [0.0] * n, "signals": {"ilc.error": [[0.0, 0.0]] * n}})
            subprocess.run([binary, "session", "tell", cli_dir, "--id", str(p["id"]), "--json"], input=doc, check=True, capture_output=True, text=True)
        cli_step = (time.perf_counter() - start) / STEPS

    print(f"1. eval of {N_THETA} via-point θ, one thread: Python {py_eval * 1e3:.1f} ms, Rust {rust['eval_s'] * 1e3:.1f} ms: ratio {py_eval / rust['eval_s']:.3f}")
    over = (py_ask_tell - rust["ask_tell_s"]) / TRIALS
    print(f"2. ask + tell on demo (PI²), {TRIALS} trials: Python {py_ask_tell / TRIALS * 1e6:.1f} µs/trial, Rust {rust['ask_tell_s'] / TRIALS * 1e6:.1f} µs/trial: overhead {over * 1e6:.1f} µs/trial")
    print(f"3. a session step (ask + tell): Python {py_step * 1e3:.2f} ms, two CLI processes {cli_step * 1e3:.2f} ms: ratio {cli_step / py_step:.1f}")


if __name__ == "__main__":
    sys.exit(main())
