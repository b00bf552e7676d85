#!/usr/bin/env python3
"""Rolls out the same pose DMP in direx and in movement_primitives' CartesianDMP and
prints how far apart the two trajectories are.

The two coincide in their equations when both use: α = 25, β = 6.25, the phase
exp(-α_x t/τ) with α_x = -ln 0.01, the forcing term x Σ w_i ψ_i / Σ ψ_i without goal
scaling (movement_primitives' smooth_scaling=False), the same kernels (movement_primitives'
centres and widths are copied into the direx file) and τ = the execution time. They
differ in the integrator only: direx takes explicit Euler steps (every rate at step n,
the phase by its own Euler recurrence), movement_primitives semi-implicit Euler (the
velocity first, then the position or orientation with the new velocity, the phase
exp(-α_x t_{n+1}/τ) in closed form). The differences must therefore shrink in proportion
to the step; the script prints them at two steps to show it.

Usage: python scripts/compare_movement_primitives.py path/to/direx
(needs `pip install movement-primitives`; not part of the test suite).
"""
import json
import math
import subprocess
import sys
import tempfile

import numpy as np
from movement_primitives.dmp import CartesianDMP


def quat(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def rotation_between(a, b):
    """The angle of the rotation between unit quaternions a and b, rad."""
    d = qmul(a, b * np.array([1, -1, -1, -1]))
    return 2.0 * math.atan2(np.linalg.norm(d[1:]), abs(d[0]))


def compare(direx, dt, weights, start, goal):
    dmp = CartesianDMP(execution_time=1.0, dt=dt, n_weights_per_dim=10, int_dt=dt)
    dmp.set_weights(weights.ravel())
    dmp.configure(start_y=start, goal_y=goal)
    t_ref, y_ref = dmp.open_loop(step_function="euler", quaternion_step_function="python")
    ft = dmp.forcing_term_pos
    w = weights.reshape(6, 10)
    spec = {
        "tau": 1.0,
        "alpha_z": 25.0,
        "beta_z": 6.25,
        "alpha_x": -math.log(0.01),
        "centers": list(map(float, ft.centers)),
        "widths": list(map(float, ft.widths)),
        "position": {
            "weights": w[:3].tolist(),
            "goal": list(map(float, goal[:3])),
            "start": list(map(float, start[:3])),
        },
        "orientation": {
            "weights": w[3:].tolist(),
            "goal": list(map(float, goal[3:])),
            "start": list(map(float, start[3:])),
        },
    }
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(spec, f)
        path = f.name
    out = subprocess.run(
        [direx, "dmp", "rollout", "--dmp", path, "--dt", repr(dt)],
        check=True, capture_output=True, text=True,
    ).stdout.splitlines()
    rows = np.array([[float(v) for v in line.split(",")] for line in out[1:]])
    n = min(len(rows), len(t_ref))
    assert abs(rows[n - 1, 0] - t_ref[n - 1]) < 1e-9, (rows[n - 1, 0], t_ref[n - 1])
    pos = np.max(np.abs(rows[:n, 1:4] - y_ref[:n, :3]))
    rot = max(rotation_between(rows[k, 4:8], y_ref[k, 3:]) for k in range(n))
    end_pos = np.max(np.abs(rows[n - 1, 1:4] - y_ref[n - 1, :3]))
    end_rot = rotation_between(rows[n - 1, 4:8], y_ref[n - 1, 3:])
    return n, pos, rot, end_pos, end_rot


def main():
    direx = sys.argv[1]
    rng = np.random.default_rng(1)
    weights = rng.normal(0.0, 50.0, size=(6, 10))
    start = np.concatenate([[0.0, 0.0, 0.0], quat([0.0, 0.0, 1.0], 0.3)])
    goal = np.concatenate([[0.3, 0.2, 0.1], quat([1.0, 1.0, 0.0], 1.2)])
    print("dt        samples  max |Δ position| m  max Δ orientation rad  at the end: m, rad")
    for dt in (1e-3, 1e-4):
        n, pos, rot, end_pos, end_rot = compare(direx, dt, weights, start, goal)
        print(f"{dt:<9g} {n:<8d} {pos:<19.3e} {rot:<22.3e} {end_pos:.3e}, {end_rot:.3e}")


if __name__ == "__main__":
    main()
