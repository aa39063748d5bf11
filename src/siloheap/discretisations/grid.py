"""The Cartesian grid of the finite-difference evolution, masked to the silo, with its boundary faces.

A node is *active* when it lies in the closed silo, and owns a control volume; the
discrete silo is the union of the control volumes, and mass, poured mass and c are
all measured on it (docs/method.md §5). Two layouts:

* ``"vertex"`` — nodes at ``lower + h·(i, j)``, control volumes the dual cells
  ``[x_i − h/2, x_i + h/2] × [y_j − h/2, y_j + h/2]`` clipped to the bounding box:
  half a cell on a wall of the box, a quarter in a corner. On a silo that is its
  own box (interval, rectangle) h must divide the box, the walls carry nodes, and the
  discrete silo is Ω. On a silo whose walls are not grid lines (disk, ellipse,
  annulus, polygon) the grid is the smallest one of spacing h that covers the box,
  centred on it; the control volumes of the active nodes form a staircase, whose
  area approximates |Ω| to first order in h.
* ``"cell"`` — on a grid-aligned silo with walls inside its box (the L-shape): nodes
  at the cell centres ``lower + h·(i + ½, j + ½)``, control volumes the whole cells,
  and h must divide the distance between any two wall lines, so that every wall is
  a cell face and the discrete silo is Ω exactly. (Dual cells on such walls would be
  half cells that the separable coefficients of the grid kernel cannot describe;
  the vertex layout's full cells stick out of Ω by h/2 along the notch.)

The faces between an active node and an inactive or missing one are walls (no flux);
:class:`GridFaces` lists them with the part of the silo's boundary each lies on.

Arrays on the grid have shape (Ny, Nx), x varying fastest; a 1D grid has Ny = 1.
"""

from functools import cached_property

import numpy as np

from .. import schema
from ..errors import CaseError
from ..problem.boundary import ON_BOUNDARY_RTOL, nearest_part
from . import memory
from .boundary import BoundaryFaces

__all__ = ["Grid", "GridFaces", "LAYOUTS", "grid_layout", "lattice_axes"]

#: Relative tolerance accepted when checking that h divides the silo's extent.
DIVIDE_RTOL = 1e-9
#: The silo must span at least this many cells along each axis.
MIN_CELLS = 2
#: The grid's layouts: nodes on the lattice lower + h·i, or at the centres of its cells.
LAYOUTS = ("vertex", "cell")


def grid_layout(silo):
    """The silo's grid layout: ``"cell"`` on a grid-aligned silo with a wall inside its box, else ``"vertex"``."""
    if silo.grid_aligned and any(len(lines) > 2 for lines in silo.wall_lines()):
        return "cell"
    return "vertex"


def _cells(extent, h):
    """The number of cells of spacing h nearest to extent, and whether it fits to DIVIDE_RTOL."""
    cells = extent / h
    n = int(round(cells))
    return cells, n, abs(cells - n) <= DIVIDE_RTOL * max(1.0, cells)


def _refuse(k, extent, cells, divides):
    """The one-line refusal of a spacing that does not divide a grid-aligned extent, or spans too few cells."""
    if not divides:
        raise CaseError("grid.h", f"must divide the silo's extent {extent:g} along axis {k} (got {cells:.6g} cells)")
    raise CaseError("grid.h", f"too coarse: the silo spans only {cells:.6g} cells along axis {k}")


def lattice_axes(silo, h):
    """The node lattice ``lower + h·i`` along each axis (the vertex layout's nodes).

    On a grid-aligned silo h must divide the bounding box (the last node is then the
    box's upper corner exactly); on any other silo the lattice is the smallest one of
    spacing h that covers the box, centred on it.

    Returns
    -------
    list of ndarray
        The node coordinates along x (Nx,) and, in 2D, y (Ny,).

    Raises
    ------
    CaseError
        ``grid.h`` does not divide a grid-aligned silo's box, or the box spans fewer
        than :data:`MIN_CELLS` cells.
    """
    lower, upper = silo.bounds()
    axes = []
    for k in range(silo.dim):
        extent = upper[k] - lower[k]
        cells, n, divides = _cells(extent, h)
        start = lower[k]
        if not divides:
            if silo.grid_aligned:
                _refuse(k, extent, cells, divides)
            n = int(np.ceil(cells))
            start = lower[k] - 0.5 * (n * h - extent)
        if n < MIN_CELLS:
            _refuse(k, extent, cells, True)
        x = start + h * np.arange(n + 1)
        if divides:
            x[-1] = upper[k]
        axes.append(x)
    return axes


