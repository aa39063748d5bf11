"""A stockpile on open ground: the square (0, 2)², every edge open, a uniform rain f₀ = 0.5.

At the steady state the standing layer is the pyramid u = α min(x, y, 2 − x, 2 − y) (α
times the distance to the open edges) and the rolling layer v = f₀(ρ − d)/(βα) runs
down its faces, zero on the diagonal ridges (docs/open-edges.md §4): the exact state of
``siloheap steady examples/cases/stockpile.toml``. Expected run time: 10 s.
"""

from siloheap.interfaces import figure_open, paper

main = figure_open.figure_stockpile

if __name__ == "__main__":
    paper.run_example(main)
