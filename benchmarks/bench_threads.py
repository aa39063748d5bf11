"""Benchmark of the thread policy: the evolution on one thread, on a fixed two, and as chosen
automatically, on an idle machine and beside one busy process.

    python benchmarks/bench_threads.py [--n 201] [--steps N] [--sizes 501 1001] [--repeats 3]

The run to similarity on the N² unit square with the central ball f = 1 on
B((0.5, 0.5), 0.1) (13 010 steps at N = 201), three ways: ``threads=1`` (serial),
``fixed`` (every step parallel on numba's threads: the behaviour before the policy) and
``auto`` (the default, :class:`siloheap.threads.ThreadPolicy`); first idle, then
with one background process spinning (``python -c "while True: pass"``, started and
ended here). Then the same for a fixed number of steps on larger grids (``--sizes``).
Each line gives the wall time, its ratio to the last serial run and the load average when
it ran; with ``--repeats`` the serial and automatic runs alternate and their medians are
compared; the runs are identical to the last bit whatever the policy
chose (checked).

Targets: beside a busy process, ``auto`` within 1.25× of serial; idle, ``auto`` at least as
fast as the better of serial and fixed. Timings are only meaningful on an otherwise idle
machine (load average below about 1.3 on 2 cores before the run). Expected run time:
about 2 minutes on 2 cores.
"""

import argparse
import contextlib
import os
import subprocess
import sys
import time

import numba
import numpy as np
from bench_fd import square_case  # benchmarks/ is the script's directory

import siloheap as sh
from siloheap.threads import ThreadPolicy, worth_threads

MODES = ("serial", "fixed", "auto")


@contextlib.contextmanager
def busy_process(count=1):
    """``count`` background processes that spin on a core each, for the duration of the block (0: none)."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        if procs:
            time.sleep(0.5)  # let them reach the scheduler
        yield
    finally:
        for proc in procs:
            proc.kill()
            proc.wait()


def policy(mode, shape):
    work = worth_threads(shape[0] * shape[1], shape[0])
    if mode == "serial":
        return ThreadPolicy(work, threads=1)
    if mode == "fixed":
        return ThreadPolicy(work, threads=numba.config.NUMBA_NUM_THREADS)
    return ThreadPolicy(work)


def timed_run(n, mode, max_steps=None):
    """(seconds, result, policy) of one run."""
    case = square_case(n, max_steps=max_steps)
    evolution = sh.Evolution(case)
    evolution.stepper.policy = chosen = policy(mode, evolution.stepper.shape)
    if max_steps is None:
        sh.Evolution(square_case(n, max_steps=20)).run()  # compiled kernels and thread pool warm
    start = time.perf_counter()
    result = evolution.run()
    return time.perf_counter() - start, result, chosen


def compare(n, max_steps, label, repeats=1, modes=MODES):
    """Run the three modes in turn (serial and auto ``repeats`` times, interleaved, so that a
    change of the machine's load falls on both); print each run and return the medians."""
    runs = {mode: [] for mode in modes}
    results = {}
    order = [m for m in MODES if m in modes] + [m for m in ("serial", "auto") if m in modes] * (repeats - 1)
    for mode in order:
        load = os.getloadavg()[0]
        seconds, result, chosen = timed_run(n, mode, max_steps)
        runs[mode].append(seconds)
        results[mode] = result
        note = f"probes {chosen.probes}, ends on {chosen.threads}" if mode == "auto" else ""
        print(
            f"{n:>5}² {label:<6} {mode:<6} {result.steps:>6} steps {seconds:>7.2f} s "
            f"{seconds / runs['serial'][-1]:>5.2f}x serial  load {load:>4.2f}  {note}",
            flush=True,
        )
    times = {mode: float(np.median(t)) for mode, t in runs.items()}
    same = all(np.array_equal(results[m].u, results["serial"].u) for m in modes)
    if repeats > 1:
        print(f"{'':>6} {label:<6} medians: " + ", ".join(f"{m} {t:.2f} s" for m, t in times.items()))
    print(f"{'':>6} {label:<6} identical results: {same}")
    return times


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=201)
    parser.add_argument("--steps", type=int, default=None, help="stop the N² runs after this many steps")
    parser.add_argument("--sizes", type=int, nargs="*", default=[501, 1001])
    parser.add_argument("--size-steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=1, help="interleaved serial/auto runs of the N² case")
    parser.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES), help="serial must be among them")
    args = parser.parse_args(argv)
    print(f"numba threads: {numba.config.NUMBA_NUM_THREADS}, cores: {len(os.sched_getaffinity(0))}, "
          f"threading layer after a parallel step: ", end="")  # fmt: skip
    timed_run(201, "fixed", 3)
    print(numba.threading_layer())
    summary = {}
    for label in ("idle", "busy"):
        with busy_process(int(label == "busy")):
            summary[label] = compare(args.n, args.steps, label, args.repeats, args.modes)
            for n in args.sizes:
                compare(n, args.size_steps, label, 1, args.modes)
    idle, busy = summary["idle"], summary["busy"]
    if "auto" in args.modes:
        best = min(idle[m] for m in ("serial", "fixed") if m in idle)
        print(f"{args.n}² busy: auto / serial = {busy['auto'] / busy['serial']:.2f} (target ≤ 1.25); "
              f"idle: auto / best of the others = {idle['auto'] / best:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
