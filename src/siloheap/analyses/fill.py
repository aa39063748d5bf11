r"""Filling a silo: how much it holds when the heap first touches the top, and when.

From an empty silo the heap grows into its similarity shape u = U(x) + c t + k,
v = V(x) (docs/method.md §2), with c = F/|Ω| (F = ∫ f, the volume poured per unit time)
and the offset k fixed by the mass balance ∫(u + v) = F t:

.. math::

    k = -\frac{1}{|\Omega|}\Big(\int_\Omega U + \int_\Omega V\Big).

The top is T(x) = H + tan θ · d(x), d the distance to the wall: a flat top (θ = 0) or
a conical roof rising from the wall at height H. The heap's free surface is u + v (the
rolling layer lies on the standing one): it first touches the top where
g = U + V − tan θ · d is largest, at

.. math::

    t_\mathrm{full} = \frac{S}{F}, \qquad
    S = |\Omega| H + \tan\theta \int d \;-\; A, \qquad
    A = \int_\Omega \big(\tan\theta\, d - U - V + \max g\big) ,

S the stored volume (the standing and the rolling layer), A = ∫(T − u − v) ≥ 0 the air
between the free surface and the top (so S never exceeds the volume below the top), and
u(x, t_full) + v(x) = U + V − max g + H the free surface. At a point inlet in 2D, V grows
like F/(2παβ r) (Example 2): there the free surface is the falling stream's, and within
h of the point (the case's resolution: a point inlet stands for one narrower than h) the
touch is judged by the standing layer alone. With a flat top and a point inlet at the
centre of a cylinder of radius R, as the rolling length ℓ → 0 with a rolling layer thin
beside the heap, U becomes the cone of slope α and A → πR²·Rα − πR²·Rα/3 = (2/3)πR³α,
the engineers' cone formula (the cylinder of the cone's height less the cone; the
issue's πR²·R tan φ/3 is the cone itself).

The shape U comes from the exact formulas where they exist (an interval; a disk with a
source radially symmetric about its centre: docs/method.md §3), integrated by
Gauss–Legendre panels, and from the true finite-element similarity solution elsewhere;
``method`` says which. ``method="evolution"`` (``siloheap fill --evolve``) instead runs the
evolution from the empty silo until u + v first reaches T at a node, and reads the same
numbers off that state (the similarity shape is then not assumed: docs/units.md §3).

A silo with open edges has no similarity shape: it fills until it spills over an open
part and tends to a steady state, and :func:`fill` runs the evolution
(:mod:`siloheap.analyses.fill_open`, docs/units.md §6).

References
----------
docs/units.md §3 (the method and the measured tables); docs/method.md §2–§3.
"""

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from ..errors import CaseError
from ..outputs import FillResult, with_units
from ..problem import units as _units
from ..problem.boundary import nearest_part
from ..problem.domains import Disk, Interval
from ..problem.openings import is_open
from .fill_open import WALL_LAYER, fill_open, near_point_inlets

__all__ = [
    "fill", "fill_with_heap", "labelled", "FILL_METHODS", "QUADRATURE_PANELS", "QUADRATURE_POINTS", "WALL_LAYER",
    "T_MAX_FACTOR",
]  # fmt: skip

FILL_METHODS = ("auto", "exact", "fe", "evolution")
#: Panels of the Gauss–Legendre quadrature of the exact profiles over the interval or
#: the radius (refined at the source's breakpoints): ∫U and ∫V to about 1e-10 relative.
QUADRATURE_PANELS = 2048
#: Gauss points per panel.
QUADRATURE_POINTS = 8
#: An evolution fills for at most this many times |volume below the top| / F: the heap
#: touches the top before the silo could hold all it was poured.
T_MAX_FACTOR = 1.5


class _Profile(NamedTuple):
    """What a fill needs of a similarity shape: integrals and values at candidate points."""

    method: str
    U_integral: float  #: ∫U over the domain of integration (Ω, or Ω_h for the finite elements)
    V_integral: float  #: ∫V
    d_integral: float  #: ∫d, d the distance to the wall
    area: float  #: the measure of the domain of integration
    rate: float  #: F, the volume poured per unit time
    points: np.ndarray  #: (k, dim) candidate points of the touch
    U: np.ndarray  #: (k,) U there
    V: np.ndarray  #: (k,) V there (infinite at a point inlet in 2D)
    d: np.ndarray  #: (k,) d there
    U_wall: np.ndarray  #: U + V at the wall (its nodes): the free surface there
    result: object = None  #: the finite elements' SimilarityResult (None for the exact formulas)


