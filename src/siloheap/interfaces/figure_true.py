"""The true similarity solution beside the paper's construction, on an annulus (docs/true-similarity.md §6).

An annular silo (R = 1, inner radius 0.3, centred at the origin) with an off-centre
inlet, f = 2 on B((0.6, 0.2), 0.15), α = β = γ = 1. Top row: U of the true solution
(the minimiser of J), U of the paper's construction, and their difference; bottom
row: the same for V (P0). The titles give each pair's exchange residual
max |γ(α − |∇U|)V − c|/c: zero to round-off for the true solution, 0.76 for the
paper's at every h.

References
----------
docs/true-similarity.md §2, §6.
"""

from pathlib import Path

import numpy as np

from ..problem.case import Case
from ..problem.domains import Annulus
from ..problem.sources import Ball

__all__ = ["figure_true_vs_paper", "annulus_case"]


def annulus_case(h):
    """The annulus of docs/true-similarity.md §6 at mesh size h."""
    return Case(silo=Annulus(1.0, 0.3), source=[Ball([0.6, 0.2], 0.15, 2.0)], h=h)


def _field(ax, points, cells, values, title, cmap="viridis", limits=None, per_cell=False):
    """A filled plot of nodal (Gouraud) or cellwise (flat) values on a triangulation."""
    x, y = points[:, 0], points[:, 1]
    vmin, vmax = limits if limits is not None else (None, None)
    if per_cell:
        image = ax.tripcolor(x, y, cells, facecolors=values, cmap=cmap, vmin=vmin, vmax=vmax)
    else:
        image = ax.tripcolor(x, y, cells, values, shading="gouraud", cmap=cmap, vmin=vmin, vmax=vmax)
    ax.figure.colorbar(image, ax=ax, shrink=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(title, fontsize=9)


def figure_true_vs_paper(out, quick=False):
    """The annulus with an off-centre inlet: true similarity solution, the paper's, and their difference."""
    from ..discretisations.mesh import mesh_silo
    from ..solutions.paper import solve_similarity
    from ..solutions.true import solve_true_similarity
    from . import plotting

    case = annulus_case(0.05 if quick else 0.0125)
    mesh = mesh_silo(case.silo, case.h)
    true = solve_true_similarity(case, mesh=mesh)
    paper = solve_similarity(case, mesh=mesh)
    res_true = true.meta["residuals"]["exchange"]["max"]
    res_paper = true.meta["residuals"]["paper_exchange"]["max"]
    points, cells = true.points, true.cells
    fig = plotting.figure(figsize=(15, 9))
    axes = fig.subplots(2, 3)
    u_limits = (0.0, max(true.U.max(), paper.U.max()))
    v_limits = (min(true.V_cells.min(), paper.V_cells.min()), max(true.V_cells.max(), paper.V_cells.max()))
    _field(axes[0, 0], points, cells, true.U, f"U, true (exchange residual {res_true:.1e})", limits=u_limits)
    _field(axes[0, 1], points, cells, paper.U, f"U, paper (exchange residual {res_paper:.2f})", limits=u_limits)
    dU = true.U - paper.U
    bound = np.abs(dU).max()
    _field(axes[0, 2], points, cells, dU, f"U true − U paper (max |·| = {bound:.4f})", "RdBu_r", (-bound, bound))
    _field(axes[1, 0], points, cells, true.V_cells, f"V, true (P0; exchange residual {res_true:.1e})",
           limits=v_limits, per_cell=True)  # fmt: skip
    _field(axes[1, 1], points, cells, paper.V_cells, f"V, paper (P0; exchange residual {res_paper:.2f})",
           limits=v_limits, per_cell=True)  # fmt: skip
    dV = true.V_cells - paper.V_cells
    bound = np.abs(dV).max()
    _field(axes[1, 2], points, cells, dV, f"V true − V paper (max |·| = {bound:.3f})", "RdBu_r", (-bound, bound),
           per_cell=True)  # fmt: skip
    fig.suptitle(
        f"annulus, f = 2 on B((0.6, 0.2), 0.15), h = {case.h:g} ({true.meta['nodes']} nodes): "
        f"the minimiser of J ({true.meta['newton']['iterations']} Newton steps) against the paper's construction"
    )
    path = Path(out) / "fig_true_vs_paper.png"
    plotting.save(fig, path)
    return [path]
