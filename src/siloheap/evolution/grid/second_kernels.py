r"""The second-order grid step compiled: the twin of :func:`.second.step_second_numpy`.

Heun's SSP Runge–Kutta 2 on the semi-implicit stage of the second-order rate
(docs/method.md §5.7): per direction, the weighted ENO2 differences in the Godunov
slope and the upwind flux with smoothness-weighted face values of v, as
:mod:`siloheap.evolution.grid.second` defines them, written as loops over the active
nodes, each loop writing only its own node (the flux of the face after a node is stored
at that node, and each node gathers its two faces'). The numba functions take raw arrays
and floats only: the node maps (the nodes at −1 and +1 along each direction, mirrored
beyond a wall, and the real neighbours, −1 at a wall) are built once per grid, in numpy,
by :func:`second_step`, which returns a step with the first-order step's signature. The
tests compare it with the numpy version on random states (to 1e-12).

Where every line of the grid has runs of at least four active nodes, far enough apart
(:class:`.second_rows.RowLayout`), the rate runs on padded lines instead
(:mod:`.second_rows`: the stencils at fixed offsets, which vectorise), the same numbers bit
for bit; the node maps serve the other grids and the open edges. Its cost per node update is
still several first-order ones (benchmarks/bench_second.py): about six divisions per node
and direction in the weights.

References
----------
docs/method.md §5.7.
"""

import math

import numba
import numpy as np

from .kernels import DU_MAX, DU_MIN, DU_SUM, DU_VOLUME, NOT_FINITE, OUTFLOW_MAX, V_MAX, V_MIN
from .scheme import open_faces
from .second import OUTER, SMOOTH_V, WALL_HALF, box_length
from .second_rows import BUFFERS, RowLayout, _rate_rows, _smoothness, _upwind_face, _weighted

__all__ = ["second_step", "SecondKernel", "OpenSecondKernel"]


@numba.njit(cache=True, error_model="numpy")
def _rate(u, v, f, prev, nxt, left, right, inv, hs, smooth, cut, alpha, beta, gamma, e, supply, outflow, work):
    """e, G + f and the outflow-and-erosion rate at the n active nodes (arrays of the node numbering).

    Along each direction: the second differences d, their smoothness B and the Godunov
    slope at every node (``prev``, ``nxt``: the nodes at −1 and +1, mirrored beyond a
    wall); then the flux of the face after each node (``right``: its real neighbour at +1,
    −1 where a wall is), with v reconstructed from the face's upwind node only; then each
    node gathers the fluxes and outflow rates of its two faces (``left``: its real
    neighbour at −1). Every loop runs over the nodes and writes only its own node. ``cut``
    (bit 1: the node at −1 is open, bit 2: the node at +1) makes the ENO2 difference beside
    an open node take the stencil without it (:func:`.second.eno2_differences`); 0 on a closed silo.
    """
    n = u.shape[0]
    dims = hs.shape[0]
    g2, d, B = work[0], work[1], work[2]
    flux, rate_a, rate_b = work[5], work[6], work[7]
    for k in range(n):
        g2[k] = 0.0
        supply[k] = f[k]
        outflow[k] = 0.0
    for q in range(dims):
        inv_h = 1.0 / hs[q]
        pq, nq, lq, rq, iq, cq = prev[q], nxt[q], left[q], right[q], inv[q], cut[q]
        for k in range(n):
            d[k] = ((u[nq[k]] - u[k]) - (u[k] - u[pq[k]])) * inv_h
        for k in range(n):
            B[k] = _smoothness(d[k] - d[pq[k]], d[nq[k]] - d[k])
        for k in range(n):
            kp, kn = pq[k], nq[k]
            wm = d[k] if cq[k] & 1 else _weighted(d[kp], d[k], B[kp], B[k], OUTER)
            wp = d[k] if cq[k] & 2 else _weighted(d[k], d[kn], B[k], B[kn], 1.0 - OUTER)
            minus = (u[k] - u[kp]) * inv_h + 0.5 * wm
            plus = (u[kn] - u[k]) * inv_h - 0.5 * wp
            g = max(max(minus, -plus), 0.0)
            g2[k] += g * g
        sq = smooth[q]
        for a in range(n):  # the face (a, b) after node a
            b = rq[a]
            if b < 0:
                flux[a] = 0.0
                rate_a[a] = 0.0
                rate_b[a] = 0.0
                continue
            va, vb = v[a], v[b]
            eps = sq * 0.5 * (va + vb)
            eps = eps * eps
            before, after = lq[a], rq[b]
            outer_a = va - v[before] if before >= 0 else math.nan  # v_a − v_{a−1}
            outer_b = v[after] - vb if after >= 0 else math.nan  # v_{b+1} − v_b
            s = (u[b] - u[a]) * inv_h
            if s > 0:  # upwind b: v^R = v_b − ½W(v_{b+1} − v_b, v_b − v_a)
                v_up = vb
                v_face = _upwind_face(vb, va, outer_b, outer_a, eps)
            else:  # upwind a: v^L = v_a + ½W(v_a − v_{a−1}, v_b − v_a)
                v_up = va
                v_face = _upwind_face(va, vb, -outer_a, -outer_b, eps)
            flux[a] = -beta * v_face * s
            if v_up > 0:
                ratio = v_face / v_up
            else:
                ratio = 2.0 if v_face > 0 else 0.0
            r = beta * abs(s) * ratio
            rate_a[a] = 0.0 if s > 0 else r
            rate_b[a] = r if s > 0 else 0.0
        for k in range(n):
            gain = -flux[k]
            out = rate_a[k]
            kp = lq[k]
            if kp >= 0:
                gain += flux[kp]
                out += rate_b[kp]
            supply[k] += gain * iq[k]
            outflow[k] += out * iq[k]
    for k in range(n):
        e[k] = gamma * (alpha - math.sqrt(g2[k]))
        outflow[k] += max(-e[k], 0.0)


