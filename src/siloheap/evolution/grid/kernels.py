r"""One step of the two-layer model on a masked grid: the hot path.

.. math::

    v^{n+1}_i = \frac{v^n_i + \Delta t\,(G_i + f_i)}{1 + \Delta t\,e_i}, \qquad
    u^{n+1}_i = u^n_i + \Delta t\, e_i\, v^{n+1}_i, \qquad e_i = \gamma(\alpha - |Du_i|),

explicit in the transport G and pointwise implicit in the exchange e v (no system
to solve). Σ|cell|(u + v) changes by exactly Δt Σ|cell| f, and the steady states —
the discrete similarity solutions, where e_i v_i = G_i + f_i — are those of the
paper's forward Euler step. Forward Euler in the exchange, though, is unstable where
the heap is flat (walls, valleys, the staircase corners of a masked grid) unless
Δt ≲ h²/(βV): there the two layers form a damped wave, v_t ≈ βV Δu, u_t ≈ γα v,
whose only damping is the exchange itself (measured: runs never stopped at
h = 0.001 in 1D, or at h = 0.0125 on a disk, with Δt at 0.1 h).

Transport, per direction (docs/method.md §5):

* ``conservative`` (default): with the face slope :math:`s = (u_{i+1} - u_i)/h`
  and the upwind value :math:`v_{up} = v_{i+1}` if :math:`s > 0`, else :math:`v_i`,
  the face flux is :math:`q_{i+1/2} = -\beta v_{up} s` and
  :math:`G_i = -(q_{i+1/2} - q_{i-1/2}) / |cell_i|`; no flux crosses a wall;
* ``node``: the paper's node-based formula, :math:`G_i = \beta(v_{i+1}Du_{i+1} -
  v_iDu_i)/|cell_i|` if :math:`Du_i > 0`, else :math:`\beta(v_iDu_i -
  v_{i-1}Du_{i-1})/|cell_i|`, with :math:`Du` the one-sided difference of larger
  absolute value. It is neither conservative nor positive; it is kept for comparison.

Slope in the exchange term, per direction, combined as :math:`\sqrt{g_x^2 + g_y^2}`:
``godunov`` :math:`g = \max(D^-u, -D^+u, 0)` (default) or ``maxabs``
:math:`g = \max(|D^-u|, |D^+u|)` (the paper's). A difference across a wall is 0,
which is the homogeneous Neumann condition.

The step also returns, per row and for the whole grid, what the time loop needs, in
the same pass over memory: the largest outflow-and-erosion rate
:math:`\beta\sum_{out}|s|/|cell| + \gamma\max(|Du| - \alpha, 0)` of the state it
starts from (v^{n+1} ≥ 0 when Δt times it is ≤ 1), the largest v^{n+1} (for the
other two stability rates, see :func:`stability_rate`), the min, max and sum of the
growth δu = u^{n+1} − u^n and Σ|cell| δu, the min of v^{n+1}, and whether a new
value is not finite.

The scheme's pieces and its update are defined once, in plain numpy, in
:mod:`siloheap.evolution.grid.scheme`, whose :func:`~siloheap.evolution.grid.scheme.step_numpy`
is the readable reference of this step; :func:`numba_step` returns its compiled
twin (parallel over rows on large grids; compiled on first use and cached on disk).
Both take arrays and scalars only, and write into ``u_out``, ``v_out`` and ``stats``.
The compiled step works row by row, in loops the compiler vectorises: on a row's open
span (:func:`open_spans`) without any mask, with the extremes taken as integer order
keys in the same loop, which also show a NaN or an infinity (no separate check); beside
walls with the mask, the extremes in a second pass over scratch rows.

Each node's update is :func:`siloheap.evolution.update.semi_implicit`, inlined; the
statistics are :mod:`siloheap.evolution.stats`' and reduced as in
:mod:`siloheap.evolution.reductions`. Several steps in one compiled call, each with
the time loop's own rule for Δt, are :mod:`siloheap.evolution.grid.blocks`, which
runs these rows.

References
----------
Finzi Vita, MASCOT 2015, §4; docs/method.md §5.
"""

