"""The analyses a sweep runs at each point: name → function(case, **options) → named scalars.

Each entry of :data:`ANALYSES` is a plain function of a :class:`~siloheap.problem.case.Case`
and keyword options that returns a dict of named scalars (numbers, booleans, strings),
with the names and types it can return declared by :func:`analysis` (a sweep file's
``outputs`` are checked against them before anything runs, and the store's variables get
their types from them). A new analysis is one decorated function here.

An analysis that computes its outputs but finds the point not a success (an evolution that
does not settle) raises :class:`PointFailure` with its status and the values it has.

References
----------
docs/sweeps.md.
"""

import math

import numpy as np

from ..errors import EXIT_UNSTABLE, CaseError

__all__ = ["ANALYSES", "analysis", "check_outputs", "output_types", "PointFailure"]

#: name → function(case, **options) -> dict of named scalars; each has ``.outputs`` (name → type).
ANALYSES = {}


class PointFailure(Exception):
    """A point computed but not a success: its exit status, one line, and the values it has.

    Parameters
    ----------
    status : int
        The command line's exit status for the same outcome (4: does not settle).
    message : str
    values : dict
    """

    def __init__(self, status, message, values):
        super().__init__(message)
        self.status = status
        self.values = values


def analysis(name, outputs):
    """Register ``function(case, **options) -> dict`` as the analysis ``name``.

    Parameters
    ----------
    name : str
    outputs : dict
        name → type (float, int, bool or str) of every scalar it returns.
    """

    def register(function):
        function.outputs = dict(outputs)
        ANALYSES[name] = function
        return function

    return register


def output_types(name):
    """name → type of the outputs of an analysis."""
    return ANALYSES[name].outputs


def check_outputs(name, outputs):
    """Refuse, with one line, an output the analysis does not return."""
    known = ANALYSES[name].outputs
    for output in outputs:
        if output not in known:
            raise CaseError("outputs", f"{name} has no output {output!r} (it has {', '.join(known)})")


def _finite_max(values):
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else math.nan


def _finite_min(values):
    finite = values[np.isfinite(values)]
    return float(finite.min()) if finite.size else math.nan


@analysis(
    "similarity",
    {"c": float, "max_U": float, "min_V": float, "max_V": float, "nodes": int, "newton_iterations": int},
)
def similarity_point(case, method="fe", solver=None):
    """The similarity solution (docs/method.md §2): c, max U (min U = 0), the range of V.

    Parameters
    ----------
    case : siloheap.problem.case.Case
    method : {"exact", "fe", "paper"}
    solver : str, optional
        The finite elements' linear solver.
    """
    from ..solutions.solve import similarity
    from ..threads import serial_blas

    options = {} if solver is None else {"solver": solver}
    with serial_blas():
        result = similarity(case, method, **options)
    return {
        "c": float(result.c),
        "max_U": float(np.max(result.U - np.min(result.U))),
        "min_V": _finite_min(result.V),
        "max_V": _finite_max(result.V),
        "nodes": int(len(result.points)),
        "newton_iterations": int(result.meta.get("newton_iterations", 0) or 0),
    }


EVOLVE_OPTIONS = ("scheme", "slope", "tol", "safety", "t_max", "max_steps", "backend")


@analysis(
    "evolve",
    {
        "t_stop": float, "steps": int, "stop": str, "converged": bool, "spread": float, "rise_rate": float,
        "c": float, "mass_error": float, "max_U": float, "instability_rate": float,
    },
)  # fmt: skip
def evolve_point(case, wall_time=None, **options):
    """The evolution to its similarity state (docs/method.md §5), on one thread.

    A sweep runs its points side by side, one per core, so each evolution takes the
    serial kernel (``threads = 1``; the parallel one computes the same numbers). An
    evolution that does not settle raises :class:`PointFailure` with status 4.

    Parameters
    ----------
    case : siloheap.problem.case.Case
    wall_time : float, optional
    **options
        Settings of the ``[evolution]`` table: scheme, slope, tol, safety, t_max,
        max_steps, backend.
    """
    from ..evolution.loop import evolve

    unknown = [k for k in options if k not in EVOLVE_OPTIONS]
    if unknown:
        raise CaseError(f"options.{unknown[0]}", f"not an option of evolve ({', '.join(EVOLVE_OPTIONS)}, wall_time)")
    settings = case.evolution.replace(threads=1, **options)
    result = evolve(case, settings, wall_time=wall_time)
    instability = result.meta.get("instability") or {}
    profile = result.u - result.u.min()
    values = {
        "t_stop": float(result.t),
        "steps": int(result.steps),
        "stop": str(result.meta["stop"]),
        "converged": bool(result.converged),
        "spread": float(result.spread),
        "rise_rate": float(result.rise_rate),
        "c": float(result.c),
        "mass_error": float((result.mass - result.poured) / result.poured) if result.poured else 0.0,
        "max_U": float(profile.max()),
        "instability_rate": float(instability.get("growth", math.nan)),
    }
    if result.meta["stop"] == "unstable":
        raise PointFailure(EXIT_UNSTABLE, f"the evolution does not settle (t = {result.t:.4g})", values)
    return values