@numba.njit(cache=True, error_model="numpy")
def _stage(
    u, v, f, prev, nxt, left, right, inv, hs, smooth, cut, rows, alpha, beta, gamma, dt, u_new, v_new, out, work
):  # fmt: skip
    """One semi-implicit stage S of the second-order rate; ``out`` receives the rate of (u, v).

    ``rows`` (:func:`row_arrays`): where its first entry is true the rate runs on the padded
    lines of :mod:`.second_rows` (the same numbers bit for bit, faster), else through the node maps.
    """
    e = work[3]
    supply = work[4]
    if rows[0]:
        _rate_rows(
            u, v, f, rows[1], rows[2], rows[3], rows[4], rows[5], rows[6], rows[7], rows[8], hs, smooth,
            alpha, beta, gamma, e, supply, out, rows[9], rows[10], rows[11], rows[12], rows[13], rows[14],
            rows[15], rows[16], rows[17], rows[18],
        )  # fmt: skip
    else:
        _rate(u, v, f, prev, nxt, left, right, inv, hs, smooth, cut, alpha, beta, gamma, e, supply, out, work)
    for k in range(u.shape[0]):
        vn = (v[k] + dt * supply[k]) / (1.0 + dt * e[k])
        v_new[k] = vn
        u_new[k] = u[k] + dt * e[k] * vn


@numba.njit(inline="always", error_model="numpy")
def _gather(u, v, f, index, nodes):
    """The state and source at the active nodes (nodes[0], nodes[1], nodes[2])."""
    for k in range(index.shape[0]):
        nodes[0][k] = u[index[k]]
        nodes[1][k] = v[index[k]]
        nodes[2][k] = f[index[k]]


@numba.njit(inline="always", error_model="numpy")
def _finish(u, v, index, row, volume, u_out, v_out, stats, nodes):
    """xⁿ⁺¹ = ½(xⁿ + x²) back on the flat grid arrays, with the per-row statistics."""
    n = index.shape[0]
    un, vn = nodes[0], nodes[1]
    u2, v2 = nodes[5], nodes[6]
    out0, out1 = nodes[7], nodes[8]
    rows = stats.shape[0] - 1
    for r in range(rows):
        stats[r, OUTFLOW_MAX] = 0.0
        stats[r, DU_MIN] = np.inf
        stats[r, DU_MAX] = -np.inf
        stats[r, DU_SUM] = 0.0
        stats[r, V_MIN] = np.inf
        stats[r, NOT_FINITE] = 0.0
        stats[r, DU_VOLUME] = 0.0
        stats[r, V_MAX] = -np.inf
    for i in range(u.shape[0]):
        u_out[i] = u[i]
        v_out[i] = v[i]
    for k in range(n):
        i = index[k]
        r = row[k]
        du = 0.5 * (un[k] + u2[k]) - un[k]
        v_new = 0.5 * (vn[k] + v2[k])
        u_new = u[i] + du
        u_out[i] = u_new
        v_out[i] = v_new
        stats[r, OUTFLOW_MAX] = max(stats[r, OUTFLOW_MAX], max(out0[k], out1[k]))
        stats[r, DU_MIN] = min(stats[r, DU_MIN], du)
        stats[r, DU_MAX] = max(stats[r, DU_MAX], du)
        stats[r, DU_SUM] += du
        stats[r, V_MIN] = min(stats[r, V_MIN], v_new)
        if not (math.isfinite(v_new) and math.isfinite(u_new)):
            stats[r, NOT_FINITE] = 1.0
        stats[r, DU_VOLUME] += du * volume[k]
        stats[r, V_MAX] = max(stats[r, V_MAX], v_new)
    total = stats[rows]
    for c in (OUTFLOW_MAX, DU_MAX, NOT_FINITE, V_MAX):
        total[c] = stats[0, c]
        for r in range(1, rows):
            total[c] = max(total[c], stats[r, c])
    for c in (DU_MIN, V_MIN):
        total[c] = stats[0, c]
        for r in range(1, rows):
            total[c] = min(total[c], stats[r, c])
    for c in (DU_SUM, DU_VOLUME):
        total[c] = 0.0
        for r in range(rows):
            total[c] += stats[r, c]


