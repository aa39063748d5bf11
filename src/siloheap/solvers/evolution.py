r"""The time evolution of the two-layer model: the upwind scheme's main loop.

.. math::

    v_t = \beta\nabla\cdot(v\nabla u) - \gamma(\alpha - |\nabla u|)v + f, \qquad
    u_t = \gamma(\alpha - |\nabla u|)v, \qquad u(\cdot, 0) = 0,\; v(\cdot, 0) = 0,

on the masked grid of :mod:`siloheap.grid`, one step at a time by the kernel of
:mod:`siloheap.kernels`. The loop owns the time step, the stop conditions and the
observers (:mod:`siloheap.trackers`):

* **time step** — Δt = ``safety`` / rate, where rate is the largest stability rate
  of the nodes (positivity of v, monotonicity of the exchange's Hamilton–Jacobi term,
  the damped wave of flat regions; see :mod:`siloheap.kernels`) measured by the
  previous step; a step whose own rate shows Δt · rate > 1 is discarded and repeated
  with the smaller step. The first step, from the empty silo, takes
  Δt = ``safety`` · h/(αβ√d);
* **stop** — the similarity criterion (max δu − min δu)/mean δu < ``tol`` (for a
  source that does not change with time), or t ≥ ``t_max``, or ``max_steps``, or a
  wall-clock limit;
* **failure** — a non-finite value, a clearly negative v or a time step that
  collapses (the layers blowing up) raises :class:`~siloheap.errors.EvolutionError`
  carrying the last good state.

The run is deterministic: a run resumed from a checkpointed :class:`State` takes the
same steps and gives the same numbers as an uninterrupted one.

References
----------
Finzi Vita, MASCOT 2015, §4; SPEC §5.
"""

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import CaseError, EvolutionError
from ..results import EvolutionResult
from . import kernels
from .kernels import SLOPES, TRANSPORTS

__all__ = ["EvolutionOptions", "State", "Evolution", "evolve"]

#: A new v below −NEGATIVE_RTOL · max v is a failure, not round-off.
NEGATIVE_RTOL = 1e-12
#: Times closer than this (relative to the time scale) count as equal.
TIME_RTOL = 1e-12
#: A time step below this (relative to the time scale) is a failure.
DT_MIN_RTOL = 1e-12
BACKENDS = ("numba", "numpy")
#: Default Δt as a fraction of the stability bound.
SAFETY = 0.4


@dataclass(frozen=True)
class EvolutionOptions:
    """Settings of the evolution (the ``[evolution]`` table of a case file).

    Parameters
    ----------
    scheme : {"conservative", "node"}
        Transport formula: conservative upwind fluxes (default) or the paper's
        node-based formula (not conservative; for comparison).
    slope : {"godunov", "maxabs"}
        |Du| in the exchange term: Godunov/Rouy–Tourin (default) or the paper's
        one-sided difference of larger absolute value.
    tol : float
        Similarity criterion: stop when (max δu − min δu)/mean δu < tol. Default 1e-3.
    safety : float
        Δt as a fraction of the stability bound (:func:`siloheap.kernels.stability_rate`),
        in (0, 1]. Default 0.4 (:data:`SAFETY`): measured, every 1D and 2D test case
        stops at 0.7; at 1.0 the strong 1D sources oscillate forever.
    t_max : float
        Stop at this time at the latest. Default 1000.
    max_steps : int, optional
        Stop after this many steps.
    snapshots : list of float
        Times at which to record u and v (the steps land on them exactly).
    backend : {"numba", "numpy"}
        The compiled kernel (default) or its numpy twin.
    """

    scheme: str = "conservative"
    slope: str = "godunov"
    tol: float = 1e-3
    safety: float = SAFETY
    t_max: float = 1000.0
    max_steps: int | None = None
    snapshots: tuple = ()
    backend: str = "numba"

    def __post_init__(self):
        choices = {"scheme": TRANSPORTS, "slope": SLOPES, "backend": BACKENDS}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise CaseError(
                    f"evolution.{name}", f"must be one of {', '.join(allowed)} (got {getattr(self, name)!r})"
                )
        for name in ("tol", "t_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise CaseError(f"evolution.{name}", f"must be a positive number (got {value!r})")
        safety = self.safety
        if isinstance(safety, bool) or not isinstance(safety, (int, float)) or not 0 < safety <= 1:
            raise CaseError("evolution.safety", f"must be in (0, 1]: beyond 1 v can turn negative (got {safety!r})")
        if self.max_steps is not None and (
            isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) or self.max_steps < 1
        ):
            raise CaseError("evolution.max_steps", f"must be a positive integer (got {self.max_steps!r})")
        try:
            snaps = tuple(float(s) for s in self.snapshots)
        except (TypeError, ValueError):
            raise CaseError("evolution.snapshots", f"must be a list of times (got {self.snapshots!r})") from None
        if any(not np.isfinite(s) or s <= 0 for s in snaps) or list(snaps) != sorted(set(snaps)):
            raise CaseError("evolution.snapshots", f"must be increasing positive times (got {list(snaps)})")
        object.__setattr__(self, "snapshots", snaps)

    def to_dict(self):
        """The options as an ``[evolution]`` table (unset values left out)."""
        out = asdict(self)
        out["snapshots"] = list(self.snapshots)
        return {k: v for k, v in out.items() if v is not None}

    def replace(self, **changes):
        """A copy with some options changed; None values leave an option as it is."""
        data = asdict(self)
        data.update({k: v for k, v in changes.items() if v is not None})
        return EvolutionOptions(**data)


