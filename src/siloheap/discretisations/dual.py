r"""Median-dual control volumes of a triangulation: the finite volumes of the mesh evolution.

Every node i of a triangulation owns the control volume C_i made of the pieces
(node, midpoint, centroid, midpoint) of its triangles — each triangle is split by
its centroid and its edge midpoints into three quadrilaterals of a third of its
area each — so that

.. math::

    |C_i| = \sum_{K \ni i} \frac{|K|}{3} = \int_{\Omega_h} \varphi_i , \qquad
    \sum_i |C_i| = |\Omega_h| ,

with φ_i the P1 hat function. The control volumes of the wall nodes are clipped by
the mesh boundary: the walls of the silo are the walls of the cells, and nothing
crosses them. The face between neighbours i and j is the two segments
midpoint–centroid of the triangles next to the edge ij (one on a wall). The boundary
edges are kept, each with the part of the silo's boundary it lies on
(:class:`DualFaces`): the half of a boundary edge next to node i is C_i's face on ∂Ω_h.

Fluxes through a face are two-point fluxes with the P1 ("cotangent")
transmissibility

.. math::

    T_{ij} = -K_{ij} = -\int_{\Omega_h} \nabla\varphi_i\cdot\nabla\varphi_j
           = \tfrac12 \sum_{K \ni i, j} \cot\theta^K_{ij} ,

θ^K_ij the angle of K opposite the edge. Σ_j T_ij (u_j − u_i) is the flux of ∇u_h
out of C_i for the P1 interpolant u_h on every mesh, so the two-point flux is the
finite-volume-element flux; T_ij ≥ 0 exactly when the two opposite angles add up to
at most π (a Delaunay edge; a wall edge needs its one opposite angle ≤ π/2). A
Courant triangulation has T = 1 on the grid edges (½ along a wall) and T = 0 on its
diagonals, which makes the flux the Cartesian five-point one.

For the slope in the exchange term every node also has its *sectors*: the angles of
its triangles at the node, with the two triangles on either side of an edge with
T_ij = 0 (four nodes on a circle) merged into one sector of less than π. A
Courant triangulation then has the four quadrants of the Cartesian grid as sectors.

Everything a step needs is stored per *slot* — a directed edge i → j, grouped by i
(CSR) — see :attr:`DualMesh.slot_ptr`.

References
----------
Finzi Vita, MASCOT 2015, §4; docs/mesh-evolution.md.
"""

import numpy as np

from ..errors import CaseError
from .boundary import UNLABELLED, BoundaryFaces

__all__ = ["DualMesh", "DualFaces", "DEGENERATE_TOL", "NEGATIVE_POLICIES", "MERGE_ANGLE_MARGIN"]

#: |T_ij| at or below this is T_ij = 0 (the two opposite angles add up to π: four
#: nodes on a circle). T is a sum of cotangents, so the threshold is absolute; its
#: round-off is about ε |x|/h: exactly 0 on an axis-aligned Courant triangulation,
#: measured 1.7e-12 on one rotated by 0.3 rad at distance 10 with h = 1e-3, 2.2e-10
#: with h = 1e-5.
DEGENERATE_TOL = 1e-9
#: What to do with edges of negative transmissibility (non-Delaunay): refuse the
#: mesh (default), or set their T to 0 (v stays ≥ 0, the flux loses consistency on
#: those edges).
NEGATIVE_POLICIES = ("raise", "clip")
#: Two sectors are merged only when together they stay below π by this much (radians).
MERGE_ANGLE_MARGIN = 1e-6


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


