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

A step is four passes over the nodes — ∇v and H(u), stage 1, ∇v¹ and H(u¹), stage 2 with
Heun's average and the statistics — each node computed alone from the previous pass's
arrays, in the mesh's own node order. The fitted Hessian is computed once per node and each
slot takes tᵀHt at its two ends from it (the numpy step applies the slots' combined
operators: the same numbers to round-off, at a third of the products). The parallel build
shares every pass out in the first-order step's :data:`~siloheap.evolution.mesh.kernels.CHUNKS`
chunks and sums the statistics chunk by chunk, in order, as the serial build does: the two
give the same numbers bit for bit on any thread count (:class:`~siloheap.threads.Threaded`).
No floating-point freedoms (IEEE arithmetic, the sparse products summed in their stored
order as scipy does): the compiled step equals the numpy step to round-off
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
from ..reductions import larger, smaller
from ..stats import DU_MAX, DU_MIN, DU_SUM, DU_VOLUME, NOT_FINITE, OUTFLOW_MAX, V_MAX, V_MIN
from .kernels import CHUNKS, _reduce, _sector
from .layout import COSINE, INV_SINE2

__all__ = ["SecondArrays", "second_step"]

#: The fits, in the rows of :attr:`SecondArrays.fit_val`.
FITS = ("d/dx", "d/dy", "d2/dx2", "d2/dxdy", "d2/dy2")
#: The rows of :attr:`SecondArrays.scratch`: the first stage's u¹, v¹, ∇v and the fitted Hessian
#: (H_xx, H_xy, H_yy) of u of the stage's input.
U1, V1, GRAD_X, GRAD_Y, H_XX, H_XY, H_YY = range(7)

#: The time update of one node, inlined (:func:`siloheap.evolution.update.semi_implicit`).
_semi_implicit = numba.njit(inline="always", error_model="numpy")(update.semi_implicit)


class SecondArrays(NamedTuple):
    """The fits of a mesh as raw arrays, for the compiled second-order step.

    The five fits of :class:`~siloheap.evolution.mesh.second.Fits` (∇ and the Hessian) as one
    CSR structure (row pointers, columns: each node's ring) with five rows of values, applied
    in one pass; slots are the DualMesh's (grouped by node, as in
    :class:`~siloheap.evolution.mesh.kernels.DualArrays`). Flat: numba's parallel loops take
    no nested tuples. ``scratch`` and ``down`` are written by every step: one set of arrays
    serves one step at a time.
    """

    fit_ptr: np.ndarray  #: (n + 1,) the fits' rows: one ring (or ring of rings) per node, shared by all five
    fit_col: np.ndarray  #: (nnz,)
    fit_val: np.ndarray  #: (5, nnz) ∂/∂x, ∂/∂y, ∂²/∂x², ∂²/∂x∂y, ∂²/∂y² (rows in :data:`FITS` order)
    along: np.ndarray  #: (S, 3) (t_x², 2 t_x t_y, t_y²) of the slot: tᵀHt from a node's Hessian
    length: np.ndarray  #: (S,) |x_j − x_i|
    half: np.ndarray  #: (S, 2) (x_j − x_i)/2
    sector: np.ndarray  #: (S, 4) the ring step's sector coefficients: c and 1/(1 − c²) where a sector starts, else 0
    scratch: np.ndarray  #: (7, n) u¹, v¹, ∂v/∂x, ∂v/∂y, H_xx, H_xy, H_yy (rows :data:`U1` … :data:`H_YY`)
    down: np.ndarray  #: (S,) the corrected downhill slopes of the stage under way

    @classmethod
    def from_fits(cls, fit, dual):
        """The arrays of the fits ``fit`` (:func:`~siloheap.evolution.mesh.second.fits`) of ``dual``."""
        fields = {}
        ops = (fit.gx, fit.gy, *fit.hessian)
        first = ops[0]
        for op in ops[1:]:  # the five fits of a node are rows of one pseudo-inverse: one ring, one order
            if not (np.array_equal(op.indptr, first.indptr) and np.array_equal(op.indices, first.indices)):
                raise ValueError("the fits' operators do not share their sparsity")
        fields.update(fit_ptr=first.indptr, fit_col=first.indices, fit_val=np.stack([op.data for op in ops]))
        partner, cosine = dual.slot_partner, dual.slot_cosine
        sector = np.zeros((len(partner), 4))
        starts = partner >= 0
        sector[starts, COSINE] = cosine[starts]
        sector[starts, INV_SINE2] = 1.0 / (1.0 - cosine[starts] ** 2)
        n = dual.n_nodes
        return cls(
            **fields, along=np.ascontiguousarray(fit.along), length=np.ascontiguousarray(fit.length),
            half=np.ascontiguousarray(fit.half), sector=sector, scratch=np.empty((7, n)), down=np.empty(len(partner)),
        )  # fmt: skip


