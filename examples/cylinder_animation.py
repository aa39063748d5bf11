"""An animation (GIF) of a heap growing in a cylindrical silo from an off-centre inlet.

The unit disk on a masked grid (h = 0.02), f = 1 on B((0.35, 0), 0.12), 40 frames up
to t = 20. Expected run time: 48 s.
(Measured once: the whole script, Python's start-up included, on a shared 2-core machine
busy with other work.)
"""

from siloheap.interfaces import paper

main = paper.animation_cylinder

if __name__ == "__main__":
    paper.run_example(main)
