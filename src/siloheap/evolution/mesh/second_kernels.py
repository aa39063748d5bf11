r"""The second-order step on the median-dual cells of a triangulation, compiled.

The numba twin of :func:`siloheap.evolution.mesh.second.second_step` (docs/method.md §5.7,
"On the triangulation"): the same arithmetic, node by node,

* **slope**: the sector formula on the corrected downhill slopes

  .. math::

      \tilde d_j = \frac{u_i - u_j}{\ell} + \tfrac12\,\ell\,\mathrm{minmod}(\kappa_i, \kappa_j),

  κ_i, κ_j the second derivative along the slot from the quadratic least-squares fits
  (:func:`siloheap.evolution.mesh.second.fits`), each sector's g² the first-order ring
  step's own inlined function (:mod:`.kernels`), here read in the DualMesh's slot order;
* **transport**: β T_ij v_face (u_j − u_i), v_face = v_up + ∇v_up·(x_mid − x_up) clipped to
  [0, 2 v_up]; the outflow-and-erosion rate β Σ_out T |u_j − u_i| (v_face/v_i)/|C_i| + max(−e, 0);
* **time**: Heun's SSP Runge–Kutta 2 on the semi-implicit stage
  (:func:`siloheap.evolution.update.semi_implicit`, inlined),
  x¹ = S(xⁿ), x² = S(x¹), xⁿ⁺¹ = ½(xⁿ + x²),

with the statistics of :class:`~siloheap.evolution.stats.StepStats` (the rate the larger
of the two stages'). The fits' sparse operators enter as raw CSR arrays
(:class:`SecondArrays`, built once per mesh).

A step is four passes over the nodes — ∇v, stage 1, ∇v¹, stage 2 with Heun's average and
the statistics — each node computed alone from the previous pass's arrays, in the mesh's
own node order. The parallel build shares every pass out in the first-order step's
:data:`~siloheap.evolution.mesh.kernels.CHUNKS` chunks and sums the statistics chunk by
chunk, in order, as the serial build does: the two give the same numbers bit for bit on any
thread count (:class:`~siloheap.threads.Threaded`). No floating-point freedoms (IEEE
arithmetic in the numpy twin's order of operations, the sparse products summed in their
stored order as scipy does): the compiled step equals the numpy step to round-off
(``tests/test_mesh_second.py``).

References
----------
docs/method.md §5.7; docs/mesh-evolution.md; Gottlieb, Shu & Tadmor, SIAM Rev. 43 (2001).
"""

from typing import NamedTuple

import numba
import numpy as np

from ...threads import Threaded
from .. import update
from ..reductions import combine_stats, larger, smaller
from ..stats import DU_MAX, DU_MIN, DU_SUM, DU_VOLUME, NOT_FINITE, OUTFLOW_MAX, V_MAX, V_MIN
from .kernels import CHUNKS, _sector
from .layout import COSINE, INV_SINE2

__all__ = ["SecondArrays", "second_step"]

#: The rows of :attr:`SecondArrays.scratch`: the first stage's u¹, v¹, and ∇v of the stage's input.
U1, V1, GRAD_X, GRAD_Y = range(4)

#: The time update of one node, inlined (:func:`siloheap.evolution.update.semi_implicit`).
_semi_implicit = numba.njit(inline="always", error_model="numpy")(update.semi_implicit)


