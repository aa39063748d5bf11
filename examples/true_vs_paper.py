"""Beyond the paper: the true similarity solution against the paper's construction on an annulus.

Annulus R = 1, inner radius 0.3, f = 2 on B((0.6, 0.2), 0.15), α = β = γ = 1: the true U
and V (the minimiser of the convex functional, docs/true-similarity.md) beside the paper's,
and their difference, with the exchange residual of each.
Expected run time: 15 s.
(Measured once: the whole script, Python's start-up included, on a shared 2-core machine
busy with other work.)
"""

from siloheap.interfaces import figure_true, paper

main = figure_true.figure_true_vs_paper

if __name__ == "__main__":
    paper.run_example(main)
