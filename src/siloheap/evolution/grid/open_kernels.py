r"""The grid's open faces compiled: the open nodes' update after a walled step, and blocks of open steps.

The open edge's terms (docs/open-edges.md §2, :mod:`siloheap.evolution.grid.outlets`)
touch only the open nodes: u = 0 held there, and the outflow o = β Σ_F σ_F |F|/|cell|,
σ_F = max((u_in − u_node)/h, α), in the exchange's place of the semi-implicit update.
:func:`correct` gives a step of the walled compiled kernel
(:mod:`siloheap.evolution.grid.kernels`) those terms, in compiled code: the walled step
leaves v^{n+1} = (v + Δt(G + f))/(1 + Δt e) at an open node, so v + Δt(G + f) is
v^{n+1}(1 + Δt e), e recomputed at the open nodes alone, and the open update divides it
by 1 + Δt o instead; the outflow per open part is recorded and the statistics of the rows
holding open nodes are recomputed. It is the compiled twin of
:meth:`~siloheap.evolution.grid.outlets.Outlets.correct` (equal to round-off; tests).

:data:`open_block` is :data:`siloheap.evolution.grid.blocks.block` with that correction
after every step — the same rule for Δt, the same rows, the same judge — which also
records, per accepted step, the outflow per open part and max |u^{n+1} − u^n| (what
:class:`~siloheap.evolution.steady.SteadyStop` reads). A single step and a block run the
same arithmetic, so an open run in blocks is the open run step by step, bit for bit. One
thread. The walled kernels and blocks are not changed: a closed silo never runs this
module.

numba caches these functions by this file alone: after a change to the rows (kernels.py),
the rule (control.py), blocks.py or the statistics, touch this file.

References
----------
docs/open-edges.md §2; docs/performance.md §5.
"""

import math

import numba
import numpy as np

from ..stats import DU_MAX, DU_MIN, DU_SUM, DU_VOLUME, NOT_FINITE, V_MAX, V_MIN
from .blocks import (
    _ACCEPTED,
    _RETRY,
    END_REDO,
    _block_end,
    _block_judge,
    _block_propose,
    _block_record_change,
    _largest_change,
)
from .kernels import ALPHA, BETA, DT, GAMMA, INV_HX, INV_HY, SLOPE, _reduce_rows, _rows

__all__ = ["OpenFaces", "correct", "open_block"]


