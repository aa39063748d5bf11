"""Benchmark of a sweep: the wall time on a LocalCluster against the same points in this process.

    python benchmarks/bench_sweep.py [--points 8] [--h 0.01] [--workers N] [--housekeeping]

The points are true finite-element similarity solutions of the unit square with a central
inlet, one α each (about 10⁴ nodes at h = 0.01: a second or more per point on one core).
The sweep runs three times into fresh stores: serially (``scheduler="serial"``), then on a
LocalCluster of one-thread worker processes (as many as the cores allowed, or --workers);
the cluster's start is timed apart and included in the ratio; then once more on a
LocalCluster that the sweep starts itself, as ``siloheap sweep`` does (the cluster starting
while the client makes the store). The stores must be identical. Prints the seconds per
point, the wall times and the ratios LocalCluster /
serial (the target on 2 cores: ≤ 0.6), and the warm-up W of a fresh process (its first
point less its second: the imports and the first solve's setup, paid once by the serial run
and once by every worker side by side), with the ratio it allows, (W + Nt/p)/(W + Nt) for
N points of t seconds on p workers (docs/sweeps.md), and the machine's own ceiling: the
same points dealt to p plain processes side by side, no Dask, against one process. Run it on
a quiet machine: the ratio is the machine's, not the package's, when other processes hold the cores.
With ``--housekeeping`` it runs instead the sweep on started LocalClusters with Dask's own
housekeeping (ticks, monitors, work stealing at their defaults) and with the package's
(``siloheap.analyses.sweep.WORKER_CONFIG``), in turns, against one serial run, idle and then
beside one busy process. Expected run
time: about 2 × points × the time of one point, two clusters' starts, and three points
more for W.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from siloheap.analyses.sweep import local_cluster, run_sweep
from siloheap.analyses.sweepfile import sweep_from_dict
from siloheap.threads import available_cores


def square_sweep(points, h):
    """``points`` similarity solutions of the square, α from 0.5 to 2."""
    return sweep_from_dict({
        "case": {
            "silo": {"shape": "rectangle", "size": [1.0, 1.0]},
            "source": [{"kind": "ball", "center": [0.5, 0.5], "radius": 0.1, "intensity": 1.0}],
            "grid": {"h": h},
        },
        "analysis": "similarity",
        "outputs": ["c", "max_U", "max_V", "newton_iterations"],
        "axes": {"material.alpha": {"start": 0.5, "stop": 2.0, "num": points}},
    })  # fmt: skip


#: A fresh process times its first point and its second (the same case): the difference is its warm-up.
WARM_UP = """
import json, sys, time
from siloheap.analyses.sweep import run_point
data, names = json.loads(sys.argv[1]), ["c"]
times = []
for _ in range(2):
    clock = time.perf_counter()
    run_point((0,), data, "similarity", {}, names)
    times.append(time.perf_counter() - clock)
print(json.dumps(times))
"""


#: The same points without Dask: one plain process runs the points it is given, one after another.
PLAIN = """
import json, sys
from siloheap.analyses.sweep import run_point
for data in json.loads(sys.argv[1]):
    run_point((0,), data, "similarity", {}, ["c"])
"""


def plain_processes(sweep, processes):
    """Wall time of the sweep's points dealt round-robin to ``processes`` plain processes run side by side."""
    from siloheap.analyses.sweep import WORKER_ENV

    cases = [sweep.case_at(index) for index in sweep.indices()]
    clock = time.perf_counter()
    running = [
        subprocess.Popen([sys.executable, "-c", PLAIN, json.dumps(cases[k::processes])], env={**os.environ, **WORKER_ENV})
        for k in range(processes)
    ]
    if any(process.wait() for process in running):
        raise RuntimeError("a plain process failed")
    return time.perf_counter() - clock


def warm_up(sweep):
    """The first and the second time of the sweep's first point in a fresh process of one thread."""
    from siloheap.analyses.sweep import WORKER_ENV

    out = subprocess.run(
        [sys.executable, "-c", WARM_UP, json.dumps(sweep.case_at(sweep.indices()[0]))],
        capture_output=True, text=True, check=True, env={**os.environ, **WORKER_ENV},
    )  # fmt: skip
    return json.loads(out.stdout)


def idle_cpu(cluster, seconds=10.0):
    """CPU seconds this process (client and scheduler) and each worker process take in ``seconds`` of idling."""
    import psutil
    from distributed import Client

    with Client(cluster) as client:
        client.run(lambda: None)  # every worker up
        me = psutil.Process()
        processes = [me] + [p for p in me.children(recursive=True) if p.pid in set(client.run(os.getpid).values())]
        before = [sum(p.cpu_times()[:2]) for p in processes]
        time.sleep(seconds)
        used = [sum(p.cpu_times()[:2]) - b for p, b in zip(processes, before)]
    return f"client and scheduler {used[0]:.2f} s, workers " + ", ".join(f"{u:.2f}" for u in used[1:]) + \
        f" s of CPU in {seconds:g} s"


