"""Benchmark of the paper's finite-element similarity solve on a disk, from 10⁴ to 10⁶ nodes.

    python benchmarks/bench_fem.py [--max-nodes 1e6] [--busy]

Each size runs in a fresh process, end to end as a user runs it — mesh, load, the two
Neumann solves, the .npz output — and reports its wall time, the time of each stage
and the peak memory (resident set) of the process. The growth exponent of time and
memory is the least-squares slope in log-log. Then the same process solves again on
the same silo and h with another source (a repeated solve: the mesh, the Laplacian and
its AMG hierarchy come from the cache of :mod:`siloheap.solutions.paper`) and reports that
solve's stages. Target: the 10⁶-node disk in under 30 s on 2 cores. Expected run
time: about two minutes.
"""

import argparse
import json
import subprocess
import sys
import tempfile

import numpy as np

#: Nodes per unit area of the meshes, times h² (measured: mean edge h, 1.23/h²).
NODE_DENSITY = 1.23

CHILD = r"""
import json, resource, sys, time
start = time.perf_counter()
import siloheap as sh
from siloheap.solutions.paper import solve_similarity
h, out = float(sys.argv[1]), sys.argv[2]
case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.0, 0.0], 0.3, 1.0)], h=h)
result = solve_similarity(case)
clock = time.perf_counter()
result.save(out)
timings = dict(result.meta["timings"], save=time.perf_counter() - clock)
seconds = time.perf_counter() - start
clock = time.perf_counter()
again = solve_similarity(case.replace(source=[sh.Ball([0.2, 0.1], 0.2, 2.0)]))
print(json.dumps({
    "nodes": result.meta["nodes"],
    "seconds": seconds,
    "timings": timings,
    "solver": result.meta["solver"],
    "again": dict(again.meta["timings"], total=time.perf_counter() - clock),
    "rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
}))
"""


def run(nodes, workdir):
    # h must divide the disk's bounding box (the case's grid is checked too).
    h = 2.0 / round(2.0 / np.sqrt(NODE_DENSITY * np.pi / nodes))
    out = subprocess.run(
        [sys.executable, "-c", CHILD, repr(h), f"{workdir}/disk.npz"], check=True, capture_output=True, text=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-nodes", type=float, default=1e6)
    parser.add_argument("--busy", action="store_true", help="beside one busy background process")
    args = parser.parse_args(argv)
    from bench_threads import busy_process  # benchmarks/ is the script's directory

    with busy_process(int(args.busy)):
        if args.busy:
            print("-- beside one busy background process")
        table(args)


def table(args):
    """Run and print every size up to args.max_nodes."""
    sizes = [n for n in (1e4, 3e4, 1e5, 3e5, 1e6) if n <= args.max_nodes]
    rows = []
    with tempfile.TemporaryDirectory() as workdir:
        run(1e3, workdir)  # warm the file cache and the compiled kernels
        columns = ("nodes", "total s", "mesh", "load", "psi", "u", "save", "AMG it", "peak GB", "| again", "mesh",
                   "load", "psi", "u")  # fmt: skip
        print(" ".join(f"{c:>{w}}" for c, w in zip(columns, (9, 8, 6, 6, 6, 6, 6, 7, 8, 8, 6, 6, 6, 6))))
        for n in sizes:
            r = run(n, workdir)
            t = r["timings"]
            iterations = "/".join(str(s.get("iterations", "-")) for s in r["solver"].values())
            a = r["again"]
            print(
                f"{r['nodes']:>9d} {r['seconds']:>8.2f} {t['mesh']:>6.2f} {t['load']:>6.2f} {t['psi']:>6.2f} "
                f"{t['u']:>6.2f} {t['save']:>6.2f} {iterations:>7} {r['rss_gb']:>8.3f} | {a['total']:>6.2f} "
                f"{a['mesh']:>6.2f} {a['load']:>6.2f} {a['psi']:>6.2f} {a['u']:>6.2f}",
                flush=True,
            )
            rows.append(r)
    nodes = np.array([r["nodes"] for r in rows], dtype=float)
    big = nodes >= 1e5
    if big.sum() >= 2:
        seconds = np.array([r["seconds"] for r in rows])
        memory = np.array([r["rss_gb"] for r in rows])
        print(f"growth exponent (n ≥ 1e5): time {np.polyfit(np.log(nodes[big]), np.log(seconds[big]), 1)[0]:.2f}, "
              f"memory {np.polyfit(np.log(nodes[big]), np.log(memory[big]), 1)[0]:.2f}")  # fmt: skip
    largest = rows[-1]
    print(f"largest: {largest['nodes']} nodes end to end in {largest['seconds']:.1f} s (target < 30 s)")


if __name__ == "__main__":
    main()
