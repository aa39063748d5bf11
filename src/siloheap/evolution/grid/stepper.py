"""The evolution's step on the masked Cartesian grid: the source per control volume and the stepper.

References
----------
docs/method.md §5.
"""

import math

import numpy as np

from ...discretisations.grid import Grid
from ...errors import CaseError
from ...problem.options import SECOND, SLOPES, TRANSPORTS
from ..control import rate_for_step
from ..stats import N_STATS, StepStats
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
    :data:`~siloheap.threads.PARALLEL_MIN_NODES` nodes and 1D grids run serial), the
    cores free to this process and the measured time of each; the results are the
    same bit for bit (docs/performance.md). Where the source is constant the steps up to
    the trackers' horizon are taken in blocks (:mod:`siloheap.evolution.grid.blocks`).

    Parameters
    ----------
    case : siloheap.problem.case.Case
    options : siloheap.problem.options.EvolutionOptions, optional
        ``case.evolution`` by default. ``options.threads``, where the options have it,
        fixes the thread count (1 = serial; at most ``NUMBA_NUM_THREADS`` and the cores
        of the CPU affinity); None or absent chooses automatically.

    Attributes
    ----------
    grid : siloheap.discretisations.grid.Grid
    kernel : callable
        The step without a thread count (the numpy twin, or the compiled step for the
        grid's work): what :meth:`step` runs where there is no policy.
    policy : siloheap.threads.ThreadPolicy or None
        The thread policy of the compiled backend (None with the numpy twin).
    block_end : str or None
        Why the last block ended (one of :data:`~siloheap.evolution.grid.blocks.BLOCK_ENDS`).
    """

    #: The discretisation, as outputs name it.
    name = "grid"

    @classmethod
    def suits(cls, case):
        """The grid where the silo's walls lie on grid lines (interval, rectangle, L-shape)."""
        return case.silo.grid_aligned

    def __init__(self, case, options=None):
        from . import blocks, kernels

        options = case.evolution if options is None else options
        self.grid = g = Grid(case.silo, case.h)
        g.boundary.require(BOUNDARY_KINDS, "the grid evolution")
        self.material = mat = case.material
        self.sources = GridSources(g, case.source)
        if self.sources.static_total <= 0 and not self.sources.dynamic:
            raise CaseError("source", "no mass falls on the grid: the source misses every control volume")
        self._kernels, self._blocks = kernels, blocks
        self.shape = g.shape
        self.area = g.area
        self.points = g.points
        self.static = not self.sources.dynamic
        self.constant_after = self.sources.constant_after
        self._mask = g.mask.astype(np.uint8)
        self._inv_ext = [1.0 / e for e in g.extents]
        self._inv_h = 1.0 / g.h
        #: Whether this is the second-order scheme (:mod:`siloheap.evolution.grid.second`).
        self.second = options.scheme == SECOND
        self._params = kernels.step_parameters(
            self._inv_h, self._inv_h, mat.alpha, mat.beta, mat.gamma, 0.0,
            0 if self.second else TRANSPORTS.index(options.scheme), SLOPES.index(options.slope),
        )  # fmt: skip
        self._stats = np.empty((g.shape[0] + 1, N_STATS))
        self._spans = None
        if self.second:  # on one thread, in blocks once the source is constant where compiled
            self.kernel = _second_kernel(g, options.backend, self._inv_ext)
            if self._compiled(options, 0, 1) and math.isfinite(self.constant_after):
                self.block_steps = int(min(BLOCK_MAX, max(1, BLOCK_WORK // g.mask.size)))
        elif self._compiled(options, g.mask.size, g.shape[0]):
            self.kernel = kernels.numba_step(g.shape)
            self._spans = kernels.open_spans(self._mask)
            if math.isfinite(self.constant_after):  # blocks once the source is constant
                self.block_steps = int(min(BLOCK_MAX, max(1, BLOCK_WORK // g.mask.size)))
        else:
            from .scheme import step_numpy

            self.kernel = step_numpy
        self.block_end = None
        self.records = np.empty((self.block_steps, len(blocks.RECORD)))
        self._control = np.empty(len(blocks.CONTROL))
        # The empty silo has no rate of its own: the first step takes Δt = safety·h/(αβ√d).
        self.first_rate = mat.alpha * mat.beta * math.sqrt(g.dim) / g.h

    @property
    def n_active(self):
        return self.grid.n_active

    def step(self, u, v, t, dt, u_out, v_out):
        f, mass_rate = self.sources.at(t)
        self._params[self._kernels.DT] = dt
        args = (u, v, f, self._mask, self._inv_ext[0], self._inv_ext[1], self._params, u_out, v_out, self._stats)
        if self.policy is None or self.second:
            self.kernel(*args)
        else:
            self._on_threads(self._kernels.step, *args, self._spans)
        return StepStats(*self._stats[-1].tolist()), mass_rate

    def block(self, u, v, u_next, v_next, t, rate, poured, target, controller, horizon, max_steps):
        blocks = self._blocks
        f, mass_rate = self.sources.at(t)  # constant over the block, which starts at t ≥ constant_after
        self._control[:] = blocks.BlockControl(
            t=t, rate=rate_for_step(rate, self.first_rate), state_rate=rate, poured=poured, target=target,
            safety=controller.safety, time_tol=controller.time_tol, dt_min=controller.dt_min,
            first_rate=self.first_rate, mass_rate=mass_rate, area=self.area, n_active=self.n_active,
            dim=self.grid.dim, t_until=horizon.t, spread_below=horizon.spread, v_change_below=horizon.v_change_below,
            max_steps=self.policy.block_limit(min(max_steps, self.block_steps)),
        )  # fmt: skip
        if self.second:
            from .second_blocks import block

            flat = [_flat(a) for a in (u, v, u_next, v_next, f)]
            n, end = self._on_threads(
                block, *flat, self.kernel.arrays, self._params, self._stats, self._control, self.records,
                steps=_steps_taken,
            )  # fmt: skip
        else:
            n, end = self._on_threads(
                blocks.block, u, v, u_next, v_next, f, self._mask, self._inv_ext[0], self._inv_ext[1],
                self._params, self._stats, self._spans, self._control, self.records, steps=_steps_taken,
            )  # fmt: skip
        self.block_end = blocks.BLOCK_ENDS[end]
        return n, dict(zip(blocks.RECORD, self.records[:n].T.copy()))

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

        if self.second:
            from .second import SecondOrder

            return SecondOrder(self.grid, self.material, self.sources.at(t)[0].copy())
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


def _second_kernel(grid, backend, inv_ext):
    """The second-order step of a grid: compiled (:mod:`.second_kernels`) or its numpy twin."""
    if backend == "numpy":
        from .second import step_second_numpy

        return step_second_numpy
    from .second_kernels import second_step

    return second_step(grid.mask, inv_ext[0], inv_ext[1], (grid.h, grid.h))


def _flat(array):
    """A C-contiguous grid array's flat view (the second-order block writes through it)."""
    if not array.flags.c_contiguous:
        raise ValueError("the second-order block takes C-contiguous grid arrays")
    return array.reshape(-1)


def _steps_taken(block):
    """The accepted steps of a block's value (n, end)."""
    return block[0]
