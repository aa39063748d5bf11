r"""The grid scheme's open edges: the standing layer held at the floor and the rolling layer let out.

A node of the masked grid with a boundary face on an open part of ∂Ω (an *open node*:
on the edge itself in the vertex layout, beside it on a staircase or in the cell
layout) carries the open edge's condition (docs/open-edges.md §2):

* **u = 0** — the standing layer is held at the floor: the node neither deposits nor
  erodes (its exchange is replaced), so that u stays at its initial 0;
* **upwind outflow, no condition on v** — the rolling layer leaves through each open
  face F of the node with the flux β v σ_F |F|, σ_F = max((u_in − u_node)/h, α): the
  slope down to the edge from the node's inward neighbour across it (the one-sided
  difference of the interior, as upwinding takes it for a face whose upwind side is
  the node itself), and at least the angle of repose α — grains on the edge fall off
  it, as they roll down a critical slope, even where the heap beside them is still
  flat (a corner between two open edges, the empty table); in the steady state the
  slope at the edge is α and the floor does not act.

In the semi-implicit update the outflow takes the exchange's place at open nodes,

.. math::

    o_i = \frac{\beta}{|cell_i|}\sum_{F \subset \partial cell_i \cap \Gamma_o} \sigma_F |F|, \qquad
    v_i^{n+1} = \frac{v_i^n + \Delta t\,(G_i + f_i)}{1 + \Delta t\, o_i}, \qquad u_i^{n+1} = u_i^n = 0,

implicit in the outflow (v ≥ 0 at any Δt) and conservative: the mass that leaves in the
step is Δt Σ_i o_i v_i^{n+1} |cell_i|, exactly what v loses to the open faces, recorded
per open part (:attr:`Outlets.rate`). :class:`OpenGridStepper` is the grid's stepper with
these terms: the numpy step (:func:`~siloheap.evolution.grid.scheme.step_numpy` with
``outlets``), or with the compiled backend the compiled step of the walled grid followed
by a correction that gives the open nodes their update — the compiled step leaves
v^{n+1} = (v + Δt(G + f))/(1 + Δt e) there, so v + Δt(G + f) is v^{n+1}(1 + Δt e) with
the exchange e recomputed at those nodes alone, and the open update divides it by
1 + Δt o instead — and recomputes the step's statistics: :meth:`Outlets.correct` in
numpy, its compiled twin :func:`~siloheap.evolution.grid.open_kernels.correct` in the
compiled path, which also takes blocks of steps
(:data:`~siloheap.evolution.grid.open_kernels.open_block`; tests compare them with the
numpy step to round-off, and blocks with single steps bit for bit).

References
----------
docs/open-edges.md §2; docs/method.md §5.
"""

from functools import partial

import numpy as np

from ...discretisations.grid import Grid
from ...problem.openings import Boundary
from ...problem.options import SLOPES
from ..stats import DU_MAX, DU_MIN, DU_SUM, DU_VOLUME, NOT_FINITE, V_MAX, V_MIN
from .second import step_second_numpy
from .stepper import GridStepper, _flat

__all__ = ["Outlets", "OpenGridStepper", "OpenSemiDiscrete", "compiled_open_step"]


