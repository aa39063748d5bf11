"""The evolution stopped at similarity converges to the true similarity solution (docs/true-similarity.md).

Annulus R = 1, inner radius 0.3, f = 2 on B((0.6, 0.2), 0.15), α = β = γ = 1: the paper's
construction is not the similarity solution there (∇ψ/V is not a gradient); the minimiser
of the convex functional is. The evolution runs on the same triangulation as the finite
elements (docs/mesh-evolution.md), so the two are compared node by node, without
interpolation. The same on an ellipse.
"""

import numpy as np

import siloheap as sh
from siloheap.analyses.compare import observed_orders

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


def test_on_an_ellipse_the_stopped_evolution_converges_to_the_true_solution():
    """Ellipse with semi-axes 1 and 0.6, f = 1 on B((0.3, 0.1), 0.15) (c = 0.0375): the run stops at
    every h (measured t = 36.9, 42.0, 43.2) and ‖u^d − U_true‖∞ falls at a fitted order ≥ 0.7
    (measured 5.0e-3, 3.1e-3, 1.5e-3, fit 0.89), while ‖u^d − U_paper‖∞ stalls near the paper's
    error (1.3e-2, 1.1e-2, 9.0e-3, fit 0.25)."""
    to_true, to_paper = [], []
    for h in HS:
        case = sh.Case(silo=sh.Ellipse((1.0, 0.6)), source=[sh.Ball([0.3, 0.1], 0.15, 1.0)], h=h)
        run = sh.evolve(case)
        assert run.converged
        true = sh.similarity(case, "fe")
        np.testing.assert_array_equal(true.points, run.points)
        to_true.append(np.abs(run.profile - true.U).max())
        to_paper.append(np.abs(run.profile - sh.similarity(case, "paper").U).max())
    _, order = observed_orders(HS, to_true)
    assert order >= 0.7, (to_true, order)
    _, paper_order = observed_orders(HS, to_paper)
    assert paper_order < 0.4 and min(to_paper) > 0.005, to_paper
