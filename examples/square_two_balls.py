"""The unit square with two inlets of different intensities: FE above, FD below.

f = 1 on B((0.3, 0.3), 0.1) and 0.5 on B((0.7, 0.65), 0.1), 101 × 101 shared nodes.
Expected run time: 21 s.
(Measured once: the whole script, Python's start-up included, on a shared 2-core machine
busy with other work.)
"""

from siloheap.interfaces import paper

main = paper.figure_square_two_balls

if __name__ == "__main__":
    paper.run_example(main)
