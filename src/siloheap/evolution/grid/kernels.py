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

:func:`block_serial` and :func:`block_parallel` take several steps in one call, each
with the time loop's own rule for Δt (:func:`propose_step`, :func:`stability_rate`,
compiled here and called by the loop too): the loop's states bit for bit, without its
Python side at every step (docs/performance.md §5).

References
----------
Finzi Vita, MASCOT 2015, §4; docs/method.md §5.
"""

import math
from typing import NamedTuple

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic, overload

from ...problem.options import SLOPES, TRANSPORTS
from ...threads import on_threads

__all__ = [
    "TRANSPORTS",
    "SLOPES",
    "STATS",
    "N_STATS",
    "StepStats",
    "PARAMS",
    "step_parameters",
    "numba_step",
    "worth_threads",
    "open_spans",
    "step_serial",
    "step_parallel",
    "PARALLEL_MIN_NODES",
    "stability_rate",
    "propose_step",
    "combine_stats",
    "CONTROL",
    "RECORD",
    "BLOCK_ENDS",
    "block_serial",
    "block_parallel",
]


class StepStats(NamedTuple):
    """What one step reports about the grid (the last row of a kernel's ``stats``)."""

    outflow_max: float  #: largest outflow-and-erosion rate of the starting state
    du_min: float  #: smallest growth δu = u^{n+1} − u^n over the active nodes
    du_max: float  #: largest growth
    du_sum: float  #: Σ δu over the active nodes
    v_min: float  #: smallest new v over the active nodes
    not_finite: float  #: 1 when a new value is not finite, else 0
    du_volume: float  #: Σ |cell| δu
    v_max: float  #: largest new v over the active nodes


#: The statistics a step writes for each row (and, in the last row, for the grid):
#: the column of each is its position here.
STATS = StepStats._fields
N_STATS = len(STATS)
OUTFLOW_MAX, DU_MIN, DU_MAX, DU_SUM, V_MIN, NOT_FINITE, DU_VOLUME, V_MAX = range(N_STATS)

#: The scalars of a step, packed into one float array (the kernels read them by
#: these positions); the flags are positions in TRANSPORTS and SLOPES.
PARAMS = ("inv_hx", "inv_hy", "alpha", "beta", "gamma", "dt", "transport", "slope")
INV_HX, INV_HY, ALPHA, BETA, GAMMA, DT, TRANSPORT, SLOPE = range(len(PARAMS))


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

    Compiled, so that the loop and a block of steps (:func:`block_serial`) take the
    same Δt bit for bit.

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
def propose_step(t, rate, target, safety, time_tol, dt_min):
    """The loop's Δt from t at a stability rate, and whether the step lands on ``target``.

    Δt = safety / rate, shortened to land on the target when it would reach it within
    ``time_tol``; NaN when it is not above ``dt_min`` (the layers are blowing up). The
    rule of :class:`siloheap.evolution.control.TimeStepController`, compiled here so that
    the loop and a block of steps (:func:`block_serial`) take the same Δt bit for bit.

    Returns
    -------
    dt : float
    landing : bool
    """
    dt = safety / rate
    if not dt > dt_min:
        return math.nan, False
    if t + dt >= target - time_tol:
        return target - t, True
    return dt, False


@numba.njit(inline="always", error_model="numpy")
def _max(a, b):
    """The larger of a and b, a bare select (floats or integers).

    numba's max() handles NaN with branches that stop the SIMD loop; the compiler
    vectorises a select.
    """
    return a if a > b else b


@numba.njit(inline="always", error_model="numpy")
def _min(a, b):
    """The smaller of a and b, a bare select (see :func:`_max`)."""
    return a if a < b else b


@numba.njit(inline="always", error_model="numpy")
def combine_stats(total, part):
    """Take the statistics ``part`` (of some rows or nodes) into ``total``, in place.

    Shared by the grid's rows and the mesh's chunks: maxima, minima and sums by the
    columns of :data:`STATS`.
    """
    total[OUTFLOW_MAX] = _max(total[OUTFLOW_MAX], part[OUTFLOW_MAX])
    total[DU_MIN] = _min(total[DU_MIN], part[DU_MIN])
    total[DU_MAX] = _max(total[DU_MAX], part[DU_MAX])
    total[DU_SUM] += part[DU_SUM]
    total[V_MIN] = _min(total[V_MIN], part[V_MIN])
    total[NOT_FINITE] = _max(total[NOT_FINITE], part[NOT_FINITE])
    total[DU_VOLUME] += part[DU_VOLUME]
    total[V_MAX] = _max(total[V_MAX], part[V_MAX])


@numba.njit(cache=True, error_model="numpy")
def _reduce_rows(stats):
    """Combine the per-row statistics stats[:-1] into the last row, stats[-1] (compiled twin of
    :func:`siloheap.evolution.grid.scheme._reduce_rows_numpy`)."""
    ny = stats.shape[0] - 1
    total = stats[ny]
    total[:] = stats[0]
    for j in range(1, ny):
        combine_stats(total, stats[j])


#: Grids with fewer nodes than this run the serial kernel: starting threads would
#: cost more than the step.
PARALLEL_MIN_NODES = 16384
#: Row chunks of the parallel kernel, shared out among the threads; each chunk
#: allocates its own scratch rows once.
CHUNKS = 16
#: Floating-point freedoms of the compiled step: reassociation and contraction let
#: the interior loop run in SIMD lanes (results differ from the numpy twin by
#: round-off). No "no-NaN/no-inf" assumption: the step must still see them. The
#: kernels also use numpy's error model (IEEE division without a ZeroDivisionError
#: branch), without which no loop that divides is vectorised.
FASTMATH = {"nsz", "arcp", "contract", "reassoc"}


def worth_threads(shape):
    """Whether a grid of this shape is worth a parallel step (2D, ≥ PARALLEL_MIN_NODES nodes)."""
    return shape[0] * shape[1] >= PARALLEL_MIN_NODES and shape[0] > 1


def numba_step(shape):
    """The compiled twin of :func:`siloheap.evolution.grid.scheme.step_numpy` for a grid of this shape (same signature).

    Parallel over rows for large grids, serial for small ones (1D grids included). The
    grid stepper chooses between the two at every step instead
    (:mod:`siloheap.threads`); both compute the same numbers bit for bit.
    """
    return _step_parallel if worth_threads(shape) else _step_serial


def step_serial(u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats, spans):
    """The compiled step on the calling thread (``spans`` from :func:`open_spans`)."""
    _step_serial(u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats, spans)


def step_parallel(threads, u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats, spans):
    """The compiled step on ``threads`` threads of numba's pool (:func:`~siloheap.threads.on_threads`)."""
    on_threads(threads, _step_parallel, u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats, spans)


@numba.njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _node(uc, vc, e, w, n, s, ve, vw, vn, vs, fc, cx, cy, inv_hx, inv_hy, alpha, gamma, dt, maxabs):
    """Conservative upwind update of one node, branch-free.

    e, w, n, s are the drops u_c − u_nb towards the four neighbours (h times the slopes
    −D⁺ₓu, D⁻ₓu, −D⁺ᵧu, D⁻ᵧu), 0 across a wall; cx, cy are β / (h |cell|) along x and y.
    Returns the new u and v, the outflow-and-erosion rate and δu.

    Written in drops, one formula serves what the slopes feed: a face carries mass out
    where its drop is positive, with the node's own v (the upwind value), in with the
    neighbour's v otherwise; the outflow sums the positive drops, and the Godunov slope
    is the largest of them. The spacings enter once, in g and in cx, cy.
    """
    out_e = _max(e, 0.0)
    out_w = _max(w, 0.0)
    out_n = _max(n, 0.0)
    out_s = _max(s, 0.0)
    gx = _max(abs(e), abs(w)) if maxabs else _max(out_e, out_w)
    gy = _max(abs(n), abs(s)) if maxabs else _max(out_n, out_s)
    gx *= inv_hx
    gy *= inv_hy
    excess = np.sqrt(gx * gx + gy * gy) - alpha  # |Du| − α: the exchange e is −γ times it
    dt_exchange = -(dt * gamma) * excess
    v_e = vc if e > 0 else ve
    v_w = vc if w > 0 else vw
    v_n = vc if n > 0 else vn
    v_s = vc if s > 0 else vs
    transport = -((v_e * e + v_w * w) * cx + (v_n * n + v_s * s) * cy)
    outflow = (out_e + out_w) * cx + (out_n + out_s) * cy
    v_new = (vc + dt * (transport + fc)) / (1.0 + dt_exchange)
    du = dt_exchange * v_new
    return uc + du, v_new, outflow + gamma * _max(excess, 0.0), du


@numba.njit(inline="always", error_model="numpy")
def _edge(j, i, u, v, f, mask, cx, cy, inv_hx, inv_hy, alpha, gamma, dt, maxabs, jn, js, hn, hs):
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
    return _node(
        uc, v[j, i], e, w, n, s, v[j, ie], v[j, iw], v[jn, i], v[js, i], f[j, i], cx[i], cy,
        inv_hx, inv_hy, alpha, gamma, dt, maxabs,
    )  # fmt: skip


_LOW_BITS = np.int64(0x7FFFFFFFFFFFFFFF)
_NEG_INF_BITS = np.array(-np.inf).view(np.int64)[()]
_POS_INF_BITS = np.array(np.inf).view(np.int64)[()]


@intrinsic
def _bits(typingctx, x):
    """The bits of a double as an int64 (a plain bit cast, free in SIMD code)."""
    if not (isinstance(x, types.Float) and x.bitwidth == 64):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(x), codegen


@intrinsic
def _double(typingctx, x):
    """The double whose bits an int64 holds (the inverse of :func:`_bits`)."""
    if not (isinstance(x, types.Integer) and x.bitwidth == 64):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(x), codegen


@numba.njit(inline="always", error_model="numpy")
def _order_key(bits):
    """An int64 that orders like the double whose bits it is (an involution).

    Positive doubles already order like their bits; flipping the 63 low bits of the
    negative ones reverses theirs. The compiler vectorises integer minima and maxima,
    not floating-point ones that must keep NaN.
    """
    return bits ^ ((bits >> 63) & _LOW_BITS)


#: The order keys of −∞ and +∞: the start of every maximum and minimum (an empty
#: row's maximum is −∞, its minimum +∞).
_KEY_NEG_INF = np.int64(_NEG_INF_BITS ^ ((_NEG_INF_BITS >> 63) & _LOW_BITS))
_KEY_POS_INF = np.int64(_POS_INF_BITS)


@numba.njit(inline="always", error_model="numpy")
def _no_keys():
    """The extremes of no node, as (rate bits, δu low, δu high, v low, v high) order keys.

    Rates are ≥ 0 (0 at inactive nodes): their bits order like them and start at 0. An
    empty row's maxima are −∞, its minima +∞, as numpy's.
    """
    return np.int64(0), _KEY_POS_INF, _KEY_NEG_INF, _KEY_POS_INF, _KEY_NEG_INF


@numba.njit(inline="always", error_model="numpy")
def _take(keys, rate, du, v, active):
    """The extremes ``keys`` with one node's rate, δu and new v taken in (δu and v if active).

    Integer order keys (:func:`_order_key`): the compiler vectorises integer minima and
    maxima beside the node update, not floating-point ones that must keep NaN.
    """
    rate_bits, du_low, du_high, v_low, v_high = keys
    key = _order_key(_bits(du))
    du_low = _min(du_low, key if active else _KEY_POS_INF)
    du_high = _max(du_high, key if active else _KEY_NEG_INF)
    key = _order_key(_bits(v))
    v_low = _min(v_low, key if active else _KEY_POS_INF)
    v_high = _max(v_high, key if active else _KEY_NEG_INF)
    return _max(rate_bits, _bits(rate)), du_low, du_high, v_low, v_high


@numba.njit(inline="always", error_model="numpy")
def _take_columns(lo, hi, rate, du, v, mask, keys):
    """The extremes ``keys`` with columns [lo, hi) of a row's scratch values taken in."""
    first = max(lo, 0)  # i ≥ 0 known to the compiler: no negative-index wraparound, SIMD
    for k in range(max(hi - first, 0)):
        i = first + k
        keys = _take(keys, rate[i], du[i], v[i], mask[i] != 0)
    return keys


@numba.njit(inline="always", error_model="numpy")
def _write_extremes(keys, stats):
    """The extremes of a row into its stats: max rate, min/max δu and v, and NOT_FINITE.

    Not finite: a NaN's key lies above +∞'s or below −∞'s, so the extremes of δu and v
    show any NaN or infinity among them. That covers the new u = u + δu too: a
    non-finite u makes the node's own drops, hence its transport and new v, NaN or
    infinite (0·∞ is NaN: no wall factor or zero Δt hides it). Not covered: a new u
    that overflows from finite u and δu (|u| near 1.8e308).
    """
    rate_bits, du_low, du_high, v_low, v_high = keys
    stats[OUTFLOW_MAX] = _double(rate_bits)
    stats[DU_MIN] = _double(_order_key(du_low))
    stats[DU_MAX] = _double(_order_key(du_high))
    stats[V_MIN] = _double(_order_key(v_low))
    stats[V_MAX] = _double(_order_key(v_high))
    # A row without active nodes keeps the start keys, +∞ low and −∞ high: finite.
    finite = du_low > _KEY_NEG_INF and du_high < _KEY_POS_INF and v_low > _KEY_NEG_INF and v_high < _KEY_POS_INF
    stats[NOT_FINITE] = 0.0 if finite else 1.0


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
def _masked_columns(
    i0, i1, j, jn, js, hn, hs, cy, u, v, f, mask, cx, ext_x, inv_hx, inv_hy, alpha, gamma, dt, maxabs,
    u_out, v_out, s_rate, s_du,
):  # fmt: skip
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
            uc, vc, e, w, n, s, v[j, i + 1], v[j, i - 1], v[jn, i], v[js, i], f[j, i], cx[i], cy,
            inv_hx, inv_hy, alpha, gamma, dt, maxabs,
        )  # fmt: skip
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
def _open_columns(i0, i1, j, jn, js, cy, u, v, f, cx, ext_x, inv_hx, inv_hy, alpha, gamma, dt, maxabs, u_out, v_out):
    """Columns [i0, i1) of row j where the node and its four neighbours are active (no mask).

    Returns Σ δu, Σ δu·ext_x and the extremes keys of the columns (:func:`_take`, in
    the loop: no scratch rows, no second pass).
    """
    du_sum = 0.0
    du_vol = 0.0
    keys = _no_keys()
    first = max(i0, 1)  # i ≥ 1 known to the compiler: no negative-index wraparound, SIMD
    for k in range(max(i1 - first, 0)):
        i = first + k
        uc = u[j, i]
        u_new, v_new, rate, du = _node(
            uc, v[j, i], uc - u[j, i + 1], uc - u[j, i - 1], uc - u[jn, i], uc - u[js, i],
            v[j, i + 1], v[j, i - 1], v[jn, i], v[js, i], f[j, i], cx[i], cy, inv_hx, inv_hy, alpha, gamma, dt, maxabs,
        )  # fmt: skip
        u_out[j, i] = u_new
        v_out[j, i] = v_new
        du_sum += du
        du_vol += du * ext_x[i]
        keys = _take(keys, rate, du, v_new, True)
    return du_sum, du_vol, keys


