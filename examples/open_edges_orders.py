"""The evolution's steady states against the exact ones on open tables: errors and fitted orders.

A uniform rain f₀ = 1 (α = β = γ = 1) on: the interval open at both ends
(u = α min(x, 1 − x), v = f₀|x − 1/2|/(βα)), open at 0 only (u = αx, v = f₀(1 − x)/(βα)),
the bay (0, 1) × (0, 0.5) open at y = 0 (u = αy, v = f₀(0.5 − y)/(βα)), the open square
(the pyramid), the disk with its rim open (u = α(1 − r), v = f₀r/(2βα)) on the grid and on
the triangulation, and
the bay (0, 2) × (0, 1) with an inner wall (u = α × the geodesic distance, fast marching).
Writes the table of docs/open-edges.md §5 (max and L¹ errors of u and v on three grids,
and the slopes of log error against log h). Expected run time: 3 min (quick: 10 s).
"""

from pathlib import Path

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


def main(out, quick=False):
    """Write open_edges_orders.md: per case the errors on each grid and their fitted orders."""
    lines = ["| case | h | u max | u L¹ | v max | v L¹ |", "| --- | --- | --- | --- | --- | --- |"]
    for name, silo, opened, hs, *where in CASES[:2] if quick else CASES:
        evolution = {"backend": "numpy", "tol": 1e-5, "t_max": 80.0, "discretisation": where[0] if where else "auto"}
        case = Case.from_dict({"silo": silo, "source": RAIN, "grid": {"h": hs[0]}, "boundary": {"open": opened},
                               "evolution": evolution})  # fmt: skip
        table = steady_orders(case, hs[:2] if quick else hs)
        for h, row in zip(table.h, table.errors):
            lines.append(f"| {name} | {h:g} | " + " | ".join(f"{row[k]:.3g}" for k in ("u_max", "u_l1", "v_max", "v_l1")) + " |")
        orders = table.orders
        lines.append(f"| {name} | order | " + " | ".join("—" if orders[k] is None else f"{orders[k]:.2f}"
                                                           for k in ("u_max", "u_l1", "v_max", "v_l1")) + " |")  # fmt: skip
    path = Path(out) / "open_edges_orders.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return [path]


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=".")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    for p in main(args.out, quick=args.quick):
        print(p)
