"""The unit square with a small central inlet: similarity solution above, stopped evolution below.

f = 1 on the ball of radius 0.1 at (0.5, 0.5); the finite elements on the Courant
triangulation of the same 101 × 101 nodes as the finite differences.
Expected run time: 25 s.
(Measured once: the whole script, Python's start-up included, on a shared 2-core machine
busy with other work.)
"""

from siloheap.interfaces import paper

main = paper.figure_square_center_ball

if __name__ == "__main__":
    paper.run_example(main)