@dataclass
class State:
    """Everything the loop needs to continue a run exactly.

    Attributes
    ----------
    u, v : ndarray, shape (Ny, Nx)
    t : float
    steps : int
    poured : float
        Mass poured so far, Σ Δt Σ |cell| f.
    rate : float
        Positivity rate of the last step's starting state (sets the next Δt).
    spread, growth : float
        Similarity criterion and growth rate Σ |cell| δu / (Δt |Ω_h|) at the last step.
    converged : bool
    snapshot_t : list of float
    snapshot_u, snapshot_v : list of ndarray, each (n,)
    """

    u: np.ndarray
    v: np.ndarray
    t: float = 0.0
    steps: int = 0
    poured: float = 0.0
    rate: float = np.nan
    spread: float = np.inf
    growth: float = 0.0
    converged: bool = False
    snapshot_t: list = field(default_factory=list)
    snapshot_u: list = field(default_factory=list)
    snapshot_v: list = field(default_factory=list)

    def copy(self):
        return State(
            self.u.copy(),
            self.v.copy(),
            self.t,
            self.steps,
            self.poured,
            self.rate,
            self.spread,
            self.growth,
            self.converged,
            list(self.snapshot_t),
            list(self.snapshot_u),
            list(self.snapshot_v),
        )


class _SourceRates:
    """The source as the kernel sees it: a rate (mass/volume/time) per node.

    Time-independent terms are integrated once; moving or time-dependent terms are
    re-integrated on their own block of cells at every step.
    """

    def __init__(self, grid, source):
        self.grid = grid
        self.volume = grid.volume
        self.dynamic = [term for term in source if term.time_dependent]
        static = [term for term in source if not term.time_dependent]
        self.static_masses = source.cell_masses(grid.bounds, 0.0, terms=static) * grid.mask
        with np.errstate(invalid="ignore", divide="ignore"):
            self.static_rate = np.where(grid.mask, self.static_masses / np.where(grid.mask, self.volume, 1.0), 0.0)
        self.rate = self.static_rate.copy()
        self.static_total = float(self.static_masses.sum())
        self._blocks = []

    def at(self, t):
        """Rate array (Ny, Nx) and total mass rate Σ |cell| f at time t."""
        if not self.dynamic:
            return self.rate, self.static_total
        for block in self._blocks:
            self.rate[block] = self.static_rate[block]
        self._blocks = []
        total = self.static_total
        for term in self.dynamic:
            block, masses = term.cell_masses(self.grid.bounds, t)
            masses = masses * self.grid.mask[block]
            vol = self.volume[block]
            self.rate[block] += np.divide(masses, vol, out=np.zeros_like(masses), where=vol > 0)
            total += float(masses.sum())
            self._blocks.append(block)
        return self.rate, total


