"""Benchmark of the true similarity solution against the paper's construction.

    python benchmarks/bench_newton.py [--max-nodes 1e6] [--threads 1]
    python benchmarks/bench_newton.py --accuracy

Timing: a unit disk with an off-centre ball (f = 1 on B((0.4, 0.1), 0.25)), at about
10⁴, 10⁵ and 10⁶ nodes. Each run is a fresh process, end to end as a user runs it: the
paper's construction (``solve_similarity``: mesh, load, two Neumann solves) and the true
solution (``solve_true_similarity``: mesh, load, the warm start — the paper's
construction, or from 5·10⁴ nodes on the true solution of a 4× coarser mesh — and the
Newton steps), with the wall time of each stage, the Newton steps, the CG iterations
and the peak memory. ``--threads`` sets the BLAS threads of the children (default 1:
on a shared 2-core machine multithreaded BLAS made the same runs up to 5 times
slower). Target: the 10⁶-node true solution in under 60 s. Expected run time: 5–10
minutes.

Accuracy (``--accuracy``): the tables of docs/true-similarity.md §6 — on the annulus,
the L-shape, the ellipse and a non-convex polygon with an off-centre ball, the
difference between the two methods, the residual of the continuous equation
(docs/true-similarity.md §5) of each and its fitted order, the paper's exchange
residual and the Newton steps. Expected run time: 3 minutes.
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

#: Nodes per unit area of the meshes, times h² (measured: mean edge h, 1.23/h²).
NODE_DENSITY = 1.23

CHILD = r"""
import json, resource, sys, time
start = time.perf_counter()
import siloheap as sh
from siloheap.solutions.paper import solve_similarity
from siloheap.solutions.true import solve_true_similarity
h, method = float(sys.argv[1]), sys.argv[2]
case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.4, 0.1], 0.25, 1.0)], h=h)
if method == "paper":
    result = solve_similarity(case)
    newton = {}
else:
    result = solve_true_similarity(case, start="paper" if method == "true-paper-start" else "auto")
    info = result.meta["newton"]
    newton = {"steps": info["iterations"], "cg": info["linear_iterations"], "start": result.meta["start"]["kind"],
              "decrement": info["decrement"], "solver": info["solver"]}
