"""Beyond the paper: the unstable eigenmodes of the similarity state on the square and on a disk at c = 0.5.

The evolution linearised at its discrete similarity state, in the frame that rises with
it; shift-invert Arnoldi for the rightmost eigenvalues (docs/stability.md).
Expected run time: 25 s (quick: 5 s).
"""

from siloheap.interfaces import figure_stability, paper

main = figure_stability.figure_unstable_modes

if __name__ == "__main__":
    paper.run_example(main)