class SecondArrays(NamedTuple):
    """The fits of a mesh as raw arrays, for the compiled second-order step.

    Each operator of :class:`~siloheap.evolution.mesh.second.Fits` as its CSR triple (row
    pointers, columns, values); slots are the DualMesh's (grouped by node, as in
    :class:`~siloheap.evolution.mesh.kernels.DualArrays`). Flat: numba's parallel loops take
    no nested tuples. ``scratch`` and ``down`` are written by every step: one set of arrays
    serves one step at a time.
    """

    gx_ptr: np.ndarray  #: (n + 1,) ∂/∂x at the nodes
    gx_col: np.ndarray  #: (nnz,)
    gx_val: np.ndarray  #: (nnz,)
    gy_ptr: np.ndarray  #: (n + 1,) ∂/∂y
    gy_col: np.ndarray
    gy_val: np.ndarray
    kt_ptr: np.ndarray  #: (S + 1,) tᵀHt of the slot's own node along the slot
    kt_col: np.ndarray
    kt_val: np.ndarray
    kh_ptr: np.ndarray  #: (S + 1,) tᵀHt of its neighbour along the slot
    kh_col: np.ndarray
    kh_val: np.ndarray
    length: np.ndarray  #: (S,) |x_j − x_i|
    half: np.ndarray  #: (S, 2) (x_j − x_i)/2
    sector: np.ndarray  #: (S, 4) the ring step's sector coefficients: c and 1/(1 − c²) where a sector starts, else 0
    scratch: np.ndarray  #: (4, n) u¹, v¹, ∂v/∂x, ∂v/∂y (rows :data:`U1` … :data:`GRAD_Y`)
    down: np.ndarray  #: (S,) the corrected downhill slopes of the stage under way

    @classmethod
    def from_fits(cls, fit, dual):
        """The arrays of the fits ``fit`` (:func:`~siloheap.evolution.mesh.second.fits`) of ``dual``."""
        fields = {}
        for name, op in (("gx", fit.gx), ("gy", fit.gy), ("kt", fit.kappa_tail), ("kh", fit.kappa_head)):
            fields.update({name + "_ptr": op.indptr, name + "_col": op.indices, name + "_val": op.data})
        partner, cosine = dual.slot_partner, dual.slot_cosine
        sector = np.zeros((len(partner), 4))
        starts = partner >= 0
        sector[starts, COSINE] = cosine[starts]
        sector[starts, INV_SINE2] = 1.0 / (1.0 - cosine[starts] ** 2)
        n = dual.n_nodes
        return cls(
            **fields, length=np.ascontiguousarray(fit.length), half=np.ascontiguousarray(fit.half), sector=sector,
            scratch=np.empty((4, n)), down=np.empty(len(partner)),
        )  # fmt: skip


@numba.njit(inline="always", error_model="numpy")
def _row(ptr, col, val, r, x):
    """Row r of a CSR operator times x, summed in the stored order (scipy's)."""
    total = 0.0
    for k in range(ptr[r], ptr[r + 1]):
        total += val[k] * x[col[k]]
    return total


@numba.njit(inline="always", error_model="numpy")
def _minmod(a, b):
    """The one of a, b of smaller modulus where they agree in sign, else 0."""
    if a * b > 0:
        return a if abs(a) < abs(b) else b
    return 0.0


