r"""One step of the two-layer model on the median-dual cells of a triangulation: the hot path.

.. math::

    v^{n+1}_i = \frac{v^n_i + \Delta t\,(G_i + f_i)}{1 + \Delta t\,e_i}, \qquad
    u^{n+1}_i = u^n_i + \Delta t\, e_i\, v^{n+1}_i, \qquad e_i = \gamma(\alpha - |Du|_i),

the step of :mod:`siloheap.evolution.grid.kernels` — explicit transport, pointwise implicit
exchange, the one update :func:`siloheap.evolution.update.semi_implicit` — on the control
volumes C_i of :class:`~siloheap.discretisations.dual.DualMesh`:

* **transport**, upwind two-point fluxes with the P1 transmissibility T_ij ≥ 0:

  .. math::

      G_i = \frac{\beta}{|C_i|} \sum_j T_{ij}\, v_{up}\, (u_j - u_i), \qquad
      v_{up} = v_j \text{ if } u_j > u_i \text{ else } v_i ;

  the flux of the pair is antisymmetric, so Σ|C_i|(u + v) changes by exactly
  Δt Σ|C_i| f; nothing crosses a wall (a wall is no pair);
* **slope**, monotone and upwind: with d_j = (u_i − u_j)/|x_j − x_i| the downhill
  slope towards j, each sector (i; j → k) of angle θ (cos θ = c) gives the largest
  downhill slope over its directions for the linear interpolant of u_i, u_j, u_k,

  .. math::

      g^2 = \frac{d_j^2 - 2c\,d_jd_k + d_k^2}{1 - c^2}
      \text{ if } d_j - c\,d_k \ge 0 \text{ and } d_k - c\,d_j \ge 0
      \text{ (steepest descent inside the sector), else } \max(d_j, d_k, 0)^2 ,

  and :math:`|Du|_i = \sqrt{\max_{\text{sectors}} g^2}`. It does not decrease with
  u_i nor increase with a neighbour; on a right-angled sector (c = 0) it is the
  Godunov (Rouy–Tourin) quadrant :math:`\max(d_j, 0)^2 + \max(d_k, 0)^2`, so on a
  Courant triangulation, whose sectors are the grid's four quadrants, it is
  :math:`g_x^2 + g_y^2` with :math:`g = \max(D^-u, -D^+u, 0)`.

The step also returns the statistics of :class:`~siloheap.evolution.stats.StepStats`
in the same pass: the largest outflow-and-erosion rate
:math:`\beta\sum_{u_j < u_i} T_{ij}(u_i - u_j)/|C_i| + \max(-e_i, 0)` of the state
it starts from (v^{n+1} ≥ 0 when Δt times it is ≤ 1), the min, max and sum of
δu = u^{n+1} − u^n and Σ|C_i| δu, the min and max of v^{n+1}, and whether a new value
is not finite.

:func:`step_numpy` is the readable reference; :func:`numba_step` returns its compiled
twin (parallel over chunks of nodes on large meshes; compiled on first use and
cached on disk), and :data:`step` runs it on a given thread count. All take arrays and
scalars only (the mesh's arrays bundled in a :class:`DualArrays`) and write into
``u_out``, ``v_out`` and ``stats``.

The compiled step reads the mesh in its own layout (:mod:`siloheap.evolution.mesh.layout`):
u, v and f gathered into a reverse Cuthill–McKee order, each node's slots a
counter-clockwise ring whose slots carry the sector ending there with 1/(1 − c²)
precomputed — one gather of u and v per slot, no partner index, no division in the
rings' loop — and u⁺, v⁺ written back at the mesh's own indices. It sums the rings
of :data:`BLOCK` nodes, then runs their updates, with the grid's floating-point
freedoms (:data:`FASTMATH`): its sums are the numpy twin's in another order, so the
two agree to round-off (measured ≤ 6e-17 in u and v, ≤ 5e-16 relative in the
statistics), not bit for bit.

References
----------
Finzi Vita, MASCOT 2015, §4; docs/mesh-evolution.md.
"""