import math
from typing import NamedTuple

import numba
import numpy as np
from numba import types
from numba.extending import overload

from ...problem.options import SLOPES, TRANSPORTS
from ...threads import Threaded, worth_threads
from .. import update
from ..reductions import combine_stats, larger, no_keys, take_keys, write_extremes
from ..stats import (
    DU_MAX,
    DU_MIN,
    DU_SUM,
    DU_VOLUME,
    N_STATS,
    NOT_FINITE,
    OUTFLOW_MAX,
    STATS,
    V_MAX,
    V_MIN,
    StepStats,
)

__all__ = [
    "TRANSPORTS",
    "SLOPES",
    "STATS",
    "N_STATS",
    "StepStats",
    "PARAMS",
    "step_parameters",
    "numba_step",
    "step",
    "open_spans",
    "stability_rate",
    "CHUNKS",
    "FASTMATH",
]


#: The scalars of a step, packed into one float array (the kernels read them by
#: these positions); the flags are positions in TRANSPORTS and SLOPES.
PARAMS = ("inv_hx", "inv_hy", "alpha", "beta", "gamma", "dt", "transport", "slope")
INV_HX, INV_HY, ALPHA, BETA, GAMMA, DT, TRANSPORT, SLOPE = range(len(PARAMS))


class _Scalars(NamedTuple):
    """The scalars of a step as the compiled rows read them, by name (from ``params``)."""

    inv_hx: float  #: 1 / grid spacing along x
    inv_hy: float  #: 1 / grid spacing along y
    alpha: float
    beta: float
    gamma: float
    dt: float


def step_parameters(inv_hx, inv_hy, alpha, beta, gamma, dt, transport=0, slope=0):
    """The ``params`` array of a step, shape (len(PARAMS),)."""
    return np.array([inv_hx, inv_hy, alpha, beta, gamma, dt, transport, slope], dtype=float)


@numba.njit(cache=True, error_model="numpy")
def stability_rate(outflow_max, v_max, inv_hx, inv_hy, dim, alpha, beta, gamma):
    """The grid's stability rate: the time loop keeps Δt times it below 1.

    The largest of

    * the outflow-and-erosion rate, measured by the step (v stays ≥ 0);
    * γ v_max |1/h| — the upwind Hamilton–Jacobi term u_t = γv(α − |∇u|) is monotone
      (its coefficients Σ_k g_k/(h_k|Du|) are at most |1/h| = √(Σ_k 1/h_k²));
    * √(γαβ v_max Λ), Λ = 2 Σ_k 1/h_k², the largest eigenvalue of the grid's Laplacian
      bounded node by node — the frequency of the damped wave of flat regions, which
      the step follows stably for Δt below about 2 over it.

    Compiled, so that the loop and a block of steps
    (:mod:`siloheap.evolution.grid.blocks`) take the same Δt bit for bit.

    Parameters
    ----------
    outflow_max, v_max : float
        From the step's statistics.
    inv_hx, inv_hy : float
        1 / grid spacing.
    dim : int
        1 or 2 (inv_hy is not used in 1D).
    alpha, beta, gamma : float

    Returns
    -------
    float
    """
    inv_h2 = inv_hx * inv_hx + (inv_hy * inv_hy if dim == 2 else 0.0)
    v_max = max(v_max, 0.0)
    return max(outflow_max, gamma * v_max * math.sqrt(inv_h2), math.sqrt(2.0 * gamma * alpha * beta * v_max * inv_h2))




@numba.njit(cache=True, error_model="numpy")
def _reduce_rows(stats):
    """Combine the per-row statistics stats[:-1] into the last row, stats[-1] (compiled twin of
    :func:`siloheap.evolution.stats.reduce_rows`)."""
    ny = stats.shape[0] - 1
    total = stats[ny]
    total[:] = stats[0]
    for j in range(1, ny):
        combine_stats(total, stats[j])


