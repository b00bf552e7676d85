"""A task written in Python, learned by PI² on a DMP: pass (0.2, 0.1) half-way."""
import numpy as np
import direx


class Reach:
    def run(self, plan):
        costs = 1e-6 * (plan["ydd"] ** 2).sum(axis=1)
        mid = len(costs) // 2
        costs[mid] += 1e3 * ((plan["y"][mid] - [0.2, 0.1]) ** 2).sum()
        return {"costs": costs, "terminal": 0.0}


t = np.linspace(0.0, 1.0, 101)
s = t
demo = np.column_stack([0.3, 0.2]) * (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None]
task = direx.PythonTask(Reach(), direx.Dmp.fit(t, demo, kernels=8), sigma=5.0)
result = direx.run(task, ["pi2"], series=3, iterations=60, n_best=5)
mean = result["runs"][0]["mean"]
print(f"mean policy cost: {mean[0]:.4g} at trial 1, {mean[-1]:.4g} at trial 60")