class Evolution:
    """The explicit scheme for one case.

    Parameters
    ----------
    case : siloheap.case.Case
    options : EvolutionOptions, optional
        Defaults to ``case.evolution``.
    """

    def __init__(self, case, options=None):
        self.case = case
        self.grid = case.grid
        self.options = case.evolution if options is None else options
        self.material = case.material
        self.sources = _SourceRates(self.grid, case.source)
        self.kernel = kernels.numba_step(self.grid.shape) if self.options.backend == "numba" else kernels.step_numpy
        g = self.grid
        self._mask = g.mask.astype(np.uint8)
        self._inv_ext = [1.0 / e for e in g.extents]
        self._inv_h = 1.0 / g.h
        # The empty silo has no rate of its own: the first step takes Δt = safety·h/(αβ√d).
        self._first_rate = self.material.alpha * self.material.beta * math.sqrt(g.dim) / g.h
        self._flags = (TRANSPORTS.index(self.options.scheme), SLOPES.index(self.options.slope))
        if self.sources.static_total <= 0 and not self.sources.dynamic:
            raise CaseError("source", "no mass falls on the grid: the source misses every control volume")

    def initial_state(self):
        """The empty silo: u = v = 0."""
        return State(np.zeros(self.grid.shape), np.zeros(self.grid.shape))

    def mass(self, state):
        """Σ |cell| (u + v): the mass the scheme conserves."""
        return float((self.grid.volume * (state.u + state.v)).sum())

    def run(self, state=None, trackers=(), wall_time=None):
        """Advance until a stop condition holds.

        Parameters
        ----------
        state : State, optional
            Start (or resume) from this state; the empty silo by default.
        trackers : sequence
            Observers with ``initialize(evolution, state)``, ``handle(evolution,
            state)`` and ``finalize(evolution, state, reason)``.
        wall_time : float, optional
            Stop after this many seconds of wall-clock time.

        Returns
        -------
        EvolutionResult

        Raises
        ------
        EvolutionError
            On a non-finite value or a negative rolling layer; ``error.state`` is the
            last good state.
        """
        opts, mat, g = self.options, self.material, self.grid
        state = self.initial_state() if state is None else state
        if state.u.shape != g.shape:
            raise CaseError("resume", f"the state has grid shape {state.u.shape}, the case {g.shape}")
        similarity = not self.sources.dynamic
        u_new, v_new = np.empty_like(state.u), np.empty_like(state.v)
        stats = np.empty((g.shape[0] + 1, kernels.N_STATS))
        total = stats[-1]
        targets = sorted(set(opts.snapshots) | {opts.t_max})
        scale = max(opts.t_max, 1.0)
        start = time.monotonic()
        for tracker in trackers:
            tracker.initialize(self, state)
        reason = None
        try:
            while reason is None:
                reason = self._stop_reason(state, similarity, start, wall_time)
                if reason is not None:
                    break
                rate = state.rate if math.isfinite(state.rate) else self._first_rate
                target = next(s for s in targets if s > state.t + TIME_RTOL * scale)
                while True:
                    dt = opts.safety / rate
                    if not dt > DT_MIN_RTOL * scale:
                        raise EvolutionError(
                            f"the time step fell to {dt:.3g} at t = {state.t:.6g} (step {state.steps}): "
                            f"the layers are blowing up; last good state t = {state.t:.6g}, step {state.steps}",
                            state,
                        )
                    landing = state.t + dt >= target - TIME_RTOL * scale
                    if landing:
                        dt = target - state.t
                    f, mass_rate = self.sources.at(state.t)
                    self.kernel(
                        state.u, state.v, f, self._mask, self._inv_ext[0], self._inv_ext[1], self._inv_h, self._inv_h,
                        mat.alpha, mat.beta, mat.gamma, dt, self._flags[0], self._flags[1], u_new, v_new, stats,
                    )  # fmt: skip
                    outflow, du_min, du_max, du_sum, v_min, bad, du_vol, v_max = total.tolist()
                    rate_now = kernels.stability_rate(
                        outflow, v_max, self._inv_h, self._inv_h, g.dim, mat.alpha, mat.beta, mat.gamma
                    )
                    poured = state.poured + dt * mass_rate
                    if bad > 0 or not math.isfinite(poured):
                        raise EvolutionError(
                            f"non-finite values at t = {state.t + dt:.6g} (step {state.steps + 1}); "
                            f"last good state t = {state.t:.6g}, step {state.steps}",
                            state,
                        )
                    if dt * rate_now <= 1.0:
                        break
                    rate = rate_now
                v_scale = float(np.max(v_new)) if v_min < 0 else 0.0
                if v_min < -NEGATIVE_RTOL * v_scale:
                    raise EvolutionError(
                        f"negative rolling layer v = {v_min:.3g} at t = {state.t + dt:.6g} (step {state.steps + 1}); "
                        f"last good state t = {state.t:.6g}, step {state.steps}",
                        state,
                    )
                state.u, u_new = u_new, state.u
                state.v, v_new = v_new, state.v
                state.t = target if landing else state.t + dt
                state.steps += 1
                state.poured = poured
                state.rate = rate_now if rate_now > 0 else rate
                mean = du_sum / g.n_active
                state.growth = du_vol / (dt * g.area)
                state.spread = (du_max - du_min) / mean if mean > 0 else np.inf
                state.converged = bool(similarity and state.spread < opts.tol)
                if landing and target in opts.snapshots:
                    state.snapshot_t.append(state.t)
                    state.snapshot_u.append(g.to_nodes(state.u).copy())
                    state.snapshot_v.append(g.to_nodes(state.v).copy())
                for tracker in trackers:
                    tracker.handle(self, state)
        finally:
            for tracker in trackers:
                tracker.finalize(self, state, reason)
        return self.result(state, reason)

    def _stop_reason(self, state, similarity, start, wall_time):
        opts = self.options
        if state.converged:
            return "similarity"
        if state.t >= opts.t_max * (1 - TIME_RTOL):
            return "t_max"
        if opts.max_steps is not None and state.steps >= opts.max_steps:
            return "max_steps"
        if wall_time is not None and time.monotonic() - start >= wall_time:
            return "wall_time"
        return None

    def result(self, state, reason=None):
        """The :class:`EvolutionResult` of a state."""
        g = self.grid
        _, mass_rate = self.sources.at(state.t)
        snaps = {}
        if state.snapshot_t:
            snaps = {
                "snapshot_t": np.array(state.snapshot_t),
                "snapshot_u": np.array(state.snapshot_u),
                "snapshot_v": np.array(state.snapshot_v),
            }
        return EvolutionResult(
            points=g.points,
            u=g.to_nodes(state.u).copy(),
            v=g.to_nodes(state.v).copy(),
            t=float(state.t),
            steps=int(state.steps),
            mass=self.mass(state),
            poured=float(state.poured),
            converged=bool(state.converged),
            spread=float(state.spread),
            growth=float(state.growth),
            c=mass_rate / g.area,
            grid_shape=np.array(g.shape),
            grid_index=g.index,
            axis_x=g.axes[0],
            axis_y=g.axes[1] if g.dim == 2 else np.zeros(1),
            meta={
                "method": "fd",
                "stop": reason,
                "case": self.case.to_dict(),
                "options": self.options.to_dict(),
                "area": g.area,
            },
            **snaps,
        )


def evolve(case, options=None, trackers=(), state=None, wall_time=None):
    """Run the evolution of a case; see :meth:`Evolution.run`."""
    return Evolution(case, options).run(state=state, trackers=trackers, wall_time=wall_time)