#: Row chunks of the parallel kernel, shared out among the threads; each chunk
#: allocates its own scratch rows once.
CHUNKS = 16
#: Floating-point freedoms of the compiled step: reassociation and contraction let
#: the interior loop run in SIMD lanes (results differ from the numpy twin by
#: round-off). No "no-NaN/no-inf" assumption: the step must still see them. The
#: kernels also use numpy's error model (IEEE division without a ZeroDivisionError
#: branch), without which no loop that divides is vectorised.
FASTMATH = {"nsz", "arcp", "contract", "reassoc"}

#: The time update of one node (:func:`siloheap.evolution.update.semi_implicit`),
#: inlined into the loops that call it: they compile as if it were written there.
_semi_implicit = numba.njit(inline="always", error_model="numpy")(update.semi_implicit)


def numba_step(shape):
    """The compiled twin of :func:`siloheap.evolution.grid.scheme.step_numpy` for a grid of this shape (same signature).

    Parallel over rows for large grids, serial for small ones (1D grids included). The
    grid stepper chooses between the two at every step instead
    (:mod:`siloheap.threads`); both compute the same numbers bit for bit.
    """
    return step.for_work(worth_threads(shape[0] * shape[1], shape[0]))


@numba.njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _node(uc, vc, e, w, n, s, ve, vw, vn, vs, fc, cx, cy, p, maxabs):
    """Conservative upwind update of one node, branch-free.

    e, w, n, s are the drops u_c − u_nb towards the four neighbours (h times the slopes
    −D⁺ₓu, D⁻ₓu, −D⁺ᵧu, D⁻ᵧu), 0 across a wall; cx, cy are β / (h |cell|) along x and y;
    p the step's :class:`_Scalars`.
    Returns the new u and v, the outflow-and-erosion rate and δu.

    Written in drops, one formula serves what the slopes feed: a face carries mass out
    where its drop is positive, with the node's own v (the upwind value), in with the
    neighbour's v otherwise; the outflow sums the positive drops, and the Godunov slope
    is the largest of them. The spacings enter once, in g and in cx, cy.
    """
    out_e = larger(e, 0.0)
    out_w = larger(w, 0.0)
    out_n = larger(n, 0.0)
    out_s = larger(s, 0.0)
    gx = larger(abs(e), abs(w)) if maxabs else larger(out_e, out_w)
    gy = larger(abs(n), abs(s)) if maxabs else larger(out_n, out_s)
    gx *= p.inv_hx
    gy *= p.inv_hy
    excess = np.sqrt(gx * gx + gy * gy) - p.alpha  # |Du| − α: the exchange e is −γ times it
    dt_exchange = -(p.dt * p.gamma) * excess
    v_e = vc if e > 0 else ve
    v_w = vc if w > 0 else vw
    v_n = vc if n > 0 else vn
    v_s = vc if s > 0 else vs
    transport = -((v_e * e + v_w * w) * cx + (v_n * n + v_s * s) * cy)
    outflow = (out_e + out_w) * cx + (out_n + out_s) * cy
    v_new, du = _semi_implicit(vc, transport + fc, p.dt, dt_exchange)
    return uc + du, v_new, outflow + p.gamma * larger(excess, 0.0), du


@numba.njit(inline="always", error_model="numpy")
def _edge(j, i, u, v, f, mask, cx, cy, p, maxabs, jn, js, hn, hs):
    """_node at a node of the first or last column (a missing neighbour is a wall)."""
    nx = u.shape[1]
    ie = i + 1 if i < nx - 1 else i
    iw = i - 1 if i > 0 else i
    m = float(mask[j, i])
    uc = u[j, i]
    e = (uc - u[j, ie]) * (m * mask[j, ie] * (1.0 if i < nx - 1 else 0.0))
    w = (uc - u[j, iw]) * (m * mask[j, iw] * (1.0 if i > 0 else 0.0))
    n = (uc - u[jn, i]) * (m * hn * mask[jn, i])
    s = (uc - u[js, i]) * (m * hs * mask[js, i])
    return _node(uc, v[j, i], e, w, n, s, v[j, ie], v[j, iw], v[jn, i], v[js, i], f[j, i], cx[i], cy, p, maxabs)


