"""The evolution's step on the masked Cartesian grid: the source per control volume and the stepper.

References
----------
docs/method.md §5.
"""

import math

import numpy as np

from ...discretisations.grid import Grid
from ...errors import CaseError
from ...problem.options import SLOPES, TRANSPORTS
from ..stepper import Stepper

__all__ = ["GridStepper", "GridSources", "BLOCK_WORK", "BLOCK_MAX"]

#: A block of steps (:meth:`GridStepper.block`) takes about this many node updates in
#: one compiled call: some milliseconds, long against the loop's Python side (22–34 µs
#: a step), short enough that the wall-clock limit, the progress line and the thread
#: policy see the run often.
BLOCK_WORK = 2**20
#: The most steps in a block (a 1D grid of 1000 nodes would take a thousand).
BLOCK_MAX = 256
#: The boundary kinds the grid kernel implements: walls (no flux across a face).
BOUNDARY_KINDS = ("wall",)


class GridSources:
    """The source as the grid kernel sees it: a rate (mass/volume/time) per node.

    Time-independent terms are integrated once; moving or time-dependent terms are
    re-integrated on their own block of cells at every step until the source's
    ``constant_after`` (the end of a moving ball's path), and from then on the rate at
    that time is integrated once and kept, as a static source's (docs/method.md §5.6).

    Attributes
    ----------
    constant_after : float
        The time from which the rate no longer changes (0: static; inf: never known).
    """

    def __init__(self, grid, source):
        self.grid = grid
        self.volume = grid.volume
        self.constant_after = source.constant_after
        self.dynamic = [term for term in source if term.time_dependent]
        static = [term for term in source if not term.time_dependent]
        self.static_masses = source.cell_masses(grid.bounds, 0.0, terms=static) * grid.mask
        with np.errstate(invalid="ignore", divide="ignore"):
            self.static_rate = np.where(grid.mask, self.static_masses / np.where(grid.mask, self.volume, 1.0), 0.0)
        self.rate = self.static_rate.copy()
        self.static_total = float(self.static_masses.sum())
        self._blocks = []
        self._final = None

    def at(self, t):
        """Rate array (Ny, Nx) and total mass rate Σ |cell| f at time t."""
        if not self.dynamic:
            return self.rate, self.static_total
        if t >= self.constant_after:
            if self._final is None:
                rate = self.static_rate.copy()
                self._final = (rate, self._add_dynamic(self.constant_after, rate)[1])
            return self._final
        for block in self._blocks:
            self.rate[block] = self.static_rate[block]
        self._blocks, total = self._add_dynamic(t, self.rate)
        return self.rate, total

    def _add_dynamic(self, t, rate):
        """Add the time-dependent terms at time t to ``rate``; their blocks of cells and the total mass rate."""
        blocks, total = [], self.static_total
        for term in self.dynamic:
            block, masses = term.cell_masses(self.grid.bounds, t)
            masses = masses * self.grid.mask[block]
            vol = self.volume[block]
            rate[block] += np.divide(masses, vol, out=np.zeros_like(masses), where=vol > 0)
            total += float(masses.sum())
            blocks.append(block)
        return blocks, total