@analysis("stability", {"sigma": float, "omega": float, "c": float, "n": int, "unstable": bool})
def stability_point(case, modes=1, h=None):
    """The leading eigenvalue σ ± iω of the scheme linearised at its similarity state (docs/stability.md).

    Parameters
    ----------
    case : siloheap.problem.case.Case
    modes : int
        Eigenvalues sought (the leading one is kept).
    h : float, optional
        Grid spacing of the analysis (the case's by default).
    """
    from ..stability.analysis import stability

    result = stability(case, modes=modes, h=h)
    return {
        "sigma": float(result.sigma),
        "omega": float(result.omega),
        "c": float(result.c),
        "n": int(result.n),
        "unstable": bool(result.sigma > 0),
    }


#: The fill analysis' outputs: the scalar fields of siloheap.outputs.FillResult.
FILL_OUTPUTS = {
    "time_to_full": float, "stored_volume": float, "effective_capacity": float, "geometric_volume": float,
    "air_volume": float, "rolling_volume": float, "wall_height_min": float, "wall_height_max": float,
    "height_range": float, "rise_speed": float, "volume_rate": float,
}  # fmt: skip


@analysis("fill", FILL_OUTPUTS)
def fill_point(case, height, roof_angle=None, method="auto"):
    """The silo filled until the heap first touches its top (siloheap.analyses.fill).

    Parameters
    ----------
    case : siloheap.problem.case.Case
    height : float or str
        The wall's height (a number in the case's length unit, or a quantity).
    roof_angle : float or str, optional
        A conical roof's angle (default a flat top).
    method : {"auto", "exact", "fe"}
    """
    from ..threads import serial_blas
    from .fill import fill

    with serial_blas():
        result = fill(case, height, roof_angle=roof_angle, method=method)
    return {name: float(getattr(result, name)) for name in FILL_OUTPUTS}


#: The steady analysis' outputs: the scalar fields of siloheap.outputs.SteadySummary (``t`` as ``t_stop``).
STEADY_OUTPUTS = {
    "method": str, "converged": bool, "verdict": str, "poured": float, "stored": float, "outflow": float,
    "max_height": float, "mass_error": float, "t_stop": float, "steps": int, "u_rate": float, "imbalance": float,
}  # fmt: skip


@analysis("steady", STEADY_OUTPUTS)
def steady_point(case, method=None, **options):
    """The steady state of a silo with open edges (siloheap.analyses.steady, docs/open-edges.md), on one thread.

    The outputs are ``siloheap steady --json``'s scalars under the same names, ``t`` as
    ``t_stop``; what that summary leaves empty (``t``, ``steps``, ``u_rate``, ``imbalance`` of
    the exact state) is NaN or −1. An evolution that does not settle raises
    :class:`PointFailure` with status 4, as the command exits.

    Parameters
    ----------
    case : siloheap.problem.case.Case
    method : {"exact", "evolve"}, optional
        Default: exact where it applies (a uniform rain), else the evolution.
    **options
        Settings of the ``[evolution]`` table: scheme, slope, tol, safety, t_max,
        max_steps, backend.
    """
    from .steady import steady

    unknown = [k for k in options if k not in EVOLVE_OPTIONS]
    if unknown:
        raise CaseError(f"options.{unknown[0]}", f"not an option of steady ({', '.join(EVOLVE_OPTIONS)}, method)")
    summary, _ = steady(case, method, options=case.evolution.replace(threads=1, **options))

    def number(value, fill):
        return fill if value is None else value

    values = {
        "method": str(summary.method),
        "converged": bool(summary.converged),
        "verdict": str(summary.verdict),
        "poured": float(summary.poured),
        "stored": float(summary.stored),
        "outflow": float(summary.outflow),
        "max_height": float(summary.max_height),
        "mass_error": float(summary.mass_error),
        "t_stop": float(number(summary.t, math.nan)),
        "steps": int(number(summary.steps, -1)),
        "u_rate": float(number(summary.u_rate, math.nan)),
        "imbalance": float(number(summary.imbalance, math.nan)),
    }
    if not summary.converged:
        message = f"the evolution does not reach its steady state (t = {summary.t:.4g})"
        raise PointFailure(EXIT_UNSTABLE, message, values)
    return values
