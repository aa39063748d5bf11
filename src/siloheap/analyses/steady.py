r"""The steady state of a silo with open edges: exact under a uniform rain, else the evolution's.

:func:`steady` answers ``siloheap steady CASE``: with ``method="exact"`` (the default
where it applies: a uniform rain over the whole table) the distance-function state
u = α d and its ray transport (:mod:`siloheap.solutions.steady`) at the nodes of the
case's grid; with ``method="evolve"`` the evolution run until its steady stop rule
(:class:`~siloheap.evolution.steady.SteadyStop`) or its limits. Either way it reports
the stored volume, the outflow per open part and the heap's maximum height
(:class:`~siloheap.outputs.SteadySummary`), and the result has the arrays of an
evolution's (``points``, ``u``, ``v``, ``t``).

:func:`steady_orders` is ``compare`` for open cases: the evolution against the exact
steady state on a sequence of grids, with the errors of u and v (max and L¹) and their
fitted orders.

References
----------
docs/open-edges.md §3–§5.
"""

import math

import numpy as np

from ..errors import CaseError
from ..outputs import EvolutionMeta, SteadyOrders, SteadySummary
from ..results import EvolutionResult

__all__ = ["steady", "exact_applies", "steady_orders", "errors_against_exact", "STEADY_METHODS"]

STEADY_METHODS = ("exact", "evolve")
#: Distances to two open parts this close, relative to the basin lattice's spacing, are a tie.
TIE = 1e-9


def exact_applies(case):
    """Whether the exact steady state applies: a uniform rain (every source term uniform)."""
    return {term.kind for term in case.source} == {"uniform"}


def _basin_fractions(case, state):
    """The share of the rain that leaves through each open part: the areas of their basins.

    A closed form's basins are those of the nearest open part (the rays are straight), on a
    lattice finer than the case's h; a lattice node as near to two parts as to one (on the
    ridge between them, to :data:`TIE` of the lattice's spacing) drains to them in equal shares,
    so that a symmetric table splits its outflow exactly.
    """
    from ..discretisations.grid import Grid

    parts = case.silo.boundary_parts()
    opens = [k for k, p in enumerate(parts) if p.open]
    if len(opens) == 1:
        return {parts[opens[0]].label: 1.0}
    grid = Grid(case.silo, case.h / 4 if case.dim == 2 else case.h / 64)
    distance = np.column_stack([parts[k].distance(grid.points) for k in opens])
    nearest = distance <= distance.min(axis=1, keepdims=True) + TIE * grid.h
    area = grid.to_nodes(grid.volume) @ (nearest / nearest.sum(axis=1, keepdims=True))
    return {parts[k].label: float(a / area.sum()) for k, a in zip(opens, area)}


def _exact(case):
    from ..discretisations.grid import Grid
    from ..solutions.steady import exact_steady

    state = exact_steady(case)
    grid = Grid(case.silo, case.h)
    points = grid.points
    u, v = state.u(points), state.v(points)
    vol = grid.to_nodes(grid.volume)
    pouring = state.f0 * grid.area
    shares = _basin_fractions(case, state)
    parts = {label: pouring * share for label, share in shares.items()}
    result = EvolutionResult(
        points=points, u=u, v=v, t=math.inf, steps=0, mass=float(vol @ (u + v)), poured=pouring, converged=True,
        spread=math.nan, v_residual=math.nan, rise_rate=0.0, c=pouring / grid.area,
        grid_shape=np.array(grid.shape), grid_index=grid.index, axis_x=grid.axes[0],
        axis_y=grid.axes[1] if grid.dim == 2 else np.zeros(1),
        meta=EvolutionMeta(
            method="exact", discretisation="grid", stop="exact", instability=None, stability=None,
            case=case.to_dict(), options=case.evolution.to_dict(), area=grid.area,
            steady={"outflow": parts, "formula": state.formula},
        ).to_dict(),
    )  # fmt: skip
    summary = SteadySummary(
        method="exact", converged=True, verdict="steady", poured=pouring, stored=result.mass,
        outflow=float(sum(parts.values())), outflow_parts=parts, max_height=float(u.max()), mass_error=0.0,
        t=None, steps=None, formula=state.formula,
    )  # fmt: skip
    return summary, result