class OpenFaces:
    """The open faces of :class:`~siloheap.evolution.grid.outlets.Outlets` as flat-index arrays for the compiled code.

    Attributes
    ----------
    node : ndarray of int64, shape (m,)
        Flat index (into the (Ny, Nx) layers) of each open node.
    neighbours : ndarray of int64, shape (4, m)
        Flat index of its west, east, south and north neighbours among the active nodes (−1: none).
    face : ndarray of int64, shape (k,)
        Position among :attr:`node` of each open face's node.
    inner : ndarray of int64, shape (k,)
        Flat index of its inward neighbour across the face (−1: none).
    coef, length : ndarray, shape (k,)
        |F|/|cell| and |F|.
    part : ndarray of int64, shape (k,)
        Position of its part among the outlets' labels.
    rows : ndarray of int64
        The grid rows holding open nodes (their statistics are recomputed).
    rate : ndarray, shape (parts,)
        The outflow per open part of the last corrected step (written by :func:`correct`).
    h : float
    """

    def __init__(self, outlets):
        index = outlets.index
        self.node = index[outlets.nodes].astype(np.int64)
        self.neighbours = np.array([np.where(nb >= 0, index[np.maximum(nb, 0)], -1) for nb in outlets.neighbours],
                                   dtype=np.int64).reshape(4, len(outlets.nodes))  # fmt: skip
        self.face = np.searchsorted(outlets.nodes, outlets.node).astype(np.int64)
        self.inner = np.where(outlets.inner >= 0, index[np.maximum(outlets.inner, 0)], -1).astype(np.int64)
        self.coef = np.ascontiguousarray(outlets.coef, dtype=float)
        self.length = np.ascontiguousarray(outlets.length, dtype=float)
        self.part = np.asarray(outlets.part, dtype=np.int64)
        nx = outlets.mask.shape[1]
        self.rows = np.unique(self.node // nx).astype(np.int64)
        self.rate = np.zeros(len(outlets.labels))
        self.h = float(outlets.h)

    def arrays(self):
        """The arguments :func:`correct` takes after the step's, in its order."""
        return (self.node, self.neighbours, self.face, self.inner, self.coef, self.length, self.part, self.rows,
                self.h, self.rate)  # fmt: skip


@numba.njit(inline="always", error_model="numpy")
def _axis_slope(uc, u, lower, upper, h_inv, godunov):
    """g of one axis at a node, as the walled step takes it (D⁻u, D⁺u; 0 across a wall)."""
    minus = (uc - u[lower]) * h_inv if lower >= 0 else 0.0
    plus = (u[upper] - uc) * h_inv if upper >= 0 else 0.0
    if godunov:
        a = minus if lower >= 0 else -math.inf
        b = -plus if upper >= 0 else -math.inf
        return max(max(a, b), 0.0)
    return max(abs(minus), abs(plus))


@numba.njit(cache=True, error_model="numpy")
def correct(u, v, u_out, v_out, params, stats, inv_ext_x, inv_ext_y, mask,
            node, neighbours, face, inner, coef, length, part, rows, h, rate):  # fmt: skip
    """Turn a walled step (u, v) → (u_out, v_out) into the open one, in place; its statistics too.

    The open nodes' update, the outflow per part into ``rate``, the rows of ``stats``
    holding open nodes recomputed and reduced into ``stats[-1]`` (the rows' outflow-and-
    erosion rate is the walled step's, as in the numpy correction).
    """
    uf, uo, vo = u.ravel(), u_out.ravel(), v_out.ravel()
    alpha, beta, gamma, dt = params[ALPHA], params[BETA], params[GAMMA], params[DT]
    godunov = int(params[SLOPE]) == 0
    m = node.size
    o = np.zeros(m)
    sigma = np.empty(face.size)
    for k in range(face.size):
        c = node[face[k]]
        up = uf[inner[k]] if inner[k] >= 0 else uf[c]
        sigma[k] = max((up - uf[c]) / h, alpha)
        o[face[k]] += beta * coef[k] * sigma[k]
    for i in range(m):
        c = node[i]
        gx = _axis_slope(uf[c], uf, neighbours[0, i], neighbours[1, i], params[INV_HX], godunov)
        gy = _axis_slope(uf[c], uf, neighbours[2, i], neighbours[3, i], params[INV_HY], godunov)
        g2 = 0.0 + gx * gx
        g2 = g2 + gy * gy
        e = gamma * (alpha - math.sqrt(g2))
        supply = vo[c] * (1.0 + dt * e)  # v + Δt(G + f)
        vo[c] = supply / (1.0 + dt * o[i])
        uo[c] = uf[c]
    rate[:] = 0.0
    for k in range(face.size):
        rate[part[k]] += beta * vo[node[face[k]]] * sigma[k] * length[k]
    nx = u.shape[1]
    for j in rows:
        mn, mx, vmin, vmax = math.inf, -math.inf, math.inf, -math.inf
        total, vol, bad = 0.0, 0.0, 0.0
        for i in range(nx):
            if mask[j, i]:
                du = u_out[j, i] - u[j, i]
                mn, mx = min(mn, du), max(mx, du)
                vmin, vmax = min(vmin, v_out[j, i]), max(vmax, v_out[j, i])
                if not (math.isfinite(v_out[j, i]) and math.isfinite(u_out[j, i])):
                    bad = 1.0
                total += du
                vol += du / (inv_ext_y[j] * inv_ext_x[i])
        row = stats[j]
        row[DU_MIN], row[DU_MAX], row[DU_SUM], row[V_MIN], row[V_MAX] = mn, mx, total, vmin, vmax
        row[NOT_FINITE], row[DU_VOLUME] = bad, vol
    _reduce_rows(stats)


@numba.njit(cache=True, error_model="numpy")
def _open_block(u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records,
                node, neighbours, face, inner, coef, length, part, rows, h, rate, outflow, u_change):  # fmt: skip
    ny = u.shape[0]
    n, code = 0, _RETRY
    while code == _RETRY:
        dt, landing = _block_propose(control)
        if math.isnan(dt):
            code = END_REDO
            break
        params[DT] = dt
        _rows(0, ny, u, v, f, mask, inv_ext_x, inv_ext_y, params, u_next, v_next, stats, spans)
        correct(u, v, u_next, v_next, params, stats, inv_ext_x, inv_ext_y, mask,
                node, neighbours, face, inner, coef, length, part, rows, h, rate)  # fmt: skip
        verdict = _block_judge(control, params, stats, records, n, dt, landing)
        if verdict == _ACCEPTED:
            outflow[n, :] = rate
            u_change[n] = _largest_change(u_next, u)
            u, v, u_next, v_next = u_next, v_next, u, v
            n += 1
            _block_record_change(control, records, n, v, v_next)
            code = _block_end(control, records, n, landing)
        else:
            code = verdict
    return n, code


#: Up to ``control[C_MAX_STEPS]`` open steps from (u, v), on one thread:
#: ``open_block(u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control,
#: records, *faces.arrays(), outflow, u_change)`` — the arguments of
#: :data:`siloheap.evolution.grid.blocks.block` (without the thread count), the open faces
#: (:meth:`OpenFaces.arrays`), and two outputs with a row per accepted step: ``outflow``
#: (steps, parts), the outflow rate per open part, and ``u_change`` (steps,), max |u^{n+1} − u^n|.
#: Returns (n, end) as a block does.
open_block = _open_block
