"""A round bunker with a gate: the disk of radius 1, its wall open between −15° and 15°.

A central inlet pours f = 2 on B(0, 0.2); material leaves only through the gate
(u = 0 there, free outflow), and the evolution stops at the steady state
(``siloheap steady examples/cases/bunker.toml``, docs/open-edges.md §6).
Expected run time: 45 s (the mesh settles at t ≈ 370).
"""

from siloheap.interfaces import figure_open, paper

main = figure_open.figure_bunker

if __name__ == "__main__":
    paper.run_example(main)
