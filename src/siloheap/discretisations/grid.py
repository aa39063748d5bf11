"""The Cartesian grid of the finite-difference evolution, masked to the silo.

Nodes sit at ``lower + h·(i, j)`` over the silo's bounding box; a node is *active*
when it lies in the closed silo. For a silo whose walls lie on grid lines
(interval, rectangle, L-shape) h must divide the box, so that the walls carry
nodes; for any other silo the walls are not on nodes anyway, and the grid is the
smallest one of spacing h that covers the box, centred on it. Each active node owns a control volume, its dual
cell ``[x_i − h/2, x_i + h/2] × [y_j − h/2, y_j + h/2]`` clipped to the bounding box:
half a cell on a wall of the box, a quarter in a corner (docs/method.md §5). For a silo that
is not a rectangle the control volumes of the active nodes form a staircase; the
faces between an active and an inactive node are walls (no flux). The discrete silo
is the union of the control volumes, and mass, poured mass and c are all measured
on it.

Arrays on the grid have shape (Ny, Nx), x varying fastest; a 1D grid has Ny = 1.
"""

from functools import cached_property

import numpy as np

from .. import schema
from ..errors import CaseError
from . import memory

__all__ = ["Grid"]

#: Relative tolerance accepted when checking that h divides the silo's extent.
DIVIDE_RTOL = 1e-9
#: The silo must span at least this many cells along each axis.
MIN_CELLS = 2


class Grid:
    """Masked Cartesian grid over a silo.

    Parameters
    ----------
    silo : siloheap.domains.Silo
    h : float
        Grid spacing; on a grid-aligned silo it must divide the extent of the
        silo's bounding box.

    Attributes
    ----------
    h : float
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
        lower, upper = silo.bounds()
        memory.check(float(np.prod((upper - lower) / self.h + 1)), memory.GRID_BYTES_PER_NODE, "the grid")
        self.axes, self.bounds = [], []
        for k in range(self.dim):
            extent = upper[k] - lower[k]
            cells = extent / self.h
            n = int(round(cells))
            start, divides = lower[k], abs(cells - n) <= DIVIDE_RTOL * max(1.0, cells)
            if not divides:
                if silo.grid_aligned:
                    raise CaseError(
                        "grid.h", f"must divide the silo's extent {extent:g} along axis {k} (got {cells:.6g} cells)"
                    )
                n = int(np.ceil(cells))
                start = lower[k] - 0.5 * (n * self.h - extent)
            if n < MIN_CELLS:
                raise CaseError("grid.h", f"too coarse: the silo spans only {cells:.6g} cells along axis {k}")
            x = start + self.h * np.arange(n + 1)
            if divides:
                x[-1] = upper[k]
            self.axes.append(x)
            self.bounds.append((np.maximum(x - self.h / 2, x[0]), np.minimum(x + self.h / 2, x[-1])))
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