def _cell_faces(silo, h):
    """The cell faces along each axis of the cell layout, every wall line among them exactly."""
    lower, upper = silo.bounds()
    faces = []
    for k, lines in enumerate(silo.wall_lines()):
        extent = upper[k] - lower[k]
        cells, n, divides = _cells(extent, h)
        if not divides or n < MIN_CELLS:
            _refuse(k, extent, cells, divides)
        x = lower[k] + h * np.arange(n + 1)
        for line in lines:
            at, m, fits = _cells(line - lower[k], h)
            if not fits:
                raise CaseError(
                    "grid.h",
                    f"must divide the distance {line - lower[k]:g} from the silo's wall at {'xy'[k]} = {lower[k]:g} to "
                    f"its wall at {'xy'[k]} = {line:g} (got {at:.6g} cells): every wall must be a cell face",
                )
            x[m] = line
        faces.append(x)
    return faces


class Grid:
    """Masked Cartesian grid over a silo.

    Parameters
    ----------
    silo : siloheap.domains.Silo
    h : float
        Grid spacing; on a grid-aligned silo it must divide the extent of the
        silo's bounding box (in the cell layout, the distances between its walls).

    Attributes
    ----------
    h : float
    layout : {"vertex", "cell"}
        Nodes on the lattice or at the centres of its cells (:func:`grid_layout`).
    axes : list of ndarray
        Node coordinates along x (Nx,) and, in 2D, y (Ny,).
    shape : tuple
        (Ny, Nx).
    mask : ndarray of bool, shape (Ny, Nx)
        Active nodes (inside the closed silo).
    bounds : list of (lo, hi)
        Control-volume edges along x and y, each shape (N_axis,); in 1D the y
        "edges" are (0, 1) so that volumes are lengths.
    volume : ndarray, shape (Ny, Nx)
        Control-volume measure of each node, zero at inactive nodes.
    index : ndarray of int, shape (n,)
        Flat (row-major) indices of the active nodes.
    points : ndarray, shape (n, d)
        Coordinates of the active nodes.
    """

    def __init__(self, silo, h):
        self.silo = silo
        self.h = schema.number(h, "grid.h")
        self.dim = silo.dim
        self.layout = grid_layout(silo)
        lower, upper = silo.bounds()
        memory.check(float(np.prod((upper - lower) / self.h + 1)), memory.GRID_BYTES_PER_NODE, "the grid")
        self.axes, self.bounds = [], []
        if self.layout == "vertex":
            for x in lattice_axes(silo, self.h):
                self.axes.append(x)
                self.bounds.append((np.maximum(x - self.h / 2, x[0]), np.minimum(x + self.h / 2, x[-1])))
        else:
            for faces in _cell_faces(silo, self.h):
                self.axes.append(0.5 * (faces[:-1] + faces[1:]))
                self.bounds.append((faces[:-1], faces[1:]))
        if self.dim == 1:
            self.bounds.append((np.zeros(1), np.ones(1)))
        nx = len(self.axes[0])
        ny = len(self.axes[1]) if self.dim == 2 else 1
        self.shape = (ny, nx)
        self.extents = [hi - lo for lo, hi in self.bounds]
        self.mask = silo.contains(self.nodes()).reshape(self.shape)
        self.volume = np.outer(self.extents[1], self.extents[0]) * self.mask
        self.index = np.flatnonzero(self.mask)
        self.points = self.nodes()[self.index]
        self._check_connected()

    def nodes(self):
        """Coordinates of all nodes, active or not, shape (Ny·Nx, d)."""
        if self.dim == 1:
            return self.axes[0][:, None]
        X, Y = np.meshgrid(self.axes[0], self.axes[1])
        return np.column_stack([X.ravel(), Y.ravel()])

    @property
    def n_active(self):
        """Number of active nodes."""
        return len(self.index)

    @cached_property
    def area(self):
        """Measure of the discrete silo: the sum of the control volumes."""
        return float(self.volume.sum())

    @cached_property
    def boundary(self):
        """The faces of the control volumes on the discrete silo's boundary (:class:`GridFaces`)."""
        return GridFaces(self)

    def to_nodes(self, field):
        """Values of a grid array (Ny, Nx) at the active nodes, shape (n,)."""
        return np.asarray(field).reshape(-1)[self.index]

    def from_nodes(self, values, fill=np.nan):
        """Grid array (Ny, Nx) from values at the active nodes; `fill` elsewhere."""
        out = np.full(self.shape[0] * self.shape[1], fill, dtype=float)
        out[self.index] = values
        return out.reshape(self.shape)

    def _check_connected(self):
        if self.n_active == 0:
            raise CaseError("grid.h", "too coarse: no grid node lies inside the silo")
        if self.dim == 1:
            return
        from scipy import ndimage

        _, pieces = ndimage.label(self.mask)
        if pieces > 1:
            raise CaseError(
                "grid.h", f"too coarse for the silo: its grid nodes fall apart into {pieces} separate pieces"
            )


