r"""Filling a bay with open edges: when it first spills over its front, and what it holds then and at steady state.

With part of the boundary open (docs/open-edges.md) there is no similarity shape: the heap
grows from the empty silo until its rolling layer reaches an open part, spills over it,
and tends to the steady state in which the outflow balances the pouring. :func:`fill_open`
runs that evolution (the steady stop rule of :class:`~siloheap.evolution.steady.SteadyStop`)
and reads off it

* the **first spill**: the first accepted step at whose end the volume that has left
  through the open parts exceeds :data:`SPILL_FRACTION` of the volume poured,

  .. math::

      \mathrm{out}(t_s) > \varepsilon\, \mathrm{poured}(t_s), \qquad \varepsilon = 10^{-9},

  the open part it spills over (the one through which most has left by then), the stored
  volume Σ|cell|(u + v) and the volume out at that step;
* the **steady state**: the stored volume and the volume out when the stop rule fires
  (or, where it does not settle by ``t_max``, at ``t_max`` with ``steady_converged`` false);
* with a height H, the first step where the free surface u + v reaches H at a node (u alone
  within h of a 2D point inlet, as for a closed silo), and whether that or the spill came
  first.

Why a fraction and not the first step with positive outflow: the upwind transport carries
the rolling layer one cell further per step with values that fall geometrically ahead of
the heap, so the first positive outflow is a denormal (5e-324 measured on an interval at
h = 0.025, long before the heap's foot reaches the edge): a property of the arithmetic, not
of the heap. The mass balance poured = stored + out holds to round-off, 1e-12 relative;
ε = 1e-9 is a thousand times that, and in a real bay (hundreds of m³) a few cm³, a handful
of grains. The spill time so defined converges at first order in h (docs/units.md §6).

References
----------
docs/units.md §6 (the method and the measured bay); docs/open-edges.md §3.
"""

import math

import numpy as np

from ..errors import CaseError
from ..evolution.trackers import ANY_TIME, Tracker
from ..outputs import FillResult, with_units
from ..problem.boundary import nearest_part

__all__ = ["fill_open", "near_point_inlets", "SpillWatch", "SPILL_FRACTION", "WALL_LAYER"]

#: The first spill: the volume out exceeds this fraction of the volume poured (the module's docstring).
SPILL_FRACTION = 1e-9
#: An evolution's wall nodes: those within this many h of the wall (the first layer of
#: a staircase grid lies within h/√2 of a curved wall).
WALL_LAYER = 0.75


def near_point_inlets(case, points):
    """True at the points within h of a point inlet of a 2D silo, where V is the stream's (∝ 1/r).

    There the touch is judged by the standing layer alone (docs/units.md §3); a 1D point
    inlet's rolling layer is finite (Example 1) and needs no such exclusion.
    """
    points = np.asarray(points, dtype=float).reshape(len(points), -1)
    near = np.zeros(len(points), dtype=bool)
    if case.dim != 2:
        return near
    for term in case.source:
        if term.singular:  # a point mass: V ∝ 1/r about it
            near |= np.linalg.norm(points - np.asarray(term.at, dtype=float), axis=1) < case.h
    return near


class _Moment(dict):
    """What a moment of the run was: t, steps, poured, stored, out (and, for a touch, the heap's numbers)."""


class SpillWatch(Tracker):
    """Observe a run with open edges: its first spill and, given a top, its first touch.

    A :class:`~siloheap.evolution.trackers.Tracker` placed after the run's
    :class:`~siloheap.evolution.steady.SteadyStop` (which adds each step's outflow to
    ``state.out`` first). It needs every step while a moment is pending (its horizon is
    None), and lets the loop take blocks once both are recorded. It never stops the run.

    Parameters
    ----------
    top : float or None
        H: the free surface u + v reaching it at a node is the touch.
    near : ndarray of bool, shape (n,)
        The nodes within h of a 2D point inlet (judged by u alone).
    walls : ndarray of bool, shape (n,)
        The nodes within :data:`WALL_LAYER` h of the boundary whose nearest part is a wall
        (the heap's height at the wall).
    """

    def __init__(self, top, near, walls):
        self.top, self.near, self.walls = top, near, walls
        self.spill = self.touch = None

    def _pending(self):
        return self.spill is None or (self.top is not None and self.touch is None)

    def _moment(self, evolution, state):
        return _Moment(t=float(state.t), steps=int(state.steps), poured=float(state.poured),
                       stored=float(evolution.mass(state)), out=float(state.out.sum()))  # fmt: skip

    def handle(self, evolution, state):
        stepper = evolution.stepper
        if self.spill is None and float(state.out.sum()) > SPILL_FRACTION * state.poured:
            self.spill = self._moment(evolution, state)
            self.spill["part"] = stepper.outlets.labels[int(np.argmax(state.out))]
        if self.top is not None and self.touch is None:
            u, v = stepper.to_nodes(state.u), stepper.to_nodes(state.v)
            surface = np.where(self.near, u, u + v)
            if float(np.max(surface)) >= self.top:
                touch = self._moment(evolution, state)
                wall = (u + v)[self.walls]
                touch.update(
                    rolling=float(stepper.mass(np.zeros_like(state.u), state.v)),
                    wall_min=float(wall.min()) if wall.size else None,
                    wall_max=float(wall.max()) if wall.size else None,
                    height_range=float(u.max() - u.min()),
                    point=stepper.points[int(np.argmax(surface))].tolist(),
                )
                self.touch = touch
        return None

    def horizon(self, evolution, state):
        return None if self._pending() else ANY_TIME

    def handle_steps(self, evolution, state, steps):
        return None  # both moments recorded before the loop takes blocks


