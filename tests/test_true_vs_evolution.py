"""The evolution stopped at similarity converges to the true similarity solution (docs/true-similarity.md).

Annulus R = 1, inner radius 0.3, f = 2 on B((0.6, 0.2), 0.15), α = β = γ = 1: the paper's
construction is not the similarity solution there (∇ψ/V is not a gradient); the minimiser
of the convex functional is. The evolution runs on the same triangulation as the finite
elements (docs/mesh-evolution.md), so the two are compared node by node, without
interpolation.
"""

import numpy as np

import siloheap as sh
from siloheap.interfaces.compare import observed_orders

HS = (0.1, 0.05, 0.025)


def test_the_stopped_evolution_converges_to_the_true_solution_not_to_the_papers():
    """‖u^d − U_true‖∞ falls at a fitted order ≥ 0.7; ‖u^d − U_paper‖∞ stays near the 3 % gap.

    Measured: to the true U 8.5e-3, 4.9e-3, 2.3e-3 (fit 0.94); to the paper's 0.041, 0.033,
    0.030 — the paper's U is 0.029 from the true one at every h.
    """
    to_true, to_paper = [], []
    for h in HS:
        case = sh.Case(silo=sh.Annulus(1.0, 0.3), source=[sh.Ball([0.6, 0.2], 0.15, 2.0)], h=h)
        run = sh.evolve(case)
        assert run.converged
        true = sh.similarity(case, "fe")
        paper = sh.similarity(case, "paper")
        np.testing.assert_array_equal(true.points, run.points)  # the same nodes
        to_true.append(np.abs(run.profile - true.U).max())
        to_paper.append(np.abs(run.profile - paper.U).max())
    _, order = observed_orders(HS, to_true)
    assert order >= 0.7, (to_true, order)
    _, paper_order = observed_orders(HS, to_paper)
    assert paper_order < 0.3 and min(to_paper) > 0.02, to_paper
