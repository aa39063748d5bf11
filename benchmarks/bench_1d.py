"""Benchmark of the 1D study: the run time of the convergence table, and the
node-updates per second of the compiled step against its numpy twin.

    python benchmarks/bench_1d.py

Every figure is measured in this run, on this machine (expected run time: ~30 s).
The kernels are timed on the table's finest grid (h = 0.001, 1001 nodes) in the
state the table's run reaches, and inside the full time loop.
"""

import time

import numpy as np

import siloheap as sh
from siloheap.analyses.compare import table1
from siloheap.evolution.trackers import Tracker


def best_of(repeats, func):
    """The best wall time of `repeats` calls of func (seconds)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        func()
        times.append(time.perf_counter() - start)
    return min(times)


def kernel_rate(stepper, state, steps):
    """Node updates per second of `steps` steps of a stepper from a state."""
    u, v = state.u.copy(), state.v.copy()
    u1, v1 = np.empty_like(u), np.empty_like(v)

    def run():
        a, b, c, d = u, v, u1, v1
        for _ in range(steps):
            stepper.step(a, b, 0.0, 1e-4, c, d)
            a, c = c, a
            b, d = d, b

    run()  # compile / warm up
    return steps * stepper.n_active / best_of(3, run)


def main():
    start = time.perf_counter()
    table = table1()
    table_seconds = time.perf_counter() - start
    spacings = ", ".join(f"{row['h']:g}" for row in table["rows"])
    print(f"convergence table (h = {spacings}): {table_seconds:.1f} s")
    for row in table["rows"]:
        print(f"  h = {row['h']:<7g} {row['steps']:>7d} steps  {row['seconds']:.2f} s")

    options = sh.EvolutionOptions(t_max=5.0)
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 0.1)], h=0.001, evolution=options)
    evolution = sh.Evolution(case)
    tracker = _Keep()
    evolution.run(trackers=[tracker])
    state = tracker.state

    numba_rate = kernel_rate(evolution.stepper, state, 20000)
    numpy_rate = kernel_rate(sh.Evolution(case, options.replace(backend="numpy")).stepper, state, 2000)
    print(f"1D step, {evolution.stepper.n_active} nodes:")
    print(f"  numba kernel  {numba_rate:10.3e} node-updates/s")
    print(f"  numpy twin    {numpy_rate:10.3e} node-updates/s")
    print(f"  ratio         {numba_rate / numpy_rate:10.1f}")

    for backend in ("numba", "numpy"):
        start = time.perf_counter()
        result = sh.evolve(case, options.replace(backend=backend))
        seconds = time.perf_counter() - start
        rate = result.steps * evolution.stepper.n_active / seconds
        print(f"  time loop ({backend}) to t = 5: {result.steps} steps in {seconds:.2f} s, {rate:.3e} node-updates/s")


class _Keep(Tracker):
    def handle(self, evolution, state):
        self.state = state


if __name__ == "__main__":
    main()
