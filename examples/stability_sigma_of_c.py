"""Beyond the paper: the growth rate σ(c) of the similarity state and the critical c* (1D box, square).

The evolution linearised at its discrete similarity state, in the frame that rises with
it; shift-invert Arnoldi for the rightmost eigenvalues (docs/stability.md).
Expected run time: 80 s (quick: 5 s).
"""

from siloheap.interfaces import figure_stability, paper

main = figure_stability.figure_sigma_of_c

if __name__ == "__main__":
    paper.run_example(main)
