"""Heaps growing in (0, 1) from three inlets, with the similarity profile dotted.

f = 1 on [0.45, 0.55]; f = 1 on [0.9, 1]; f = 1 on [0.25, 0.35] and 0.5 on
[0.65, 0.75]: the explicit upwind evolution from the empty silo, at t = 1, 2, 4, 8,
16. Expected run time: 15 s.
(Measured once: the whole script, Python's start-up included, on a shared 2-core machine
busy with other work.)
"""

from siloheap.interfaces import paper

main = paper.figure_growing_heaps_1d

if __name__ == "__main__":
    paper.run_example(main)
