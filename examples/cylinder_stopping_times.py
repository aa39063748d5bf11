r"""When the evolution of the cylinder stops, and how far it is then from the exact radial solution.

The case is examples/cases/cylinder.toml — the unit disk, f = 1 on B(0, 0.3), α = β = γ = 1
(c = 0.09) — evolved on the silo's triangulation (the default for a disk) and on the masked
Cartesian grid (``discretisation = "grid"``) at h = 0.05, 0.025, 0.0125 with the default
tol = 1e-3 and safety 0.4. For each it prints the nodes, the stop and its time, the steps,
and on the triangulation the errors against the radial exact solution
(``siloheap.solutions.exact.similarity_radial``; U against u − min u, at every node, and V
at the wall nodes apart) and the mass error. Its continuum similarity state is unstable from
angular order 18 on (``siloheap stability examples/cases/cylinder.toml --continuum``): the
runs stop because the scheme damps those orders, later as h falls (docs/mesh-evolution.md,
Measured). The README's known limits point here rather than quote the times.

Writes the table as Markdown (cylinder_stopping_times.md). Expected run time: 6 min of one
core (the h = 0.0125 runs most of it; 10 s with quick=True: h = 0.1 only).
"""

from pathlib import Path

import numpy as np

import siloheap as sh
from siloheap.solutions.exact import similarity_radial

CASE = Path(__file__).parent / "cases" / "cylinder.toml"
COLUMNS = (
    "| h | nodes | stop (mesh) | t_stop mesh | steps | stop (grid) | t_stop grid | ‖U − u‖∞ | ‖V − v‖∞"
    " | ‖V − v‖∞ at walls | mass error |"
)


def _row(case, h):
    mesh = sh.evolve(case.replace(h=h))
    grid = sh.evolve(case.replace(h=h, evolution=case.evolution.replace(discretisation="grid")))
    r = np.hypot(*mesh.points.T)
    U, V, _ = similarity_radial(case.source, 1.0, np.zeros(2), case.material, r)
    wall = r > 1.0 - 1e-9
    dV = np.abs(V - mesh.v)
    return (
        f"| {h:g} | {len(mesh.points)} | {mesh.meta['stop']} | {mesh.t:.1f} | {mesh.steps} | {grid.meta['stop']}"
        f" | {grid.t:.1f} | {np.abs(U - (mesh.u - mesh.u.min())).max():.2g} | {dV.max():.2g} | {dV[wall].max():.2g}"
        f" | {(mesh.mass - mesh.poured) / mesh.poured:.0e} |"
    )


def main(out=".", quick=False):
    """The table; returns the file written."""
    case = sh.load_case(CASE)
    rows = [COLUMNS, "| --- " * 11 + "|"]
    for h in (0.1,) if quick else (0.05, 0.025, 0.0125):
        rows.append(_row(case, h))
        print(rows[-1], flush=True)
    path = Path(out) / "cylinder_stopping_times.md"
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return [path]


if __name__ == "__main__":
    main()