def _gauss_panels(length, breakpoints):
    """Gauss–Legendre points and weights on [0, length] and the panel knots, shape (q,), (q,), (k,)."""
    knots = np.linspace(0.0, length, QUADRATURE_PANELS + 1)
    inside = [b for b in np.asarray(breakpoints, dtype=float) if 0.0 < b < length]
    knots = np.unique(np.concatenate([knots, inside]))
    g, w = np.polynomial.legendre.leggauss(QUADRATURE_POINTS)
    a, b = knots[:-1, None], knots[1:, None]
    x = 0.5 * (a + b) + 0.5 * (b - a) * g
    return x.ravel(), (0.5 * (b - a) * w).ravel(), knots


def _exact_profile(case):
    """The exact profile of an interval, or of a disk with a source symmetric about its centre."""
    from ..solutions.exact import similarity_1d, similarity_radial

    silo, material, source = case.silo, case.material, case.source
    if isinstance(silo, Interval):
        length = float(silo.length)
        x, w, knots = _gauss_panels(length, source.breakpoints())
        U, V, c = similarity_1d(source, length, material, np.concatenate([x, knots]))
        q = len(x)
        d = np.minimum(knots, length - knots)
        return _Profile(
            "exact",
            float(w @ U[:q]),
            float(w @ V[:q]),
            float(w @ np.minimum(x, length - x)),
            length,
            c * length,
            knots[:, None],
            U[q:],
            V[q:],
            d,
            (U[q:] + V[q:])[[0, -1]],
        )
    radius, center = float(silo.radius), np.array(silo.center)
    # A ball's edge, and for a point inlet the edge of the disk of radius h where the touch is
    # judged by U alone (near_point_inlets): both are knots.
    breaks = [*source.radial_breakpoints(), *(case.h for term in source if term.singular)]
    r, w, knots = _gauss_panels(radius, breaks)
    U, V, c = similarity_radial(source, radius, center, material, np.concatenate([r, knots]))
    q = len(r)
    w = 2.0 * np.pi * r * w
    points = center + np.column_stack([knots, np.zeros_like(knots)])
    area = math.pi * radius**2
    return _Profile(
        "exact", float(w @ U[:q]), float(w @ V[:q]), float(w @ (radius - r)), area, c * area,
        points, U[q:], V[q:], radius - knots, (U[q:] + V[q:])[-1:],
    )


def _fe_profile(case):
    """The true finite-element similarity solution's profile, integrated on its mesh Ω_h."""
    from ..discretisations.mesh import Mesh, boundary_facets
    from ..solutions.solve import similarity

    result = similarity(case, "fe")
    mesh = Mesh(result.points, result.cells)
    weights = mesh.basis_integrals()
    area = float(mesh.measure.sum())
    d = nearest_part(case.silo.boundary_parts(), result.points)[1]
    wall = np.unique(boundary_facets(result.cells))
    return _Profile(
        "fe",
        float(weights @ result.U),
        float(result.V_cells @ mesh.measure),
        float(weights @ d),
        area,
        result.c * area,
        result.points,
        result.U,
        result.V,
        d,
        (result.U + result.V)[wall],
        result,
    )


def _has_exact(case):
    """True for an interval, and for a disk whose every term is symmetric about its centre."""
    silo = case.silo
    if isinstance(silo, Interval):
        return True
    if not isinstance(silo, Disk):
        return False
    try:
        case.source.radial_mass(np.array([float(silo.radius)]), np.array(silo.center))
    except CaseError:
        return False
    return True


def _length(value, case, key):
    """A height in the case's length unit: a quantity (a case in units) or a number (also as text: "20")."""
    if isinstance(value, str):
        try:
            return _units.number(float(value), key)
        except ValueError:
            pass
        if case.units is None:
            raise CaseError(key, f"the case has no units: give a number in its own length unit (got {value!r})")
    return _units.number(value, key, kind="length")


def labelled(result):
    """The keys and values of a :class:`~siloheap.outputs.FillResult` as text, each number with its unit."""
    units = result.units or {}
    return {
        key: f"{value:.6g} {units[key]}".rstrip() if isinstance(value, float) and key in units else value
        for key, value in result.to_dict().items()
        if key != "units"
    }


def fill(case, height=None, roof_angle=None, method="auto"):
    """The silo filled until its heap first touches the top; see :func:`fill_with_heap`.

    Returns
    -------
    siloheap.outputs.FillResult
    """
    return _fill(case, height, roof_angle, method)[0]


