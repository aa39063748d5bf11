"""Benchmark of the 2D evolution: the fused kernel against its numpy twin and against the
memory bandwidth of this machine, and the wall time to similarity.

    python benchmarks/bench_fd.py

Measured in one run, on this machine:

* a STREAM-like triad a = b + s·c (parallel, numba, 2·10⁷ doubles) gives the
  bandwidth B; the kernel moves at least 41 bytes per node update (reads u, v, f
  as doubles and the mask as a byte, writes u and v), so B/41 node updates per
  second is its memory-bandwidth bound;
* node updates per second of the compiled step and of the numpy twin on 201² and
  1001² grids, in a state of a real run;
* the wall time of the whole run to the similarity criterion on the 201² unit
  square with the central ball f = 1 on B((0.5, 0.5), 0.1), with the compiled
  kernel and with the numpy twin (a plain numpy explicit scheme) in the same loop.

Targets: the compiled kernel at ≥ 60 % of the bandwidth bound at 1001², and ≥ 10× the
numpy scheme to similarity. Expected run time: about 2 minutes.
"""

import time

import numba
import numpy as np

import siloheap as sh
from siloheap.solvers.trackers import Tracker

#: Bytes a node update must move: u, v, f read (doubles), mask read (byte), u, v written.
BYTES_PER_UPDATE = 3 * 8 + 1 + 2 * 8
TRIAD_SIZE = 20_000_000


@numba.njit(parallel=True)
def _triad(a, b, c, s):
    for i in numba.prange(a.size):
        a[i] = b[i] + s * c[i]


def triad_bandwidth(repeats=20):
    """Bytes per second of the triad a = b + s c (24 bytes an element, as STREAM counts)."""
    a, b, c = np.zeros(TRIAD_SIZE), np.ones(TRIAD_SIZE), np.ones(TRIAD_SIZE)
    _triad(a, b, c, 3.0)
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        _triad(a, b, c, 3.0)
        best = min(best, time.perf_counter() - start)
    return 24 * TRIAD_SIZE / best


def square_case(n, **options):
    return sh.Case(
        silo=sh.Rectangle((1.0, 1.0)),
        source=[sh.Ball([0.5, 0.5], 0.1, 1.0)],
        h=1.0 / (n - 1),
        evolution=sh.EvolutionOptions(**options),
    )


def running_state(case, t):
    """The state of the case's run at time t (a heap with slopes and a rolling layer)."""
    keep = {}

    class Keep(Tracker):
        def handle(self, evolution, state):
            keep["state"] = state

    sh.evolve(case, case.evolution.replace(t_max=t), trackers=[Keep()])
    return keep["state"]


def kernel_rate(evolution, state, seconds=2.0):
    """Node updates per second of repeated steps from the state (best of batches)."""
    stepper = evolution.stepper
    u, v = state.u.copy(), state.v.copy()
    u1, v1 = np.empty_like(u), np.empty_like(v)
    dt = evolution.options.safety / state.rate
    stepper.step(u, v, 0.0, dt, u1, v1)
    best, spent, batch = np.inf, 0.0, 1
    while spent < seconds:
        start = time.perf_counter()
        for _ in range(batch):
            stepper.step(u, v, 0.0, dt, u1, v1)
        elapsed = time.perf_counter() - start
        spent += elapsed
        best = min(best, elapsed / batch)
        batch = min(2 * batch, 64)
    return stepper.n_active / best


def main():
    bandwidth = triad_bandwidth()
    bound = bandwidth / BYTES_PER_UPDATE
    print(f"threads: {numba.get_num_threads()}")
    print(
        f"triad bandwidth: {bandwidth / 1e9:.2f} GB/s -> bound {bound:.3e} node-updates/s at {BYTES_PER_UPDATE} B each"
    )
    for n in (201, 1001):
        case = square_case(n)
        evolution = sh.Evolution(case)
        state = running_state(case, 0.5 if n > 500 else 2.0)
        fast = kernel_rate(evolution, state)
        slow = kernel_rate(sh.Evolution(case, case.evolution.replace(backend="numpy")), state, seconds=3.0)
        print(
            f"{n}²: numba {fast:.3e} node-updates/s = {fast / bound:.0%} of the bound; "
            f"numpy twin {slow:.3e}; ratio {fast / slow:.1f}"
        )
    case = square_case(201)
    timings = {}
    for backend in ("numba", "numpy"):
        start = time.perf_counter()
        run = sh.evolve(case, case.evolution.replace(backend=backend))
        timings[backend] = time.perf_counter() - start
        print(f"201² to similarity ({backend}): t = {run.t:.2f}, {run.steps} steps, {timings[backend]:.1f} s")
    print(f"speed-up to similarity: {timings['numpy'] / timings['numba']:.1f}x (target ≥ 10x)")


if __name__ == "__main__":
    main()