import math
from typing import NamedTuple

import numba
import numpy as np

from ...threads import Threaded, worth_threads
from .. import update
from ..reductions import combine_stats, larger, smaller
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
from .layout import rings

__all__ = [
    "DualArrays",
    "StepStats",
    "STATS",
    "N_STATS",
    "slope_numpy",
    "sector_slope",
    "step_numpy",
    "numba_step",
    "step",
    "stability_rate",
    "CHUNKS",
    "BLOCK",
]

#: Node chunks of the parallel kernel, shared out among the threads.
CHUNKS = 64
#: Nodes whose rings are summed before their updates run, in a loop of their own: the
#: rings' loop ends at an unpredictable trip count, and the updates (a square root and
#: a division each) overlap across the block instead of waiting behind it.
BLOCK = 256
#: Floating-point freedoms of the compiled step, the grid's
#: (:data:`siloheap.evolution.grid.kernels.FASTMATH`): reassociation and contraction
#: (results differ from the numpy twin by round-off), no "no-NaN/no-inf" assumption.
FASTMATH = {"nsz", "arcp", "contract", "reassoc"}


class DualArrays(NamedTuple):
    """The arrays of a :class:`~siloheap.discretisations.dual.DualMesh` that a step reads.

    Slots are the directed edges i → j, grouped by i; see the DualMesh's attributes
    of the same names. The numpy twin reads these; the compiled step reads
    the ``ring_`` fields, the same mesh in its own layout (:mod:`siloheap.evolution.mesh.layout`),
    and writes ``ring_scratch``: one set of arrays serves one step at a time.
    """

    slot_ptr: np.ndarray  #: (n + 1,) int64
    slot_node: np.ndarray  #: (S,) int32, j
    slot_trans: np.ndarray  #: (S,) T_ij
    slot_inv_length: np.ndarray  #: (S,) 1/|x_j − x_i|
    slot_cosine: np.ndarray  #: (S,) cosine of the sector starting at the slot
    slot_partner: np.ndarray  #: (S,) int32, the sector's other slot, or −1
    volume: np.ndarray  #: (n,) |C_i|
    inv_volume: np.ndarray  #: (n,) 1/|C_i|
    # The compiled step's layout (:class:`~siloheap.evolution.mesh.layout.Rings`, flat:
    # numba's parallel loops take no nested tuples).
    ring_order: np.ndarray  #: (n,) int64, the mesh node at each position
    ring_ptr: np.ndarray  #: (n + 1,) int64
    ring_node: np.ndarray  #: (S,) int32, the neighbour's position
    ring_coef: np.ndarray  #: (S, 4) T, 1/|x_j − x_i|, c and 1/(1 − c²) of the sector ending at the slot
    ring_volume: np.ndarray  #: (n,) |C| by position
    ring_inv_volume: np.ndarray  #: (n,) 1/|C| by position
    ring_scratch: np.ndarray  #: (3, n) u, v, f gathered into the order (written by every step)

    @classmethod
    def from_dual(cls, dual, volume=None, order=None):
        """The arrays of ``dual``; ``volume`` (n,) replaces its control volumes (tests: the grid's),
        ``order`` (n,) the compiled step's node order (the benchmark's; reverse Cuthill–McKee by default)."""
        fields = {name: getattr(dual, name) for name in cls._fields if not name.startswith("ring_")}
        layout = rings(dual, order)
        if volume is not None:
            volume = np.asarray(volume, dtype=float)
            fields.update(volume=volume, inv_volume=1.0 / volume)
            layout = layout._replace(volume=volume[layout.order], inv_volume=1.0 / volume[layout.order])
        return cls(**fields, **{"ring_" + name: value for name, value in layout._asdict().items()})


