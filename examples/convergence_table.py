"""The paper's convergence table, as Markdown and CSV.

f = 0.1 on [0.45, 0.55], α = β = γ = 1, h = 0.01, 0.005, 0.0025, 0.001: the errors of
the finite elements and of the stopped evolution against the exact solution, with
the observed orders. Expected run time: 11 s.
(Measured once: the whole script, Python's start-up included, on a shared 2-core machine
busy with other work.)
"""

from siloheap.interfaces import paper

main = paper.write_table1

if __name__ == "__main__":
    paper.run_example(main)
