"""Comparisons: exact vs finite elements vs the stopped evolution, and the paper's table.

Conventions (docs/method.md §3–§4): every U is normalised to min 0 over the nodes before it
is compared. Against an exact solution, the finite-element V (P0) is compared at
the element midpoints (centroids), where the 1D construction is exact, and the
finite-difference v^d at the grid nodes. Between the two methods, the nodal
finite-element V (the mean of the cells around a node) is compared with v^d at the
grid nodes. Errors are maxima (L∞) over those points.
"""

import time

import numpy as np

from ..errors import CaseError
from ..outputs import Comparison, Residuals, Table1Row

__all__ = ["compare", "compare_runs", "table1", "table1_work", "TABLE1_H", "observed_orders", "fe_at_points"]

#: The grid spacings of the paper's convergence table.
TABLE1_H = (0.01, 0.005, 0.0025, 0.001)
#: Stopping tolerance of the table's evolutions. With the default 1e-3 the stopping
#: criterion, not the grid, sets ‖U − u^d‖∞ from h = 0.0025 on (7.4e-6, then 7.5e-6
#: at h = 0.001); at 1e-5 the grid does down to h = 0.001.
TABLE1_TOL = 1e-5
#: Errors below this are round-off: no order is fitted to them.
ROUNDOFF = 1e-13
V_COMPARISON = "V: finite elements at element midpoints (P0), finite differences at the nodes"


def observed_orders(h, errors):
    """Orders log(e_k/e_{k+1}) / log(h_k/h_{k+1}) between successive rows, and the fitted slope.

    Parameters
    ----------
    h, errors : array_like, shape (k,)

    Returns
    -------
    pairwise : ndarray, shape (k - 1,)
    fitted : float
        Least-squares slope of log e against log h.
    """
    h, e = np.log(np.asarray(h, dtype=float)), np.log(np.asarray(errors, dtype=float))
    return (e[:-1] - e[1:]) / (h[:-1] - h[1:]), float(np.polyfit(h, e, 1)[0])


def fe_at_points(fe, points):
    """The finite-element U and nodal V, interpolated (P1) at arbitrary points of the mesh.

    The nodal V is the measure-weighted mean of the P0 values around each node; at
    the mesh's own nodes the interpolation returns the nodal values.

    Parameters
    ----------
    fe : SimilarityResult
        A finite-element result (with cells).
    points : ndarray, shape (n, d)

    Returns
    -------
    U, V : ndarray, shape (n,)
        NaN at points outside the mesh (a curved wall's polygon Ω_h lies inside Ω).
        At the mesh's own nodes (an evolution on the same triangulation) the nodal
        values themselves, without interpolation.
    """
    if points.shape == fe.points.shape and np.array_equal(points, fe.points):
        return fe.U.copy(), fe.V.copy()
    from ..discretisations.mesh import Mesh

    if fe.points.shape[1] == 1:
        x = fe.points[:, 0]
        order = np.argsort(x)
        return np.interp(points[:, 0], x[order], fe.U[order]), np.interp(points[:, 0], x[order], fe.V[order])
    cell, bary = Mesh(fe.points, fe.cells).locate(points, outside="mark")
    U = np.full(len(points), np.nan)
    V = np.full(len(points), np.nan)
    ok = cell >= 0
    vertices = fe.cells[cell[ok]]
    U[ok] = (bary[ok] * fe.U[vertices]).sum(axis=1)
    V[ok] = (bary[ok] * fe.V[vertices]).sum(axis=1)
    return U, V