def housekeeping(sweep, workers, repeats=2):
    """The sweep on started LocalClusters with Dask's housekeeping and with the package's, in turns, against serial.

    Dask's: the settings of ``local_cluster`` before (only its profiler off); the package's:
    :data:`siloheap.analyses.sweep.WORKER_CONFIG` (ticks, monitors and work stealing slowed or off).
    """
    from siloheap.analyses import sweep as module

    settings = {"Dask's": {"distributed.worker.profile.enabled": False}, "the package's": dict(module.WORKER_CONFIG)}
    for name, config in settings.items():  # the CPU a started cluster takes doing nothing
        module.WORKER_CONFIG = config
        cluster = local_cluster(workers)
        try:
            print(f"{name:>14s} housekeeping, the cluster idle: {idle_cpu(cluster)}")
        finally:
            cluster.close()
    module.WORKER_CONFIG = settings["the package's"]
    work = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        for label, busy in (("idle", None), ("beside one busy process", "while True: pass")):
            process = subprocess.Popen([sys.executable, "-c", busy]) if busy else None
            try:
                clock = time.perf_counter()
                run_sweep(sweep, work / f"serial-{len(label)}.zarr", scheduler="serial")
                serial = time.perf_counter() - clock
                times = {name: [] for name in settings}
                for repeat in range(repeats):
                    for k, (name, config) in enumerate(settings.items()):
                        module.WORKER_CONFIG = config
                        cluster = local_cluster(workers)
                        try:
                            clock = time.perf_counter()
                            store = work / f"{k}-{repeat}-{len(label)}.zarr"
                            run_sweep(sweep, store, scheduler=cluster.scheduler_address)
                            times[name].append(time.perf_counter() - clock)
                        finally:
                            cluster.close()
                module.WORKER_CONFIG = settings["the package's"]
                print(f"{label}: serial {serial:.2f} s")
                for name, seconds in times.items():
                    ratios = ", ".join(f"{t / serial:.3f}" for t in seconds)
                    print(f"  {name:>14s} housekeeping: {', '.join(f'{t:.2f}' for t in seconds)} s, ratio {ratios}")
            finally:
                if process is not None:
                    process.kill()
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=8, help="points of the sweep (default 8)")
    parser.add_argument("--h", type=float, default=0.01, help="mesh size (default 0.01)")
    parser.add_argument("--workers", type=int, help="LocalCluster processes (default: the cores allowed)")
    parser.add_argument("--housekeeping", action="store_true",
                        help="instead: Dask's own housekeeping against the package's (sweep.WORKER_CONFIG), "
                             "interleaved, idle and beside one busy process")  # fmt: skip
    args = parser.parse_args(argv)
    if args.housekeeping:
        return housekeeping(square_sweep(args.points, args.h), args.workers or available_cores())
    import xarray as xr
    import zarr  # noqa: F401 - the client's store library, imported before either run is timed

    sweep = square_sweep(args.points, args.h)
    workers = args.workers or available_cores()
    work = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        clock = time.perf_counter()
        run_sweep(sweep, work / "serial.zarr", scheduler="serial")
        serial = time.perf_counter() - clock

        clock = time.perf_counter()
        cluster = local_cluster(workers)
        started = time.perf_counter() - clock
        address = cluster.scheduler_address
        try:
            clock = time.perf_counter()
            summary = run_sweep(sweep, work / "local.zarr", scheduler=address)
            on_cluster = time.perf_counter() - clock
        finally:
            cluster.close()
        clock = time.perf_counter()
        run_sweep(sweep, work / "whole.zarr", scheduler="local", workers=workers)
        whole = time.perf_counter() - clock
        reference = xr.open_zarr(work / "serial.zarr").load()
        same = all(reference.identical(xr.open_zarr(work / name).load()) for name in ("local.zarr", "whole.zarr"))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    first, second = warm_up(sweep)
    alone, side_by_side = plain_processes(sweep, 1), plain_processes(sweep, workers)
    per_point = serial / args.points
    print(f"{args.points} points, h = {args.h:g}, {summary.workers} worker processes of one thread")
    print(f"  serial                      {serial:8.2f} s   ({per_point:.2f} s per point, its fixed costs included)")
    print(f"  LocalCluster start          {started:8.2f} s")
    print(f"  LocalCluster sweep          {on_cluster:8.2f} s")
    print(f"  LocalCluster of the sweep   {whole:8.2f} s   (started by it, as by `siloheap sweep`)")
    print(f"  ratio LocalCluster / serial: {(started + on_cluster) / serial:.3f} "
          f"(without the start: {on_cluster / serial:.3f}; started by the sweep: {whole / serial:.3f})")  # fmt: skip
    print(f"  stores identical: {same}")
    w, p, n, t = max(first - second, 0.0), summary.workers, args.points, second
    bound = (w + n * t / p) / (w + n * t)
    print(f"  a point in a warm process {t:.2f} s; the warm-up of a fresh process {w:.2f} s"
          f" (its first point {first:.2f} s)")  # fmt: skip
    print(f"  the ratio that warm-up allows without the start, (W + Nt/p)/(W + Nt): {bound:.3f}")
    print(f"  the machine's own ceiling: the points in {workers} plain processes side by side (no Dask) "
          f"{side_by_side:.2f} s against {alone:.2f} s in one: {side_by_side / alone:.3f}")  # fmt: skip
    if second < 1.0:
        print("  (points under 1 s: take a smaller --h for the issue's figure)")


if __name__ == "__main__":
    main()