@numba.njit(inline="always", error_model="numpy")
def _stage_node(i, u, v, f, arrays, second, alpha, beta, gamma, dt):
    """The semi-implicit stage S at node i: u⁺, v⁺ and the outflow-and-erosion rate.

    Reads u and v at i and its neighbours and ∇v (the scratch rows, of this v) at both;
    writes the corrected downhill slopes of i's slots into ``second.down``.
    """
    ptr, node, trans = arrays.slot_ptr, arrays.slot_node, arrays.slot_trans
    inv_length, partner = arrays.slot_inv_length, arrays.slot_partner
    length, half, down = second.length, second.half, second.down
    gvx, gvy = second.scratch[GRAD_X], second.scratch[GRAD_Y]
    ui = u[i]
    vi = v[i]
    gxi = gvx[i]
    gyi = gvy[i]
    transport = 0.0
    outflow = 0.0
    for s in range(ptr[i], ptr[i + 1]):
        j = node[s]
        rise = u[j] - ui
        k_tail = _row(second.kt_ptr, second.kt_col, second.kt_val, s, u)
        k_head = _row(second.kh_ptr, second.kh_col, second.kh_val, s, u)
        d = (ui - u[j]) * inv_length[s]
        down[s] = d + 0.5 * length[s] * _minmod(k_tail, k_head)
        hx = half[s, 0]
        hy = half[s, 1]
        if rise > 0:
            v_up = v[j]
            face = v[j] - gvx[j] * hx - gvy[j] * hy
        else:
            v_up = vi
            face = vi + gxi * hx + gyi * hy
        face = smaller(larger(face, 0.0), larger(2.0 * v_up, 0.0))
        transport += trans[s] * face * rise
        if not rise > 0:
            if v_up > 0:
                ratio = face / v_up
            else:
                ratio = 2.0 if face > 0 else 0.0
            outflow += trans[s] * -rise * ratio
    slope2 = 0.0
    for s in range(ptr[i], ptr[i + 1]):
        p = partner[s]
        if p >= 0:
            slope2 = larger(slope2, _sector(down[s], down[p], s, second.sector))
    exchange = gamma * (alpha - np.sqrt(slope2))
    iv = arrays.inv_volume[i]
    v_new, du = _semi_implicit(vi, beta * transport * iv + f[i], dt, dt * exchange)
    return ui + du, v_new, beta * outflow * iv + larger(-exchange, 0.0)


@numba.njit(cache=True, error_model="numpy")
def _gradients(start, stop, v, second):
    """∇v at nodes start..stop − 1 from the fits, into the scratch rows."""
    gvx, gvy = second.scratch[GRAD_X], second.scratch[GRAD_Y]
    for i in range(start, stop):
        gvx[i] = _row(second.gx_ptr, second.gx_col, second.gx_val, i, v)
        gvy[i] = _row(second.gy_ptr, second.gy_col, second.gy_val, i, v)


@numba.njit(cache=True, error_model="numpy")
def _first_stage(start, stop, u, v, f, arrays, second, alpha, beta, gamma, dt):
    """x¹ = S(xⁿ) at nodes start..stop − 1 into the scratch rows; their largest rate."""
    u1, v1 = second.scratch[U1], second.scratch[V1]
    rate_max = 0.0
    for i in range(start, stop):
        u1[i], v1[i], rate = _stage_node(i, u, v, f, arrays, second, alpha, beta, gamma, dt)
        rate_max = larger(rate_max, rate)
    return rate_max


@numba.njit(cache=True, error_model="numpy")
def _second_stage(start, stop, u, v, f, arrays, second, alpha, beta, gamma, dt, rate0, u_out, v_out, out):
    """x² = S(x¹) and xⁿ⁺¹ = ½(xⁿ + x²) at nodes start..stop − 1; their statistics into out.

    ``rate0`` is the first stage's largest rate over the same nodes.
    """
    u1, v1, volume = second.scratch[U1], second.scratch[V1], arrays.volume
    rate_max = rate0
    du_min = np.inf
    du_max = -np.inf
    du_sum = 0.0
    du_vol = 0.0
    v_min = np.inf
    v_max = -np.inf
    check = 0.0
    for i in range(start, stop):
        u2, v2, rate = _stage_node(i, u1, v1, f, arrays, second, alpha, beta, gamma, dt)
        du = 0.5 * (u2 - u[i])
        v_new = 0.5 * (v[i] + v2)
        u_new = u[i] + du
        u_out[i] = u_new
        v_out[i] = v_new
        rate_max = larger(rate_max, rate)
        du_min = smaller(du_min, du)
        du_max = larger(du_max, du)
        du_sum += du
        du_vol += du * volume[i]
        v_min = smaller(v_min, v_new)
        v_max = larger(v_max, v_new)
        check += u_new + v_new
    out[OUTFLOW_MAX] = rate_max
    out[DU_MIN] = du_min
    out[DU_MAX] = du_max
    out[DU_SUM] = du_sum
    out[V_MIN] = v_min
    # A NaN or an infinity anywhere makes the sum non-finite.
    out[NOT_FINITE] = 0.0 if np.isfinite(check) else 1.0
    out[DU_VOLUME] = du_vol
    out[V_MAX] = v_max


