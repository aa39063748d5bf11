r"""A second-order step on the median-dual cells of a triangulation (numpy reference).

The mesh's first-order step (:mod:`.kernels`) with the grid's second-order changes
(docs/method.md §5.7) carried to the triangulation:

* **slope**: the sector formula of :func:`.kernels.sector_slope` on corrected downhill
  slopes. Along a slot i → j of length ℓ and direction t, u_j − u_i = ℓ ∇u_i·t + ½ℓ²κ + O(ℓ³)
  with κ = tᵀH t, so d_j = (u_i − u_j)/ℓ = −∇u_i·t − ½ℓκ + O(ℓ²); the step takes

  .. math::

      \tilde d_j = d_j + \tfrac12\,\ell\, \mathrm{minmod}(\kappa_i, \kappa_j),

  κ_i, κ_j the second derivative along the slot from the quadratic least-squares fits at
  i and at j (:func:`fits`): exact for quadratics where the two agree in sign, the
  first-order d_j where they do not (an inflection of u along the slot);
* **transport**: the two-point flux β T_ij v_face (u_j − u_i) with v_face reconstructed
  from the upwind node, v_up + ∇v_up·(x_mid − x_up) (∇v from the same fits, x_mid the
  edge's midpoint), clipped to [0, 2 v_up]: the same value for the slots i → j and
  j → i, so the flux stays antisymmetric and Σ|C|(u + v) changes by Δt Σ|C| f exactly;
* **time**: Heun's SSP Runge–Kutta 2 on the semi-implicit stage (explicit transport,
  pointwise implicit exchange, :func:`siloheap.evolution.update.semi_implicit`),
  x¹ = S(xⁿ), x² = S(x¹), xⁿ⁺¹ = ½(xⁿ + x²).

**Positivity and mass.** Each stage keeps v ≥ 0 when Δt times its outflow-and-erosion
rate β Σ_out T |u_j − u_i| (v_face/v_i)/|C_i| + max(−e, 0) is ≤ 1 (v_face ≤ 2 v_i); the
step reports the larger of the two stages' rates, and the convex combination keeps both
properties.

The fits: at each node the weighted least-squares quadratic u_k − u_i ≈ g·δ_k + ½δ_kᵀHδ_k
(δ_k = x_k − x_i, weights 1/|δ_k|²) over its ring of neighbours, or over the ring of
rings where the ring has fewer than :data:`RING_MIN` nodes (wall nodes): g is second-order
accurate, H first-order, on every mesh; both are linear in u, stored as sparse operators.

:func:`second_step` builds the step for one :class:`~siloheap.discretisations.dual.DualMesh`,
with the first-order kernel's signature (the mesh stepper's ``kernel``).

References
----------
docs/method.md §5.7 (the grid's second-order scheme); Barth & Jespersen, AIAA 89-0366
(least-squares reconstruction on unstructured meshes); Gottlieb, Shu & Tadmor, SIAM Rev. 43
(2001) (SSP Runge–Kutta).
"""

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from .. import update
from ..stats import DU_MAX, DU_MIN, DU_SUM, DU_VOLUME, NOT_FINITE, OUTFLOW_MAX, V_MAX, V_MIN
from .kernels import sector_slope

__all__ = ["RING_MIN", "Fits", "fits", "minmod", "slope_second", "transport_second", "second_step"]

#: A node whose ring has fewer neighbours than this takes its fit over the ring of rings
#: (a quadratic has 5 coefficients beyond u_i; 6 keeps the fit overdetermined).
RING_MIN = 6


class Fits(NamedTuple):
    """The least-squares operators of a mesh and the slots' geometry."""

    gx: sp.csr_matrix  #: (n, n): ∂u/∂x at the nodes
    gy: sp.csr_matrix  #: (n, n): ∂u/∂y
    kappa_tail: sp.csr_matrix  #: (S, n): tᵀH t of the slot's own node i along the slot
    kappa_head: sp.csr_matrix  #: (S, n): tᵀH t of its neighbour j along the slot
    owner: np.ndarray  #: (S,) the slot's node i
    length: np.ndarray  #: (S,) |x_j − x_i|
    half: np.ndarray  #: (S, 2) (x_j − x_i)/2: from a node to its edge's midpoint
    hessian: tuple  #: (hxx, hxy, hyy), each (n, n): the fitted second derivatives at the nodes
    along: np.ndarray  #: (S, 3) (t_x², 2 t_x t_y, t_y²): tᵀHt = along · (hxx, hxy, hyy) at either end of the slot


def _rings(dual):
    """Each node's neighbours (from the slots) as a CSR adjacency (n × n, no diagonal)."""
    n = dual.n_nodes
    owner = np.repeat(np.arange(n), np.diff(dual.slot_ptr))
    adj = sp.csr_matrix((np.ones(len(owner)), (owner, dual.slot_node)), shape=(n, n))
    adj.data[:] = 1.0
    return adj


