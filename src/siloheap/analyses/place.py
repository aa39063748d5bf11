r"""Placing the inlets: the positions that let a silo hold the most (or keep its heap flattest).

N inlets, each a copy of the case's first source term (a ball or a box: its size and
intensity kept) centred at x_1, …, x_N, each at least ``min_distance`` from the wall, are
placed to maximise the effective capacity of the filled silo
(:func:`siloheap.analyses.fill.fill`: the stored volume over the silo's volume when the heap
first touches the top) or to minimise the heap's height range max U − min U:

.. math::

    \max_{x_1, \dots, x_N \in \Omega_\delta} \; \mathrm{capacity}(x_1, \dots, x_N),
    \qquad \Omega_\delta = \{x \in \Omega : \mathrm{dist}(x, \partial\Omega) \ge \delta\}.

With a flat top the capacity is 1 − A/(|Ω|H), A the air between the heap and the top, so
the best layout does not depend on H; a roof (``roof_angle``) weighs the air near the wall.

**The optimiser** is a multistart Nelder–Mead. The objective is one finite-element solve
per layout (the true similarity shape: ``method="fe"`` throughout, so that the closed
form of a centred inlet does not make the objective jump there); it is continuous in the
positions but not smooth — the inlets' intersections with the mesh change as they move —
so difference gradients are noise, and a derivative-free simplex search suits its 2N
variables. The optimum is not unique (inlets can be exchanged, a symmetric silo reflects a
layout) and local optima exist, hence the starts: ``starts × CANDIDATES_PER_START`` layouts
drawn in Ω_δ (seeded: the result is reproducible) are evaluated side by side on the
cluster, and Nelder–Mead runs from the best ``starts`` of them, each search one task on
the cluster. Layouts outside Ω_δ cost :data:`INFEASIBLE` (the simplex turns back).

References
----------
docs/sweeps.md (placing the inlets); docs/units.md §3 (the fill).
"""

import math
from dataclasses import dataclass

import numpy as np

from ..errors import CaseError

__all__ = ["PlaceResult", "place", "layout_objective", "OBJECTIVES", "CANDIDATES_PER_START", "INFEASIBLE", "XATOL"]

OBJECTIVES = ("capacity", "height-range")
#: Layouts drawn per local search; the best ``starts`` of them start the searches.
CANDIDATES_PER_START = 4
#: The objective of a layout with an inlet closer to the wall than allowed.
INFEASIBLE = 1e6
#: Nelder–Mead's tolerance on the positions, in mesh sizes h: below a fraction of h the
#: objective's variation is the mesh's own (the inlet's cut of the cells, the peak
#: sampled at nodes; measured on the unit disk, f on a ball of radius 0.2: the capacity
#: varies by ±1e-3 between centres 0.02 apart at h = 0.05 and 0.1, and falls steadily
#: away from the centre at h = 0.025: 0.879066, 0.878809, 0.876997 at 0, 0.05, 0.1).
XATOL = 0.25
#: Nelder–Mead's tolerance on the objective (capacities and height ranges are O(1)).
FATOL = 1e-5
#: Evaluations of one local search at most, per variable.
EVALUATIONS_PER_VARIABLE = 40


@dataclass
class PlaceResult:
    """The best layout found.

    Attributes
    ----------
    centers : ndarray, shape (N, d)
    objective : str
    value : float
        The capacity (to be maximised) or the height range (minimised) at the layout.
    capacity, height_range : float
    evaluations : int
        Layouts evaluated (each a finite-element solve).
    starts : int
    """

    centers: np.ndarray
    objective: str
    value: float
    capacity: float
    height_range: float
    evaluations: int
    starts: int

    def summary(self):
        """The result as :class:`siloheap.outputs.PlaceSummary` (``siloheap place --json``)."""
        from ..outputs import PlaceSummary

        return PlaceSummary(
            centers=self.centers.tolist(), objective=self.objective, value=self.value,
            effective_capacity=self.capacity, height_range=self.height_range, evaluations=self.evaluations,
            starts=self.starts,
        )  # fmt: skip


def _template(case):
    term = list(case.source)[0]
    if not hasattr(term, "center") and not hasattr(term, "lower"):
        raise CaseError("source[0]", "an inlet to place must be a ball or a box")
    return term


def _moved(term, center):
    """A copy of a ball or a box term centred at ``center``."""
    import dataclasses

    center = np.asarray(center, dtype=float)
    if getattr(term, "center", None) is not None:
        return dataclasses.replace(term, center=center)
    lower, upper = np.asarray(term.lower, dtype=float), np.asarray(term.upper, dtype=float)
    half = (upper - lower) / 2
    return dataclasses.replace(term, lower=center - half, upper=center + half)


def _reach(term):
    """How far the inlet reaches from its centre (a ball's radius; a box's half-diagonal)."""
    if getattr(term, "center", None) is not None:
        return float(term.radius)
    return float(np.linalg.norm((np.asarray(term.upper) - np.asarray(term.lower)) / 2))


