r"""The second-order rate on the grid's lines: each direction as padded rows, the stencils at fixed offsets.

:func:`.second_kernels._rate` reaches a node's neighbours through node maps (the nodes at
−1 and +1, mirrored beyond a wall): gathers, which the compiler cannot vectorise. Here
each direction's lines (the grid's rows for x, its columns for y) are laid end to end,
each padded by :data:`PAD` cells at both ends, and the node values are scattered into that
layout once per rate; beyond each wall the standing layer's values are the mirror images
the node maps give (about the wall node where the wall passes through it, about the face
where the wall is a face: :data:`~siloheap.evolution.grid.second.WALL_HALF`), three deep,
and the rolling layer's are NaN (no neighbour: the reconstruction's one-sided case). The
loops then run along each line at offsets −1, 0, +1 and vectorise.

The arithmetic is :func:`.second_kernels._rate`'s operation for operation: a second
difference at a mirrored position equals the one at the node it mirrors bit for bit
(the same differences in the other order), so the rates are that function's to the last
bit (tests). The mirror three deep is the node maps' only where each line's runs of
active nodes are at least :data:`RUN_MIN` long and :data:`GAP_MIN` apart (the ghosts of two
runs do not meet): :meth:`RowLayout.build` returns None otherwise, and the node maps serve.

The loops over a line are written over a count from 0 (``for j in range(m): c = j + 3``):
numba's lowering of ``range(3, m)`` with an access at ``c − 1`` is not vectorised by LLVM
(checked on the assembly: no packed instructions), the same loop counted from 0 is.

References
----------
docs/method.md §5.7 (the scheme, and its cost per node update).
"""

import math
from typing import NamedTuple

import numba
import numpy as np

from .second import OUTER, WALL_HALF

__all__ = ["PAD", "RUN_MIN", "GAP_MIN", "BUFFERS", "RowLayout", "rate_rows"]

#: Cells of padding at each end of a line: the slope's stencil reaches three nodes.
PAD = 3
#: The shortest run of active nodes a line may have (the mirror three deep needs it).
RUN_MIN = 4
#: The fewest inactive cells between two runs of a line (two runs' ghosts do not meet).
GAP_MIN = 2 * PAD

#: The work arrays of :attr:`RowLayout.buffers`, in order. Each is its own allocation: views of
#: the rows of one array, taken inside the compiled function, ran the line loops at half the
#: speed (measured: 27–33 against 14 ns per cell).
BUFFERS = ("u", "v", "d", "B", "g2", "flux", "rate_a", "rate_b", "supply", "outflow")