class GridFaces(BoundaryFaces):
    """The boundary faces of a grid: every face of an active node's control volume whose neighbour
    across it is inactive or missing, with the part of the silo's boundary it lies on.

    A face lies on ∂Ω itself (``on_wall``: a side of the box in the vertex layout, any
    wall in the cell layout) or is a step of the staircase of a silo whose walls are
    not grid lines; a step gets the label of the part nearest to its midpoint. Faces
    are ordered by node, then axis, then side.

    Parameters
    ----------
    grid : Grid

    Attributes
    ----------
    node : ndarray of int, shape (k,)
        Position of the face's node among the active nodes (``grid.points``).
    flat : ndarray of int, shape (k,)
        Its flat index in the grid's arrays.
    axis : ndarray of int, shape (k,)
        0 for a face x = const, 1 for y = const.
    side : ndarray of int, shape (k,)
        −1 on the node's lower side, +1 on its upper side (the outward normal is
        ``side`` times the axis' unit vector).
    on_wall : ndarray of bool, shape (k,)
        The face's midpoint lies on ∂Ω (to :data:`~siloheap.problem.boundary.ON_BOUNDARY_RTOL`).
    parts, label, midpoint, length, normal
        See :class:`~siloheap.discretisations.boundary.BoundaryFaces`.
    """

    def __init__(self, grid):
        ny, nx = grid.shape
        mask = grid.mask
        lo = [b[0] for b in grid.bounds[: grid.dim]]
        hi = [b[1] for b in grid.bounds[: grid.dim]]
        centre = [0.5 * (a + b) for a, b in zip(lo, hi)]
        flat, axis, side, mid, length = [], [], [], [], []
        rows, cols = np.indices(grid.shape)
        for k in range(grid.dim):
            along = 1 - k  # the array axis of this coordinate: x varies along columns
            for sign in (-1, 1):
                beyond = np.zeros_like(mask)
                inner = [slice(None)] * 2
                outer = [slice(None)] * 2
                inner[along] = slice(0, mask.shape[along] - 1) if sign > 0 else slice(1, None)
                outer[along] = slice(1, None) if sign > 0 else slice(0, mask.shape[along] - 1)
                beyond[tuple(inner)] = mask[tuple(outer)]
                face = mask & ~beyond
                j, i = rows[face], cols[face]
                index = (i, j)
                at = np.empty((len(i), grid.dim))
                for m in range(grid.dim):
                    at[:, m] = (hi[m] if sign > 0 else lo[m])[index[m]] if m == k else centre[m][index[m]]
                flat.append(j * nx + i)
                axis.append(np.full(len(i), k))
                side.append(np.full(len(i), sign))
                mid.append(at)
                length.append(np.ones(len(i)) if grid.dim == 1 else grid.extents[1 - k][index[1 - k]])
        flat, axis, side = np.concatenate(flat), np.concatenate(axis), np.concatenate(side)
        mid, length = np.concatenate(mid), np.concatenate(length)
        order = np.lexsort((side, axis, flat))
        self.flat, self.axis, self.side = flat[order], axis[order], side[order]
        self.node = np.searchsorted(grid.index, self.flat)
        mid, length = mid[order], length[order]
        normal = np.zeros_like(mid)
        normal[np.arange(len(mid)), self.axis] = self.side
        parts = grid.silo.boundary_parts()
        label, distance = nearest_part(parts, mid) if len(mid) else (np.zeros(0, dtype=np.int64), np.zeros(0))
        self.on_wall = distance <= grid.silo.diameter * ON_BOUNDARY_RTOL
        super().__init__(parts, label, mid, length, normal)