class Outlets:
    """The open faces of a grid and the pieces of the scheme they add.

    Parameters
    ----------
    grid : siloheap.discretisations.grid.Grid
        A grid whose silo has open parts (``grid.boundary`` labels its faces).

    Attributes
    ----------
    node : ndarray of int, shape (k,)
        Position among the active nodes of each open face's node.
    inner : ndarray of int, shape (k,)
        Position of the node's neighbour across it, on the inward side (−1: none).
    coef : ndarray, shape (k,)
        |F| / |cell| of each face.
    length : ndarray, shape (k,)
        |F| (1 at the end of an interval).
    part : ndarray of int, shape (k,)
        Position of each face's part among :attr:`labels`.
    labels : tuple of str
        The open parts, in the order of the silo's boundary parts.
    nodes : ndarray of int
        The open nodes (sorted, unique).
    rate : ndarray, shape (len(labels),)
        Mass per unit time that left through each open part in the last step
        (β v^{n+1} σ_F |F| summed over its faces).
    """

    def __init__(self, grid):
        faces = grid.boundary
        parts = faces.parts
        kinds = np.array([p.kind == "open" for p in parts], dtype=bool)
        chosen = kinds[faces.label] if len(faces) else np.zeros(0, dtype=bool)
        opened = [k for k in range(len(parts)) if kinds[k]]
        self.labels = tuple(parts[k].label for k in opened)
        position = np.full(len(parts), -1)
        position[opened] = np.arange(len(opened))
        ny, nx = grid.shape
        flat = faces.flat[chosen]
        axis, side = faces.axis[chosen], faces.side[chosen]
        row, col = flat // nx, flat % nx
        ncol = col - np.where(axis == 0, side, 0)
        nrow = row - np.where(axis == 1, side, 0)
        inside = (ncol >= 0) & (ncol < nx) & (nrow >= 0) & (nrow < ny)
        neighbour = nrow * nx + ncol
        active = np.zeros(nx * ny, dtype=bool)
        active[grid.index] = True
        inside[inside] &= active[neighbour[inside]]
        self.node = faces.node[chosen]
        self.inner = np.where(inside, np.searchsorted(grid.index, np.where(inside, neighbour, 0)), -1)
        self.length = faces.length[chosen]
        self.coef = self.length / grid.volume.reshape(-1)[flat]
        self.part = position[faces.label[chosen]]
        self.nodes = np.unique(self.node)
        self.h = grid.h
        self.n = grid.n_active
        self.rate = np.zeros(len(self.labels))
        self._sigma = np.zeros(len(self.node))
        self.index = grid.index
        self.mask = grid.mask
        # The open nodes' neighbours among the active nodes, (west, east, south, north); −1: none.
        number = np.full(nx * ny, -1)
        number[grid.index] = np.arange(grid.n_active)
        flat_nodes = grid.index[self.nodes]
        row, col = flat_nodes // nx, flat_nodes % nx
        self.neighbours = []
        for dr, dc in ((0, -1), (0, 1), (-1, 0), (1, 0)):
            r, c = row + dr, col + dc
            inside = (r >= 0) & (r < ny) & (c >= 0) & (c < nx)
            self.neighbours.append(np.where(inside, number[np.clip(r, 0, ny - 1) * nx + np.clip(c, 0, nx - 1)], -1))

    def __len__(self):
        return len(self.node)

    def slopes(self, u, alpha):
        """σ_F = max((u_in − u_node)/h, α) on each open face, shape (k,); u at the active nodes (n,)."""
        up = np.where(self.inner >= 0, u[np.maximum(self.inner, 0)], u[self.node])
        return np.maximum((up - u[self.node]) / self.h, alpha)

    def outflow_rate(self, u, alpha, beta):
        """o_i = β Σ_F σ_F |F| / |cell_i| at the n nodes (0 away from the open nodes)."""
        self._sigma = self.slopes(u, alpha)
        return np.bincount(self.node, beta * self.coef * self._sigma, minlength=self.n)

    def exchange(self, e, u, alpha, beta):
        """The exchange e with the outflow rate o in its place at the open nodes (u = 0 held there)."""
        e = np.array(e, dtype=float)
        e[self.nodes] = self.outflow_rate(u, alpha, beta)[self.nodes]
        self._beta = beta
        return e

    def drain(self, du, v_new, dt):
        """The growth δu with 0 at the open nodes; records :attr:`rate` from the new v (call after :meth:`exchange`)."""
        flux = self._beta * v_new[self.node] * self._sigma * self.length
        self.rate = np.bincount(self.part, flux, minlength=len(self.labels))
        du = np.array(du, dtype=float)
        du[self.nodes] = 0.0
        return du


    def _exchange_at_nodes(self, u, alpha, gamma, slope, inv_h):
        """e = γ(α − |Du|) at the open nodes as the walled step computes it (u at the active nodes)."""
        g2 = 0.0
        un = u[self.nodes]
        for (lower, upper), h_inv in zip((self.neighbours[:2], self.neighbours[2:]), inv_h):
            minus = np.where(lower >= 0, (un - u[np.maximum(lower, 0)]) * h_inv, 0.0)  # D⁻u, 0 across a wall
            plus = np.where(upper >= 0, (u[np.maximum(upper, 0)] - un) * h_inv, 0.0)  # D⁺u
            if slope == "godunov":
                g = np.maximum(np.where(lower >= 0, minus, -np.inf), np.where(upper >= 0, -plus, -np.inf))
                g = np.maximum(g, 0.0)
            else:
                g = np.maximum(np.abs(minus), np.abs(plus))
            g2 = g2 + g * g
        return gamma * (alpha - np.sqrt(g2))

    def correct(self, u, v, u_out, v_out, params, stats, inv_ext_x, inv_ext_y):
        """Turn a step of the walled grid into the open one: the open nodes' update, the outflow, the statistics.

        Parameters
        ----------
        u, v : ndarray, shape (Ny, Nx)
            The state the step started from.
        u_out, v_out : ndarray, shape (Ny, Nx)
            The walled step's result, corrected in place.
        params, stats, inv_ext_x, inv_ext_y
            As for :func:`~siloheap.evolution.grid.scheme.step_numpy`; the rows of
            ``stats`` other than the outflow rate are recomputed.
        """
        from .kernels import SLOPE

        inv_hx, inv_hy, alpha, beta, gamma, dt = params[:6]
        slope = SLOPES[int(params[SLOPE])]
        un = u.reshape(-1)[self.index]
        flat = self.index[self.nodes]
        e = self._exchange_at_nodes(un, alpha, gamma, slope, (inv_hx, inv_hy))
        supply = v_out.reshape(-1)[flat] * (1.0 + dt * e)  # v + Δt(G + f)
        o = self.outflow_rate(un, alpha, beta)[self.nodes]
        v_out.reshape(-1)[flat] = supply / (1.0 + dt * o)
        u_out.reshape(-1)[flat] = u.reshape(-1)[flat]
        self._beta = beta
        self.drain(np.zeros(self.n), v_out.reshape(-1)[self.index], dt)
        m = self.mask
        du = np.where(m, u_out - u, 0.0)
        rows = stats[:-1]
        rows[:, DU_MIN] = np.where(m, du, np.inf).min(axis=1)
        rows[:, DU_MAX] = np.where(m, du, -np.inf).max(axis=1)
        rows[:, DU_SUM] = du.sum(axis=1)
        rows[:, V_MIN] = np.where(m, v_out, np.inf).min(axis=1)
        rows[:, V_MAX] = np.where(m, v_out, -np.inf).max(axis=1)
        rows[:, NOT_FINITE] = (m & ~(np.isfinite(v_out) & np.isfinite(u_out))).any(axis=1)
        rows[:, DU_VOLUME] = (du / (inv_ext_y[:, None] * inv_ext_x[None, :])).sum(axis=1)
        from ..stats import reduce_rows

        reduce_rows(stats)