@numba.njit(cache=True, error_model="numpy")
def _step(
    u, v, f, index, row, volume, prev, nxt, left, right, inv, hs, smooth, cut, rows, alpha, beta, gamma, dt,
    u_out, v_out, stats, nodes, work,
):  # fmt: skip
    """The Heun step on flat grid arrays (u, v, f, u_out, v_out: C order), with the per-row statistics.

    ``index`` the active nodes' positions in the flat arrays, ``row`` their grid rows.
    """
    _gather(u, v, f, index, nodes)
    un, vn, fn = nodes[0], nodes[1], nodes[2]
    u1, v1, u2, v2 = nodes[3], nodes[4], nodes[5], nodes[6]
    maps = (prev, nxt, left, right, inv, hs, smooth, cut, rows)
    _stage(un, vn, fn, *maps, alpha, beta, gamma, dt, u1, v1, nodes[7], work)
    _stage(u1, v1, fn, *maps, alpha, beta, gamma, dt, u2, v2, nodes[8], work)
    _finish(u, v, index, row, volume, u_out, v_out, stats, nodes)


# ---------------------------------------------------------------------------------------
# Open edges: the open update in each stage (docs/open-edges.md §2 and §6)
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True, error_model="numpy")
def _open_stage(
    u, v, f, prev, nxt, left, right, inv, hs, smooth, cut, alpha, beta, gamma, dt, u_new, v_new, out, work,
    onodes, fnode, finner, coef, length, part, h, sigma, rate,
):  # fmt: skip
    """:func:`_stage` with the open update at the open nodes (the twin of :func:`.second.stage` with outlets).

    ``onodes`` the open nodes, and per open face ``fnode`` its node and ``finner`` its inward
    neighbour (−1: none), all positions among the active nodes; ``coef`` |F|/|cell|,
    ``length`` |F|, ``part`` its open part. The outflow rate o = β Σ_F σ_F |F|/|cell|,
    σ_F = max((u_in − u_node)/h, α), takes the exchange's place, u is held; ``rate``
    receives the outflow per part, β Σ_F v_new σ_F |F| (``sigma`` a work array of the faces).
    """
    e = work[3]
    supply = work[4]
    _rate(u, v, f, prev, nxt, left, right, inv, hs, smooth, cut, alpha, beta, gamma, e, supply, out, work)
    for i in range(onodes.shape[0]):
        e[onodes[i]] = 0.0
    for j in range(fnode.shape[0]):
        c = fnode[j]
        up = u[finner[j]] if finner[j] >= 0 else u[c]
        sigma[j] = max((up - u[c]) / h, alpha)
        e[c] += beta * coef[j] * sigma[j]
    for k in range(u.shape[0]):
        vn = (v[k] + dt * supply[k]) / (1.0 + dt * e[k])
        v_new[k] = vn
        u_new[k] = u[k] + dt * e[k] * vn
    for i in range(onodes.shape[0]):
        u_new[onodes[i]] = u[onodes[i]]
    rate[:] = 0.0
    for j in range(fnode.shape[0]):
        rate[part[j]] += beta * v_new[fnode[j]] * sigma[j] * length[j]


