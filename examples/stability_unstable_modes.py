"""Beyond the paper: the unstable eigenmodes of the similarity state on the square and on a disk at c = 0.5.

The evolution linearised at its discrete similarity state, in the frame that rises with
it; shift-invert Arnoldi for the rightmost eigenvalues (docs/stability.md).
Expected run time: 62 s.
(Measured once: the whole script, Python's start-up included, on a shared 2-core machine
busy with other work.)
"""

from siloheap.interfaces import figure_stability, paper

main = figure_stability.figure_unstable_modes

if __name__ == "__main__":
    paper.run_example(main)