@numba.njit(inline="always", error_model="numpy")
def _take_columns(lo, hi, rate, du, v, mask, keys):
    """The extremes ``keys`` with columns [lo, hi) of a row's scratch values taken in."""
    first = max(lo, 0)  # i ≥ 0 known to the compiler: no negative-index wraparound, SIMD
    for k in range(max(hi - first, 0)):
        i = first + k
        keys = take_keys(keys, rate[i], du[i], v[i], mask[i] != 0)
    return keys


@numba.njit(error_model="numpy")
def _open_span(mask, j, jn, js):
    """Columns [start, stop) of row j whose nodes and four neighbours are all active.

    The span runs from the first such column to the last; if a column between them is
    not open (a row across a hole) the span is empty, (Nx − 1, Nx − 1). Its nodes need
    no mask: the step there is the masked one with every face open.
    """
    nx = mask.shape[1]
    row, north, south = mask[j], mask[jn], mask[js]
    start = 1
    while start < nx - 1 and not (row[start - 1] & row[start] & row[start + 1] & north[start] & south[start]):
        start += 1
    stop = nx - 1
    while stop > start and not (row[stop - 2] & row[stop - 1] & row[stop] & north[stop - 1] & south[stop - 1]):
        stop -= 1
    closed = 0
    first = max(start, 1)  # i ≥ 1 known to the compiler: SIMD byte operations
    for k in range(max(stop - first, 0)):
        i = first + k
        closed |= (row[i - 1] & row[i] & row[i + 1] & north[i] & south[i]) ^ 1
    return (start, stop) if closed == 0 else (nx - 1, nx - 1)


@numba.njit(cache=True, error_model="numpy")
def open_spans(mask):
    """The open span of each row: columns whose node and four neighbours are active.

    Parameters
    ----------
    mask : ndarray of uint8, shape (Ny, Nx)
        Active nodes (0 or 1).

    Returns
    -------
    ndarray of int64, shape (Ny, 2)
        [start, stop) per row; empty, (Nx − 1, Nx − 1), on the first and last rows,
        on 1D grids and where a row's open columns are not contiguous.
    """
    ny, nx = mask.shape
    spans = np.full((ny, 2), max(nx - 1, 0), dtype=np.int64)
    for j in range(1, ny - 1):
        spans[j, 0], spans[j, 1] = _open_span(mask, j, j + 1, j - 1)
    return spans


def _spans_of(mask, spans):
    """The open spans passed to a kernel, or those of the mask when none were."""


@overload(_spans_of)
def _spans_of_overload(mask, spans):
    if isinstance(spans, (types.NoneType, types.Omitted)):
        return lambda mask, spans: open_spans(mask)
    return lambda mask, spans: spans


@numba.njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _masked_columns(i0, i1, j, jn, js, hn, hs, cy, u, v, f, mask, cx, ext_x, p, maxabs, u_out, v_out, s_rate, s_du):
    """Columns [i0, i1) of row j (interior ones), walls from the mask; returns Σ δu and Σ δu·ext_x.

    The rate (0 at inactive nodes) and δu of each node go to the scratch rows s_rate and
    s_du, for :func:`_take_columns`.
    """
    du_sum = 0.0
    du_vol = 0.0
    first = max(i0, 1)  # i ≥ 1 known to the compiler: no negative-index wraparound, SIMD
    for k in range(max(i1 - first, 0)):
        i = first + k
        m = float(mask[j, i])
        uc = u[j, i]
        vc = v[j, i]
        e = (uc - u[j, i + 1]) * (m * mask[j, i + 1])
        w = (uc - u[j, i - 1]) * (m * mask[j, i - 1])
        n = (uc - u[jn, i]) * (m * hn * mask[jn, i])
        s = (uc - u[js, i]) * (m * hs * mask[js, i])
        _, v_new, rate, du = _node(
            uc, vc, e, w, n, s, v[j, i + 1], v[j, i - 1], v[jn, i], v[js, i], f[j, i], cx[i], cy, p, maxabs
        )
        du *= m
        v_new = vc + m * (v_new - vc)
        u_out[j, i] = uc + du
        v_out[j, i] = v_new
        s_rate[i] = rate * m
        s_du[i] = du
        du_sum += du
        du_vol += du * ext_x[i]
    return du_sum, du_vol


