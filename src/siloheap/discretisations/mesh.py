"""Triangulations of silo cross-sections: the mesh of the finite elements, with its labelled boundary.

* an interval: the nodes of the finite-difference grid (so both methods share nodes);
* a silo whose walls lie on grid lines (rectangle, L-shape), when every wall lies on
  a line of the node lattice ``lower + h·i``: the Courant triangulation of the lattice
  squares inside it — every square cut by its south-west to north-east diagonal —
  which covers Ω exactly; on a rectangle its nodes are those of the finite-difference
  grid, in the same order (docs/method.md §6);
* any other silo (disk, ellipse, annulus, polygon, an L-shape whose inner walls miss
  the lattice): a quality Delaunay mesh by Shewchuk's Triangle with wall vertices at
  most h apart and a mean edge of about h. A curved wall becomes the inscribed
  polygon Ω_h. The silo's features must be at least h/100 (checked before Triangle is
  called: :func:`siloheap.problem.validate.check_features`); Triangle works on the
  silo scaled by a power of two (exact) to a size near 1 where its size is far from
  1, and its own messages (it prints to the C-level standard output) are caught: a
  failure is one line, :class:`~siloheap.errors.CaseError` naming ``silo``.

Every mesh of a silo keeps its boundary facets (edges in 2D, end nodes in 1D) with the
label of the part of the silo's boundary each lies on (:class:`MeshBoundary`);
Triangle carries the labels as its segment markers.
"""

import math

import numpy as np

from ..errors import CaseError
from ..problem import validate
from ..problem.boundary import ON_BOUNDARY_RTOL, nearest_part
from ..streams import captured_stdout
from .grid import DIVIDE_RTOL, lattice_axes

__all__ = [
    "Mesh",
    "MeshBoundary",
    "mesh_silo",
    "courant_triangulation",
    "courant_cells",
    "boundary_facets",
    "MIN_ANGLE",
    "AREA_FACTOR",
    "UNSCALED_SIZES",
]

#: Smallest angle, in degrees, Triangle is asked to keep.
MIN_ANGLE = 30.0
#: Triangle's largest allowed area, in units of the equilateral triangle of side h.
#: Its quality triangles come out smaller than the bound; with 1.5 their mean edge
#: is h (measured on disks: 1.01 h; without it, 0.82 h).
AREA_FACTOR = 1.5
#: Silos whose size (the bounding box's largest side) lies in this range go to Triangle
#: as they are; others are scaled by a power of two to a size in [1, 2) and back, which
#: is exact, so that Triangle's area bound (written in fixed-point notation) and its
#: arithmetic see ordinary numbers.
UNSCALED_SIZES = (2.0**-10, 2.0**10)