def compare_runs(case, evolution=None, solver="auto"):
    """The finite-element similarity solution, the stopped evolution and their differences.

    Parameters
    ----------
    case : siloheap.case.Case
    evolution : EvolutionResult, optional
        A stopped evolution; run with the case's options when not given.
    solver : str
        Finite-element linear solver.

    Returns
    -------
    fe : SimilarityResult
    fd : EvolutionResult
    errors : siloheap.outputs.Comparison
        ``U_fd_vs_fe`` = ‖u^d − U_fe‖∞ and ``V_fd_vs_fe`` = ‖v^d − V_fe‖∞ at the evolution's
        nodes (the two methods share their nodes on grid-aligned silos and on the
        triangulation of a curved silo; a masked grid's nodes get the finite elements
        interpolated, and nodes outside Ω_h are left out), with ``t_stop``, ``steps``,
        ``converged``, ``stop``, ``c_fe``, ``c_fd``, ``rise_rate``, ``mass_error``; and the
        paper's construction against the true solution on the same nodes:
        ``U_paper_vs_fe``, ``V_paper_vs_fe``, with the exchange residuals (max, relative
        to c) of both (docs/outputs.md).
    """
    from ..evolution.loop import Evolution
    from ..solutions.solve import similarity

    # The evolution is built first: its discretisation and its up-front checks (the pour's rate
    # against the exchange's) refuse a case before the finite elements are solved.
    clock = time.perf_counter()
    run = Evolution(case) if evolution is None else None
    t_build = time.perf_counter() - clock
    clock = time.perf_counter()
    fe = similarity(case, "fe", solver=solver)
    t_fe = time.perf_counter() - clock
    paper = similarity(case, "paper", solver=solver)
    clock = time.perf_counter()
    fd = run.run() if evolution is None else evolution
    t_fd = time.perf_counter() - clock + t_build
    U_fe_nodes, V_fe_nodes = fe_at_points(fe, fd.points)
    U_paper_nodes, V_paper_nodes = fe_at_points(paper, fd.points)
    inside = np.isfinite(U_fe_nodes)
    U_paper_nodes = U_paper_nodes - U_paper_nodes[inside].min()
    U_fe_nodes = U_fe_nodes - U_fe_nodes[inside].min()
    profile = fd.u - fd.u[inside].min()
    errors = Comparison(
        U_fd_vs_fe=float(np.abs(U_fe_nodes - profile)[inside].max()),
        V_fd_vs_fe=float(np.abs(V_fe_nodes - fd.v)[inside].max()),
        U_paper_vs_fe=float(np.abs(U_paper_nodes - U_fe_nodes)[inside].max()),
        V_paper_vs_fe=float(np.abs(V_paper_nodes - V_fe_nodes)[inside].max()),
        exchange_residual_fe=_residual_max(fe, "exchange"),
        exchange_residual_paper=_residual_max(fe, "paper_exchange"),
        compared_nodes=int(inside.sum()),
        stop=fd.meta.get("stop"),
        t_stop=fd.t,
        steps=fd.steps,
        converged=fd.converged,
        c_fe=fe.c,
        c_fd=fd.c,
        rise_rate=fd.rise_rate,
        mass_error=(fd.mass - fd.poured) / fd.poured,
        seconds_fe=t_fe,
        seconds_fd=t_fd,
        comparison="fe vs fd: U and nodal V at the evolution's nodes",
    )
    return fe, fd, errors


def _residual_max(fe, name):
    """max |γ(α − |∇U|)V − c|/c over the cells of the pair the true solution records as ``name``."""
    residuals = Residuals.from_meta(fe.meta)
    record = None if residuals is None else getattr(residuals, name)
    return None if record is None else float(record["max"])


def compare(case, evolution=None, solver="auto"):
    """Compare the similarity solutions of a case with each other and with the evolution.

    The finite elements and the stopped evolution are compared with each other at the
    grid nodes (:func:`compare_runs`). In 1D, and on disks with radial sources, the
    exact solution is also the reference: the finite elements are compared with it
    at their nodes (U) and midpoints (V), the evolution at the grid nodes.

    Returns
    -------
    dict
        The keys of :class:`siloheap.outputs.Comparison`: the errors of
        :func:`compare_runs`, and where an exact solution exists ``U_fe``, ``V_fe``,
        ``U_fd``, ``V_fd`` (errors against it).
    """
    from ..solutions.exact import exact_at

    fe, fd, out = compare_runs(case, evolution, solver)
    try:
        U_fe_ex, _, _ = exact_at(case, fe.points)
    except CaseError:
        return out.to_dict()
    U_ex, V_ex, _ = exact_at(case, fd.points)
    _, mid_V, _ = exact_at(case, fe.points[fe.cells].mean(axis=1))
    finite = np.isfinite(V_ex)
    out.U_fe = float(np.abs(U_fe_ex - fe.U).max())
    out.V_fe = float(np.nanmax(np.abs(mid_V - fe.V_cells)))
    out.U_fd = float(np.abs(U_ex - fd.profile).max())
    out.V_fd = float(np.abs(V_ex - fd.v)[finite].max())
    out.comparison += "; against the exact solution: " + V_COMPARISON
    return out.to_dict()


