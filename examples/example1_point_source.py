"""Example 1: a point source f = δ at the middle of the silo (0, 1).

The exact similarity solution, V = 1/(γαL) + min(x, L − x)/(αβL) and
U = α(x − (β/γ) log(1 + γx/β)) for x ≤ L/2 (mirrored beyond), against the P1/P0
finite elements with the Dirac in the load vector. Expected run time: 8 s.
(Measured once: the whole script, Python's start-up included, on a shared 2-core machine
busy with other work.)
"""

from siloheap.interfaces import paper

main = paper.figure_example1

if __name__ == "__main__":
    paper.run_example(main)