def fits(dual):
    """The :class:`Fits` of a :class:`~siloheap.discretisations.dual.DualMesh`."""
    n, p = dual.n_nodes, dual.points
    adj = _rings(dual)
    wide = ((adj @ adj + adj) > 0).tolil()
    wide.setdiag(0)
    wide = wide.tocsr()
    wide.eliminate_zeros()
    rows = {"gx": [], "gy": [], "hxx": [], "hxy": [], "hyy": []}
    cols = []
    owners = []
    for i in range(n):
        ring = adj.indices[adj.indptr[i]:adj.indptr[i + 1]]
        if len(ring) < RING_MIN:
            ring = wide.indices[wide.indptr[i]:wide.indptr[i + 1]]
        d = p[ring] - p[i]
        w = 1.0 / np.einsum("kd,kd->k", d, d)
        A = np.column_stack([d[:, 0], d[:, 1], 0.5 * d[:, 0] ** 2, d[:, 0] * d[:, 1], 0.5 * d[:, 1] ** 2])
        sw = np.sqrt(w)
        P = np.linalg.pinv(A * sw[:, None]) * sw[None, :]  # (5, k): coefficients = P (u_ring − u_i)
        for name, row in zip(rows, P):
            rows[name].append(np.concatenate([row, [-row.sum()]]))
        cols.append(np.concatenate([ring, [i]]))
        owners.append(np.full(len(ring) + 1, i))
    cols, owners = np.concatenate(cols), np.concatenate(owners)
    ops = {name: sp.csr_matrix((np.concatenate(r), (owners, cols)), shape=(n, n)) for name, r in rows.items()}
    owner = np.repeat(np.arange(n), np.diff(dual.slot_ptr))
    head = dual.slot_node.astype(np.int64)
    vec = p[head] - p[owner]
    length = np.linalg.norm(vec, axis=1)
    t = vec / length[:, None]

    def along(nodes):
        pick = sp.csr_matrix((np.ones(len(nodes)), (np.arange(len(nodes)), nodes)), shape=(len(nodes), n))
        return (
            sp.diags(t[:, 0] ** 2) @ pick @ ops["hxx"] + sp.diags(2.0 * t[:, 0] * t[:, 1]) @ pick @ ops["hxy"]
            + sp.diags(t[:, 1] ** 2) @ pick @ ops["hyy"]
        ).tocsr()  # fmt: skip

    return Fits(
        gx=ops["gx"], gy=ops["gy"], kappa_tail=along(owner), kappa_head=along(head), owner=owner,
        length=length, half=0.5 * vec, hessian=(ops["hxx"], ops["hxy"], ops["hyy"]),
        along=np.column_stack([t[:, 0] ** 2, 2.0 * t[:, 0] * t[:, 1], t[:, 1] ** 2]),
    )  # fmt: skip


def minmod(a, b):
    """The one of a, b of smaller modulus where they agree in sign, else 0, elementwise."""
    return np.where(a * b > 0, np.where(np.abs(a) < np.abs(b), a, b), 0.0)


def slope_second(u, arrays, fit):
    """The second-order slope |D₂u| at each node: the sector formula on the corrected slopes, (n,)."""
    owner = fit.owner
    down = (u[owner] - u[arrays.slot_node]) * arrays.slot_inv_length
    down = down + 0.5 * fit.length * minmod(fit.kappa_tail @ u, fit.kappa_head @ u)
    return sector_slope(down, owner, arrays)


def transport_second(u, v, arrays, fit, beta):
    """The transport G with reconstructed face values, and the outflow rate, each (n,)."""
    node, trans, inv_volume = arrays.slot_node, arrays.slot_trans, arrays.inv_volume
    owner = fit.owner
    n = len(u)
    rise = u[node] - u[owner]
    gx, gy = fit.gx @ v, fit.gy @ v
    # From the slot's own node i: +half; from its neighbour j: −half (the same midpoint).
    from_i = v[owner] + gx[owner] * fit.half[:, 0] + gy[owner] * fit.half[:, 1]
    from_j = v[node] - gx[node] * fit.half[:, 0] - gy[node] * fit.half[:, 1]
    up_j = rise > 0
    v_up = np.where(up_j, v[node], v[owner])
    v_face = np.clip(np.where(up_j, from_j, from_i), 0.0, np.maximum(2.0 * v_up, 0.0))
    G = beta * np.bincount(owner, trans * v_face * rise, minlength=n) * inv_volume
    ratio = np.divide(v_face, v_up, out=np.where(v_face > 0, 2.0, 0.0), where=v_up > 0)
    out = beta * np.bincount(owner, np.where(up_j, 0.0, trans * -rise * ratio), minlength=n) * inv_volume
    return G, out


def second_step(dual):
    """The second-order step for this mesh, with :func:`.kernels.step_numpy`'s signature (no outlets)."""
    fit = fits(dual)

    def stage(u, v, f, arrays, alpha, beta, gamma, dt):
        G, out = transport_second(u, v, arrays, fit, beta)
        e = gamma * (alpha - slope_second(u, arrays, fit))
        v_new, du = update.semi_implicit(v, G + f, dt, dt * e)
        return u + du, v_new, out + np.maximum(-e, 0.0)

    def step(u, v, f, arrays, alpha, beta, gamma, dt, u_out, v_out, stats, outlets=None):
        if outlets is not None:
            raise ValueError("the second-order mesh step has no open edges")
        u1, v1, rate0 = stage(u, v, f, arrays, alpha, beta, gamma, dt)
        u2, v2, rate1 = stage(u1, v1, f, arrays, alpha, beta, gamma, dt)
        du = 0.5 * (u2 - u)
        v_new = 0.5 * (v + v2)
        u_out[...] = u + du
        v_out[...] = v_new
        stats[OUTFLOW_MAX] = max(rate0.max(), rate1.max())
        stats[DU_MIN] = du.min()
        stats[DU_MAX] = du.max()
        stats[DU_SUM] = du.sum()
        stats[V_MIN] = v_new.min()
        stats[NOT_FINITE] = float(not (np.all(np.isfinite(v_new)) and np.all(np.isfinite(u_out))))
        stats[DU_VOLUME] = (du * arrays.volume).sum()
        stats[V_MAX] = v_new.max()

    step.fits = fit
    return step