@numba.njit(inline="always", error_model="numpy")
def _minmod(a, b):
    """The one of a, b of smaller modulus where they agree in sign, else 0."""
    if a * b > 0:
        return a if abs(a) < abs(b) else b
    return 0.0


@numba.njit(inline="always", error_model="numpy")
def _stage_node(i, u, v, f, arrays, second, alpha, beta, gamma, dt):
    """The semi-implicit stage S at node i: u⁺, v⁺ and the outflow-and-erosion rate.

    Reads u and v at i and its neighbours, and ∇v and the Hessian of u (the scratch rows,
    of this u and v) at both; writes the corrected downhill slopes of i's slots into
    ``second.down``.
    """
    ptr, node, trans = arrays.slot_ptr, arrays.slot_node, arrays.slot_trans
    inv_length, partner = arrays.slot_inv_length, arrays.slot_partner
    length, half, down = second.length, second.half, second.down
    gvx, gvy = second.scratch[GRAD_X], second.scratch[GRAD_Y]
    hxx, hxy, hyy, along = second.scratch[H_XX], second.scratch[H_XY], second.scratch[H_YY], second.along
    ui = u[i]
    vi = v[i]
    gxi = gvx[i]
    gyi = gvy[i]
    transport = 0.0
    outflow = 0.0
    for s in range(ptr[i], ptr[i + 1]):
        j = node[s]
        rise = u[j] - ui
        k_tail = along[s, 0] * hxx[i] + along[s, 1] * hxy[i] + along[s, 2] * hyy[i]
        k_head = along[s, 0] * hxx[j] + along[s, 1] * hxy[j] + along[s, 2] * hyy[j]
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
def _fitted(start, stop, u, v, second):
    """∇v and the Hessian of u at nodes start..stop − 1 from the fits, into the scratch rows.

    Once per node: each slot then takes tᵀHt at its two ends from them (three products
    where the fitted κ of each slot's ends would be two rows of the fits per slot).
    """
    scratch, ptr, col, val = second.scratch, second.fit_ptr, second.fit_col, second.fit_val
    for i in range(start, stop):
        gx = gy = hxx = hxy = hyy = 0.0
        for k in range(ptr[i], ptr[i + 1]):  # each sum in the stored order, as scipy's products
            uj, vj = u[col[k]], v[col[k]]
            gx += val[0, k] * vj
            gy += val[1, k] * vj
            hxx += val[2, k] * uj
            hxy += val[3, k] * uj
            hyy += val[4, k] * uj
        scratch[GRAD_X, i] = gx
        scratch[GRAD_Y, i] = gy
        scratch[H_XX, i] = hxx
        scratch[H_XY, i] = hxy
        scratch[H_YY, i] = hyy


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
def _step_serial(u, v, f, arrays, second, alpha, beta, gamma, dt, u_out, v_out, stats):
    # The parallel step's chunks, one after the other: the same numbers, bit for bit.
    n = u.size
    chunks = min(n, CHUNKS)
    partial = np.empty((chunks, stats.size))
    rate0 = np.empty(chunks)
    _fitted(0, n, u, v, second)
    for c in range(chunks):
        rate0[c] = _first_stage(c * n // chunks, (c + 1) * n // chunks, u, v, f, arrays, second, alpha, beta, gamma, dt)
    _fitted(0, n, second.scratch[U1], second.scratch[V1], second)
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
        _fitted(c * n // chunks, (c + 1) * n // chunks, u, v, second)
    for c in numba.prange(chunks):
        rate0[c] = _first_stage(c * n // chunks, (c + 1) * n // chunks, u, v, f, arrays, second, alpha, beta, gamma, dt)
    u1, v1 = second.scratch[U1], second.scratch[V1]
    for c in numba.prange(chunks):
        _fitted(c * n // chunks, (c + 1) * n // chunks, u1, v1, second)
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