class RowLayout(NamedTuple):
    """The padded lines of each direction of a masked grid.

    Direction q has ``lines[q]`` lines of ``width[q]`` cells each (the line's length plus
    2·PAD); node k sits at ``pos[q, k]`` of its flat layout.
    """

    pos: np.ndarray  #: (dims, n) int64
    ghost_dst: np.ndarray  #: (G,) int64: a ghost cell (flat, in its direction's layout)
    ghost_src: np.ndarray  #: (G,) int64: the cell it mirrors
    ghost_ptr: np.ndarray  #: (dims + 1,) int64: direction q's ghosts are ghost_ptr[q]:ghost_ptr[q+1]
    face: np.ndarray  #: (dims, size) float: 1 where the cell and the next along the line are both nodes
    inv: np.ndarray  #: (dims, size) float: 1/extent of the node's control volume along the line, 0 elsewhere
    lines: np.ndarray  #: (dims,) int64
    width: np.ndarray  #: (dims,) int64
    buffers: tuple  #: ten (dims, size) float work arrays, one per quantity (BUFFERS), each its own allocation

    @classmethod
    def build(cls, mask, inv_ext_x, inv_ext_y, spacing):
        """The layout of a masked grid (Ny, Nx), or None where a line's runs are too short or too close."""
        mask = np.asarray(mask, dtype=bool)
        rows, cols = np.nonzero(mask)  # C order: node k is the k-th active cell
        n = len(rows)
        axes = [(mask, rows, cols, np.asarray(inv_ext_x, float), spacing[0])]
        if mask.shape[0] > 1:
            axes.append((mask.T, cols, rows, np.asarray(inv_ext_y, float), spacing[1]))
        if mask.shape[1] == 1:
            axes = axes[1:]
        sizes = [m.shape[0] * (m.shape[1] + 2 * PAD) for m, *_ in axes]
        size = max(sizes) if sizes else 0
        dims = len(axes)
        pos = np.empty((dims, n), dtype=np.int64)
        face = np.zeros((dims, size))
        inv = np.zeros((dims, size))
        dst, src, ptr = [], [], [0]
        for q, (m, line, along, inv_along, h) in enumerate(axes):
            width = m.shape[1] + 2 * PAD
            pos[q] = line * width + along + PAD
            for ell in range(m.shape[0]):
                active = np.flatnonzero(m[ell])
                if not len(active):
                    continue
                breaks = np.flatnonzero(np.diff(active) > 1)
                starts = np.concatenate([[active[0]], active[breaks + 1]])
                stops = np.concatenate([active[breaks], [active[-1]]])
                if np.any(stops - starts + 1 < RUN_MIN) or np.any(starts[1:] - stops[:-1] - 1 < GAP_MIN):
                    return None
                base = ell * width + PAD
                for c0, c1 in zip(starts, stops):
                    wall0 = inv_along[c0] * h > 1.0 / WALL_HALF
                    wall1 = inv_along[c1] * h > 1.0 / WALL_HALF
                    for j in range(1, PAD + 1):
                        dst += [base + c0 - j, base + c1 + j]
                        src += [base + c0 + (j if wall0 else j - 1), base + c1 - (j if wall1 else j - 1)]
                    face[q, base + c0 : base + c1] = 1.0
                    inv[q, base + c0 : base + c1 + 1] = inv_along[c0 : c1 + 1]
            ptr.append(len(dst))
        lines = np.array([m.shape[0] for m, *_ in axes], dtype=np.int64)
        widths = np.array([m.shape[1] + 2 * PAD for m, *_ in axes], dtype=np.int64)
        buffers = tuple(np.zeros((dims, size)) for _ in BUFFERS)
        buffers[1][:] = np.nan  # v beyond the walls: no neighbour
        return cls(
            pos, np.array(dst, dtype=np.int64), np.array(src, dtype=np.int64), np.array(ptr, dtype=np.int64),
            face, inv, lines, widths, buffers,
        )  # fmt: skip


@numba.njit(inline="always", error_model="numpy")
def _smoothness(left, right):
    l2 = left * left
    r2 = right * right
    total = l2 + r2
    return l2 * r2 / total if total > 0 else 0.0


@numba.njit(inline="always", error_model="numpy")
def _weighted(d_a, d_b, B_a, B_b, c_a):
    wa = c_a * B_b
    wb = (1.0 - c_a) * B_a
    total = wa + wb
    return (wa * d_a + wb * d_b) / total if total > 0 else c_a * d_a + (1.0 - c_a) * d_b


@numba.njit(inline="always", error_model="numpy")
def _clip(value, up):
    return min(max(value, 0.0), max(2.0 * up, 0.0))


@numba.njit(inline="always", error_model="numpy")
def _upwind_face(v_up, v_down, outer, beyond, eps):
    """The face value of v from its upwind node: v_up − ½W(outer, own) clipped to [0, 2 v_up].

    ``outer`` the difference beyond the upwind node (away from the face; NaN where there is
    no node beyond it), ``beyond`` the same beyond the downwind node (NaN where none), both
    oriented as v_up − v_down is; W weighs the outer difference against the face's own
    (own = v_up − v_down) by their smoothness (:func:`.second.face_values`). Both cases are
    computed and one kept, so that a loop over faces has no branch on the data. Shared by
    the node maps' rate (:mod:`.second_kernels`).
    """
    own = v_up - v_down
    first = _clip(v_up - 0.5 * own, v_up)
    dd_up = outer - own
    dd_down = own - beyond
    dd_down = 0.0 if math.isnan(beyond) else dd_down
    xc = _smoothness(dd_up, dd_down) + eps
    second = _clip(v_up - 0.5 * _weighted(outer, own, dd_up * dd_up + eps, xc, 0.5), v_up)
    return first if math.isnan(outer) else second