class GridStepper(Stepper):
    """The upwind scheme on the masked Cartesian grid of a case (docs/method.md §5).

    With the compiled backend each step runs serial or parallel as
    :class:`~siloheap.threads.ThreadPolicy` chooses: from the work (grids below
    :data:`~siloheap.evolution.grid.kernels.PARALLEL_MIN_NODES` nodes and 1D grids run
    serial), the cores free to this process and the measured time of each; the
    results are the same bit for bit (docs/performance.md).

    Parameters
    ----------
    case : siloheap.problem.case.Case
    options : siloheap.problem.options.EvolutionOptions
        ``options.threads``, where the options have it, fixes the thread count
        (1 = serial; at most ``NUMBA_NUM_THREADS`` and the cores of the CPU
        affinity); None or absent chooses automatically.

    Attributes
    ----------
    policy : siloheap.threads.ThreadPolicy or None
        The thread policy of the compiled backend (None with the numpy twin).
    """

    #: The discretisation, as outputs name it.
    name = "grid"

    def __init__(self, case, options):
        from ...threads import ThreadPolicy
        from . import kernels

        self.grid = g = Grid(case.silo, case.h)
        g.boundary.require(BOUNDARY_KINDS, "the grid evolution")
        self.material = mat = case.material
        self.sources = GridSources(g, case.source)
        if self.sources.static_total <= 0 and not self.sources.dynamic:
            raise CaseError("source", "no mass falls on the grid: the source misses every control volume")
        self._kernels = kernels
        self.shape = g.shape
        self.area = g.area
        self.points = g.points
        self.static = not self.sources.dynamic
        self.constant_after = self.sources.constant_after
        self._mask = g.mask.astype(np.uint8)
        self._inv_ext = [1.0 / e for e in g.extents]
        self._inv_h = 1.0 / g.h
        self._params = kernels.step_parameters(
            self._inv_h, self._inv_h, mat.alpha, mat.beta, mat.gamma, 0.0,
            TRANSPORTS.index(options.scheme), SLOPES.index(options.slope),
        )  # fmt: skip
        self._stats = np.empty((g.shape[0] + 1, kernels.N_STATS))
        self.policy = None
        if options.backend == "numba":
            self.kernel = kernels.numba_step(g.shape)
            self._spans = kernels.open_spans(self._mask)
            self.policy = ThreadPolicy(kernels.worth_threads(g.shape), getattr(options, "threads", None))
            if math.isfinite(self.constant_after):  # blocks once the source is constant
                self.block_steps = int(min(BLOCK_MAX, max(1, BLOCK_WORK // g.mask.size)))
        else:
            from .scheme import step_numpy

            self.kernel = step_numpy
        self._args = None
        self._block = (0, 0)
        self.records = np.empty((self.block_steps, len(kernels.RECORD)))
        self._control = np.empty(len(kernels.CONTROL))
        # The empty silo has no rate of its own: the first step takes Δt = safety·h/(αβ√d).
        self.first_rate = mat.alpha * mat.beta * math.sqrt(g.dim) / g.h

    @property
    def n_active(self):
        return self.grid.n_active

    def step(self, u, v, t, dt, u_out, v_out):
        f, mass_rate = self.sources.at(t)
        self._params[self._kernels.DT] = dt
        if self.policy is None:
            self.kernel(
                u, v, f, self._mask, self._inv_ext[0], self._inv_ext[1], self._params, u_out, v_out, self._stats
            )
        else:
            self._args = (
                u, v, f, self._mask, self._inv_ext[0], self._inv_ext[1], self._params, u_out, v_out, self._stats,
                self._spans,
            )  # fmt: skip
            self.policy.run(self._run_kernel)
            self._args = None
        return self._kernels.StepStats(*self._stats[-1].tolist()), mass_rate

    def _run_kernel(self, threads):
        """The compiled step on the arguments of the step under way, on this many threads."""
        kernels = self._kernels
        if threads == 1:
            kernels.step_serial(*self._args)
        else:
            kernels.step_parallel(threads, *self._args)

    def block(self, u, v, u_next, v_next, t, rate, poured, target, controller, horizon, max_steps):
        kernels = self._kernels
        c = self._control
        c[kernels.C_T] = t
        c[kernels.C_RATE] = rate if math.isfinite(rate) else self.first_rate
        c[kernels.C_STATE_RATE] = rate
        c[kernels.C_POURED] = poured
        c[kernels.C_TARGET] = target
        c[kernels.C_SAFETY] = controller.safety
        c[kernels.C_TIME_TOL] = controller.time_tol
        c[kernels.C_DT_MIN] = controller.dt_min
        c[kernels.C_FIRST_RATE] = self.first_rate
        f, mass_rate = self.sources.at(t)  # constant over the block, which starts at t ≥ constant_after
        c[kernels.C_MASS_RATE] = mass_rate
        c[kernels.C_AREA] = self.area
        c[kernels.C_N_ACTIVE] = self.n_active
        c[kernels.C_DIM] = self.grid.dim
        c[kernels.C_T_UNTIL] = horizon.t
        c[kernels.C_SPREAD_BELOW] = horizon.spread
        c[kernels.C_V_CHANGE_BELOW] = horizon.v_change_below
        c[kernels.C_MAX_STEPS] = self.policy.block_limit(min(max_steps, self.block_steps))
        self._args = (
            u, v, u_next, v_next, f, self._mask, self._inv_ext[0], self._inv_ext[1], self._params,
            self._stats, self._spans, c, self.records,
        )  # fmt: skip
        self.policy.run(self._run_block)
        self._args = None
        n = self._block[0]
        records = self.records[:n].T.copy()
        return n, dict(zip(kernels.RECORD, records))

    def _run_block(self, threads):
        """The compiled block on the arguments of the call under way; the steps it took."""
        kernels = self._kernels
        if threads == 1:
            self._block = kernels.block_serial(*self._args)
        else:
            self._block = kernels.block_parallel(threads, *self._args)
        return self._block[0]

    def stability_rate(self, stats):
        mat, g = self.material, self.grid
        return self._kernels.stability_rate(
            stats.outflow_max, stats.v_max, self._inv_h, self._inv_h, g.dim, mat.alpha, mat.beta, mat.gamma
        )

    def mass_rate(self, t):
        return self.sources.at(t)[1]

    def linearisation(self, t=0.0):
        """The scheme's rate and Jacobian on this grid, the source at time t
        (:class:`~siloheap.evolution.grid.scheme.SemiDiscrete`); None for a scheme
        without a Jacobian (:data:`~siloheap.evolution.grid.scheme.LINEARISED`)."""
        from .scheme import LINEARISED, SemiDiscrete

        kernels = self._kernels
        scheme = TRANSPORTS[int(self._params[kernels.TRANSPORT])], SLOPES[int(self._params[kernels.SLOPE])]
        if scheme not in LINEARISED:
            return None
        f, _ = self.sources.at(t)
        return SemiDiscrete(self.grid, self.material, f.copy(), transport=scheme[0], slope=scheme[1])

    def mass(self, u, v):
        return float((self.grid.volume * (u + v)).sum())

    def to_nodes(self, field):
        return self.grid.to_nodes(field)

    def layout(self):
        """The arrays an evolution result needs to put node values back on the grid."""
        g = self.grid
        return {
            "grid_shape": np.array(g.shape),
            "grid_index": g.index,
            "axis_x": g.axes[0],
            "axis_y": g.axes[1] if g.dim == 2 else np.zeros(1),
        }