class DualMesh:
    """The median-dual control volumes of a triangulation, with the data of a step.

    Plain data: arrays built once from the points and triangles.

    Parameters
    ----------
    points : array_like, shape (n, 2)
    cells : array_like of int, shape (m, 3)
        Triangles, either orientation (stored counter-clockwise).
    negative : {"raise", "clip"}
        Edges with T_ij < −:data:`DEGENERATE_TOL` (non-Delaunay): raise a
        :class:`~siloheap.errors.CaseError` naming their number and the worst one
        (default), or set their T to 0 (:attr:`clipped` lists them).
    boundary : siloheap.discretisations.mesh.MeshBoundary, optional
        The labelled boundary edges of the triangulation (a mesh of a silo has them);
        without it every boundary edge belongs to one unnamed wall.

    Attributes
    ----------
    points : ndarray, shape (n, 2)
    cells : ndarray of int, shape (m, 3)
        Counter-clockwise triangles.
    cell_area : ndarray, shape (m,)
    volume : ndarray, shape (n,)
        |C_i|, the control volumes (the P1 lumped mass ∫ φ_i).
    inv_volume : ndarray, shape (n,)
    area : float
        |Ω_h| = Σ |C_i|.
    edges : ndarray of int, shape (E, 2)
        The mesh edges (i, j), i < j, sorted.
    transmissibility : ndarray, shape (E,)
        T_ij (exactly 0 on degenerate edges; clipped edges 0).
    edge_length : ndarray, shape (E,)
        |x_j − x_i|.
    face_length : ndarray, shape (E,)
        Length of the dual face: the segments midpoint–centroid of the adjacent triangles.
    face_normal : ndarray, shape (E, 2)
        ∫ n ds over the dual face, n pointing from C_i into C_j (edges[:, 0] to
        edges[:, 1]): the flux of a constant vector field g through the face is g · face_normal.
    wall_edge : ndarray of bool, shape (E,)
        Edges with one adjacent triangle (on a wall).
    wall_node : ndarray of bool, shape (n,)
    boundary : DualFaces
        The boundary edges with their labels, normals and lengths.
    degenerate : ndarray of bool, shape (E,)
        Edges with |T_ij| ≤ :data:`DEGENERATE_TOL` (four nodes on a circle), set to T = 0.
    clipped : ndarray of int, shape (k,)
        Edges whose negative transmissibility was set to 0.
    slot_ptr : ndarray of int64, shape (n + 1,)
        Slots of node i are slot_ptr[i]:slot_ptr[i + 1]. A slot is a directed edge
        i → j; edges with T = 0 that are no sector's side have no slot.
    slot_node : ndarray of int32, shape (S,)
        j of each slot.
    slot_edge : ndarray of int64, shape (S,)
        The edge (row of :attr:`edges`) of each slot.
    slot_trans : ndarray, shape (S,)
        T_ij of each slot.
    slot_inv_length : ndarray, shape (S,)
        1 / |x_j − x_i|.
    slot_partner : ndarray of int32, shape (S,)
        The slot i → k of the sector that starts at i → j and turns counter-clockwise
        to i → k; −1 where no sector starts.
    slot_cosine : ndarray, shape (S,)
        Cosine of that sector's angle (0 where no sector starts).
    inv_altitude : ndarray, shape (n,)
        The largest 1/altitude of node i over its sectors' triangles (i, j, k) —
        |∇φ_i| there: the Lipschitz constant of the slope in u_i.
    laplacian_rate : ndarray, shape (n,)
        Σ_j T_ij / |C_i|: half of the Gershgorin bound of the P1 Laplacian's row i.

    References
    ----------
    docs/mesh-evolution.md.
    """

    def __init__(self, points, cells, negative="raise", boundary=None):
        if negative not in NEGATIVE_POLICIES:
            raise CaseError("mesh.negative", f"must be one of {', '.join(NEGATIVE_POLICIES)} (got {negative!r})")
        points = np.ascontiguousarray(points, dtype=float)
        cells = np.array(cells, dtype=np.int64)
        if points.ndim != 2 or points.shape[1] != 2 or cells.ndim != 2 or cells.shape[1] != 3:
            raise CaseError("mesh", f"needs points (n, 2) and triangles (m, 3) (got {points.shape}, {cells.shape})")
        n = len(points)
        if cells.min() < 0 or cells.max() >= n:
            raise CaseError("mesh", "a triangle refers to a point that does not exist")
        x = points[cells]
        det = _cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
        if np.any(det == 0):
            raise CaseError("mesh", "degenerate triangle (zero area)")
        flip = det < 0
        cells[flip] = cells[flip][:, [0, 2, 1]]
        self.points = points
        self.cells = cells
        self.cell_area = 0.5 * np.abs(det)
        self.volume = np.bincount(cells.ravel(), np.repeat(self.cell_area / 3.0, 3), minlength=n)
        if np.any(self.volume == 0):
            raise CaseError("mesh", f"{int((self.volume == 0).sum())} points belong to no triangle")
        self.inv_volume = 1.0 / self.volume
        self.area = float(self.cell_area.sum())
        self._build_edges(negative)
        self.boundary = DualFaces(self, boundary)
        del self._wall_opposite
        self._build_slots()

    @classmethod
    def from_mesh(cls, mesh, negative="raise"):
        """From a triangle mesh: ``mesh.points`` (n, 2) and ``mesh.cells`` (m, 3) (and its
        ``boundary``, where it has one), or scikit-fem's ``p``, ``t``."""
        if hasattr(mesh, "cells"):
            return cls(mesh.points, mesh.cells, negative=negative, boundary=getattr(mesh, "boundary", None))
        return cls(mesh.p.T, mesh.t.T, negative=negative)

    @property
    def n_nodes(self):
        return len(self.points)

    @property
    def shape(self):
        """Shape of a field on the mesh: (n,)."""
        return (self.n_nodes,)

    def to_nodes(self, field):
        """Values of a field at the nodes, shape (n,): fields already are (identity)."""
        return np.asarray(field)

    # -- construction ---------------------------------------------------------

    def _build_edges(self, negative):
        cells, p = self.cells, self.points
        n = self.n_nodes
        # Local edge a of a triangle joins vertices a+1 and a+2, opposite vertex a.
        nxt = np.array([1, 2, 0])
        prv = np.array([2, 0, 1])
        tail, head = cells[:, nxt], cells[:, prv]  # (m, 3)
        xo, xt, xh = p[cells], p[tail], p[head]
        ea, eb = xt - xo, xh - xo
        # Half the cotangent of the angle opposite each edge: −|K| ∇φ_t · ∇φ_h.
        half_cot = 0.5 * np.einsum("mkd,mkd->mk", ea, eb) / _cross(ea, eb)
        lo, hi = np.minimum(tail, head), np.maximum(tail, head)
        key = (lo * n + hi).ravel()
        unique, inverse, count = np.unique(key, return_inverse=True, return_counts=True)
        if count.max() > 2:
            raise CaseError("mesh", "an edge is shared by more than two triangles (not a planar triangulation)")
        self.edges = np.column_stack([unique // n, unique % n])
        trans = np.bincount(inverse, half_cot.ravel(), minlength=len(unique))
        # Dual face pieces: midpoint → centroid, normal pointing from lo to hi.
        centroid = p[cells].mean(axis=1)
        mid = 0.5 * (xt + xh)
        seg = centroid[:, None, :] - mid
        normal = np.stack([seg[..., 1], -seg[..., 0]], axis=-1)
        sign = np.sign(np.einsum("mkd,mkd->mk", normal, p[hi] - p[lo]))
        normal *= sign[..., None]
        self.face_length = np.bincount(inverse, np.linalg.norm(seg, axis=2).ravel(), minlength=len(unique))
        self.face_normal = np.column_stack(
            [np.bincount(inverse, normal[..., k].ravel(), minlength=len(unique)) for k in range(2)]
        )
        self.edge_length = np.linalg.norm(p[self.edges[:, 1]] - p[self.edges[:, 0]], axis=1)
        self.wall_edge = count == 1
        opposite = np.zeros(len(unique), dtype=np.int64)
        opposite[inverse] = cells.ravel()  # the vertex opposite each edge (the only one on a wall)
        self._wall_opposite = opposite[self.wall_edge]
        self.wall_node = np.zeros(n, dtype=bool)
        self.wall_node[self.edges[self.wall_edge].ravel()] = True
        self.degenerate = np.abs(trans) <= DEGENERATE_TOL
        trans[self.degenerate] = 0.0
        bad = np.flatnonzero(trans < 0)
        if len(bad) and negative == "raise":
            worst = bad[np.argmin(trans[bad])]
            at = 0.5 * (p[self.edges[worst, 0]] + p[self.edges[worst, 1]])
            raise CaseError(
                "mesh",
                f"{len(bad)} edges have negative transmissibility (the mesh is not Delaunay); the worst, "
                f"T = {trans[worst]:.3g}, at {np.round(at, 6).tolist()}; pass negative='clip' to set them to 0",
            )
        trans[bad] = 0.0
        self.clipped = bad
        self.transmissibility = trans
        # Directed edge lo → hi of edge k is k, hi → lo is k + E; per triangle, its
        # local edge a runs from vertex a + 1 to vertex a + 2.
        self._local_directed = inverse.reshape(-1, 3) + len(unique) * (tail > head)

    def _build_slots(self):
        n, p = self.n_nodes, self.points
        e = self.edges
        # All directed edges i → j, sorted by (i, j).
        tails = np.concatenate([e[:, 0], e[:, 1]])
        heads = np.concatenate([e[:, 1], e[:, 0]])
        edge_of = np.tile(np.arange(len(e)), 2)
        order = np.argsort(tails * n + heads)
        tails, heads, edge_of = tails[order], heads[order], edge_of[order]
        S = len(tails)
        slot_of = np.empty(S, dtype=np.int64)
        slot_of[order] = np.arange(S)
        # The sector of triangle (a, b, c) at a turns counter-clockwise from a → b
        # (local edge c, forwards) to a → c (local edge b, backwards).
        local = self._local_directed
        start = slot_of[local[:, [2, 0, 1]]].ravel()
        back = np.where(local >= len(e), local - len(e), local + len(e))
        end = slot_of[back[:, [1, 2, 0]]].ravel()
        partner = np.full(S, -1, dtype=np.int64)
        partner[start] = end
        ending = np.full(S, -1, dtype=np.int64)  # the slot whose sector ends at this one
        ending[end] = start
        vec = p[heads] - p[tails]
        angle = np.full(S, np.nan)
        angle[start] = np.arctan2(_cross(vec[start], vec[end]), np.einsum("sd,sd->s", vec[start], vec[end]))
        self._merge_sectors(partner, ending, angle, self.degenerate[edge_of] & ~self.wall_edge[edge_of])
        # Sector geometry, per starting slot s (i → j, turning to i → k).
        starts = np.flatnonzero(partner >= 0)
        a, b = vec[starts], vec[partner[starts]]
        la, lb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
        cosine = np.zeros(S)
        cosine[starts] = np.einsum("sd,sd->s", a, b) / (la * lb)
        inv_alt = np.linalg.norm(b - a, axis=1) / np.abs(_cross(a, b))
        first = np.searchsorted(tails[starts], np.arange(n))
        self.inv_altitude = np.maximum.reduceat(inv_alt, first)
        trans = self.transmissibility[edge_of]
        self.laplacian_rate = np.bincount(tails, trans, minlength=n) * self.inv_volume
        # Keep the slots that carry a flux or bound a sector.
        keep = (trans != 0) | (partner >= 0) | (ending >= 0)
        renumber = np.cumsum(keep) - 1
        partner = np.where(partner >= 0, renumber[np.maximum(partner, 0)], -1)
        self.slot_ptr = np.concatenate([[0], np.cumsum(np.bincount(tails[keep], minlength=n))]).astype(np.int64)
        self.slot_node = heads[keep].astype(np.int32)
        self.slot_edge = edge_of[keep]
        self.slot_trans = trans[keep]
        self.slot_inv_length = 1.0 / np.linalg.norm(vec[keep], axis=1)
        self.slot_partner = partner[keep].astype(np.int32)
        self.slot_cosine = cosine[keep]
        del self._local_directed

    @staticmethod
    def _merge_sectors(partner, ending, angle, degenerate):
        """Merge the sectors on either side of each degenerate interior slot, in place.

        A slot i → k absorbed by the merge starts no sector any more and ends none.
        A merge is skipped when the merged sector would reach π. Rounds of merges: in
        a chain of degenerate slots at a node, each round absorbs the slots whose
        preceding sector is not itself being merged.
        """
        absorbable = degenerate & (partner >= 0) & (ending >= 0)
        while absorbable.any():
            ray = np.flatnonzero(absorbable)
            before = ending[ray]
            fits = angle[before] + angle[ray] < np.pi - MERGE_ANGLE_MARGIN
            absorbable[ray[~fits]] = False  # sectors only grow: it will never fit
            go = fits & ~absorbable[before]
            if fits.any() and not go.any():  # closed rings of candidates: leave them
                break
            ray, before = ray[go], before[go]
            after = partner[ray]
            partner[before] = after
            ending[after] = before
            angle[before] += angle[ray]
            partner[ray] = -1
            ending[ray] = -1
            angle[ray] = np.nan
            absorbable[ray] = False


class DualFaces(BoundaryFaces):
    """The boundary edges of a triangulation, each with the part of the silo's boundary it lies on.

    Edge k (nodes i, j) bounds the control volumes C_i and C_j on ∂Ω_h, each along half
    its length. Ordered as the wall edges in :attr:`DualMesh.edges`.

    Parameters
    ----------
    dual : DualMesh
        Its edges built.
    boundary : siloheap.discretisations.mesh.MeshBoundary or None
        The labelled boundary facets; None labels every edge with one unnamed wall.

    Attributes
    ----------
    edge : ndarray of int, shape (k,)
        The edge (row of :attr:`DualMesh.edges`).
    nodes : ndarray of int, shape (k, 2)
        Its two nodes, i < j.
    parts, label, midpoint, length, normal
        See :class:`~siloheap.discretisations.boundary.BoundaryFaces`; ``length`` is
        the edge's, ``normal`` points out of the mesh.
    """

    def __init__(self, dual, boundary):
        self.edge = np.flatnonzero(dual.wall_edge)
        self.nodes = dual.edges[self.edge]
        p = dual.points
        a, b = p[self.nodes[:, 0]], p[self.nodes[:, 1]]
        tangent = b - a
        length = np.linalg.norm(tangent, axis=1)
        normal = np.column_stack([tangent[:, 1], -tangent[:, 0]]) / length[:, None]
        inward = np.einsum("kd,kd->k", normal, p[dual._wall_opposite] - a) > 0
        normal[inward] *= -1.0
        if boundary is None:
            parts, label = (UNLABELLED,), np.zeros(len(self.edge), dtype=np.int64)
        else:
            n = dual.n_nodes
            facets = np.sort(boundary.facets, axis=1)
            keys = facets[:, 0] * n + facets[:, 1]
            order = np.argsort(keys)
            wanted = self.nodes[:, 0] * n + self.nodes[:, 1]
            at = np.minimum(np.searchsorted(keys[order], wanted), len(keys) - 1)
            found = keys[order][at] == wanted
            if len(keys) != len(wanted) or not found.all():
                raise CaseError(
                    "mesh",
                    f"the labelled boundary ({len(keys)} edges) is not the triangulation's ({len(wanted)} edges)",
                )
            parts, label = boundary.parts, boundary.label[order][at]
        super().__init__(parts, label, 0.5 * (a + b), length, normal)