@numba.njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _open_columns(i0, i1, j, jn, js, cy, u, v, f, cx, ext_x, p, maxabs, u_out, v_out):
    """Columns [i0, i1) of row j where the node and its four neighbours are active (no mask).

    Returns Σ δu, Σ δu·ext_x and the extremes keys of the columns
    (:func:`~siloheap.evolution.reductions.take_keys`, in the loop: no scratch rows, no
    second pass).
    """
    du_sum = 0.0
    du_vol = 0.0
    keys = no_keys()
    first = max(i0, 1)  # i ≥ 1 known to the compiler: no negative-index wraparound, SIMD
    for k in range(max(i1 - first, 0)):
        i = first + k
        uc = u[j, i]
        u_new, v_new, rate, du = _node(
            uc, v[j, i], uc - u[j, i + 1], uc - u[j, i - 1], uc - u[jn, i], uc - u[js, i],
            v[j, i + 1], v[j, i - 1], v[jn, i], v[js, i], f[j, i], cx[i], cy, p, maxabs,
        )  # fmt: skip
        u_out[j, i] = u_new
        v_out[j, i] = v_new
        du_sum += du
        du_vol += du * ext_x[i]
        keys = take_keys(keys, rate, du, v_new, True)
    return du_sum, du_vol, keys


@numba.njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _row(j, start, stop, u, v, f, mask, cx, ext_x, inv_ext_y, p, maxabs, u_out, v_out, stats, s_rate, s_du):
    """Update row j with the conservative transport and write its statistics to stats[j].

    The interior columns run in branch-free loops that the compiler vectorises, sums
    and extremes included: the open span [start, stop) of the row (:func:`open_spans`)
    without a mask, the columns on either side of it with one (walls); the two end
    columns go through :func:`_edge`. Beside walls the extremes go through the scratch
    rows s_rate and s_du, and the new row of v, in one more pass over those columns
    (:func:`_take_columns`): the masked choice of each key does not vectorise inside
    the node loop.
    """
    ny, nx = u.shape
    jn = min(j + 1, ny - 1)
    js = max(j - 1, 0)
    hn = 1.0 if j < ny - 1 else 0.0
    hs = 1.0 if j > 0 else 0.0
    iey = inv_ext_y[j]
    cy = p.beta * p.inv_hy * iey
    du_sum, du_vol, keys = _open_columns(start, stop, j, jn, js, cy, u, v, f, cx, ext_x, p, maxabs, u_out, v_out)
    for i in range(0, nx, max(nx - 1, 1)):  # the two end columns (one if Nx = 1)
        m = float(mask[j, i])
        _, v_new, rate, du = _edge(j, i, u, v, f, mask, cx, cy, p, maxabs, jn, js, hn, hs)
        du *= m
        v_new = v[j, i] + m * (v_new - v[j, i])
        u_out[j, i] = u[j, i] + du
        v_out[j, i] = v_new
        du_sum += du
        du_vol += du * ext_x[i]
        keys = take_keys(keys, rate * m, du, v_new, m != 0)
    for lo, hi in ((1, start), (stop, nx - 1)):
        sums = _masked_columns(
            lo, hi, j, jn, js, hn, hs, cy, u, v, f, mask, cx, ext_x, p, maxabs, u_out, v_out, s_rate, s_du
        )
        du_sum += sums[0]
        du_vol += sums[1]
        keys = _take_columns(lo, hi, s_rate, s_du, v_out[j], mask[j], keys)
    write_extremes(keys, stats[j])
    stats[j, DU_SUM] = du_sum
    stats[j, DU_VOLUME] = du_vol / iey


