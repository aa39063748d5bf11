r"""The compiled mesh step's data layout: the nodes in an order with locality, their neighbours in rings.

The step on the median dual (:mod:`siloheap.evolution.mesh.kernels`) is a gather over
the neighbours of each node: its cost is the data it moves more than the arithmetic
(docs/mesh-evolution.md, "Speed"). The layout here is built once from a
:class:`~siloheap.discretisations.dual.DualMesh` and serves the compiled step only (the
numpy twin reads the DualMesh's own slots):

* **locality order** — the nodes renumbered by reverse Cuthill–McKee on the mesh's edge
  graph (:func:`scipy.sparse.csgraph.reverse_cuthill_mckee`): a node's neighbours lie
  within the profile of the ordering, so the gathers u[j], v[j] hit lines the previous
  nodes brought in. The step gathers u, v, f into this order, computes there, and writes
  u⁺, v⁺ back at the mesh's own indices: the stepper's nodes stay the mesh's (the
  finite elements'). Measured against Triangle's order and a Morton curve in
  ``benchmarks/bench_mesh.py``.
* **rings** — the slots of each node (its directed edges, :attr:`DualMesh.slot_ptr`)
  sorted counter-clockwise, starting where no sector ends (the first edge of a wall
  node's fan). Each sector (i; j → k) of the DualMesh joins two consecutive slots of
  the ring (the last and the first, for the closing sector of an interior node), so
  the slot of k carries the sector that ends there: its cosine c and
  r = 1/(1 − c²), computed here once (r = 0: no sector ends at the slot). The step
  carries the previous slot's downhill slope in a register: no second gather of u, no
  partner index, no division per slot.

References
----------
docs/mesh-evolution.md ("Speed").
"""

from typing import NamedTuple

import numpy as np

__all__ = ["Rings", "locality_order", "rings"]

#: The columns of :attr:`Rings.coef`: T_ij, 1/|x_j − x_i|, and the cosine and 1/(1 − c²)
#: of the sector that ends at the slot (0 and 0 where none ends).
TRANS, INV_LENGTH, COSINE, INV_SINE2 = range(4)


class Rings(NamedTuple):
    """The compiled step's layout of a median dual (the module docstring).

    Node m of the layout is the mesh's node ``order[m]``; its slots are
    ``ptr[m]:ptr[m + 1]``, counter-clockwise.
    """

    order: np.ndarray  #: (n,) int64, the mesh node of each position
    ptr: np.ndarray  #: (n + 1,) int64
    node: np.ndarray  #: (S,) int32, the neighbour's position
    coef: np.ndarray  #: (S, 4) T, 1/|x_j − x_i|, c and 1/(1 − c²) of the sector ending here
    volume: np.ndarray  #: (n,) |C| by position
    inv_volume: np.ndarray  #: (n,) 1/|C| by position
    scratch: np.ndarray  #: (3, n) u, v, f gathered into the order (written by every step)


def locality_order(dual):
    """Reverse Cuthill–McKee order of the mesh's nodes on its edge graph, shape (n,)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    n = dual.n_nodes
    e = dual.edges
    graph = coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))
    return reverse_cuthill_mckee(graph.tocsr(), symmetric_mode=True).astype(np.int64)


def rings(dual, order=None):
    """The layout of ``dual`` for the compiled step (the module docstring).

    Parameters
    ----------
    dual : siloheap.discretisations.dual.DualMesh
    order : ndarray of int, shape (n,), optional
        The node order; :func:`locality_order` by default.

    Returns
    -------
    Rings
    """
    n = dual.n_nodes
    order = locality_order(dual) if order is None else np.asarray(order, dtype=np.int64)
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    ptr, node, partner = dual.slot_ptr, dual.slot_node, dual.slot_partner
    S = len(node)
    owner = np.repeat(np.arange(n), np.diff(ptr))
    vec = dual.points[node] - dual.points[owner]
    angle = np.arctan2(vec[:, 1], vec[:, 0])
    ends = np.zeros(S, dtype=bool)
    ends[partner[partner >= 0]] = True
    # The ring starts at a slot where no sector ends (a fan's first edge), else anywhere.
    start = ptr[:-1].copy()
    free = np.flatnonzero(~ends)
    start[owner[free[::-1]]] = free[::-1]
    turn = np.mod(angle - angle[start[owner]], 2.0 * np.pi)
    turn[start] = 0.0
    src = np.lexsort((turn, rank[owner]))  # old slot of each new slot
    counts = np.diff(ptr)[order]
    new_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    # The slot before each in its ring (the last one before the first).
    prev = np.arange(S) - 1
    prev[new_ptr[:-1]] = new_ptr[1:] - 1
    closes = partner[src[prev]] == src
    if closes.sum() != (partner >= 0).sum():
        raise ValueError("a sector's two edges are not consecutive around its node (not a planar triangulation)")
    coef = np.zeros((S, 4))
    coef[:, TRANS] = dual.slot_trans[src]
    coef[:, INV_LENGTH] = dual.slot_inv_length[src]
    c = dual.slot_cosine[src[prev[closes]]]
    coef[closes, COSINE] = c
    coef[closes, INV_SINE2] = 1.0 / (1.0 - c * c)
    return Rings(
        order=order,
        ptr=new_ptr,
        node=rank[node[src]].astype(np.int32),
        coef=coef,
        volume=dual.volume[order],
        inv_volume=dual.inv_volume[order],
        scratch=np.empty((3, n)),
    )
