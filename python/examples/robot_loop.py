"""The robot loop from Python on a stand-in robot: each joint a first-order lag of 50 ms,
joint 2 sagging 1 cm. Replace `execute` with your robot."""
import json
import tempfile

import numpy as np
import direx

t = np.linspace(0.0, 2.0, 201)
s = t / 2.0
reach = np.column_stack([0.3, 0.2]) * (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None]
dmp = direx.Dmp.fit(t, reach, kernels=20)


def execute(plan_t, command, tau=0.05, sag=np.array([0.0, -0.01]), step=1e-4):
    """A lagging, sagging robot at 0.1 ms; the measured position at each plan sample."""
    y = command[0] + sag
    out = [y.copy()]
    for k in range(1, len(plan_t)):
        for _ in range(int(round((plan_t[k] - plan_t[k - 1]) / step))):
            y += step * (command[k] + sag - y) / tau
        out.append(y.copy())
    return np.array(out)


with tempfile.TemporaryDirectory() as d:
    session = direx.Session.create(d + "/lab", direx.task("external", dmp=json.loads(dmp.to_json())))
    for trial in range(1, 11):
        p = session.ask()
        measured = execute(p["plan"]["t"], p["plan"]["y"])
        error = p["reference"]["y"] - measured
        session.tell(p["id"], (error**2).sum(axis=1), signals={"ilc.error": error})
        print(f"trial {trial:2d} ({p['exploration']}): RMS error {1e3 * np.sqrt((error**2).mean()):.2f} mm")