@numba.njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _row(
    j, start, stop, u, v, f, mask, cx, ext_x, inv_ext_y, inv_hx, inv_hy, alpha, beta, gamma, dt, maxabs,
    u_out, v_out, stats, s_rate, s_du,
):  # fmt: skip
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
    cy = beta * inv_hy * iey
    du_sum, du_vol, keys = _open_columns(
        start, stop, j, jn, js, cy, u, v, f, cx, ext_x, inv_hx, inv_hy, alpha, gamma, dt, maxabs, u_out, v_out
    )
    for i in range(0, nx, max(nx - 1, 1)):  # the two end columns (one if Nx = 1)
        m = float(mask[j, i])
        _, v_new, rate, du = _edge(
            j, i, u, v, f, mask, cx, cy, inv_hx, inv_hy, alpha, gamma, dt, maxabs, jn, js, hn, hs
        )
        du *= m
        v_new = v[j, i] + m * (v_new - v[j, i])
        u_out[j, i] = u[j, i] + du
        v_out[j, i] = v_new
        du_sum += du
        du_vol += du * ext_x[i]
        keys = _take(keys, rate * m, du, v_new, m != 0)
    for lo, hi in ((1, start), (stop, nx - 1)):
        sums = _masked_columns(
            lo, hi, j, jn, js, hn, hs, cy, u, v, f, mask, cx, ext_x, inv_hx, inv_hy, alpha, gamma, dt, maxabs,
            u_out, v_out, s_rate, s_du,
        )  # fmt: skip
        du_sum += sums[0]
        du_vol += sums[1]
        keys = _take_columns(lo, hi, s_rate, s_du, v_out[j], mask[j], keys)
    _write_extremes(keys, stats[j])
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
    def row(
        j, start, stop, u, v, f, mask, cx, ext_x, inv_ext_y, inv_hx, inv_hy, alpha, beta, gamma, dt,
        u_out, v_out, stats, s_rate, s_du,
    ):  # fmt: skip
        _row(
            j, start, stop, u, v, f, mask, cx, ext_x, inv_ext_y, inv_hx, inv_hy, alpha, beta, gamma, dt, maxabs,
            u_out, v_out, stats, s_rate, s_du,
        )  # fmt: skip

    return row