def table1_work(h):
    """The relative cost of a row of the table at spacing h: its evolution's node-steps, ∝ h⁻².

    The grid has 1/h + 1 nodes and every rate of the explicit scheme's Δt rule scales
    as 1/h (docs/method.md §5.4), so Δt ∝ h, while the time to the similarity stop hardly
    depends on h (39.1 to 41.7 from h = 0.02 to 0.0025, tol 1e-5): steps ∝ 1/h and the
    evolution's work ∝ h⁻². The finite-element solves (∝ 1/h) are a small part of a row.
    """
    return 1.0 / (h * h)


def table1(hs=TABLE1_H, tol=None, backend="numba", report=None):
    """The paper's convergence table: f = 0.1 on [0.45, 0.55], α = β = γ = 1, Ω = (0, 1).

    Parameters
    ----------
    hs : sequence of float
        Grid spacings.
    tol : float, optional
        Stopping tolerance of the evolution (default :data:`TABLE1_TOL`).
    backend : str
    report : callable, optional
        ``report(done, total, what)`` before the first row and after each: the work done
        and the whole table's, in the units of :func:`table1_work` (a progress line's
        estimate of the time left), and what has just finished.

    Returns
    -------
    dict
        ``rows``: one dict per h with ``h``, ``U_fe``, ``U_fd``, ``V_fe``, ``V_fd``,
        ``t_stop``, ``steps`` (and ``seconds``); ``orders``: for each error column,
        the pairwise orders and the fitted slope (None for a column exact to
        round-off); ``comparison``: how V is compared; ``tol``.
    """
    from ..problem.case import Case
    from ..problem.domains import Interval
    from ..problem.options import EvolutionOptions
    from ..problem.sources import Box

    tol = TABLE1_TOL if tol is None else tol
    rows = []
    total, done = sum(table1_work(h) for h in hs), 0.0
    if report is not None:
        report(done, total, f"h = {hs[0]:g} (row 1 of {len(hs)})" if len(hs) else "no rows")
    for k, h in enumerate(hs):
        clock = time.perf_counter()
        options = EvolutionOptions(tol=tol, backend=backend)
        case = Case(silo=Interval(1.0), source=[Box([0.45], [0.55], 0.1)], h=h, evolution=options)
        result = compare(case)
        rows.append(
            Table1Row(
                h=h,
                U_fe=result["U_fe"],
                U_fd=result["U_fd"],
                V_fe=result["V_fe"],
                V_fd=result["V_fd"],
                t_stop=result["t_stop"],
                steps=result["steps"],
                converged=result["converged"],
                seconds=time.perf_counter() - clock,
            ).to_dict()
        )
        done += table1_work(h)
        if report is not None:
            following = f"; next h = {hs[k + 1]:g}" if k + 1 < len(hs) else ""
            report(done, total, f"h = {h:g} done (row {k + 1} of {len(hs)}{following})")
    orders = {}
    for key in ("U_fe", "U_fd", "V_fe", "V_fd"):
        errors = [row[key] for row in rows]
        if max(errors) < ROUNDOFF or len(rows) < 2:
            orders[key] = None
            continue
        pairwise, fitted = observed_orders([row["h"] for row in rows], errors)
        orders[key] = {"pairwise": pairwise.tolist(), "fitted": fitted}
    return {
        "rows": rows,
        "orders": orders,
        "comparison": V_COMPARISON,
        "tol": tol,
    }