class Mesh:
    """A simplicial mesh — plain data, points and cells — with its P1 and P0 spaces.

    The finite elements' functions are nodal (P1: one value per point) or cellwise
    (P0: one value per cell); the mesh carries what every method built on it needs
    once: cell measures, basis gradients, point location and the P1 assembly.

    Parameters
    ----------
    points : ndarray, shape (n, d)
    cells : ndarray of int, shape (m, d + 1)
    boundary : MeshBoundary, optional
        The labelled boundary facets (meshes of a silo have them).

    Attributes
    ----------
    boundary : MeshBoundary or None
    measure : ndarray, shape (m,)
        Length or area of each cell.
    grads : ndarray, shape (m, d + 1, d)
        Gradients of the barycentric coordinates (the P1 basis) on each cell.
    """

    def __init__(self, points, cells, boundary=None):
        self.points = np.asarray(points, dtype=float)
        self.cells = np.asarray(cells, dtype=np.int64)
        self.boundary = boundary
        self.n = len(self.points)
        d = self.points.shape[1]
        x = self.points[self.cells]
        edges = np.swapaxes(x[:, 1:] - x[:, :1], 1, 2)  # (m, d, d), columns are edges
        if d == 1:
            det = edges[:, 0, 0]
            inv = (1.0 / det)[:, None, None]
        else:
            det = edges[:, 0, 0] * edges[:, 1, 1] - edges[:, 0, 1] * edges[:, 1, 0]
            inv = np.empty_like(edges)
            inv[:, 0, 0], inv[:, 1, 1] = edges[:, 1, 1] / det, edges[:, 0, 0] / det
            inv[:, 0, 1], inv[:, 1, 0] = -edges[:, 0, 1] / det, -edges[:, 1, 0] / det
        if np.any(det == 0):
            raise CaseError("mesh", "degenerate element (zero area)")
        self.dim = d
        self.measure = np.abs(det) / (1.0 if d == 1 else 2.0)
        self.grads = np.empty((len(self.cells), d + 1, d))
        self.grads[:, 1:] = inv
        self.grads[:, 0] = -inv.sum(axis=1)
        self._pattern = None
        self._tree = None

    @property
    def area(self):
        """Measure of the meshed silo Ω_h."""
        return float(self.measure.sum())

    @property
    def simplices(self):
        """Vertex coordinates of each cell, shape (m, d + 1, d)."""
        return self.points[self.cells]

    def to_skfem(self):
        """The same mesh as a scikit-fem object (for users' own forms)."""
        import skfem

        kind = skfem.MeshLine1 if self.dim == 1 else skfem.MeshTri1
        return kind(self.points.T.copy(), self.cells.T.copy())

    def locate(self, x, candidates=8, tol=1e-10, outside="raise"):
        """The cell containing each point and its barycentric coordinates there.

        Candidate cells are the ones with the nearest centroids (a k-d tree); a point
        in none of its candidates is tried against three times as many.

        Parameters
        ----------
        x : ndarray, shape (k, d)
        candidates : int
            Nearest cells tried first.
        tol : float
            Barycentric coordinates down to −tol count as inside (points on edges).
        outside : {"raise", "nearest", "mark"}
            A point in no cell (outside Ω_h: beyond the inscribed polygon of a curved
            wall) raises :class:`~siloheap.errors.CaseError`, is given the nearest
            candidate cell with its coordinates clipped to that cell (projected onto
            it), or is marked (cell −1, coordinates NaN).

        Returns
        -------
        cell : ndarray of int, shape (k,)
        bary : ndarray, shape (k, d + 1)
        """
        from scipy.spatial import cKDTree

        x = np.asarray(x, dtype=float).reshape(-1, self.dim)
        if self._tree is None:
            self._tree = cKDTree(self.points[self.cells].mean(axis=1))
        cell = np.full(len(x), -1)
        bary = np.full((len(x), self.cells.shape[1]), np.nan)
        todo = np.arange(len(x))
        for k in (candidates, 3 * candidates):
            if len(todo) == 0:
                break
            k = min(k, len(self.cells))
            _, near = self._tree.query(x[todo], k=k)
            near = near.reshape(len(todo), k)
            origin = self.points[self.cells[near, 0]]  # (n, k, d)
            lam = np.einsum("nkjd,nkd->nkj", self.grads[near][:, :, 1:], x[todo, None, :] - origin)
            lam = np.concatenate([1.0 - lam.sum(axis=2, keepdims=True), lam], axis=2)
            worst = lam.min(axis=2)
            found = worst >= -tol
            hit = found.any(axis=1)
            best = np.where(hit, found.argmax(axis=1), worst.argmax(axis=1))
            rows = np.arange(len(todo))
            take = hit | (outside == "nearest") & (k != candidates or len(self.cells) <= candidates)
            cell[todo[take]] = near[rows[take], best[take]]
            bary[todo[take]] = lam[rows[take], best[take]]
            todo = todo[~take]
        if outside == "nearest":
            clipped = np.clip(bary, 0.0, None)
            bary = clipped / clipped.sum(axis=1, keepdims=True)
        elif outside == "raise" and len(todo):
            raise CaseError("mesh", f"the point {x[todo[0]].tolist()} lies outside the mesh")
        return cell, bary

    def basis_integrals(self):
        """∫ φ_i over Ω_h, shape (n,)."""
        nv = self.cells.shape[1]
        return np.bincount(self.cells.ravel(), np.repeat(self.measure / nv, nv), minlength=self.n)

    def gradient(self, values):
        """Cellwise gradient of a P1 function, shape (m, d)."""
        return np.einsum("mkd,mk->md", self.grads, values[self.cells])

    def to_nodes(self, cell_values):
        """Measure-weighted mean of P0 values around each node, shape (n,)."""
        nv = self.cells.shape[1]
        weights = np.repeat(self.measure, nv)
        num = np.bincount(self.cells.ravel(), weights * np.repeat(cell_values, nv), minlength=self.n)
        den = np.bincount(self.cells.ravel(), weights, minlength=self.n)
        return num / den

    def stiffness(self, weight=None):
        """∫ weight ∇φ_j·∇φ_i with a P0 weight (1 by default), as a CSR matrix (n, n).

        Assembled edge by edge: the rows of a P1 stiffness matrix sum to zero, so its
        diagonal is minus the sum of the edge entries.
        """
        import scipy.sparse as sp

        if self._pattern is None:
            nv = self.cells.shape[1]
            pairs = [(a, b) for a in range(nv) for b in range(a + 1, nv)]
            ends = np.sort(np.concatenate([self.cells[:, [a, b]] for a, b in pairs]), axis=1)
            unique, inverse = np.unique(ends[:, 0] * self.n + ends[:, 1], return_inverse=True)
            self._pattern = (pairs, inverse, unique // self.n, unique % self.n)
        pairs, inverse, first, second = self._pattern
        coef = self.measure if weight is None else self.measure * weight
        local = np.concatenate([coef * np.einsum("md,md->m", self.grads[:, a], self.grads[:, b]) for a, b in pairs])
        edge = np.bincount(inverse, local, minlength=len(first))
        diagonal = -(np.bincount(first, edge, minlength=self.n) + np.bincount(second, edge, minlength=self.n))
        nodes = np.arange(self.n)
        rows = np.concatenate([first, second, nodes])
        cols = np.concatenate([second, first, nodes])
        return sp.csr_matrix((np.concatenate([edge, edge, diagonal]), (rows, cols)), shape=(self.n, self.n))


class MeshBoundary:
    """The boundary facets of a mesh of a silo, each labelled with the part of ∂Ω it lies on.

    Parameters
    ----------
    parts : tuple of siloheap.problem.boundary.BoundaryPart
        The silo's :meth:`~siloheap.problem.domains.Silo.boundary_parts`.
    facets : ndarray of int, shape (k, d)
        Nodes of each boundary facet: the two ends of an edge in 2D, the node in 1D.
    label : ndarray of int, shape (k,)
        Position of each facet's part in ``parts``.
    """

    def __init__(self, parts, facets, label):
        self.parts = tuple(parts)
        self.facets = np.asarray(facets, dtype=np.int64)
        self.label = np.asarray(label, dtype=np.int64)

    def __len__(self):
        return len(self.label)


def boundary_facets(cells):
    """The facets of a simplicial mesh that belong to one cell only: its boundary.

    Parameters
    ----------
    cells : ndarray of int, shape (m, d + 1)

    Returns
    -------
    ndarray of int, shape (k, d)
        Sorted node indices of each boundary facet (edges in 2D, nodes in 1D).
    """
    cells = np.asarray(cells, dtype=np.int64)
    nv = cells.shape[1]
    faces = np.sort(np.concatenate([np.delete(cells, a, axis=1) for a in range(nv)]), axis=1)
    n = int(cells.max()) + 1
    key = faces[:, 0] * n + faces[:, -1]  # a facet has one node in 1D, two in 2D
    unique, count = np.unique(key, return_counts=True)
    return np.column_stack([unique // n, unique % n])[count == 1][:, -faces.shape[1]:]


def _labelled(silo, points, facets, tol):
    """A MeshBoundary whose facets get the silo's part nearest to their midpoints (within tol)."""
    parts = silo.boundary_parts()
    label, distance = nearest_part(parts, points[facets].mean(axis=1))
    if len(distance) and distance.max() > tol:
        worst = int(np.argmax(distance))
        raise CaseError("mesh", f"a boundary edge at {points[facets[worst]].mean(axis=0).tolist()} lies on no wall")
    return MeshBoundary(parts, facets, label)


def mesh_silo(silo, h, grid=None):
    """A P1 mesh of the silo with size about h.

    Parameters
    ----------
    silo : siloheap.domains.Silo
    h : float
    grid : siloheap.discretisations.grid.Grid, optional
        The evolution's grid of the same h, reused for the grid-aligned meshes
        when its nodes are the lattice (its vertex layout).

    Returns
    -------
    Mesh
        With its :class:`MeshBoundary`.
    """
    from .. import schema

    h = schema.number(h, "grid.h")
    from . import memory

    # A mesh of mean edge h has about 2|Ω|/(√3 h²) nodes in 2D (|Ω|/h in 1D).
    nodes = silo.area / h if silo.dim == 1 else 2 * silo.area / (np.sqrt(3) * h * h)
    memory.check(nodes, memory.MESH_BYTES_PER_NODE, "the mesh")
    if silo.dim == 1 or silo.grid_aligned:
        if grid is not None and grid.layout == "vertex":
            axes = grid.axes
        else:
            axes = lattice_axes(silo, h)
        if silo.dim == 1:
            x = axes[0]
            n = len(x)
            facets = np.array([[0], [n - 1]])
            boundary = MeshBoundary(silo.boundary_parts(), facets, [0, 1])
            return Mesh(x[:, None].copy(), np.column_stack([np.arange(n - 1), np.arange(1, n)]), boundary)
        if _on_lattice(silo, axes):
            points, index, shape = _lattice_nodes(silo, axes)
            cells = courant_cells(shape, index)
            tol = silo.diameter * ON_BOUNDARY_RTOL
            return Mesh(points, cells, _labelled(silo, points, boundary_facets(cells), tol))
    return _triangle_mesh(silo, h)


def _on_lattice(silo, axes):
    """Whether every wall line of a grid-aligned silo is a line of the lattice ``axes``."""
    for x, lines in zip(axes, silo.wall_lines()):
        h = x[1] - x[0]
        for line in lines:
            at = (line - x[0]) / h
            m = int(round(at))
            if abs(at - m) > DIVIDE_RTOL * max(1.0, at) or not 0 <= m < len(x):
                return False
    return True


def _lattice_nodes(silo, axes):
    """The lattice nodes in the closed silo: points (n, 2), their flat indices, the lattice shape."""
    X, Y = np.meshgrid(axes[0], axes[1])
    nodes = np.column_stack([X.ravel(), Y.ravel()])
    index = np.flatnonzero(silo.contains(nodes))
    return nodes[index], index, (len(axes[1]), len(axes[0]))


def courant_triangulation(grid):
    """Courant triangulation of the grid squares whose four corners are active.

    Returns
    -------
    points : ndarray, shape (n, 2)
        The active grid nodes, in the grid's order (``grid.points``).
    cells : ndarray of int, shape (m, 3)
        Counter-clockwise triangles; each square gives (SW, SE, NE) and (SW, NE, NW).
    """
    return grid.points.copy(), courant_cells(grid.shape, grid.index)


def courant_cells(shape, index):
    """The Courant triangles over the active nodes of a grid layout.

    Parameters
    ----------
    shape : (Ny, Nx)
    index : ndarray of int, shape (n,)
        Flat indices of the active nodes; the triangles number them 0..n−1.

    Returns
    -------
    ndarray of int, shape (m, 3)
    """
    ny, nx = shape
    number = np.full(ny * nx, -1, dtype=np.int64)
    number[index] = np.arange(len(index))
    number = number.reshape(ny, nx)
    sw, se = number[:-1, :-1], number[:-1, 1:]
    nw, ne = number[1:, :-1], number[1:, 1:]
    full = (sw >= 0) & (se >= 0) & (nw >= 0) & (ne >= 0)
    sw, se, nw, ne = sw[full], se[full], nw[full], ne[full]
    return np.concatenate([np.column_stack([sw, se, ne]), np.column_stack([sw, ne, nw])])


def _triangle_mesh(silo, h):
    """Triangle's quality mesh; each wall segment carries its part's position + 1 as marker."""
    validate.check_features(silo, h)
    loops = silo.boundary_loops(h)
    vertices, segments, start = [], [], 0
    for loop in loops:
        k = len(loop)
        vertices.append(loop)
        idx = start + np.arange(k)
        segments.append(np.column_stack([idx, np.roll(idx, -1)]))
        start += k
    geometry = {"vertices": np.concatenate(vertices), "segments": np.concatenate(segments)}
    parts = silo.boundary_parts()
    # A chord of a curved wall lies within h of it (its sagitta is about h²/8 over the radius).
    label, _ = nearest_part(parts, geometry["vertices"][geometry["segments"]].mean(axis=1))
    # Markers from 1: Triangle gives marker 1 to unmarked boundary segments, 0 to interior edges.
    geometry["segment_markers"] = (label + 1).astype(np.int32)
    holes = silo.hole_points()
    if len(holes):
        geometry["holes"] = holes
    size = silo.span
    scale = 1.0 if UNSCALED_SIZES[0] <= size <= UNSCALED_SIZES[1] else 2.0 ** math.floor(math.log2(size))
    if scale != 1.0:
        geometry["vertices"] = geometry["vertices"] / scale
        if len(holes):
            geometry["holes"] = geometry["holes"] / scale
    max_area = AREA_FACTOR * np.sqrt(3.0) / 4.0 * (h / scale) ** 2
    # Fixed-point notation: Triangle would read the "e" of 1e-05 as its -e switch.
    out = _triangulate(geometry, f"pq{MIN_ANGLE:g}a{max_area:.17f}Q", h)
    boundary = MeshBoundary(parts, np.sort(out["segments"], axis=1), out["segment_markers"].ravel() - 1)
    return Mesh(out["vertices"] * scale, out["triangles"].astype(np.int64), boundary)


def _triangulate(geometry, switches, h):
    """triangle.triangulate with its C-level output caught; a failure is one CaseError naming ``silo``."""
    import triangle

    with captured_stdout() as said:
        try:
            out = triangle.triangulate(geometry, switches)
        except Exception as exc:  # Triangle's own failure ("Triangulation failed", ...)
            failure = str(exc) or type(exc).__name__
        else:
            failure = None
    if failure is None and ("triangles" not in out or len(out["triangles"]) == 0):
        failure = "no triangles"
    if failure is not None:
        told = " ".join(" ".join(said).split())
        detail = f"{failure}" + (f" ({told[:200]})" if told else "")
        raise CaseError("silo", f"the mesher (Triangle) cannot mesh this silo at h = {h:g}: {detail}")
    return out