def stability_rate(outflow_max, v_max, inv_altitude, laplacian_rate, alpha, beta, gamma):
    """The mesh's stability rate: the time loop keeps Δt times it below 1.

    The largest of

    * the outflow-and-erosion rate, measured by the step (v stays ≥ 0);
    * γ v_max A, A = max_i |∇φ_i| over the sectors' triangles (the largest inverse
      altitude): the slope's Lipschitz constant in u_i, so that the upwind
      Hamilton–Jacobi update u_t = γv(α − |Du|) is monotone;
    * √(γαβ v_max Λ), Λ = max_i Σ_j T_ij/|C_i| — half of the node-by-node
      (Gershgorin) bound of the P1 Laplacian's spectrum: the frequency of the damped
      wave v_t ≈ βV Δu, u_t ≈ γα v of flat regions.

    On a Courant triangulation A = √2/h and Λ = 4/h² away from the corners: the
    Cartesian grid's |1/h| and 2 Σ_k 1/h_k² (:func:`siloheap.evolution.grid.kernels.stability_rate`).

    Parameters
    ----------
    outflow_max, v_max : float
        From the step's statistics.
    inv_altitude, laplacian_rate : float
        A and Λ of the mesh.
    alpha, beta, gamma : float

    Returns
    -------
    float
    """
    v_max = max(v_max, 0.0)
    return max(outflow_max, gamma * v_max * inv_altitude, math.sqrt(gamma * alpha * beta * v_max * laplacian_rate))


def _slot_owner(slot_ptr):
    return np.repeat(np.arange(len(slot_ptr) - 1), np.diff(slot_ptr))


def slope_numpy(u, arrays):
    """The upwind slope |Du| at each node (see the module docstring), shape (n,).

    Parameters
    ----------
    u : ndarray, shape (n,)
    arrays : DualArrays
    """
    owner = _slot_owner(arrays.slot_ptr)
    down = (u[owner] - u[arrays.slot_node]) * arrays.slot_inv_length  # downhill slope along each slot
    return sector_slope(down, owner, arrays)


def sector_slope(down, owner, arrays):
    """|Du| at each node from the downhill slopes along its slots: the sector formula, shape (n,).

    Parameters
    ----------
    down : ndarray, shape (slots,)
        The downhill slope along each slot (first order: (u_i − u_j)/|x_i − x_j|).
    owner : ndarray of int, shape (slots,)
        The node each slot belongs to, grouped by node.
    arrays : DualArrays
    """
    cosine, partner = arrays.slot_cosine, arrays.slot_partner
    sector = np.flatnonzero(partner >= 0)
    dj, dk, c = down[sector], down[partner[sector]], cosine[sector]
    inside = np.minimum(dj - c * dk, dk - c * dj) >= 0
    edge_max = np.maximum(np.maximum(dj, dk), 0.0)
    g2 = np.where(inside, (dj * dj - 2.0 * c * dj * dk + dk * dk) / (1.0 - c * c), edge_max * edge_max)
    # Every node has a sector, and the sectors are grouped by node.
    first = np.searchsorted(owner[sector], np.arange(len(arrays.slot_ptr) - 1))
    return np.sqrt(np.maximum.reduceat(g2, first))


def step_numpy(u, v, f, arrays, alpha, beta, gamma, dt, u_out, v_out, stats, outlets=None):
    """Reference step in plain numpy (see the module docstring).

    Parameters
    ----------
    u, v : ndarray, shape (n,)
        Standing and rolling layers at step n.
    f : ndarray, shape (n,)
        Source rate: mass per unit area and time in each control volume.
    arrays : DualArrays
    alpha, beta, gamma, dt : float
    u_out, v_out : ndarray, shape (n,)
        Receive the state at step n + 1.
    stats : ndarray, shape (N_STATS,)
        Receives the statistics, in the order of :data:`STATS`.
    outlets : siloheap.evolution.mesh.outlets.MeshOutlets, optional
        Open edges: u held at 0 and an implicit outflow at their nodes (docs/open-edges.md §2).
    """
    ptr, node, trans = arrays.slot_ptr, arrays.slot_node, arrays.slot_trans
    volume, inv_volume = arrays.volume, arrays.inv_volume
    n = len(u)
    owner = _slot_owner(ptr)
    rise = u[node] - u[owner]  # u_j − u_i along each slot
    v_up = np.where(rise > 0, v[node], v[owner])
    transport = beta * np.bincount(owner, trans * v_up * rise, minlength=n) * inv_volume
    outflow = beta * np.bincount(owner, trans * np.maximum(-rise, 0.0), minlength=n) * inv_volume
    exchange = gamma * (alpha - slope_numpy(u, arrays))
    exchange = exchange if outlets is None else outlets.exchange(exchange, u, alpha, beta, arrays)
    v_new, du = update.semi_implicit(v, transport + f, dt, dt * exchange)
    du = du if outlets is None else outlets.drain(du, v_new)
    u_out[...] = u + du
    v_out[...] = v_new
    rate = outflow + np.maximum(-exchange, 0.0)
    stats[OUTFLOW_MAX] = rate.max()
    stats[DU_MIN] = du.min()
    stats[DU_MAX] = du.max()
    stats[DU_SUM] = du.sum()
    stats[V_MIN] = v_new.min()
    stats[NOT_FINITE] = float(not (np.all(np.isfinite(v_new)) and np.all(np.isfinite(u_out))))
    stats[DU_VOLUME] = (du * volume).sum()
    stats[V_MAX] = v_new.max()