_row_godunov = _row_function(False)
_row_maxabs = _row_function(True)


@numba.njit(inline="always", error_model="numpy")
def _signed_maxabs(plus, minus):
    return plus if abs(plus) >= abs(minus) else minus


@numba.njit(cache=True, error_model="numpy")
def _row_node(
    j, u, v, f, mask, inv_ext_x, inv_ext_y, inv_hx, inv_hy, alpha, beta, gamma, dt, maxabs, u_out, v_out, stats
):
    """Update row j with the paper's node-based transport (scalar; for comparison only)."""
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
        v_new = (vc + dt * (transport + f[j, i])) / (1.0 + dt * exchange)
        du = dt * exchange * v_new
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
    inv_hx, inv_hy = params[INV_HX], params[INV_HY]
    alpha, beta, gamma, dt = params[ALPHA], params[BETA], params[GAMMA], params[DT]
    maxabs = params[SLOPE] == 1
    if params[TRANSPORT] == 0:
        # Per column, once per call: the x-extents (for Σ|cell|δu) and β/(h_x|cell_x|).
        # (A grid's interior extents are all h only up to round-off, so one constant
        # for the open span would not be the numpy twin's numbers.)
        ext_x = 1.0 / inv_ext_x
        cx = beta * inv_hx * inv_ext_x
        s_rate, s_du = np.empty(nx), np.empty(nx)
        for j in range(start, stop):
            if maxabs:
                _row_maxabs(
                    j, spans[j, 0], spans[j, 1], u, v, f, mask, cx, ext_x, inv_ext_y, inv_hx, inv_hy, alpha, beta,
                    gamma, dt, u_out, v_out, stats, s_rate, s_du,
                )  # fmt: skip
            else:
                _row_godunov(
                    j, spans[j, 0], spans[j, 1], u, v, f, mask, cx, ext_x, inv_ext_y, inv_hx, inv_hy, alpha, beta,
                    gamma, dt, u_out, v_out, stats, s_rate, s_du,
                )  # fmt: skip
    else:
        for j in range(start, stop):
            _row_node(
                j, u, v, f, mask, inv_ext_x, inv_ext_y, inv_hx, inv_hy, alpha, beta, gamma, dt, maxabs,
                u_out, v_out, stats,
            )  # fmt: skip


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


