r"""The scheme's discrete similarity state, from which the stability analysis linearises.

A **discrete similarity state** is a pair (U, V) and a speed c with
:math:`R(U, V) = (c\mathbf 1, 0)`, R the grid scheme's semi-discrete rate
(:class:`siloheap.evolution.grid.scheme.SemiDiscrete`): u = U + ct, v = V solves the
scheme's ODEs, a steady state in the frame rising with the heap. It is
**scale-free**: G is linear in v for fixed u and e depends on u only, so
R(U, λV; λf) = λR(U, V; f), and the source λf has the similarity state (U, λV, λc).
:func:`similarity_state` therefore runs the evolution once, at a small (stable)
reference intensity, polishes its end state by Newton's method on the steady equations
(:func:`siloheap.evolution.grid.scheme.newton_similarity`), and rescales V to the
case's intensity. Large grids start Newton from the state of a grid of twice the
spacing instead.

References
----------
docs/stability.md §1.
"""

import dataclasses
import time

import numpy as np

from ..evolution.grid.scheme import SemiDiscrete, iterations_converged, mean_intensity, newton_similarity
from ..evolution.grid.second import SecondOrder
from ..evolution.loop import Evolution
from ..problem.options import SECOND, EvolutionOptions
from ..problem.sources import Source

__all__ = [
    "C_REFERENCE",
    "EVOLUTION_TOL",
    "EVOLUTION_MAX_NODES",
    "SimilarityState",
    "scaled_case",
    "scheme_order",
    "interpolate_state",
    "similarity_state",
]

#: Mean intensity of the reference evolution from which the similarity state is
#: taken (the paper's cases are of this size: stable, runs stop near t ≈ 30).
C_REFERENCE = 0.02
#: Stopping tolerance of the reference evolution (Newton does the rest).
EVOLUTION_TOL = 1e-4
#: Grids with more active nodes than this take their similarity state from the grid
#: of twice the spacing (interpolated, then Newton) instead of an evolution of their
#: own: measured on the unit square at h = 0.005, 65 s for the chain from h = 0.04
#: against 369 s for the reference evolution alone.
EVOLUTION_MAX_NODES = 3000


def scaled_case(case, factor, h=None):
    """The case with its source multiplied by ``factor`` (and grid spacing ``h``)."""
    changes = {"source": Source([term.scaled(factor) for term in case.source])}
    if h is not None:
        changes["h"] = h
    return dataclasses.replace(case, **changes)


@dataclasses.dataclass
class SimilarityState:
    """The discrete similarity state of a case: u = U + ct, v = V solves the scheme's ODE.

    Attributes
    ----------
    semi : siloheap.evolution.grid.scheme.SemiDiscrete
        The rate at the case's own intensity (``semi.f``).
    U, V : ndarray, shape (n,)
        At the active nodes (``grid.to_nodes`` order); min U = 0.
    c : float
        The rising speed: Σ|cell| f / |Ω_h|.
    residual : float
        max |R(U, V) − (c, 0)| / c.
    reference_c : float
        The intensity of the evolution the state was computed from (its V was
        V · reference_c / c).
    newton_iterations : int
    evolution_t : float
        Time at which the reference evolution stopped (nan when not run).
    timings : dict
        Seconds spent in the reference evolution and in Newton's method.
    """

    semi: SemiDiscrete
    U: np.ndarray
    V: np.ndarray
    c: float
    residual: float
    reference_c: float
    newton_iterations: int
    evolution_t: float
    timings: dict

    @property
    def grid(self):
        return self.semi.grid

    def scaled(self, factor):
        """The similarity state of the source factor·f: (U, factor·V, factor·c)."""
        return dataclasses.replace(self, semi=self.semi.scaled(factor), V=factor * self.V, c=factor * self.c)

    def at(self, c):
        """The similarity state for the mean intensity c (the same source shape)."""
        return self.scaled(c / self.c)

    def grid_arrays(self):
        """U and V as grid arrays (Ny, Nx), NaN at inactive nodes."""
        return self.grid.from_nodes(self.U), self.grid.from_nodes(self.V)


def scheme_order(case):
    """The order of the scheme the case's evolution runs: 2 for ``scheme = "second"``, else 1."""
    return 2 if case.evolution.scheme == SECOND else 1