def fill_with_heap(case, height=None, roof_angle=None, method="auto"):
    """The silo filled until its heap first touches the top.

    Parameters
    ----------
    case : siloheap.problem.case.Case
        A silo (every boundary part a wall), or a silo with open parts (a bay with an
        open front): then :func:`siloheap.analyses.fill_open.fill_open`, the evolution to
        the first spill and the steady state.
    height : float or str, optional
        H, the height of the wall: a number in the case's length unit, or a quantity
        ("20 m") for a case in units. Needed for a closed silo; with open edges optional
        (the first touch of the top is then also reported).
    roof_angle : str, optional
        θ with units ("30 deg"): a conical roof rising from the wall at H, T = H + tan θ · d.
        None (default): a flat top at H.
    method : {"auto", "exact", "fe", "evolution"}
        The similarity shape from the exact formulas (an interval; a disk with a source
        symmetric about its centre) or from the true finite elements, or the evolution
        from the empty silo. ``auto``: exact where it exists, finite elements elsewhere.

    Returns
    -------
    siloheap.outputs.FillResult
        In the case's units (SI for a case in units); ``units`` maps each field to its unit.
    heap : siloheap.results.SimilarityResult or siloheap.results.EvolutionResult
        The heap when it touches the top, for a figure: the similarity solution on its
        nodes (the exact formulas' on the mesh of size h) with U replaced by the standing
        layer's height then, U − max g + H (the free surface is that + V), or the
        evolution's state then; with open edges the evolution's state at its end (the
        steady state where it settled).

    Raises
    ------
    CaseError
        A bad height or angle, no height for a closed silo, a roof or a similarity method
        with open edges, a height the similarity heap exceeds already at its foot, an
        exact method where none exists.
    """
    summary, profile = _fill(case, height, roof_angle, method)
    if summary.method == "evolution":
        return summary, profile
    if profile.result is None:
        from ..solutions.exact import exact_similarity

        result = exact_similarity(case)
    else:
        result = profile.result
    d = nearest_part(case.silo.boundary_parts(), result.points)[1]
    g = _surface(case, result.points, result.U, result.V) - math.tan(math.radians(summary.roof_angle)) * d
    return summary, dataclasses.replace(result, U=result.U - float(g.max()) + summary.height)


def _surface(case, points, U, V):
    """The height the touch is judged by: U + V, and U alone within h of a 2D point inlet."""
    return np.where(near_point_inlets(case, points), U, U + V)


def _fill(case, height, roof_angle, method):
    """The FillResult and what it was read from (a _Profile, or the evolution's result)."""
    if case.source.time_dependent:
        raise CaseError("source", "fill needs a source that does not change with time")
    if is_open(case.silo):  # no similarity shape: the evolution to the first spill and the steady state
        if roof_angle is not None:
            raise CaseError("roof_angle", "a silo with open edges has a flat top only (no wall all round to rise from)")
        if method not in FILL_METHODS:
            raise CaseError("method", f"must be one of {', '.join(FILL_METHODS)} (got {method!r})")
        return fill_open(case, None if height is None else _length(height, case, "height"), method)
    if height is None:
        raise CaseError("height", "a closed silo needs the height of its wall (--height): it fills until the top")
    H = _length(height, case, "height")
    tan_theta = 0.0 if roof_angle is None else _roof_slope(roof_angle)
    if method not in FILL_METHODS:
        raise CaseError("method", f"must be one of {', '.join(FILL_METHODS)} (got {method!r})")
    if method == "evolution":
        return _by_evolution(case, H, tan_theta, roof_angle)
    if method == "auto":
        method = "exact" if _has_exact(case) else "fe"
    if method == "exact" and not _has_exact(case):
        raise CaseError("method", f"no exact similarity solution is known for this {case.silo.kind} case; use fe")
    profile = _exact_profile(case) if method == "exact" else _fe_profile(case)
    return _result(case, profile, H, tan_theta, roof_angle), profile


def _roof_slope(roof_angle):
    theta = _units.number(roof_angle, "roof_angle", kind="angle", positive=False)
    if not 0.0 <= theta < math.pi / 2:
        raise CaseError("roof_angle", f"must be at least 0 deg and less than 90 deg (got {roof_angle!r})")
    return math.tan(theta)