def _error(poured, stored, out):
    return (poured - stored - out) / poured if poured > 0 else 0.0


def fill_open(case, height=None, method="auto"):
    """The evolution of a case with open edges from the empty silo: first spill, touch, steady state.

    Parameters
    ----------
    case : siloheap.problem.case.Case
        A silo with at least one open part and a source constant in time.
    height : float, optional
        H in the case's length unit (already read: :func:`siloheap.analyses.fill.fill`
        reads quantities). None: no top.
    method : {"auto", "evolution"}
        There is no similarity shape with open edges: the evolution either way.

    Returns
    -------
    summary : siloheap.outputs.FillResult
        ``method`` = ``evolution``; the closed silo's fields (``time_to_full``,
        ``stored_volume``, … ``touch_point``) describe the touch of the top, null where
        there is none (no height, or the heap settles below it); the ``spill_*``,
        ``*_steady`` fields and ``first_event`` the open case's moments.
    result : siloheap.results.EvolutionResult
        The state at the end of the run (the steady state where it settled).

    Raises
    ------
    CaseError
        ``exact`` or ``fe`` asked for (no similarity shape).
    """
    from ..evolution.loop import Evolution

    if method not in ("auto", "evolution"):
        raise CaseError("method", "a silo with open edges has no similarity shape: fill runs the evolution (auto)")
    evolution = Evolution(case)
    stepper = evolution.stepper
    # The wall nodes: within WALL_LAYER h of the boundary, a wall the nearest part (not the
    # open nodes at a gate's ends, held at u = 0).
    parts = case.silo.boundary_parts()
    nearest, distance = nearest_part(parts, stepper.points)
    walls = (distance <= WALL_LAYER * case.h) & np.array([not parts[k].open for k in nearest], dtype=bool)
    watch = SpillWatch(None if height is None else float(height), near_point_inlets(case, stepper.points), walls)
    result = evolution.run(trackers=[watch])
    density = case.material.bulk_density
    mass = lambda volume: None if density is None or volume is None else volume * density  # noqa: E731
    spill, touch = watch.spill or {}, watch.touch or {}
    out = float(sum(result.meta["steady"]["outflow"].values()))
    geometric = None if height is None else float(height) * stepper.area
    stored = touch.get("stored")
    first = None
    if spill and touch:
        first = "top" if touch["steps"] < spill["steps"] else "spill" if spill["steps"] < touch["steps"] else "both"
    elif spill or touch:
        first = "spill" if spill else "top"
    summary = FillResult(
        method="evolution",
        height=None if height is None else float(height),
        roof_angle=0.0,
        time_to_full=touch.get("t"),
        stored_volume=stored,
        stored_mass=mass(stored),
        effective_capacity=None if stored is None else stored / geometric,
        geometric_volume=geometric,
        air_volume=None if stored is None else geometric - stored,
        rolling_volume=touch.get("rolling"),
        wall_height_min=touch.get("wall_min"),
        wall_height_max=touch.get("wall_max"),
        height_range=touch.get("height_range"),
        touch_point=touch.get("point"),
        rise_speed=result.c,
        volume_rate=result.c * stepper.area,
        steps=result.steps,
        spill_time=spill.get("t"),
        spill_part=spill.get("part"),
        stored_volume_at_spill=spill.get("stored"),
        stored_mass_at_spill=mass(spill.get("stored")),
        outflow_at_spill=spill.get("out"),
        mass_error_at_spill=_error(spill["poured"], spill["stored"], spill["out"]) if spill else None,
        stored_volume_steady=result.mass,
        stored_mass_steady=mass(result.mass),
        outflow_steady=out,
        mass_error_steady=_error(result.poured, result.mass, out),
        steady_time=result.t,
        steady_converged=bool(result.converged),
        first_event=first,
    )
    if not math.isfinite(summary.steady_time):
        summary.steady_time = None
    return with_units(summary, case), result