@numba.njit(cache=True, error_model="numpy")
def _open_step(
    u, v, f, index, row, volume, prev, nxt, left, right, inv, hs, smooth, cut, alpha, beta, gamma, dt,
    u_out, v_out, stats, nodes, work, onodes, fnode, finner, coef, length, part, h, sigma, rates, rate,
):  # fmt: skip
    """:func:`_step` with the open update in each stage; ``rate`` receives the mean ½(r¹ + r²) of the
    two stages' outflow per open part (``rates``, shape (2, parts)), the rate of the mass that leaves."""
    _gather(u, v, f, index, nodes)
    un, vn, fn = nodes[0], nodes[1], nodes[2]
    u1, v1, u2, v2 = nodes[3], nodes[4], nodes[5], nodes[6]
    _open_stage(
        un, vn, fn, prev, nxt, left, right, inv, hs, smooth, cut, alpha, beta, gamma, dt, u1, v1, nodes[7], work,
        onodes, fnode, finner, coef, length, part, h, sigma, rates[0],
    )  # fmt: skip
    _open_stage(
        u1, v1, fn, prev, nxt, left, right, inv, hs, smooth, cut, alpha, beta, gamma, dt, u2, v2, nodes[8], work,
        onodes, fnode, finner, coef, length, part, h, sigma, rates[1],
    )  # fmt: skip
    for p in range(rate.shape[0]):
        rate[p] = 0.5 * (rates[0, p] + rates[1, p])
    _finish(u, v, index, row, volume, u_out, v_out, stats, nodes)


def _call_arguments(params, state, outputs):
    """A step call's material and Δt (from ``params``), its state and source as flat C arrays
    (copied where they are not), and flat views of its outputs (which must be C-contiguous)."""
    if not all(a.flags.c_contiguous for a in outputs):
        raise ValueError("u_out and v_out must be C-contiguous grid arrays")
    scalars = tuple(float(params[k]) for k in (2, 3, 4, 5))
    flat = [np.ascontiguousarray(a, dtype=float).reshape(-1) for a in state]
    return scalars, flat, tuple(a.reshape(-1) for a in outputs)


class SecondKernel:
    """The compiled second-order step on one masked grid: raw arrays built once, called per step.

    Calling it takes the arguments of :func:`.scheme.step_numpy` (the grid, spacing and
    extents it was built for; the transport and slope flags are not read).

    Parameters
    ----------
    mask : ndarray of bool or uint8, shape (Ny, Nx)
    inv_ext_x, inv_ext_y : ndarray
        1 / extents of the control volumes along x and y.
    spacing : (float, float)
    rows : bool, optional
        Whether the rate may run on padded lines (:mod:`.second_rows`, where the grid allows);
        False: through the node maps always.
    """

    def __init__(self, mask, inv_ext_x, inv_ext_y, spacing, rows=True):
        m = np.asarray(mask, dtype=bool)
        self.shape = m.shape
        index, directions = open_faces(m, inv_ext_x, inv_ext_y, spacing)
        n = len(index)
        length = box_length(m, inv_ext_x, inv_ext_y)
        dims = len(directions)
        self.index = index.astype(np.int64)
        self.row = self.index // m.shape[1]
        self.prev = np.empty((dims, n), dtype=np.int64)
        self.next = np.empty((dims, n), dtype=np.int64)
        self.inv = np.empty((dims, n))
        self.hs = np.array([d.h for d in directions], dtype=float)
        self.smooth = SMOOTH_V * self.hs / length
        self.left = np.empty((dims, n), dtype=np.int64)
        self.right = np.empty((dims, n), dtype=np.int64)
        nodes = np.arange(n)
        for q, d in enumerate(directions):
            left = np.full(n, -1)
            right = np.full(n, -1)
            left[d.b], right[d.a] = d.a, d.b
            on_wall = d.inv * d.h > 1.0 / WALL_HALF
            # Beyond a wall node the mirror is its other neighbour; beyond a wall face, the node itself.
            self.prev[q] = np.where(left >= 0, left, np.where(on_wall, right, nodes))
            self.next[q] = np.where(right >= 0, right, np.where(on_wall, left, nodes))
            self.prev[q] = np.where(self.prev[q] >= 0, self.prev[q], nodes)
            self.next[q] = np.where(self.next[q] >= 0, self.next[q], nodes)
            self.left[q], self.right[q] = left, right
            self.inv[q] = d.inv
        ext_x = 1.0 / np.asarray(inv_ext_x, dtype=float)
        ext_y = 1.0 / np.asarray(inv_ext_y, dtype=float)
        self.volume = np.broadcast_to(ext_y[:, None] * ext_x[None, :], m.shape).reshape(-1)[index].copy()
        self.nodes = np.empty((9, n))
        self.work = np.empty((8, n))
        self.cut = np.zeros((dims, n), dtype=np.int64)  # no open nodes (OpenSecondKernel sets them)
        self.layout = RowLayout.build(m, inv_ext_x, inv_ext_y, spacing) if rows else None
        self.rows = row_arrays(self.layout, dims, n)

    @property
    def arrays(self):
        """The step's arrays after the state, in :func:`_step`'s order (what a block of steps takes)."""
        return (
            self.index, self.row, self.volume, self.prev, self.next, self.left, self.right, self.inv, self.hs,
            self.smooth, self.cut, self.rows, self.nodes, self.work,
        )  # fmt: skip

    def __call__(self, u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats):
        (alpha, beta, gamma, dt), flat, (uo, vo) = _call_arguments(params, (u, v, f), (u_out, v_out))
        index, row, volume, prev, nxt, left, right, inv, hs, smooth, cut, rows, nodes, work = self.arrays
        _step(
            flat[0], flat[1], flat[2], index, row, volume, prev, nxt, left, right, inv, hs, smooth, cut, rows,
            alpha, beta, gamma, dt, uo, vo, stats, nodes, work,
        )  # fmt: skip