def numba_step(n_nodes):
    """The compiled twin of :func:`step_numpy` for a mesh of this many nodes (same signature).

    Parallel over chunks of nodes for large meshes, serial for small ones. The mesh
    stepper chooses between the two at every step instead
    (:class:`~siloheap.threads.ThreadPolicy`); both compute the same numbers bit
    for bit (the same chunks, reduced in the same order).
    """
    return step.for_work(worth_threads(n_nodes, n_nodes))


#: The time update of one node (:func:`siloheap.evolution.update.semi_implicit`), inlined.
_semi_implicit = numba.njit(inline="always", error_model="numpy")(update.semi_implicit)


@numba.njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _slot(s, ui, vi, u, v, node, coef):
    """Slot s of a ring at a node (u_i = ui, v_i = vi): T v_up (u_j − u_i), T max(u_i − u_j, 0), the downhill slope.

    Branch-free: each choice is a product with a 0/1 weight, which selects exactly
    (the signs of u_j − u_i follow no pattern a branch predictor could learn;
    measured 1.5× faster than conditional expressions, which numba compiles to branches).
    """
    j = node[s]
    d_u = u[j] - ui
    t = coef[s, 0]
    up = 1.0 if d_u > 0 else 0.0
    return t * (up * v[j] + (1.0 - up) * vi) * d_u, t * (1.0 - up) * -d_u, -d_u * coef[s, 1]


@numba.njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _sector(dj, dk, s, coef):
    """g² of the sector that ends at slot s (downhill slopes dj before, dk at s); 0 where none ends.

    1/(1 − c²) is the layout's (no division); it is 0 where no sector ends, and the
    sector's weight is then 0.
    """
    c = coef[s, 2]
    r = coef[s, 3]
    interior = (dj * dj - 2.0 * c * dj * dk + dk * dk) * r
    g = larger(larger(dj, dk), 0.0)
    inside = 1.0 if smaller(dj - c * dk, dk - c * dj) >= 0 else 0.0
    has = 1.0 if r > 0 else 0.0
    return has * (inside * interior + (1.0 - inside) * (g * g))


@numba.njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _node(m, u, v, ptr, node, coef):
    """Σ_j T_ij v_up (u_j − u_i), Σ_out T_ij (u_i − u_j) and |Du|² at position m of the layout.

    The ring's first slot is taken first; each later slot closes the sector from its
    predecessor, whose downhill slope is carried, and the first slot's sector (from
    the last) comes at the end.
    """
    ui = u[m]
    vi = v[m]
    first = ptr[m]
    transport, outflow, d_first = _slot(first, ui, vi, u, v, node, coef)
    d_prev = d_first
    slope2 = 0.0
    for s in range(first + 1, ptr[m + 1]):
        flux, out, d = _slot(s, ui, vi, u, v, node, coef)
        transport += flux
        outflow += out
        slope2 = larger(slope2, _sector(d_prev, d, s, coef))
        d_prev = d
    slope2 = larger(slope2, _sector(d_prev, d_first, first, coef))
    return transport, outflow, slope2