def layout_objective(case, centers, objective="capacity", height=None, roof_angle=None, min_distance=None):
    """The value to minimise for a layout: −capacity or the height range; :data:`INFEASIBLE` outside Ω_δ.

    Parameters
    ----------
    case : siloheap.problem.case.Case
    centers : array_like, shape (N, d) or (N·d,)
    objective : {"capacity", "height-range"}
    height : float, optional
        The wall's height (default: the silo's diameter; the flat top's capacity ranks the
        layouts alike at any height).
    roof_angle : float or str, optional
    min_distance : float, optional
        δ (default: the inlet's reach, so that it stays inside the silo).
    """
    from ..threads import serial_blas
    from .fill import fill

    term = _template(case)
    dim = case.dim
    centers = np.asarray(centers, dtype=float).reshape(-1, dim)
    delta = _reach(term) if min_distance is None else float(min_distance)
    if not all(case.silo.contains_ball(c, delta) for c in centers):
        return INFEASIBLE
    layout = case.replace(source=[_moved(term, c) for c in centers])
    height = case.silo.diameter if height is None else height
    with serial_blas():
        result = fill(layout, height, roof_angle=roof_angle, method="fe")
    return -float(result.effective_capacity) if objective == "capacity" else float(result.height_range)


def _evaluate(case, options, centers):
    return layout_objective(case, centers, **options)


def _search(case, options, start, extent):
    """Nelder–Mead from one layout; returns (x, value, evaluations)."""
    from scipy.optimize import minimize

    count = [0]

    def f(x):
        count[0] += 1
        return layout_objective(case, x, **options)

    n = len(start)
    solution = minimize(
        f, np.asarray(start, dtype=float), method="Nelder-Mead",
        options={"xatol": XATOL * case.h, "fatol": FATOL, "maxfev": EVALUATIONS_PER_VARIABLE * n,
                 "initial_simplex": _simplex(np.asarray(start, dtype=float), 0.1 * extent)},
    )  # fmt: skip
    return solution.x, float(solution.fun), count[0]


def _simplex(x0, step):
    """The initial simplex: x0 and x0 moved by ``step`` along each axis (toward the inside of Ω's box)."""
    simplex = [x0]
    for k in range(len(x0)):
        x = x0.copy()
        x[k] += step
        simplex.append(x)
    return np.array(simplex)


def _candidates(case, inlets, count, delta, rng):
    """``count`` layouts of ``inlets`` centres drawn uniformly in Ω_δ (rejection in the box)."""
    lower, upper = (np.asarray(b, dtype=float) for b in case.silo.bounds())
    layouts, tries = [], 0
    while len(layouts) < count:
        tries += 1
        if tries > 1000 * count:
            raise CaseError("--min-distance", "leaves (almost) no room for the inlets in the silo")
        centers = lower + (upper - lower) * rng.random((inlets, case.dim))
        if all(case.silo.contains_ball(c, delta) for c in centers):
            layouts.append(centers.ravel())
    return layouts


def place(case, inlets, objective="capacity", height=None, roof_angle=None, min_distance=None, starts=4,
          seed=0, scheduler="serial", workers=None):  # fmt: skip
    """The inlet positions that maximise the capacity (or minimise the height range); the module says how.

    Parameters
    ----------
    case : siloheap.problem.case.Case
        Its first source term is the inlet copied ``inlets`` times (its position ignored).
    inlets : int
    objective : {"capacity", "height-range"}
    height, roof_angle, min_distance
        As in :func:`layout_objective`.
    starts : int
        Local searches (from the best of ``starts × CANDIDATES_PER_START`` drawn layouts).
    seed : int
    scheduler : str, optional
        ``"serial"``, ``"local"`` or a Dask scheduler's address: where the layouts and the
        searches run.
    workers : int, optional

    Returns
    -------
    PlaceResult
    """
    from .fit import _Mapper

    if objective not in OBJECTIVES:
        raise CaseError("--objective", f"must be one of {', '.join(OBJECTIVES)} (got {objective!r})")
    if not isinstance(inlets, int) or inlets < 1:
        raise CaseError("--inlets", f"must be a positive integer (got {inlets!r})")
    term = _template(case)
    delta = _reach(term) if min_distance is None else float(min_distance)
    if delta < _reach(term):
        raise CaseError("--min-distance", f"must be at least the inlet's reach {_reach(term):g} (it must stay inside)")
    options = {"objective": objective, "height": height, "roof_angle": roof_angle, "min_distance": delta}
    extent = case.silo.span
    rng = np.random.default_rng(seed)
    layouts = _candidates(case, inlets, starts * CANDIDATES_PER_START, delta, rng)
    with _Mapper(scheduler, workers) as mapper:
        values = mapper.map(_evaluate, case, options, layouts)
        order = np.argsort(values, kind="stable")[:starts]
        searches = mapper.map(_search_task, case, options, extent, [layouts[k] for k in order])
    evaluations = len(layouts) + sum(s[2] for s in searches)
    best = min(searches, key=lambda s: s[1])
    centers = np.asarray(best[0]).reshape(inlets, case.dim)
    layout = case.replace(source=[_moved(term, c) for c in centers])
    from .fill import fill

    final = fill(layout, case.silo.diameter if height is None else height, roof_angle=roof_angle, method="fe")
    value = float(final.effective_capacity) if objective == "capacity" else float(final.height_range)
    if not math.isfinite(value):
        raise CaseError("--inlets", "no feasible layout found")
    return PlaceResult(
        centers=centers, objective=objective, value=value, capacity=float(final.effective_capacity),
        height_range=float(final.height_range), evaluations=int(evaluations), starts=int(starts),
    )  # fmt: skip


def _search_task(case, options, extent, start):
    return _search(case, options, start, extent)