@numba.njit(cache=True, error_model="numpy")
def _reduce(partial, stats):
    """Combine the statistics of the chunks (rows of partial) into stats, in order."""
    stats[:] = partial[0]
    for c in range(1, partial.shape[0]):
        combine_stats(stats, partial[c])


@numba.njit(cache=True, error_model="numpy")
def _step_serial(u, v, f, arrays, second, alpha, beta, gamma, dt, u_out, v_out, stats):
    # The parallel step's chunks, one after the other: the same numbers, bit for bit.
    n = u.size
    chunks = min(n, CHUNKS)
    partial = np.empty((chunks, stats.size))
    rate0 = np.empty(chunks)
    _gradients(0, n, v, second)
    for c in range(chunks):
        rate0[c] = _first_stage(c * n // chunks, (c + 1) * n // chunks, u, v, f, arrays, second, alpha, beta, gamma, dt)
    _gradients(0, n, second.scratch[V1], second)
    for c in range(chunks):
        _second_stage(
            c * n // chunks, (c + 1) * n // chunks, u, v, f, arrays, second, alpha, beta, gamma, dt, rate0[c],
            u_out, v_out, partial[c],
        )  # fmt: skip
    _reduce(partial, stats)


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _step_parallel(u, v, f, arrays, second, alpha, beta, gamma, dt, u_out, v_out, stats):
    n = u.size
    chunks = min(n, CHUNKS)
    partial = np.empty((chunks, stats.size))
    rate0 = np.empty(chunks)
    for c in numba.prange(chunks):
        _gradients(c * n // chunks, (c + 1) * n // chunks, v, second)
    for c in numba.prange(chunks):
        rate0[c] = _first_stage(c * n // chunks, (c + 1) * n // chunks, u, v, f, arrays, second, alpha, beta, gamma, dt)
    v1 = second.scratch[V1]
    for c in numba.prange(chunks):
        _gradients(c * n // chunks, (c + 1) * n // chunks, v1, second)
    for c in numba.prange(chunks):
        _second_stage(
            c * n // chunks, (c + 1) * n // chunks, u, v, f, arrays, second, alpha, beta, gamma, dt, rate0[c],
            u_out, v_out, partial[c],
        )  # fmt: skip
    _reduce(partial, stats)


def second_step(dual, fit=None):
    """The compiled second-order step of this mesh: a :class:`~siloheap.threads.Threaded` pair.

    ``step(threads, u, v, f, arrays, alpha, beta, gamma, dt, u_out, v_out, stats)``, and
    ``step.serial``, ``step.parallel`` with the first-order compiled step's signature
    (:func:`siloheap.evolution.mesh.kernels.numba_step`): serial on one thread, parallel
    over node chunks on more, the same numbers bit for bit.

    Parameters
    ----------
    dual : siloheap.discretisations.dual.DualMesh
    fit : siloheap.evolution.mesh.second.Fits, optional
        The mesh's fits (:func:`~siloheap.evolution.mesh.second.fits` by default).

    Returns
    -------
    siloheap.threads.Threaded
    """
    from .second import fits

    second = SecondArrays.from_fits(fits(dual) if fit is None else fit, dual)

    def serial(u, v, f, arrays, alpha, beta, gamma, dt, u_out, v_out, stats):
        _step_serial(u, v, f, arrays, second, alpha, beta, gamma, dt, u_out, v_out, stats)

    def parallel(u, v, f, arrays, alpha, beta, gamma, dt, u_out, v_out, stats):
        _step_parallel(u, v, f, arrays, second, alpha, beta, gamma, dt, u_out, v_out, stats)

    return Threaded(serial, parallel)
