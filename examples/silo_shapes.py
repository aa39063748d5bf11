"""Similarity solutions on silo cross-sections beyond the paper, through the Python API.

An ellipse, a silo with a central column (annulus), an L-shape and a polygon, each
with an inlet ball and a point inlet: the P1/P0 finite elements, a figure (surface of
U, level lines of V) and a VTK file per shape. Expected run time: 4 s.
"""

from pathlib import Path

import siloheap as sh
from siloheap.interfaces import paper, plotting

SHAPES = {
    "ellipse": (sh.Ellipse((1.0, 0.6)), [0.4, 0.1]),
    "annulus": (sh.Annulus(1.0, 0.3), [0.0, 0.6]),
    "lshape": (sh.LShape(1.0), [0.25, 0.7]),
    "polygon": (sh.Polygon([[0, 0], [1.5, 0], [1.5, 1], [0.75, 0.4], [0, 1]]), [0.3, 0.3]),
}


def main(out=".", quick=False):
    """Solve, plot and save each shape; returns the files written."""
    h = 0.05 if quick else 0.01
    paths = []
    for name, (silo, inlet) in SHAPES.items():
        source = [sh.Ball(inlet, 0.1, 1.0), sh.Point([inlet[0] + 0.15, inlet[1]], 0.02)]
        result = sh.similarity(sh.Case(silo=silo, source=source, h=h), "fe")
        figure, vtk = Path(out) / f"shape_{name}.png", Path(out) / f"shape_{name}.vtu"
        plotting.plot_result(result, figure, title=f"{name}: c = {result.c:.4f}")
        result.save(vtk)
        paths += [figure, vtk]
    return paths


if __name__ == "__main__":
    paper.run_example(main)