def _result(case, p, H, tan_theta, roof_angle):
    """The fill numbers of a similarity profile (the formulas of the module's docstring)."""
    g = _surface(case, p.points, p.U, p.V) - tan_theta * p.d
    top = int(np.argmax(g))
    g_max = float(g[top])
    geometric = case.silo.area * H + tan_theta * p.d_integral
    air = tan_theta * p.d_integral - p.U_integral - p.V_integral + p.area * g_max
    stored = geometric - air
    wall = p.U_wall - g_max + H
    # The standing layer u = U − max g + H then must be nowhere negative (min U is 0, at the wall
    # or at a candidate point): a lower H would be reached by the rolling layer alone, before the
    # heap had its similarity shape.
    foot = min(float(np.min(p.U)), 0.0)
    if foot - g_max + H < 0 or stored <= 0:
        raise CaseError("height", f"the heap's similarity shape is {g_max - foot:.4g} tall: H must exceed it")
    density = case.material.bulk_density
    summary = FillResult(
        method=p.method,
        height=H,
        roof_angle=0.0 if roof_angle is None else math.degrees(math.atan(tan_theta)),
        time_to_full=stored / p.rate,
        stored_volume=stored,
        stored_mass=None if density is None else stored * density,
        effective_capacity=stored / geometric,
        geometric_volume=geometric,
        air_volume=air,
        rolling_volume=p.V_integral,
        wall_height_min=float(np.min(wall)),
        wall_height_max=float(np.max(wall)),
        height_range=float(np.max(p.U) - np.min(p.U)),
        touch_point=p.points[top].tolist(),
        rise_speed=p.rate / p.area,
        volume_rate=p.rate,
    )
    return with_units(summary, case)


def _top_distance_integral(case):
    """∫ d over the silo (d the distance to the wall), by P1 on the silo's triangulation."""
    from ..discretisations.mesh import mesh_silo

    mesh = mesh_silo(case.silo, case.h)
    return float(mesh.basis_integrals() @ nearest_part(case.silo.boundary_parts(), mesh.points)[1])


def _by_evolution(case, H, tan_theta, roof_angle):
    """The evolution from the empty silo until the free surface u + v first reaches the top at a node."""
    from ..evolution.loop import Evolution
    from ..evolution.trackers import Tracker

    class Filling(Evolution):
        """The evolution with no similarity stop: it runs until the heap touches the top."""

        def stop_rules(self):
            return []

    class TouchTop(Tracker):
        """Stop ("full") at the first step where u + v ≥ T at a node (u alone within h of a 2D point
        inlet); keep the rolling layer's volume."""

        def __init__(self, top, near):
            self.top, self.near, self.rolling = top, near, math.nan

        def surface(self, stepper, state):
            u, v = stepper.to_nodes(state.u), stepper.to_nodes(state.v)
            return np.where(self.near, u, u + v)

        def handle(self, evolution, state):
            return "full" if np.max(self.surface(evolution.stepper, state) - self.top) >= 0 else None

        def finalize(self, evolution, state, reason):
            self.rolling = float(evolution.stepper.mass(np.zeros_like(state.u), state.v))

    d_integral = tan_theta and _top_distance_integral(case)
    geometric = case.silo.area * H + tan_theta * d_integral
    evolution = Filling(case)
    stepper = evolution.stepper
    evolution.options = evolution.options.replace(t_max=T_MAX_FACTOR * geometric / stepper.mass_rate(0.0))
    d = nearest_part(case.silo.boundary_parts(), stepper.points)[1]
    near = near_point_inlets(case, stepper.points)
    touch = TouchTop(H + tan_theta * d, near)
    result = evolution.run(trackers=[touch])
    if result.meta["stop"] != "full":
        raise CaseError("height", f"the heap did not reach the top by t = {result.t:.6g} (stop: {result.meta['stop']})")
    u = result.u
    stored = result.poured
    wall = (u + result.v)[d <= WALL_LAYER * case.h]
    first = int(np.argmax(np.where(near, u, u + result.v) - touch.top))
    density = case.material.bulk_density
    summary = FillResult(
        method="evolution",
        height=H,
        roof_angle=0.0 if roof_angle is None else math.degrees(math.atan(tan_theta)),
        time_to_full=result.t,
        stored_volume=stored,
        stored_mass=None if density is None else stored * density,
        effective_capacity=stored / geometric,
        geometric_volume=geometric,
        air_volume=geometric - stored,
        rolling_volume=touch.rolling,
        wall_height_min=float(np.min(wall)),
        wall_height_max=float(np.max(wall)),
        height_range=float(np.max(u) - np.min(u)),
        touch_point=stepper.points[first].tolist(),
        rise_speed=result.c,
        volume_rate=result.c * stepper.area,
        steps=result.steps,
    )
    return with_units(summary, case), result
