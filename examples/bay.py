"""A storage bay: (0, 2) × (0, 1), retaining walls on three sides, the front y = 0 open.

A conveyor pours f = 2 on B((1, 0.7), 0.15); the heap grows until it spills over the
open front, and the evolution stops at its steady state (u_t ≈ 0, outflow = pouring,
held for a relaxation time: docs/open-edges.md §3). With a localised source the state
depends on the filling history, so the evolution is the answer
(``siloheap steady examples/cases/bay.toml``). Expected run time: 15 s.
"""

from siloheap.interfaces import figure_open, paper

main = figure_open.figure_bay

if __name__ == "__main__":
    paper.run_example(main)