def _evolve(case, options=None, trackers=()):
    from ..evolution.loop import Evolution

    evolution = Evolution(case, options)
    result = evolution.run(trackers=trackers)
    record = result.meta["steady"]
    parts = record["outflow"]
    out = float(sum(parts.values()))
    summary = SteadySummary(
        method="evolve", converged=bool(result.converged), verdict="steady" if result.converged else "unsettled",
        poured=result.poured, stored=result.mass, outflow=out, outflow_parts=parts, max_height=float(result.u.max()),
        mass_error=(result.poured - result.mass - out) / result.poured if result.poured > 0 else 0.0,
        t=result.t, steps=result.steps, u_rate=_finite(record["u_rate"]), imbalance=_finite(record["imbalance"]),
    )  # fmt: skip
    return summary, result


def _finite(x):
    return x if math.isfinite(x) else None


def steady(case, method=None, options=None, trackers=()):
    """The steady state of a case with open edges.

    Parameters
    ----------
    case : siloheap.problem.case.Case
        A silo with at least one open part.
    method : {"exact", "evolve"}, optional
        Default: ``exact`` where it applies (:func:`exact_applies`), else ``evolve``.
    options : siloheap.problem.options.EvolutionOptions, optional
        For ``evolve`` (default ``case.evolution``).
    trackers : sequence of Tracker
        Observers of the evolution (a progress bar).

    Returns
    -------
    summary : siloheap.outputs.SteadySummary
    result : siloheap.results.EvolutionResult
        ``t`` = inf for the exact state.

    Raises
    ------
    CaseError
        A closed silo, an unknown method, ``exact`` for a source that is not a uniform rain.
    """
    from ..problem.openings import is_open

    if not is_open(case.silo):
        raise CaseError("boundary", "a closed silo has no steady state (its heap rises forever): open a part in "
                                    "[boundary], or use evolve / similarity")  # fmt: skip
    if method is None:
        method = "exact" if exact_applies(case) else "evolve"
    if method == "exact":
        return _exact(case)
    if method == "evolve":
        return _evolve(case, options, trackers)
    raise CaseError("method", f"must be one of {', '.join(STEADY_METHODS)} (got {method!r})")


def _volumes(result, case):
    """The control volumes of an evolution result's nodes: the grid's, or the median dual's of its triangles."""
    if result.cells is not None:
        from ..discretisations.dual import DualMesh
        from ..discretisations.mesh import Mesh

        return DualMesh.from_mesh(Mesh(result.points, result.cells)).volume
    from ..discretisations.grid import Grid

    grid = Grid(case.silo, case.h)
    return grid.to_nodes(grid.volume)


def errors_against_exact(result, case, interior=0.0):
    """‖u − u_exact‖ and ‖v − v_exact‖, max and L¹ (Σ|cell|·|error|), at an evolution's nodes (grid or mesh).

    ``interior`` > 0 leaves out the nodes closer than that to the boundary.
    """
    from ..problem.boundary import nearest_part
    from ..solutions.steady import exact_steady

    state = exact_steady(case)
    vol = _volumes(result, case)
    keep = nearest_part(case.silo.boundary_parts(), result.points)[1] >= interior if interior > 0 else slice(None)
    eu = np.abs(result.u - state.u(result.points))[keep]
    ev = np.abs(result.v - state.v(result.points))[keep]
    w = vol[keep]
    return {"u_max": float(eu.max()), "u_l1": float(w @ eu), "v_max": float(ev.max()), "v_l1": float(w @ ev)}


def steady_orders(case, hs, options=None):
    """The evolution's steady state against the exact one at the spacings hs (on the case's discretisation).

    Returns
    -------
    siloheap.outputs.SteadyOrders
        The spacings, the errors of u and v (max and L¹) on each, and their fitted
        orders (the slope of log error against log h).
    """
    rows = []
    for h in hs:
        sub = case.replace(h=h)
        _, result = _evolve(sub, sub.evolution if options is None else options)
        if not result.converged:
            raise CaseError("evolution.t_max", f"the evolution at h = {h:g} did not settle by t = {result.t:g}")
        rows.append(errors_against_exact(result, sub))
    logh = np.log(np.asarray(hs, dtype=float))
    orders = {}
    for key in ("u_max", "u_l1", "v_max", "v_l1"):
        e = np.array([r[key] for r in rows])
        orders[key] = float(np.polyfit(logh, np.log(e), 1)[0]) if (e > 0).all() else None
    return SteadyOrders(h=[float(h) for h in hs], errors=rows, orders=orders)
