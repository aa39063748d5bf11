"""Beyond the paper: the continuum's growth rate per angular order on the cylinder, three inlets.

The model linearised about the exact radial similarity solution, one angular order at a
time (docs/stability.md §6): waves along the wall grow from order 18 on at c = 0.09.
Expected run time: 30 s (quick: 3 s).
"""

from siloheap.interfaces import figure_stability, paper

main = figure_stability.figure_continuum_orders

if __name__ == "__main__":
    paper.run_example(main)