class OpenSecondKernel(SecondKernel):
    """The compiled second-order step with open edges (:func:`_open_step`): :class:`SecondKernel` and the
    open faces of ``outlets`` (:class:`.outlets.Outlets`) as arrays of the active nodes' numbering;
    each call leaves the step's outflow per open part, ½(r¹ + r²), in ``outlets.rate``."""

    def __init__(self, mask, inv_ext_x, inv_ext_y, spacing, outlets):
        # The open stage takes the node maps (its ENO2 differences cut beside the open nodes): no padded lines.
        super().__init__(mask, inv_ext_x, inv_ext_y, spacing, rows=False)
        if not np.array_equal(self.index, outlets.index):
            raise ValueError("the outlets belong to another grid")
        self.outlets = outlets
        self.onodes = np.asarray(outlets.nodes, dtype=np.int64)
        self.fnode = np.asarray(outlets.node, dtype=np.int64)
        self.finner = np.asarray(outlets.inner, dtype=np.int64)
        self.coef = np.ascontiguousarray(outlets.coef, dtype=float)
        self.length = np.ascontiguousarray(outlets.length, dtype=float)
        self.part = np.asarray(outlets.part, dtype=np.int64)
        self.h = float(outlets.h)
        self.sigma = np.empty(len(self.fnode))
        self.rates = np.zeros((2, len(outlets.labels)))
        self.rate = np.zeros(len(outlets.labels))
        is_open = np.zeros(len(self.index), dtype=bool)
        is_open[self.onodes] = True
        for q in range(self.cut.shape[0]):
            left, right = self.left[q], self.right[q]
            self.cut[q] = (((left >= 0) & is_open[np.maximum(left, 0)]) * 1
                           + ((right >= 0) & is_open[np.maximum(right, 0)]) * 2)  # fmt: skip

    @property
    def open_arrays(self):
        """The open faces' arguments of :func:`_open_step` after the step's :attr:`arrays`."""
        return (self.onodes, self.fnode, self.finner, self.coef, self.length, self.part, self.h, self.sigma,
                self.rates, self.rate)  # fmt: skip

    def __call__(self, u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats):
        (alpha, beta, gamma, dt), flat, (uo, vo) = _call_arguments(params, (u, v, f), (u_out, v_out))
        index, row, volume, prev, nxt, left, right, inv, hs, smooth, cut, _, nodes, work = self.arrays
        _open_step(
            flat[0], flat[1], flat[2], index, row, volume, prev, nxt, left, right, inv, hs, smooth, cut,
            alpha, beta, gamma, dt, uo, vo, stats, nodes, work, *self.open_arrays,
        )  # fmt: skip
        self.outlets.rate = self.rate.copy()


def row_arrays(layout, dims, n):
    """The ``rows`` argument of :func:`_stage`: (True, the layout's arrays…), or False and empty arrays."""
    if layout is not None:
        return (True, layout.pos, layout.ghost_dst, layout.ghost_src, layout.ghost_ptr, layout.face, layout.inv,
                layout.lines, layout.width, *layout.buffers)  # fmt: skip
    ints, floats = np.zeros(0, dtype=np.int64), np.zeros((dims, 0))
    return (False, np.zeros((dims, 0), dtype=np.int64), ints, ints, np.zeros(dims + 1, dtype=np.int64), floats, floats,
            np.zeros(dims, dtype=np.int64), np.zeros(dims, dtype=np.int64), *(floats for _ in BUFFERS))  # fmt: skip


def second_step(mask, inv_ext_x, inv_ext_y, spacing):
    """The compiled second-order step of a masked grid (:class:`SecondKernel`)."""
    return SecondKernel(mask, inv_ext_x, inv_ext_y, spacing)