# A block of steps: the time loop's rule, inside the compiled code.
#
# The loop's Δt is safety / rate of the previous step, a step whose own rate shows
# Δt · rate > 1 is repeated with the smaller Δt, and a step that would pass a target
# lands on it. A block takes up to ``max_steps`` such steps in one call, with the same
# compiled rules (:func:`propose_step`, :func:`stability_rate`), the same kernel and
# the same arithmetic as the loop: its states are the loop's bit for bit. It stops
# after a landing, at the trackers' horizon (a time, or a spread below a threshold),
# and before any step the loop must take itself: a non-finite value, a negative v, a
# collapsing Δt — the loop then repeats that step and reports it with the last good
# state.

#: The scalars a block reads (and, for the first seven, updates) in its ``control`` array.
CONTROL = (
    "t", "rate", "state_rate", "poured", "target", "safety", "time_tol", "dt_min", "first_rate",
    "mass_rate", "area", "n_active", "dim", "t_until", "spread_below", "v_change_below", "max_steps",
)  # fmt: skip
(
    C_T, C_RATE, C_STATE_RATE, C_POURED, C_TARGET, C_SAFETY, C_TIME_TOL, C_DT_MIN, C_FIRST_RATE,
    C_MASS_RATE, C_AREA, C_N_ACTIVE, C_DIM, C_T_UNTIL, C_SPREAD_BELOW, C_V_CHANGE_BELOW, C_MAX_STEPS,
) = range(len(CONTROL))  # fmt: skip
#: What a block records of each accepted step, one row per step: ``v_change`` is
#: max |v^{n+1} − v^n| where the spread is below ``v_change_below``, NaN elsewhere.
RECORD = ("t", "dt", "state_rate", "poured", "growth", "spread", "v_change")
R_T, R_DT, R_STATE_RATE, R_POURED, R_GROWTH, R_SPREAD, R_V_CHANGE = range(len(RECORD))
#: Why a block ended (the code it returns is the position here).
BLOCK_ENDS = ("steps", "landed", "horizon", "redo")
END_STEPS, END_LANDED, END_HORIZON, END_REDO = range(len(BLOCK_ENDS))
#: The outcome of one try of a step inside a block.
_RETRY = -1
_ACCEPTED = -2


