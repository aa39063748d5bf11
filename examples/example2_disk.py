"""Example 2: a point source at the centre of a cylindrical silo.

c = 1/(πR²), V(r) = (c/(γα))(1 + γ(R² − r²)/(2βr)),
U_r = −α(R² − r²)/(R² − r² + 2βr/γ), against the finite elements on a Triangle mesh
of the disk. Expected run time: 21 s.
(Measured once: the whole script, Python's start-up included, on a shared 2-core machine
busy with other work.)
"""

from siloheap.interfaces import paper

main = paper.figure_example2

if __name__ == "__main__":
    paper.run_example(main)