class OpenSemiDiscrete:
    r"""The scheme's rate with open faces on the active nodes, and its Jacobian.

    At an open node R_u = 0 (u held) and R_v = G + f − o v, o = β Σ_F σ_F |F|/|cell|,
    σ_F = max(s_F, α), s_F = (u_in − u_node)/h; elsewhere the rate of
    :class:`~siloheap.evolution.grid.scheme.SemiDiscrete`. The Jacobian is that of the
    walled scheme with the open nodes' rows replaced: ∂o/∂u_in = β|F|/(h|cell|) = −∂o/∂u_node
    where s_F > α (half of it where s_F ties with α within the scheme's TIE_RTOL·α, 0 below).

    Parameters
    ----------
    semi : siloheap.evolution.grid.scheme.SemiDiscrete
        The walled system on the same grid.
    outlets : Outlets
    """

    def __init__(self, semi, outlets):
        self.semi, self.outlets = semi, outlets
        self.n = semi.n
        self.open = np.zeros(semi.n, dtype=bool)
        self.open[outlets.nodes] = True

    def rate_vector(self, x, f_scale=1.0):
        """R(x) for the state vector x = (u, v), shape (2n,)."""
        semi, out = self.semi, self.outlets
        u, v = semi.split(x)
        ev = semi.exchange(u) * v
        ov = out.outflow_rate(u, semi.alpha, semi.beta) * v
        g = semi.transport(u, v) + f_scale * semi.f_nodes
        ru = np.where(self.open, 0.0, ev)
        rv = g - np.where(self.open, ov, ev)
        return np.concatenate([ru, rv])

    def _outflow_derivative(self, u):
        """o(u) and ∂o/∂u (sparse n × n)."""
        import scipy.sparse as sp

        semi, out = self.semi, self.outlets
        o = out.outflow_rate(u, semi.alpha, semi.beta)
        up = np.where(out.inner >= 0, u[np.maximum(out.inner, 0)], u[out.node])
        s = (up - u[out.node]) / out.h
        tol = semi.tol
        weight = np.where(s > semi.alpha + tol, 1.0, np.where(s < semi.alpha - tol, 0.0, 0.5))
        weight = np.where(out.inner >= 0, weight, 0.0)
        c = semi.beta * out.coef * weight / out.h
        rows = np.concatenate([out.node, out.node])
        cols = np.concatenate([np.maximum(out.inner, 0), out.node])
        return o, sp.csr_matrix((np.concatenate([c, -c]), (rows, cols)), shape=(self.n, self.n))

    def jacobian(self, x):
        """∂R/∂x at the state vector x = (u, v), sparse (2n × 2n)."""
        import scipy.sparse as sp

        semi = self.semi
        u, v = semi.split(x)
        A, B = semi.parts(u, v)
        e, D = semi._exchange_derivative(u)
        o, dO = self._outflow_derivative(u)
        keep = sp.diags((~self.open).astype(float))
        only = sp.diags(self.open.astype(float))
        n = self.n
        A_u, A_v, B_u, B_v = A[:n], A[n:], B[:n], B[n:]
        A_v = A_v + only @ (sp.diags(v) @ D) - only @ (sp.diags(v) @ dO)
        B_v = B_v + only @ sp.diags(e) - only @ sp.diags(o)
        return sp.bmat([[keep @ A_u, keep @ B_u], [A_v, B_v]]).tocsc()


