"""Beyond the paper: the c* map of the square — σ over (α, intensity) by a sweep, and c*(α) = α² c*(1).

The unit square with the inlet B((0.5, 0.5), 0.1), β = γ = 1: the stability analysis of the
grid scheme at its similarity state at each point of a sweep (docs/sweeps.md), on a
LocalCluster (quick: 15 points in this process). Writes the store, the figure and c*(α).
Expected run time: under a minute (77 points of 0.15–0.26 s each in one process; quick: under 10 s).
"""

from siloheap.interfaces import figure_sweep, paper

main = figure_sweep.figure_c_star_map

if __name__ == "__main__":
    paper.run_example(main)