@numba.njit(inline="always", error_model="numpy")
def _line(u, v, d, B, g2, flux, rate_a, rate_b, supply, outflow, face, inv, inv_h, smooth, beta):
    """The slope's g², the fluxes' gain and the outflow rate along one padded line (views of one length)."""
    w = u.shape[0]
    for j in range(w - 2):
        c = j + 1
        d[c] = ((u[c + 1] - u[c]) - (u[c] - u[c - 1])) * inv_h
    for j in range(w - 4):
        c = j + 2
        B[c] = _smoothness(d[c] - d[c - 1], d[c + 1] - d[c])
    for j in range(w - 6):
        c = j + 3
        minus = (u[c] - u[c - 1]) * inv_h + 0.5 * _weighted(d[c - 1], d[c], B[c - 1], B[c], OUTER)
        plus = (u[c + 1] - u[c]) * inv_h - 0.5 * _weighted(d[c], d[c + 1], B[c], B[c + 1], 1.0 - OUTER)
        g = max(max(minus, -plus), 0.0)
        g2[c] = g * g
    for j in range(w - 5):  # the face after cell c (a = c, b = c + 1), zero where it is not one
        c = j + 2
        va, vb = v[c], v[c + 1]
        eps = smooth * 0.5 * (va + vb)
        eps = eps * eps
        outer_a = va - v[c - 1]  # NaN where the cell before a is no node
        outer_b = v[c + 2] - vb
        s = (u[c + 1] - u[c]) * inv_h
        up_b = s > 0  # the upwind node: b (v^R = v_b − ½W(v_{b+1} − v_b, v_b − v_a)) or a (v^L)
        v_up = vb if up_b else va
        v_down = va if up_b else vb
        outer = outer_b if up_b else -outer_a
        beyond = outer_a if up_b else -outer_b
        v_face = _upwind_face(v_up, v_down, outer, beyond, eps)
        ratio = v_face / v_up if v_up > 0 else (2.0 if v_face > 0 else 0.0)
        r = beta * abs(s) * ratio
        is_face = face[c] > 0
        flux[c] = -beta * v_face * s if is_face else 0.0
        rate_a[c] = r if is_face and not up_b else 0.0
        rate_b[c] = r if is_face and up_b else 0.0
    for j in range(w - 6):
        c = j + 3
        supply[c] = (flux[c - 1] - flux[c]) * inv[c]
        outflow[c] = (rate_a[c] + rate_b[c - 1]) * inv[c]


@numba.njit(cache=True, error_model="numpy")
def _rate_rows(
    u, v, f, pos, ghost_dst, ghost_src, ghost_ptr, face, inv, lines, width, hs, smooth, alpha, beta, gamma,
    e, supply, outflow, U, V, D, B, G2, FLUX, RATE_A, RATE_B, SUPPLY, OUTFLOW,
):  # fmt: skip
    """e, G + f and the outflow-and-erosion rate at the n active nodes, as :func:`.second_kernels._rate`."""
    n = u.shape[0]
    dims = hs.shape[0]
    for k in range(n):
        e[k] = 0.0  # g² first
        supply[k] = f[k]
        outflow[k] = 0.0
    for q in range(dims):
        pq = pos[q]
        Uq, Vq = U[q], V[q]
        for k in range(n):
            Uq[pq[k]] = u[k]
            Vq[pq[k]] = v[k]
        for i in range(ghost_ptr[q], ghost_ptr[q + 1]):
            Uq[ghost_dst[i]] = Uq[ghost_src[i]]
        inv_h = 1.0 / hs[q]
        w = width[q]
        for ell in range(lines[q]):
            a, b = ell * w, (ell + 1) * w
            _line(
                U[q, a:b], V[q, a:b], D[q, a:b], B[q, a:b], G2[q, a:b], FLUX[q, a:b], RATE_A[q, a:b],
                RATE_B[q, a:b], SUPPLY[q, a:b], OUTFLOW[q, a:b], face[q, a:b], inv[q, a:b], inv_h, smooth[q], beta,
            )  # fmt: skip
        G2q, Sq, Oq = G2[q], SUPPLY[q], OUTFLOW[q]
        for k in range(n):
            p = pq[k]
            e[k] += G2q[p]
            supply[k] += Sq[p]
            outflow[k] += Oq[p]
    for k in range(n):
        e[k] = gamma * (alpha - math.sqrt(e[k]))
        outflow[k] += max(-e[k], 0.0)


def rate_rows(layout, u, v, f, hs, smooth, alpha, beta, gamma, e, supply, outflow):
    """:func:`_rate_rows` on a :class:`RowLayout` (e, supply, outflow filled in place)."""
    _rate_rows(
        u, v, f, layout.pos, layout.ghost_dst, layout.ghost_src, layout.ghost_ptr, layout.face, layout.inv,
        layout.lines, layout.width, hs, smooth, alpha, beta, gamma, e, supply, outflow, *layout.buffers,
    )  # fmt: skip
