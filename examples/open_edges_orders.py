"""The evolution's steady states against the exact ones on open tables: errors and fitted orders.

A uniform rain f₀ = 1 (α = β = γ = 1) on: the interval open at both ends
(u = α min(x, 1 − x), v = f₀|x − 1/2|/(βα)), open at 0 only (u = αx, v = f₀(1 − x)/(βα)),
the bay (0, 1) × (0, 0.5) open at y = 0 (u = αy, v = f₀(0.5 − y)/(βα)), the open square
(the pyramid), the disk with its rim open (u = α(1 − r), v = f₀r/(2βα)) on the grid and on
the triangulation, and
the bay (0, 2) × (0, 1) with an inner wall (u = α × the geodesic distance, fast marching).
Writes the table of docs/open-edges.md §5 (max and L¹ errors of u and v on three grids,
and the slopes of log error against log h), and the grid disk's diagnosis (§5, "the disk
on the grid"): its errors on h = 0.2 … 0.025, over the whole disk and over the compact
K = {r ≤ 0.8, |x|, |y| ≥ 0.1}, with the open nodes held at u = 0 (the scheme) and, as a
diagnosis only, held at α times their distance to the rim. Expected run time: 3 min
(quick: 15 s).

``--scheme second`` writes open_edges_orders_second.md instead: the grid's second-order scheme
(docs/open-edges.md §8) on the straight edges and the pyramid (the first four cases), compiled.
"""

from pathlib import Path

import numpy as np

from siloheap.analyses.steady import steady_orders
from siloheap.problem.case import Case

RAIN = [{"kind": "uniform", "intensity": 1.0}]
NOTCH = [[0, 0], [0.8, 0], [0.8, 0.6], [1.2, 0.6], [1.2, 0], [2, 0], [2, 1], [0, 1]]
CASES = (
    ("interval, both ends open", {"shape": "interval", "length": 1.0}, ["left", "right"], (0.1, 0.05, 0.025)),
    ("interval, open at 0", {"shape": "interval", "length": 1.0}, ["left"], (0.1, 0.05, 0.025)),
    ("bay (0,1)×(0,0.5), open at y = 0", {"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"], (0.1, 0.05, 0.025)),
    ("square, every edge open", {"shape": "rectangle", "size": [1.0, 1.0]}, ["all"], (0.1, 0.05, 0.025)),
    ("disk, rim open (grid)", {"shape": "disk", "radius": 1.0}, ["rim"], (0.2, 0.1, 0.05), "grid"),
    ("disk, rim open (mesh)", {"shape": "disk", "radius": 1.0}, ["rim"], (0.2, 0.1, 0.05), "mesh"),
    ("bay with an inner wall", {"shape": "polygon", "vertices": NOTCH}, [{"edge": 0}, {"edge": 4}], (0.2, 0.1, 0.05),
     "grid"),
)


def main(out, quick=False, scheme="conservative"):
    """Write open_edges_orders.md (open_edges_orders_second.md with ``scheme = "second"``): per case
    the errors on each grid and their fitted orders."""
    lines = ["| case | h | u max | u L¹ | v max | v L¹ |", "| --- | --- | --- | --- | --- | --- |"]
    second = scheme == "second"
    cases = CASES[:4] if second else CASES  # the mesh's second order has no open edges
    for name, silo, opened, hs, *where in cases[:2] if quick else cases:
        evolution = {"backend": "numba" if second else "numpy", "tol": 1e-5, "t_max": 80.0, "scheme": scheme,
                     "discretisation": where[0] if where else "auto"}  # fmt: skip
        case = Case.from_dict({"silo": silo, "source": RAIN, "grid": {"h": hs[0]}, "boundary": {"open": opened},
                               "evolution": evolution})  # fmt: skip
        table = steady_orders(case, hs[:2] if quick else hs)
        for h, row in zip(table.h, table.errors):
            lines.append(f"| {name} | {h:g} | " + " | ".join(f"{row[k]:.3g}" for k in ("u_max", "u_l1", "v_max", "v_l1")) + " |")
        orders = table.orders
        lines.append(f"| {name} | order | " + " | ".join("—" if orders[k] is None else f"{orders[k]:.2f}"
                                                           for k in ("u_max", "u_l1", "v_max", "v_l1")) + " |")  # fmt: skip
    path = Path(out) / ("open_edges_orders_second.md" if second else "open_edges_orders.md")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return [path] if second else [path, disk_on_the_grid(out, quick)]


def disk_on_the_grid(out, quick=False):
    """Write open_disk_grid.md: the grid disk's errors, whole and on K, with the open nodes held at 0 or at α δ.

    Held at α δ (δ = 1 − r, the node's distance to the rim) is a diagnosis, not a scheme:
    the run starts from that u at the open nodes (so its poured − stored − out is off by
    their mass), and it shows what the staircase costs: the open nodes held at u = 0 lie
    up to √2 h inside the rim.
    """
    from siloheap.evolution.loop import Evolution
    from siloheap.evolution.state import State
    from siloheap.solutions.steady import exact_steady

    lines = ["| open nodes held at | h | u max | u L¹ | v max | v L¹ | v max on K | v L¹ on K | v max on the axes |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for held in ("0", "α δ"):
        rows = []
        hs = (0.2, 0.1) if quick else (0.2, 0.1, 0.05, 0.025)
        for h in hs:
            case = Case.from_dict({"silo": {"shape": "disk", "radius": 1.0}, "source": RAIN, "grid": {"h": h},
                                   "boundary": {"open": ["rim"]},
                                   "evolution": {"tol": 1e-5, "t_max": 80.0, "discretisation": "grid"}})  # fmt: skip
            evolution = Evolution(case)
            grid, nodes = evolution.stepper.grid, evolution.stepper.outlets.nodes
            x, y = grid.points.T
            r = np.hypot(x, y)
            u0 = np.zeros(grid.n_active)
            if held != "0":
                u0[nodes] = np.maximum(1.0 - r[nodes], 0.0)
            result = evolution.run(state=State(grid.from_nodes(u0, fill=0.0), np.zeros(grid.shape)))
            exact = exact_steady(case)
            eu, ev = np.abs(result.u - exact.u(grid.points)), np.abs(result.v - exact.v(grid.points))
            vol = grid.to_nodes(grid.volume)
            K = (r <= 0.8) & (np.abs(x) >= 0.1) & (np.abs(y) >= 0.1)
            axes = (np.abs(x) < 1e-9) | (np.abs(y) < 1e-9)
            row = (eu.max(), vol @ eu, ev.max(), vol @ ev, ev[K].max(), vol[K] @ ev[K], ev[axes].max())
            rows.append(row)
            lines.append(f"| {held} | {h:g} | " + " | ".join(f"{e:.3g}" for e in row) + " |")
        slopes = np.polyfit(np.log(hs), np.log(np.array(rows)), 1)[0]
        lines.append(f"| {held} | order | " + " | ".join(f"{s:.2f}" for s in slopes) + " |")
    path = Path(out) / "open_disk_grid.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=".")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--scheme", choices=("conservative", "second"), default="conservative")
    args = parser.parse_args()
    for p in main(args.out, quick=args.quick, scheme=args.scheme):
        print(p)
