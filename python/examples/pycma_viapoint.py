"""pycma on the via-point task, scored by direx (pip install cma)."""
import cma
import direx

task = direx.task("viapoint")
es = cma.CMAEvolutionStrategy(task.theta_1, 40.0, {"seed": 1, "maxfevals": 3000, "verbose": -9})
while not es.stop():
    thetas = es.ask()
    es.tell(thetas, list(task.eval(thetas)["total"]))  # one parallel batch per generation
print(f"best cost {es.result.fbest:.6g} after {es.result.evaluations} evaluations")
