"""The heap growing in the unit square from a central inlet, at t = 1, 3, 6, 12.

Explicit upwind evolution on 101 × 101 nodes from the empty silo.
Expected run time: 18 s.
(Measured once: the whole script, Python's start-up included, on a shared 2-core machine
busy with other work.)
"""

from siloheap.interfaces import paper

main = paper.figure_growing_square

if __name__ == "__main__":
    paper.run_example(main)
