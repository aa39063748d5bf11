"""Meshes of silo cross-sections for the finite elements (scikit-fem mesh objects).

* an interval: the nodes of the finite-difference grid (so both methods share nodes);
* a silo whose walls lie on grid lines (rectangle, L-shape): the Courant
  triangulation of the grid cells inside it — every grid square cut by its
  south-west to north-east diagonal — on the same nodes, in the same order, as the
  finite-difference grid (SPEC §6);
* any other silo (disk, ellipse, annulus, polygon): a quality Delaunay mesh by
  Shewchuk's Triangle with wall vertices at most h apart and a mean edge of about h.
  A curved wall becomes the inscribed polygon Ω_h.
"""

import numpy as np

__all__ = ["mesh_silo", "courant_triangulation", "MIN_ANGLE", "AREA_FACTOR"]

#: Smallest angle, in degrees, Triangle is asked to keep.
MIN_ANGLE = 30.0
#: Triangle's largest allowed area, in units of the equilateral triangle of side h.
#: Its quality triangles come out smaller than the bound; with 1.5 their mean edge
#: is h (measured on disks: 1.01 h; without it, 0.82 h).
AREA_FACTOR = 1.5


def mesh_silo(silo, h, grid=None):
    """A P1 mesh of the silo with size about h.

    Parameters
    ----------
    silo : siloheap.domains.Silo
    h : float
    grid : siloheap.grid.Grid, optional
        The case's grid, reused for the grid-aligned meshes.

    Returns
    -------
    skfem.MeshLine1 or skfem.MeshTri1
    """
    import skfem

    if silo.dim == 1 or silo.grid_aligned:
        if grid is None:
            from .grid import Grid

            grid = Grid(silo, h)
        if silo.dim == 1:
            return skfem.MeshLine(grid.axes[0].copy())
        points, cells = courant_triangulation(grid)
        return skfem.MeshTri(points.T.copy(), cells.T.copy())
    return _triangle_mesh(silo, h)


def courant_triangulation(grid):
    """Courant triangulation of the grid squares whose four corners are active.

    Returns
    -------
    points : ndarray, shape (n, 2)
        The active grid nodes, in the grid's order (``grid.points``).
    cells : ndarray of int, shape (m, 3)
        Counter-clockwise triangles; each square gives (SW, SE, NE) and (SW, NE, NW).
    """
    ny, nx = grid.shape
    number = np.full(grid.shape, -1, dtype=np.int64)
    number.reshape(-1)[grid.index] = np.arange(grid.n_active)
    sw, se = number[:-1, :-1], number[:-1, 1:]
    nw, ne = number[1:, :-1], number[1:, 1:]
    full = (sw >= 0) & (se >= 0) & (nw >= 0) & (ne >= 0)
    sw, se, nw, ne = sw[full], se[full], nw[full], ne[full]
    cells = np.concatenate([np.column_stack([sw, se, ne]), np.column_stack([sw, ne, nw])])
    return grid.points.copy(), cells


def _triangle_mesh(silo, h):
    import skfem
    import triangle

    loops = silo.boundary_loops(h)
    vertices, segments, start = [], [], 0
    for loop in loops:
        k = len(loop)
        vertices.append(loop)
        idx = start + np.arange(k)
        segments.append(np.column_stack([idx, np.roll(idx, -1)]))
        start += k
    geometry = {"vertices": np.concatenate(vertices), "segments": np.concatenate(segments)}
    holes = silo.hole_points()
    if len(holes):
        geometry["holes"] = holes
    max_area = AREA_FACTOR * np.sqrt(3.0) / 4.0 * h * h
    # Fixed-point notation: Triangle would read the "e" of 1e-05 as its -e switch.
    out = triangle.triangulate(geometry, f"pq{MIN_ANGLE:g}a{max_area:.17f}Q")
    return skfem.MeshTri(out["vertices"].T.copy(), out["triangles"].T.astype(np.int64).copy())
