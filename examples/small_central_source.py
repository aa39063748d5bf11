"""A small central source: the standing and rolling layers as its support shrinks.

f = 0.1 on [0.5 − ε, 0.5 + ε]: U tends to Example 1's profile, and V (per unit mass)
dips over the source. Exact 1D formulas. Expected run time: 13 s.
(Measured once: the whole script, Python's start-up included, on a shared 2-core machine
busy with other work.)
"""

from siloheap.interfaces import paper

main = paper.figure_small_source

if __name__ == "__main__":
    paper.run_example(main)
