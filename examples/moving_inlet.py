"""A moving inlet over a cylindrical silo, through the Python API.

The inlet (a ball of radius 0.12) travels along a path of centres; the explicit
upwind scheme on the masked grid of the disk follows the heap, with snapshots, and
the poured mass equals π r² f t exactly. Writes the final heap and a GIF.
Expected run time: 5 s.
"""

from pathlib import Path

import siloheap as sh
from siloheap.interfaces import paper, plotting

PATH = [[0.0, -0.5, 0.0], [4.0, 0.0, 0.5], [8.0, 0.5, 0.0], [12.0, 0.0, -0.5]]


def main(out=".", quick=False):
    """Run the moving inlet, plot the heap and animate it; returns the files written."""
    h = 0.1 if quick else 0.02
    times = [0.5 * k for k in range(1, 25)]
    case = sh.Case(
        silo=sh.Disk(1.0),
        source=[sh.Ball(None, 0.12, 1.0, path=PATH)],
        h=h,
        evolution=sh.EvolutionOptions(snapshots=times, t_max=times[-1]),
    )
    run = sh.evolve(case)
    print(f"t = {run.t}, {run.steps} steps, mass − poured = {run.mass - run.poured:.2e}")
    figure, gif = Path(out) / "moving_inlet.png", Path(out) / "moving_inlet.gif"
    plotting.plot_result(run, figure, title="heap under a moving inlet")
    plotting.animate_evolution(run, gif, title="moving inlet")
    return [figure, gif]


if __name__ == "__main__":
    paper.run_example(main)