def _coarse_spacing(grid):
    """The smallest multiple m·h (m ≥ 2) of the spacing that divides the silo's extents."""
    cells = [len(axis) - 1 for axis in grid.axes]
    for m in range(2, 9):
        if all(n % m == 0 and n // m >= 4 for n in cells):
            return grid.h * m
    return None


def interpolate_state(state, grid):
    """U and V of a similarity state carried to the active nodes of another grid.

    Piecewise linear on the state's grid, its inactive nodes filled with the value of
    the nearest active one. Returns U, V of shape (n,) (the target's active nodes).
    """
    from scipy import ndimage
    from scipy.interpolate import RegularGridInterpolator

    src = state.grid
    _, nearest = ndimage.distance_transform_edt(~src.mask, return_indices=True)
    out = []
    for values in (state.U, state.V):
        full = src.from_nodes(values)[tuple(nearest)]
        if src.dim == 1:
            out.append(np.interp(grid.points[:, 0], src.axes[0], full[0]))
        else:
            f = RegularGridInterpolator((src.axes[1], src.axes[0]), full, bounds_error=False, fill_value=None)
            out.append(f(grid.points[:, ::-1]))
    return out[0], out[1]


class _ReferenceEvolution(Evolution):
    """The reference run: its end state is Newton's start, and the analysis finds the eigenvalues itself
    (the run's own stability check, a scan of eigen-solver windows, would be done twice)."""

    def stop_rules(self):
        return [rule for rule in super().stop_rules() if rule is not getattr(self, "check", None)]


def similarity_state(
    case, h=None, c_reference=C_REFERENCE, tol=EVOLUTION_TOL, tie="mean", newton=True, start=None,
    max_nodes=EVOLUTION_MAX_NODES, order=None,
):  # fmt: skip
    """The scheme's discrete similarity state (U, V, c) for the case's intensity.

    One evolution of the case with its source scaled to the (stable) mean intensity
    ``c_reference`` runs until the similarity criterion ``tol`` holds; Newton's
    method on the steady equations (:func:`~siloheap.evolution.grid.scheme.newton_similarity`)
    polishes its end state; V and c are then scaled to the case's intensity (the state
    is scale-free: f → λf gives U and λV exactly). On a grid with more than
    ``max_nodes`` active nodes the starting point is instead the state of a grid of
    twice the spacing (computed the same way), interpolated; the evolution is the
    fallback when Newton does not converge from it.

    Parameters
    ----------
    case : siloheap.Case
        Conservative transport and the Godunov slope (the defaults) are assumed.
    h : float, optional
        Grid spacing (default: the case's).
    c_reference : float
        Mean intensity of the reference evolution.
    tol : float
        Its stopping tolerance.
    tie : {"mean", "minus", "plus"}
        See :class:`~siloheap.evolution.grid.scheme.SemiDiscrete`.
    newton : bool
        Polish by Newton's method (default); without it the state is the
        evolution's, with its O(tol) residual.
    start : SimilarityState, optional
        Start Newton from this state (of any grid of the same silo) instead.
    max_nodes : int
        See above.
    order : {1, 2}, optional
        The scheme whose state it is: the first-order scheme or the second-order one
        (default: the case's ``[evolution] scheme``, 2 where it is ``"second"``; so
        :func:`~siloheap.stability.analysis.stability` and the scan linearise the scheme
        the case's evolution runs) (:class:`~siloheap.evolution.grid.second.SecondOrder`; the
        reference evolution, when needed, is the first-order one, and Newton's method
        takes its state to the second-order scheme's).

    Returns
    -------
    SimilarityState
    """
    from ..problem.validate import check_exchange_resolved

    t_start = time.perf_counter()
    check_exchange_resolved(case.silo, case.material, case.h if h is None else h)
    if order is None:
        order = scheme_order(case)
    semi = (SecondOrder if order == 2 else SemiDiscrete).from_case(case, h=h, tie=tie)
    c = mean_intensity(semi)
    if not c > 0:
        raise ValueError("the source pours no mass on the grid")
    factor = c_reference / c
    ref = semi.scaled(factor)
    c_ref = mean_intensity(ref)
    timings = {"evolution": 0.0, "coarse": 0.0, "newton": 0.0}
    evolution_t = np.nan
    stopped = None  # why the reference evolution ended, where it is worth a word in an error
    result = None
    if newton and start is None and semi.n > max_nodes:
        coarse_h = _coarse_spacing(semi.grid)
        if coarse_h is not None:
            t0 = time.perf_counter()
            start = similarity_state(
                case, h=coarse_h, c_reference=c_reference, tol=tol, tie=tie, max_nodes=max_nodes, order=order
            )
            timings["coarse"] = time.perf_counter() - t0
    if newton and start is not None:
        U0, V0 = interpolate_state(start, semi.grid)
        t0 = time.perf_counter()
        U, V, c_ref, res, iterations = newton_similarity(ref, U0, V0 * (c_ref / start.c))
        timings["newton"] = time.perf_counter() - t0
        evolution_t = start.evolution_t
        if iterations_converged(ref, U, V, c_ref):
            result = U, V, c_ref, iterations
    if result is None:
        t0 = time.perf_counter()
        ref_case = scaled_case(case, factor, h=semi.h)
        # The case's max_steps bounds the reference run too (it ran unbounded: a generated case
        # of 150 steps spent minutes here).
        options = EvolutionOptions(scheme="conservative", slope="godunov", tol=tol, discretisation="grid",
                                   max_steps=case.evolution.max_steps)  # fmt: skip
        run = _ReferenceEvolution(ref_case, options).run()
        timings["evolution"] = time.perf_counter() - t0
        evolution_t = float(run.t)
        if run.meta["stop"] == "max_steps":
            stopped = f"at evolution.max_steps = {run.steps}, short of the similarity state"
        U, V = np.asarray(run.u, float), np.asarray(run.v, float)
        iterations = 0
        t0 = time.perf_counter()
        if newton:
            U, V, c_ref, _, iterations = newton_similarity(ref, U, V)
        else:
            U = U - U.min()
        timings["newton"] += time.perf_counter() - t0
        result = U, V, c_ref, iterations
    U, V, c_ref, iterations = result
    if newton and not iterations_converged(ref, U, V, c_ref):
        raise RuntimeError(
            f"Newton's method for the similarity state did not converge on the grid h = {semi.h:g} "
            f"(reference evolution stopped at t = {evolution_t:.4g}{', ' + stopped if stopped else ''})"
        )
    V = V * (c / c_ref)
    x = np.concatenate([U, V])
    res = semi.rate_vector(x)
    res[: semi.n] -= c
    timings["total"] = time.perf_counter() - t_start
    return SimilarityState(
        semi=semi, U=U, V=V, c=c, residual=float(np.abs(res).max() / c), reference_c=c_ref,
        newton_iterations=iterations, evolution_t=evolution_t, timings=timings,
    )  # fmt: skip