@numba.njit(inline="always", error_model="numpy")
def _block_propose(control):
    """Δt and landing for the next try (the loop's rule); Δt NaN ends the block."""
    return propose_step(
        control[C_T], control[C_RATE], control[C_TARGET], control[C_SAFETY], control[C_TIME_TOL], control[C_DT_MIN]
    )


@numba.njit(inline="always", error_model="numpy")
def _block_judge(control, params, stats, records, n, dt, landing):
    """Judge one try of a block's step n: _RETRY, _ACCEPTED, or the code that ends the block.

    The loop's order: a non-finite value or poured mass first, then the stability of
    the try (a rejected try is repeated at the rate it showed), then a negative v. An
    accepted step updates t, the rates and the mass poured in ``control``, and its record.
    """
    total = stats[stats.shape[0] - 1]
    rate_now = stability_rate(
        total[OUTFLOW_MAX], total[V_MAX], params[INV_HX], params[INV_HY], int(control[C_DIM]),
        params[ALPHA], params[BETA], params[GAMMA],
    )  # fmt: skip
    poured = control[C_POURED] + dt * control[C_MASS_RATE]
    if total[NOT_FINITE] > 0 or not math.isfinite(poured):
        return END_REDO
    if not dt * rate_now <= 1.0:
        control[C_RATE] = rate_now
        return _RETRY
    if total[V_MIN] < 0:
        return END_REDO
    rate = rate_now if rate_now > 0 else control[C_RATE]
    state_rate = rate if rate > 0 else control[C_STATE_RATE]
    t = control[C_TARGET] if landing else control[C_T] + dt
    mean = total[DU_SUM] / control[C_N_ACTIVE]
    row = records[n]
    row[R_T] = t
    row[R_DT] = dt
    row[R_STATE_RATE] = state_rate
    row[R_POURED] = poured
    row[R_GROWTH] = total[DU_VOLUME] / (dt * control[C_AREA])
    row[R_SPREAD] = (total[DU_MAX] - total[DU_MIN]) / mean if mean > 0 else math.inf
    control[C_T] = t
    control[C_POURED] = poured
    control[C_STATE_RATE] = state_rate
    control[C_RATE] = state_rate if math.isfinite(state_rate) else control[C_FIRST_RATE]
    return _ACCEPTED


