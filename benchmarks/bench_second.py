"""Benchmark of the second-order scheme on the grid and the mesh: the wall time to an accuracy, against first order.

    python benchmarks/bench_second.py [--target 1e-3] [--fine 0.005] [--cases square disk 1d]

The unit square with a central ball (f = 1 on B((0.5, 0.5), 0.1), α = β = γ = 1) on the grid,
the unit disk with the stable inlet (f = 0.2 on B(0, 0.3)) on its triangulation, and the paper's
Table 1 case in 1D (f = 0.1 on [0.45, 0.55]). For each scheme (the first-order ``conservative``
and ``second``) the evolution from the empty silo runs, under the stop rule at tol = 1e-5, at
h = 1/10, 1/20, 1/40, … (the disk: 0.2, 0.1, 0.05, …) until its stopped state is within the
target of the reference — the true finite elements on a fine mesh (square), the exact solution
(disk, 1D) — in max norm of U (min U = 0); the wall time of that run, its h, its steps and
stopping time are printed, and the ratio first/second of the wall times (the runs' automatic
stability check at the stop switched off unless ``--with-check``: it is an analysis of the
stopped state, not the scheme's cost). The compiled kernels are compiled before the clock
starts. Expected run time: a few minutes (the square's reference and the first-order disk take
most of it).

Every figure is measured in this run, on this machine; run it on a quiet machine.
"""

import argparse
import functools
import time

import numpy as np

import siloheap as sh
from siloheap.analyses.compare import fe_at_points
from siloheap.evolution import loop, trackers
from siloheap.solutions.exact import exact_at

SCHEMES = ("conservative", "second")
SPACINGS = (1 / 10, 1 / 20, 1 / 40, 1 / 80, 1 / 160)
SPACINGS_1D = (1 / 25, 1 / 50, 1 / 100, 1 / 200, 1 / 400, 1 / 800)
SPACINGS_DISK = (0.2, 0.1, 0.05, 0.025, 0.0125, 0.00625)
CASES = ("square", "disk", "1d")
TOL = 1e-5


def square(h, scheme):
    options = sh.EvolutionOptions(tol=TOL, scheme=scheme, t_max=2000.0)
    return sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=h, evolution=options)


def interval(h, scheme):
    options = sh.EvolutionOptions(tol=TOL, scheme=scheme, t_max=2000.0)
    return sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 0.1)], h=h, evolution=options)


def disk(h, scheme):
    options = sh.EvolutionOptions(tol=TOL, scheme=scheme, t_max=2000.0)
    return sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.0, 0.0], 0.3, 0.2)], h=h, evolution=options)


def error(run, reference):
    """‖U − u‖∞ at the run's nodes, both with min 0; reference(points) gives U there."""
    u = np.asarray(run.profile, dtype=float)
    U = reference(run.points)
    return float(np.abs((u - u.min()) - (U - np.nanmin(U))).max())


def without_check():
    """The loop's stability check at the stop switched off: the scheme's own time is what is compared.

    (The check linearises the stopped state on grids of up to STABILITY_CHECK_MAX_NODES nodes and
    scans the eigen-solver's windows: on the square at h = 0.025 about 1 s for the first-order
    Jacobian and 20 s for the second-order one, whose stencil is wider and whose windows reach
    higher frequencies; `--with-check` includes it.)
    """
    loop.StabilityCheck = functools.partial(trackers.StabilityCheck, max_nodes=0)


def to_accuracy(make_case, spacings, scheme, reference, target):
    """The first h of spacings whose stopped run is within target: (h, seconds, error, run) or None."""
    for h in spacings:
        case = make_case(h, scheme)
        start = time.perf_counter()
        run = sh.evolve(case)
        seconds = time.perf_counter() - start
        err = error(run, reference)
        print(f"    {scheme:>12s} h = {h:<8.4g} error {err:.3e}  t_stop {run.t:7.2f}  {run.steps:7d} steps  "
              f"{seconds:7.2f} s  {run.meta['stop']}", flush=True)  # fmt: skip
        if err <= target:
            return h, seconds, err, run
    return None


def compare(name, make_case, spacings, reference, target):
    print(f"{name}: wall time to ‖U − u‖∞ ≤ {target:g}")
    found = {scheme: to_accuracy(make_case, spacings, scheme, reference, target) for scheme in SCHEMES}
    first, second = found["conservative"], found["second"]
    if first is None or second is None:
        print("  not reached by one of the schemes on these grids")
        return
    print(f"  first order h = {first[0]:.4g}: {first[1]:.2f} s; second order h = {second[0]:.4g}: {second[1]:.2f} s; "
          f"ratio first/second = {first[1] / second[1]:.1f}")  # fmt: skip


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", type=float, default=1e-3, help="‖U − u‖∞ to reach (default 1e-3)")
    parser.add_argument("--target-1d", type=float, default=1e-5, help="the same in 1D (default 1e-5)")
    parser.add_argument("--fine", type=float, default=0.005, help="the reference mesh's h (default 0.005)")
    parser.add_argument("--with-check", action="store_true", help="time the stop's stability check too")
    parser.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES), help="which cases (default all)")
    args = parser.parse_args()
    if not args.with_check:
        without_check()
    print("the runs' stability check at the stop is " + ("timed with them" if args.with_check else "switched off"))
    for scheme in SCHEMES:  # compile before timing
        sh.evolve(square(0.25, scheme))
        sh.evolve(interval(0.1, scheme))
        sh.evolve(disk(0.3, scheme))
    if "square" in args.cases:
        start = time.perf_counter()
        fe = sh.similarity(
            sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=args.fine), "fe"
        )
        print(f"reference: true finite elements at h = {args.fine:g} ({len(fe.points)} nodes), "
              f"{time.perf_counter() - start:.1f} s")  # fmt: skip
        compare("square", square, SPACINGS, lambda points: fe_at_points(fe, points)[0], args.target)
    if "disk" in args.cases:
        exact_disk = disk(0.1, "conservative")
        compare("unit disk on the triangulation, f = 0.2 on B(0, 0.3)", disk, SPACINGS_DISK,
                lambda points: exact_at(exact_disk, points)[0], args.target)  # fmt: skip
    if "1d" in args.cases:
        exact_case = interval(0.01, "conservative")
        compare("1D Table 1 case", interval, SPACINGS_1D, lambda points: exact_at(exact_case, points)[0],
                args.target_1d)  # fmt: skip


if __name__ == "__main__":
    main()
