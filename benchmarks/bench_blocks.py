"""Benchmark of blocks of steps (docs/performance.md §5): the run to similarity with the steps
taken in compiled blocks (the default) against the same run one step per call, idle and beside
one busy process.

    python benchmarks/bench_blocks.py [--repeats 3] [--cases 1d-0.01 1d-0.002 2d-101 2d-201]

Cases: the unit interval with f = 1 on [0.45, 0.55] at h = 0.01 and 0.002 (the paper's 1D
runs), and the unit square with the central ball f = 1 on B((0.5, 0.5), 0.1) on 101² and
201² nodes, on one thread (so that the thread policy's choice does not enter the ratio).
The per-step run is the same evolution with one tracker that asks for every step. The two
alternate ``--repeats`` times; each line gives the median wall times, their ratio, the
steps per compiled call and whether the two runs are identical to the last bit (they must
be). Expected run time: about 3 minutes on 2 cores.
"""

import argparse
import os
import time

import numpy as np
from bench_threads import busy_process  # benchmarks/ is the script's directory

import siloheap as sh
from siloheap.evolution.grid.stepper import GridStepper
from siloheap.evolution.trackers import Tracker


class EveryStep(Tracker):
    """No horizon: the loop takes every step on its own."""


def interval(h):
    return sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 1.0)], h=h)


def square(n):
    return sh.Case(
        silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=1.0 / (n - 1),
        evolution=sh.EvolutionOptions(threads=1),
    )  # fmt: skip


CASES = {"1d-0.01": interval(0.01), "1d-0.002": interval(0.002), "2d-101": square(101), "2d-201": square(201)}


def run(case, per_step):
    """(seconds, result, compiled calls) of one run."""
    calls = []
    block = GridStepper.block

    def counted(stepper, *args):
        calls.append(1)
        return block(stepper, *args)

    GridStepper.block = counted
    try:
        start = time.perf_counter()
        result = sh.evolve(case, trackers=[EveryStep()] if per_step else [])
        seconds = time.perf_counter() - start
    finally:
        GridStepper.block = block
    return seconds, result, len(calls) if not per_step else result.steps


def compare(name, label, repeats):
    case = CASES[name]
    sh.evolve(case, sh.EvolutionOptions(max_steps=300))  # compiled and warm
    times = {True: [], False: []}
    results = {}
    calls = 0
    load = os.getloadavg()[0]
    for _ in range(repeats):
        for per_step in (False, True):
            seconds, results[per_step], n = run(case, per_step)
            times[per_step].append(seconds)
            calls = n if not per_step else calls
    blocks, steps = np.median(times[False]), np.median(times[True])
    same = np.array_equal(results[False].u, results[True].u) and results[False].t == results[True].t
    result = results[False]
    print(
        f"{name:<9} {label:<4} {result.steps:>7} steps  per step {steps:>6.2f} s  blocks {blocks:>6.2f} s  "
        f"{steps / blocks:>5.2f}x  {result.steps / max(calls, 1):>6.1f} steps/call  identical {same}  "
        f"load {load:.2f}",
        flush=True,
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
    args = parser.parse_args()
    for label in ("idle", "busy"):
        with busy_process(int(label == "busy")):
            for name in args.cases:
                compare(name, label, args.repeats)


if __name__ == "__main__":
    main()