print(json.dumps({
    "method": method,
    "nodes": result.meta["nodes"],
    "seconds": time.perf_counter() - start,
    "timings": result.meta["timings"],
    "newton": newton,
    "rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
}))
"""


def run(nodes, method, threads):
    h = 2.0 / round(2.0 / np.sqrt(NODE_DENSITY * np.pi / nodes))
    env = dict(os.environ)
    if threads:
        for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env[name] = str(threads)
    load_before = os.getloadavg()[0]
    out = subprocess.run(
        [sys.executable, "-c", CHILD, repr(h), method], check=True, capture_output=True, text=True, env=env
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result["load"] = (load_before, os.getloadavg()[0])
    return result


def timing(max_nodes, threads, paper_start):
    sizes = [n for n in (1e4, 1e5, 1e6) if n <= max_nodes]
    methods = ["paper", "true"] + (["true-paper-start"] if paper_start else [])
    run(1e3, "true", threads)  # warm the file cache
    columns = ("nodes", "method", "total s", "mesh", "load", "start", "solves", "newton", "steps", "CG its",
               "peak GB", "loadavg")  # fmt: skip
    widths = (9, 17, 8, 6, 6, 6, 6, 7, 6, 22, 8, 10)
    print(" ".join(f"{c:>{w}}" for c, w in zip(columns, widths)), flush=True)
    rows = []
    for n in sizes:
        for method in methods:
            r = run(n, method, threads)
            t = r["timings"]
            if method == "paper":
                solves, start, newton, steps, cg = t["psi"] + t["u"], 0.0, 0.0, "-", "-"
            else:
                solves, start, newton = 0.0, t["start"], t["newton"]
                steps = f"{r['newton']['steps']}"
                cg = "/".join(str(k) for k in r["newton"]["cg"]) if r["newton"]["solver"] == "amg" else "direct"
            print(
                f"{r['nodes']:>9d} {method:>17} {r['seconds']:>8.2f} {t['mesh']:>6.2f} {t['load']:>6.2f} "
                f"{start:>6.2f} {solves:>6.2f} {newton:>7.2f} {steps:>6} {cg:>22} {r['rss_gb']:>8.3f} "
                f"{r['load'][0]:>4.1f}/{r['load'][1]:<4.1f}",
                flush=True,
            )
            rows.append(r)
    largest = [r for r in rows if r["method"] == "true"][-1]
    print(f"largest true solve: {largest['nodes']} nodes end to end in {largest['seconds']:.1f} s (target < 60 s)")


#: The silos of the accuracy tables: (name, silo arguments, ball centre); ball radius 0.15, intensity 2.
ACCURACY_CASES = (
    ("annulus", ("Annulus", (1.0, 0.3)), (0.6, 0.2)),
    ("L-shape", ("LShape", (1.0,)), (0.25, 0.7)),
    ("ellipse", ("Ellipse", ((1.0, 0.6),)), (0.4, 0.2)),
    ("polygon", ("Polygon", ([[0, 0], [2, 0], [2, 1], [1, 0.4], [0, 1]],)), (1.5, 0.5)),
)
ACCURACY_H = (0.05, 0.025, 0.0125)


def accuracy():
    import siloheap as sh
    from siloheap.discretisations.mesh import mesh_silo
    from siloheap.solutions import residuals, true as newton
    from siloheap.solutions.paper import solve_similarity

    print("| silo | h | nodes | ‖ΔU‖∞ (min 0) | ‖ΔU‖∞ (mean 0) | ‖ΔV‖∞ (cells) | ‖ΔV‖₁/|Ω| | paper exchange max / mean "
          "| residual true | residual paper | Newton steps (δ₀) | max slope true / paper |")  # fmt: skip
    print("|" + " --- |" * 12)
    orders = []
    for name, (kind, args), centre in ACCURACY_CASES:
        silo = getattr(sh, kind)(*args)
        tests = residuals.SmoothTests(silo)
        res_t, res_p = [], []
        for h in ACCURACY_H:
            case = sh.Case(silo=silo, source=[sh.Ball(list(centre), 0.15, 2.0)], h=h)
            mesh = mesh_silo(silo, h)
            true = newton.solve_true_similarity(case, mesh=mesh)
            paper = solve_similarity(case, mesh=mesh)
            ones = mesh.basis_integrals()
            dU = true.U - paper.U
            dU_mean = dU - ones @ dU / ones.sum()
            dV = true.V_cells - paper.V_cells
            ex = true.meta["residuals"]["paper_exchange"]
            rt = residuals.smooth_residual(mesh, true.U, case.source, case.material, tests)
            rp = residuals.smooth_residual(mesh, paper.U, case.source, case.material, tests)
            res_t.append(rt)
            res_p.append(rp)
            info = true.meta["newton"]
            slope_t = np.linalg.norm(mesh.gradient(true.U), axis=1).max()
            slope_p = np.linalg.norm(mesh.gradient(paper.U), axis=1).max()
            print(
                f"| {name} | {h:g} | {mesh.n} | {np.abs(dU).max():.4f} | {np.abs(dU_mean).max():.4f} | "
                f"{np.abs(dV).max():.3f} | {mesh.measure @ np.abs(dV) / mesh.area:.4f} | "
                f"{ex['max']:.2f} / {ex['l1']:.3f} | {rt:.2e} | {rp:.2e} | "
                f"{info['iterations']} ({info['decrements'][0]:.1e}) | {slope_t:.3f} / {slope_p:.3f} |",
                flush=True,
            )
        logh = np.log(ACCURACY_H)
        orders.append((name, np.polyfit(logh, np.log(res_t), 1)[0], np.polyfit(logh, np.log(res_p), 1)[0]))
    print()
    print("| silo | fitted order, true | fitted order, paper |")
    print("| --- | --- | --- |")
    for name, a, b in orders:
        print(f"| {name} | {a:.2f} | {b:.2f} |")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-nodes", type=float, default=1e6)
    parser.add_argument("--threads", type=int, default=1, help="BLAS threads of the children (0: leave as is)")
    parser.add_argument("--paper-start", action="store_true", help="also time the true solution from the paper's start")
    parser.add_argument("--accuracy", action="store_true", help="print the accuracy tables instead")
    args = parser.parse_args()
    clock = time.perf_counter()
    if args.accuracy:
        accuracy()
    else:
        timing(args.max_nodes, args.threads, args.paper_start)
    print(f"(benchmark wall time {time.perf_counter() - clock:.0f} s)")


if __name__ == "__main__":
    main()