def _row_function(maxabs):
    """The compiled row update (:func:`_row`) for one slope formula, ``maxabs`` a constant in it.

    A choice of formula made inside the loops would compute both and select between
    them (a sixth of the open span's instructions); a branch between two inlined copies
    of the loops inside one function would cost reference-count updates of the arrays
    at every row.
    """

    @numba.njit(fastmath=FASTMATH, error_model="numpy")
    def row(j, start, stop, u, v, f, mask, cx, ext_x, inv_ext_y, p, u_out, v_out, stats, s_rate, s_du):
        _row(j, start, stop, u, v, f, mask, cx, ext_x, inv_ext_y, p, maxabs, u_out, v_out, stats, s_rate, s_du)

    return row


_row_godunov = _row_function(False)
_row_maxabs = _row_function(True)


@numba.njit(inline="always", error_model="numpy")
def _signed_maxabs(plus, minus):
    return plus if abs(plus) >= abs(minus) else minus


@numba.njit(cache=True, error_model="numpy")
def _row_node(j, u, v, f, mask, inv_ext_x, inv_ext_y, p, maxabs, u_out, v_out, stats):
    """Update row j with the paper's node-based transport (scalar; for comparison only)."""
    inv_hx, inv_hy, alpha, beta, gamma, dt = p.inv_hx, p.inv_hy, p.alpha, p.beta, p.gamma, p.dt
    ny, nx = u.shape
    rate_max = 0.0  # rates are ≥ 0; a row without active nodes reports 0
    du_min = np.inf
    du_max = -np.inf
    du_sum = 0.0
    du_vol = 0.0
    v_min = np.inf
    v_max = -np.inf
    bad = 0.0
    iey = inv_ext_y[j]
    for i in range(nx):
        if not mask[j, i]:
            u_out[j, i] = u[j, i]
            v_out[j, i] = v[j, i]
            continue
        uc = u[j, i]
        vc = v[j, i]
        iex = inv_ext_x[i]
        open_e = i < nx - 1 and mask[j, i + 1]
        open_w = i > 0 and mask[j, i - 1]
        open_n = j < ny - 1 and mask[j + 1, i]
        open_s = j > 0 and mask[j - 1, i]
        dxp = (u[j, i + 1] - uc) * inv_hx if open_e else 0.0
        dxm = (uc - u[j, i - 1]) * inv_hx if open_w else 0.0
        dyp = (u[j + 1, i] - uc) * inv_hy if open_n else 0.0
        dym = (uc - u[j - 1, i]) * inv_hy if open_s else 0.0
        if maxabs:
            gx = max(abs(dxm), abs(dxp))
            gy = max(abs(dym), abs(dyp))
        else:
            gx = max(max(dxm, -dxp), 0.0)
            gy = max(max(dym, -dyp), 0.0)
        exchange = gamma * (alpha - np.sqrt(gx * gx + gy * gy))
        dx = _signed_maxabs(dxp, dxm)
        dy = _signed_maxabs(dyp, dym)
        # Du at the neighbour the formula reads (0 beyond a wall).
        if dx > 0:
            other = 0.0
            if open_e:
                pe = (u[j, i + 2] - u[j, i + 1]) * inv_hx if i < nx - 2 and mask[j, i + 2] else 0.0
                other = v[j, i + 1] * _signed_maxabs(pe, dxp)
            gxt = other - vc * dx
        else:
            other = 0.0
            if open_w:
                mw = (u[j, i - 1] - u[j, i - 2]) * inv_hx if i > 1 and mask[j, i - 2] else 0.0
                other = v[j, i - 1] * _signed_maxabs(dxm, mw)
            gxt = vc * dx - other
        if dy > 0:
            other = 0.0
            if open_n:
                pn = (u[j + 2, i] - u[j + 1, i]) * inv_hy if j < ny - 2 and mask[j + 2, i] else 0.0
                other = v[j + 1, i] * _signed_maxabs(pn, dyp)
            gyt = other - vc * dy
        else:
            other = 0.0
            if open_s:
                ms = (u[j - 1, i] - u[j - 2, i]) * inv_hy if j > 1 and mask[j - 2, i] else 0.0
                other = v[j - 1, i] * _signed_maxabs(dym, ms)
            gyt = vc * dy - other
        transport = beta * (gxt * iex + gyt * iey)
        v_new, du = _semi_implicit(vc, transport + f[j, i], dt, dt * exchange)
        u_new = uc + du
        u_out[j, i] = u_new
        v_out[j, i] = v_new
        rate_max = max(rate_max, beta * (abs(dx) * iex + abs(dy) * iey) + max(-exchange, 0.0))
        du_min = min(du_min, du)
        du_max = max(du_max, du)
        du_sum += du
        du_vol += du / iex
        v_min = min(v_min, v_new)
        v_max = max(v_max, v_new)
        if not (np.isfinite(v_new) and np.isfinite(u_new)):
            bad = 1.0
    stats[j, OUTFLOW_MAX] = rate_max
    stats[j, DU_MIN] = du_min
    stats[j, DU_MAX] = du_max
    stats[j, DU_SUM] = du_sum
    stats[j, V_MIN] = v_min
    stats[j, NOT_FINITE] = bad
    stats[j, DU_VOLUME] = du_vol / iey
    stats[j, V_MAX] = v_max