@numba.njit(cache=True, error_model="numpy")
def _gather(start, stop, u, v, f, arrays):
    """u, v, f at positions start..stop − 1 of the layout into its scratch rows."""
    order, scratch = arrays.ring_order, arrays.ring_scratch
    for m in range(start, stop):
        i = order[m]
        scratch[0, m] = u[i]
        scratch[1, m] = v[i]
        scratch[2, m] = f[i]


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _nodes(start, stop, arrays, alpha, beta, gamma, dt, u_out, v_out, out):
    """Update positions start..stop − 1 (after :func:`_gather`) and write their statistics to out (N_STATS,).

    By blocks of :data:`BLOCK` positions: the rings' sums first, then the updates.
    """
    order, ptr, node, coef = arrays.ring_order, arrays.ring_ptr, arrays.ring_node, arrays.ring_coef
    volume, inv_volume, scratch = arrays.ring_volume, arrays.ring_inv_volume, arrays.ring_scratch
    u, v, f = scratch[0], scratch[1], scratch[2]
    transports = np.empty(BLOCK)
    outflows = np.empty(BLOCK)
    slopes2 = np.empty(BLOCK)
    rate_max = 0.0
    du_min = np.inf
    du_max = -np.inf
    du_sum = 0.0
    du_vol = 0.0
    v_min = np.inf
    v_max = -np.inf
    check = 0.0
    for block in range(start, stop, BLOCK):
        size = min(BLOCK, stop - block)
        for k in range(size):
            transports[k], outflows[k], slopes2[k] = _node(block + k, u, v, ptr, node, coef)
        for k in range(size):
            m = block + k
            exchange = gamma * (alpha - np.sqrt(slopes2[k]))
            iv = inv_volume[m]
            v_new, du = _semi_implicit(v[m], beta * transports[k] * iv + f[m], dt, dt * exchange)
            u_new = u[m] + du
            i = order[m]
            u_out[i] = u_new
            v_out[i] = v_new
            rate_max = larger(rate_max, beta * outflows[k] * iv + larger(-exchange, 0.0))
            du_min = smaller(du_min, du)
            du_max = larger(du_max, du)
            du_sum += du
            du_vol += du * volume[m]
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
    """Combine the statistics of the chunks (rows of partial) into stats."""
    stats[:] = partial[0]
    for c in range(1, partial.shape[0]):
        combine_stats(stats, partial[c])


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _step_parallel(u, v, f, arrays, alpha, beta, gamma, dt, u_out, v_out, stats):
    n = u.size
    chunks = min(n, CHUNKS)
    partial = np.empty((chunks, stats.size))
    for c in numba.prange(chunks):
        _gather(c * n // chunks, (c + 1) * n // chunks, u, v, f, arrays)
    for c in numba.prange(chunks):
        _nodes(c * n // chunks, (c + 1) * n // chunks, arrays, alpha, beta, gamma, dt, u_out, v_out, partial[c])
    _reduce(partial, stats)


@numba.njit(cache=True, error_model="numpy")
def _step_serial(u, v, f, arrays, alpha, beta, gamma, dt, u_out, v_out, stats):
    # The parallel step's chunks, one after the other: the same sums, bit for bit.
    n = u.size
    chunks = min(n, CHUNKS)
    partial = np.empty((chunks, stats.size))
    _gather(0, n, u, v, f, arrays)
    for c in range(chunks):
        _nodes(c * n // chunks, (c + 1) * n // chunks, arrays, alpha, beta, gamma, dt, u_out, v_out, partial[c])
    _reduce(partial, stats)


#: The compiled step (:func:`step_numpy`'s arguments): ``step(threads, *args)``,
#: serial on one thread, parallel over node chunks on more — the same chunks reduced in
#: the same order, so the same numbers bit for bit (:class:`~siloheap.threads.Threaded`).
step = Threaded(_step_serial, _step_parallel)