@numba.njit(inline="always", error_model="numpy")
def _largest_change(a, b):
    """max |a − b| over two arrays of one shape (0 where both are the same: inactive nodes)."""
    a, b = a.ravel(), b.ravel()
    largest = 0.0
    for k in range(a.size):
        largest = _max(largest, abs(a[k] - b[k]))
    return largest


@numba.njit(inline="always", error_model="numpy")
def _block_record_change(control, records, n, v, v_before):
    """Record max |Δv| of the accepted step n − 1 where its spread asks for it."""
    row = records[n - 1]
    row[R_V_CHANGE] = _largest_change(v, v_before) if row[R_SPREAD] < control[C_V_CHANGE_BELOW] else math.nan


@numba.njit(inline="always", error_model="numpy")
def _block_end(control, records, n, landing):
    """The code that ends the block after its accepted step n − 1, or _RETRY to go on."""
    if landing:
        return END_LANDED
    row = records[n - 1]
    if row[R_T] >= control[C_T_UNTIL] or row[R_SPREAD] < control[C_SPREAD_BELOW]:
        return END_HORIZON
    if n >= control[C_MAX_STEPS]:
        return END_STEPS
    return _RETRY


@numba.njit(inline="always", error_model="numpy")
def _block_loop(u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records, chunks):
    """The block's steps, each over ``chunks`` row chunks (a parallel loop where the caller is parallel)."""
    ny = u.shape[0]
    n, code = 0, _RETRY
    while code == _RETRY:
        dt, landing = _block_propose(control)
        if math.isnan(dt):
            code = END_REDO
            break
        params[DT] = dt
        for c in numba.prange(chunks):
            start, stop = c * ny // chunks, (c + 1) * ny // chunks
            _rows(start, stop, u, v, f, mask, inv_ext_x, inv_ext_y, params, u_next, v_next, stats, spans)
        _reduce_rows(stats)
        verdict = _block_judge(control, params, stats, records, n, dt, landing)
        if verdict == _ACCEPTED:
            u, v, u_next, v_next = u_next, v_next, u, v
            n += 1
            _block_record_change(control, records, n, v, v_next)
            code = _block_end(control, records, n, landing)
        else:
            code = verdict
    return n, code


@numba.njit(cache=True, error_model="numpy")
def _block_serial(u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records):
    return _block_loop(u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records, 1)


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _block_parallel(u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records):
    chunks = min(u.shape[0], CHUNKS)
    return _block_loop(
        u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records, chunks
    )


def block_serial(u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records):
    """Up to ``control[C_MAX_STEPS]`` steps of the loop from (u, v), on the calling thread.

    The states alternate between (u, v) and (u_next, v_next): after n accepted steps
    the last is in (u_next, v_next) when n is odd, in (u, v) when it is even, and the
    one before it in the other pair. ``control`` (:data:`CONTROL`) carries the loop's
    scalars in and the first four out; ``records`` (rows of :data:`RECORD`, at least
    max_steps of them) receives each accepted step; ``params``, ``stats`` and ``spans``
    are those of a step.

    Returns
    -------
    n : int
        Accepted steps.
    end : int
        Why the block ended: a position in :data:`BLOCK_ENDS`.
    """
    args = (u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records)
    return _block_serial(*args)


def block_parallel(
    threads, u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records
):
    """:func:`block_serial` with each step on ``threads`` threads of numba's pool (the same numbers)."""
    args = (u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records)
    return on_threads(threads, _block_parallel, *args)