def compiled_open_step(kernel, outlets):
    """A step with the signature of ``step_numpy``: the compiled walled ``kernel``, then the compiled
    correction of the open nodes (:func:`~siloheap.evolution.grid.open_kernels.correct`, the twin of
    :meth:`Outlets.correct`); the outflow per part in ``outlets.rate``."""
    from .open_kernels import OpenFaces, correct

    faces = OpenFaces(outlets)
    arrays = faces.arrays()

    def step(u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats):
        kernel(u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats)
        correct(u, v, u_out, v_out, params, stats, inv_ext_x, inv_ext_y, mask, *arrays)
        outlets.rate = faces.rate.copy()

    step.faces = faces
    return step


class OpenGridStepper(GridStepper):
    """The grid's stepper on a silo with open parts: :class:`GridStepper` with :class:`Outlets`.

    The step is the numpy step of the scheme with the open faces' terms
    (:func:`~siloheap.evolution.grid.scheme.step_numpy` with ``outlets``), one step at a
    time, or with the compiled backend the compiled walled step and the compiled
    correction of the open nodes (:func:`compiled_open_step`), in blocks of steps where
    the source is constant (:meth:`block`), on one thread. With ``scheme = "second"`` the
    second-order step with the open update in each stage: its numpy step
    (:func:`~siloheap.evolution.grid.second.step_second_numpy` with ``outlets``) or its
    compiled one (:class:`~siloheap.evolution.grid.second_kernels.OpenSecondKernel`, in the
    blocks of :data:`~siloheap.evolution.grid.second_blocks.open_block`; docs/open-edges.md §8).

    Attributes
    ----------
    outlets : Outlets
    """

    def __init__(self, case, options=None):
        from .scheme import step_numpy

        super().__init__(case.replace(boundary=Boundary()), options)
        self.grid = Grid(case.silo, case.h)
        self.outlets = Outlets(self.grid)
        options = case.evolution if options is None else options
        if options.backend == "numpy":
            step = step_second_numpy if self.second else step_numpy
            self.kernel = partial(step, outlets=self.outlets)
            self.block_steps = 1
        elif self.second:  # the open second-order step (docs/open-edges.md §8), in blocks as the walled one
            from .second_kernels import OpenSecondKernel

            inv_ext = self._inv_ext
            self.kernel = OpenSecondKernel(self.grid.mask, inv_ext[0], inv_ext[1], (self.grid.h, self.grid.h),
                                           self.outlets)  # fmt: skip
        else:  # blocks where the walled grid would have them (a source constant from some time on)
            self.kernel = compiled_open_step(self._kernels.numba_step((1, 1)), self.outlets)
            self._spans = self._kernels.open_spans(self._mask)
        if options.backend != "numpy":
            self.block_outflow = np.empty((self.block_steps, len(self.outlets.labels)))
            self.block_u_change = np.empty(self.block_steps)
        self.policy = None

    def block(self, u, v, u_next, v_next, t, rate, poured, target, controller, horizon, max_steps):
        """Open steps in one compiled call (:data:`~siloheap.evolution.grid.open_kernels.open_block`), on one
        thread; per step the outflow per open part in :attr:`block_outflow` and max |δu| in
        :attr:`block_u_change` (what :meth:`SteadyStop.handle_steps
        <siloheap.evolution.steady.SteadyStop.handle_steps>` reads)."""
        from ..control import rate_for_step
        from .open_kernels import open_block

        blocks = self._blocks
        f, mass_rate = self.sources.at(t)
        self._control[:] = blocks.BlockControl(
            t=t, rate=rate_for_step(rate, self.first_rate), state_rate=rate, poured=poured, target=target,
            safety=controller.safety, time_tol=controller.time_tol, dt_min=controller.dt_min,
            first_rate=self.first_rate, mass_rate=mass_rate, area=self.area, n_active=self.n_active,
            dim=self.grid.dim, t_until=horizon.t, spread_below=horizon.spread, v_change_below=horizon.v_change_below,
            max_steps=min(max_steps, self.block_steps),
        )  # fmt: skip
        if self.second:
            from .second_blocks import open_block as open_second_block

            n, end = open_second_block(
                *(_flat(a) for a in (u, v, u_next, v_next, f)), self.kernel.arrays, self.kernel.open_arrays,
                self._params, self._stats, self._control, self.records, self.block_outflow, self.block_u_change,
            )  # fmt: skip
        else:
            n, end = open_block(
                u, v, u_next, v_next, f, self._mask, self._inv_ext[0], self._inv_ext[1], self._params, self._stats,
                self._spans, self._control, self.records, *self.kernel.faces.arrays(), self.block_outflow,
                self.block_u_change,
            )  # fmt: skip
        self.block_end = blocks.BLOCK_ENDS[end]
        if n:
            self.outlets.rate = self.block_outflow[n - 1].copy()
        return n, dict(zip(blocks.RECORD, self.records[:n].T.copy()))

    def linearisation(self, t=0.0):
        """The rate with the open faces and its Jacobian (:class:`OpenSemiDiscrete`); None for a
        scheme without a Jacobian. There is no similarity state to linearise about: the steady
        state is R = 0."""
        if self.second:  # the ENO2 differences beside the open nodes cut there (docs/open-edges.md §8)
            from .second import SecondOrder

            semi = SecondOrder(self.grid, self.material, self.sources.at(t)[0].copy(), open_nodes=self.outlets.nodes)
        else:
            semi = super().linearisation(t)
        return None if semi is None else OpenSemiDiscrete(semi, self.outlets)