@numba.njit(inline="always", error_model="numpy")
def _rows(start, stop, u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats, spans):
    nx = u.shape[1]
    p = _Scalars(params[INV_HX], params[INV_HY], params[ALPHA], params[BETA], params[GAMMA], params[DT])
    maxabs = params[SLOPE] == 1
    if params[TRANSPORT] == 0:
        # Per column, once per call: the x-extents (for Σ|cell|δu) and β/(h_x|cell_x|).
        # (A grid's interior extents are all h only up to round-off, so one constant
        # for the open span would not be the numpy twin's numbers.)
        ext_x = 1.0 / inv_ext_x
        cx = p.beta * p.inv_hx * inv_ext_x
        s_rate, s_du = np.empty(nx), np.empty(nx)
        for j in range(start, stop):
            start_j, stop_j = spans[j, 0], spans[j, 1]
            if maxabs:
                _row_maxabs(
                    j, start_j, stop_j, u, v, f, mask, cx, ext_x, inv_ext_y, p, u_out, v_out, stats, s_rate, s_du
                )
            else:
                _row_godunov(
                    j, start_j, stop_j, u, v, f, mask, cx, ext_x, inv_ext_y, p, u_out, v_out, stats, s_rate, s_du
                )
    else:
        for j in range(start, stop):
            _row_node(j, u, v, f, mask, inv_ext_x, inv_ext_y, p, maxabs, u_out, v_out, stats)


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _step_parallel(u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats, spans=None):
    ny = u.shape[0]
    chunks = min(ny, CHUNKS)
    given = _spans_of(mask, spans)
    for c in numba.prange(chunks):
        start, stop = c * ny // chunks, (c + 1) * ny // chunks
        _rows(start, stop, u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats, given)
    _reduce_rows(stats)


@numba.njit(cache=True, error_model="numpy")
def _step_serial(u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats, spans=None):
    _rows(0, u.shape[0], u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats, _spans_of(mask, spans))
    _reduce_rows(stats)


#: The compiled step (:func:`numba_step`'s arguments, with the open spans of
#: :func:`open_spans`): ``step(threads, *args)``, serial on one thread, parallel over
#: row chunks on more (the same numbers bit for bit; :class:`~siloheap.threads.Threaded`).
step = Threaded(_step_serial, _step_parallel)
