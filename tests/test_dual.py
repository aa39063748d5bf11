"""Median-dual control volumes (docs/mesh-evolution.md): volumes, transmissibilities, faces, sectors.

The properties checked are identities of P1 finite elements on any triangulation:
|C_i| = ∫ φ_i, T_ij = −∫ ∇φ_i·∇φ_j, and the integrated normal of the dual face between i and j
in a triangle K is |K|(∇φ_j − ∇φ_i)/3; and the reduction to the Cartesian grid on a Courant
triangulation.
"""

import numpy as np
import pytest

import siloheap as sh
from siloheap.discretisations.dual import DEGENERATE_TOL, DualMesh
from siloheap.discretisations.grid import Grid
from siloheap.discretisations.mesh import courant_triangulation, mesh_silo
from siloheap.errors import CaseError

ROUNDOFF = 1e-13

SILOS = {
    "disk": sh.Disk(1.0, (0.2, 0.1)),
    "annulus": sh.Annulus(1.0, 0.35),
    "ellipse": sh.Ellipse((1.0, 0.5)),
    "polygon": sh.Polygon([[0, 0], [1, 0], [1, 1], [0.5, 0.4], [0, 1]]),
}


@pytest.fixture(scope="module", params=list(SILOS))
def triangle_mesh(request):
    """Triangle's quality mesh of each curved or non-convex silo, h = 0.1."""
    mesh = mesh_silo(SILOS[request.param], 0.1)
    return mesh, DualMesh.from_mesh(mesh)


def _courant(size=(1.0, 0.5), h=0.1):
    grid = Grid(sh.Rectangle(size), h)
    points, cells = courant_triangulation(grid)
    return grid, DualMesh(points, cells)


def _owner(dual):
    return np.repeat(np.arange(dual.n_nodes), np.diff(dual.slot_ptr))


def test_volumes_are_the_lumped_mass_and_sum_to_the_mesh_area(triangle_mesh):
    """|C_i| = ∫ φ_i (a third of each triangle) and Σ |C_i| = |Ω_h|, to round-off."""
    mesh, dual = triangle_mesh
    np.testing.assert_allclose(dual.volume, mesh.basis_integrals(), rtol=ROUNDOFF)
    assert dual.area == pytest.approx(mesh.area, rel=ROUNDOFF)
    assert dual.volume.sum() == pytest.approx(mesh.area, rel=ROUNDOFF)


def test_courant_volumes_are_the_grid_control_volumes_except_at_the_corners():
    """On the Courant triangulation of a rectangle grid |C_i| = h² inside and h²/2 on a side, as the
    grid's [x_i ± h/2] × [y_i ± h/2] clipped to the rectangle. The corners differ: a corner lies in 2
    triangles (SW, NE: |C| = h²/3) or 1 (SE, NW: h²/6), not h²/4; the four still add up to h²."""
    h = 0.1
    grid, dual = _courant(h=h)
    grid_volume = grid.to_nodes(grid.volume)
    x, y = dual.points.T
    corner = (np.isclose(x, 0) | np.isclose(x, 1)) & (np.isclose(y, 0) | np.isclose(y, 0.5))
    np.testing.assert_allclose(dual.volume[~corner], grid_volume[~corner], rtol=ROUNDOFF)
    sw_ne = corner & (np.isclose(x, 0) == np.isclose(y, 0))
    np.testing.assert_allclose(dual.volume[sw_ne], h * h / 3, rtol=ROUNDOFF)
    np.testing.assert_allclose(dual.volume[corner & ~sw_ne], h * h / 6, rtol=ROUNDOFF)
    assert dual.volume[corner].sum() == pytest.approx(grid_volume[corner].sum(), rel=ROUNDOFF)


def test_transmissibility_is_minus_the_p1_stiffness(triangle_mesh):
    """T_ij = ½ Σ cot θ = −K_ij, the off-diagonal of the P1 stiffness matrix, to round-off; Triangle's
    quality meshes are Delaunay, T ≥ 0 on every edge (measured min T at h = 0.1: 5e-4 to 1e-3, and 0 on
    one interior edge of the polygon's mesh, whose four nodes lie on a circle)."""
    mesh, dual = triangle_mesh
    K = mesh.stiffness()
    off = np.asarray(K[dual.edges[:, 0], dual.edges[:, 1]]).ravel()
    np.testing.assert_allclose(dual.transmissibility, -off, atol=ROUNDOFF)
    assert dual.transmissibility.min() >= 0 and len(dual.clipped) == 0


def test_courant_transmissibility_is_the_five_point_stencil():
    """Courant triangulation: T = 1 on interior grid edges, ½ on wall edges, 0 on the diagonals (two right
    angles opposite), which have no slot: each node's slots are its grid neighbours."""
    grid, dual = _courant()
    e = dual.edges
    d = dual.points[e[:, 1]] - dual.points[e[:, 0]]
    diagonal = (np.abs(d) > 1e-9).all(axis=1)
    assert np.all(dual.transmissibility[diagonal] == 0.0)
    np.testing.assert_allclose(dual.transmissibility[~diagonal & dual.wall_edge], 0.5, rtol=ROUNDOFF)
    np.testing.assert_allclose(dual.transmissibility[~diagonal & ~dual.wall_edge], 1.0, rtol=ROUNDOFF)
    assert not diagonal[dual.slot_edge].any()
    # interior nodes: 4 slots; sides: 3; corners: 2
    counts = np.bincount(np.diff(dual.slot_ptr))
    nx, ny = grid.shape[1], grid.shape[0]
    assert counts[4] == (nx - 2) * (ny - 2) and counts[3] == 2 * (nx - 2 + ny - 2) and counts[2] == 4


def test_dual_faces_are_the_p1_fluxes_and_close_the_cells(triangle_mesh):
    """The dual face's integrated normal is Σ_K |K|(∇φ_j − ∇φ_i)/3, so a constant field g has the flux
    g·ν_ij; around an interior node the faces close (Σ_j ν_ij = 0), around a wall node they balance the
    two half wall edges; and Σ_j T_ij (u_j − u_i) = 0 for linear u at interior nodes (consistency)."""
    mesh, dual = triangle_mesh
    n = dual.n_nodes
    cells = mesh.cells
    expected = np.zeros_like(dual.face_normal)
    key = dual.edges[:, 0] * n + dual.edges[:, 1]
    for a in range(3):
        for b in range(3):
            if a == b:
                continue
            i, j = cells[:, a], cells[:, b]
            forward = i < j
            row = np.searchsorted(key, i[forward] * n + j[forward])
            nu = mesh.measure[forward, None] * (mesh.grads[forward, b] - mesh.grads[forward, a]) / 3.0
            np.add.at(expected, row, nu)
    scale = np.abs(dual.face_normal).max()
    np.testing.assert_allclose(dual.face_normal, expected, atol=ROUNDOFF * scale)
    out = np.zeros((n, 2))
    np.add.at(out, dual.edges[:, 0], dual.face_normal)
    np.add.at(out, dual.edges[:, 1], -dual.face_normal)
    np.testing.assert_allclose(out[~dual.wall_node], 0.0, atol=ROUNDOFF * scale)
    # At a wall node the outward integral of n over the wall part of ∂C_i is half of each wall edge's
    # outward normal |e| n_e; with the faces it must make zero.
    wall = dual.edges[dual.wall_edge]
    d = dual.points[wall[:, 1]] - dual.points[wall[:, 0]]
    normal = np.column_stack([d[:, 1], -d[:, 0]])
    centroid = _wall_triangle_centroids(mesh, dual)
    mid = 0.5 * (dual.points[wall[:, 0]] + dual.points[wall[:, 1]])
    normal *= np.sign(np.einsum("ed,ed->e", normal, mid - centroid))[:, None]
    np.add.at(out, wall[:, 0], 0.5 * normal)
    np.add.at(out, wall[:, 1], 0.5 * normal)
    np.testing.assert_allclose(out, 0.0, atol=ROUNDOFF * scale)
    u = dual.points @ np.array([0.3, -0.7])
    e = dual.edges
    flux = dual.transmissibility * (u[e[:, 1]] - u[e[:, 0]])
    net = np.bincount(e[:, 0], flux, minlength=n) - np.bincount(e[:, 1], flux, minlength=n)
    np.testing.assert_allclose(net[~dual.wall_node], 0.0, atol=ROUNDOFF)


def _wall_triangle_centroids(mesh, dual):
    """The centroid of the one triangle next to each wall edge, shape (k, 2)."""
    n = dual.n_nodes
    cells = mesh.cells
    key = dual.edges[:, 0] * n + dual.edges[:, 1]
    centroid = np.zeros((len(dual.edges), 2))
    for a, b in ((0, 1), (1, 2), (2, 0)):
        i, j = np.minimum(cells[:, a], cells[:, b]), np.maximum(cells[:, a], cells[:, b])
        centroid[np.searchsorted(key, i * n + j)] = mesh.points[cells].mean(axis=1)
    return centroid[dual.wall_edge]


def _sector_angles(dual):
    owner = _owner(dual)
    s = np.flatnonzero(dual.slot_partner >= 0)
    a = dual.points[dual.slot_node[s]] - dual.points[owner[s]]
    b = dual.points[dual.slot_node[dual.slot_partner[s]]] - dual.points[owner[s]]
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return owner[s], np.arctan2(cross, np.einsum("sd,sd->s", a, b))


def test_sectors_tile_the_angle_around_each_node(triangle_mesh):
    """Each node's sectors are its triangles' angles, merged across T = 0 edges: they add up to 2π at
    an interior node and to the wall's interior angle at a wall node, and the cosines stored are theirs."""
    mesh, dual = triangle_mesh
    owner, angle = _sector_angles(dual)
    assert angle.min() > 0 and angle.max() < np.pi
    total = np.bincount(owner, angle, minlength=dual.n_nodes)
    np.testing.assert_allclose(total[~dual.wall_node], 2 * np.pi, rtol=ROUNDOFF)
    x = mesh.points[mesh.cells]
    corner = np.zeros(dual.n_nodes)
    for a in range(3):
        p, q = x[:, (a + 1) % 3] - x[:, a], x[:, (a + 2) % 3] - x[:, a]
        cos = np.einsum("md,md->m", p, q) / np.linalg.norm(p, axis=1) / np.linalg.norm(q, axis=1)
        np.add.at(corner, mesh.cells[:, a], np.arccos(np.clip(cos, -1, 1)))
    np.testing.assert_allclose(total, corner, rtol=1e-10)
    s = dual.slot_partner >= 0
    np.testing.assert_allclose(dual.slot_cosine[s], np.cos(angle), atol=ROUNDOFF)


def test_courant_sectors_are_the_four_quadrants():
    """Across each Courant diagonal (T = 0: four nodes on a circle) the two 45° sectors merge, so every
    sector is a right angle between grid neighbours: 4 at an interior node, 2 on a side, 1 at a corner;
    A = max |∇φ_i| = √2/h and Λ = max Σ_j T_ij/|C_i| = 4/h² inside (6/h² at the SE and NW corners)."""
    h = 0.1
    grid, dual = _courant(h=h)
    owner, angle = _sector_angles(dual)
    np.testing.assert_allclose(angle, np.pi / 2, rtol=ROUNDOFF)
    assert np.all(dual.slot_cosine == 0.0)
    counts = np.bincount(owner, minlength=dual.n_nodes)
    assert set(counts[~dual.wall_node]) == {4}
    np.testing.assert_allclose(dual.inv_altitude, np.sqrt(2) / h, rtol=1e-12)
    np.testing.assert_allclose(dual.laplacian_rate[~dual.wall_node], 4 / h**2, rtol=1e-12)
    assert dual.laplacian_rate.max() == pytest.approx(6 / h**2, rel=1e-12)


def _kite(opposite):
    """Two triangles on the diagonal (0, 0)–(1, 0) with apexes at (0.5, ±opposite): the angles opposite
    the diagonal are 2 atan(0.5/opposite) each."""
    points = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, opposite], [0.5, -opposite]])
    return points, np.array([[0, 1, 2], [1, 0, 3]])


def test_non_delaunay_edges_are_refused_or_clipped():
    """Apexes at height 0.3: each opposite angle is 2 atan(0.5/0.3) = 118°, the two add up to more than
    π and T = cot(118°) = −0.533 < 0. The mesh is refused with the count and the worst value, or
    with negative="clip" the edge gets T = 0 and is listed; the wall edges keep their T > 0."""
    points, cells = _kite(0.3)
    with pytest.raises(CaseError, match=r"1 edges have negative transmissibility.*T = -0.533"):
        DualMesh(points, cells)
    dual = DualMesh(points, cells, negative="clip")
    diagonal = np.flatnonzero((dual.edges == [0, 1]).all(axis=1))
    np.testing.assert_array_equal(dual.clipped, diagonal)
    assert dual.transmissibility[diagonal] == 0.0
    assert np.all(dual.transmissibility[dual.wall_edge] > 0)


def test_cocircular_edges_have_zero_transmissibility_and_merge_sectors():
    """Apexes at height 0.5: four points on the unit-diameter circle, right angles opposite the diagonal,
    T = 0 to round-off (below DEGENERATE_TOL) and set exactly to 0; at (0, 0) and (1, 0) the two 45°
    sectors merge into one right angle, and the diagonal keeps no slot."""
    points, cells = _kite(0.5)
    dual = DualMesh(points, cells)
    diagonal = np.flatnonzero((dual.edges == [0, 1]).all(axis=1))[0]
    assert dual.degenerate[diagonal] and dual.transmissibility[diagonal] == 0.0
    assert DEGENERATE_TOL > 0
    assert diagonal not in dual.slot_edge
    owner, angle = _sector_angles(dual)
    for node in (0, 1):
        np.testing.assert_allclose(angle[owner == node], [np.pi / 2], rtol=ROUNDOFF)


def test_bad_input_is_refused():
    """A triangle with zero area, a point in no triangle and indices past the points are refused."""
    points = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    with pytest.raises(CaseError, match="belong to no triangle"):
        DualMesh(points, [[0, 1, 2]])
    with pytest.raises(CaseError, match="zero area"):
        DualMesh(points[:3], [[0, 1, 2], [0, 1, 1]])
    with pytest.raises(CaseError, match="does not exist"):
        DualMesh(points[:3], [[0, 1, 3]])


def test_boundary_faces_close_the_wall_cells(triangle_mesh):
    """∮_{∂C_i} n = 0 (the divergence theorem for a constant field): the faces' integrated normals
    ν_ij and, along ∂Ω_h, half of each boundary edge kept by the dual mesh, |e| n_e / 2, add up to zero
    at every node; the boundary edges are the wall edges, each with a label of the silo's parts."""
    mesh, dual = triangle_mesh
    faces = dual.boundary
    np.testing.assert_array_equal(faces.edge, np.flatnonzero(dual.wall_edge))
    np.testing.assert_allclose(np.linalg.norm(faces.normal, axis=1), 1.0, rtol=ROUNDOFF)
    out = np.zeros((dual.n_nodes, 2))
    np.add.at(out, dual.edges[:, 0], dual.face_normal)
    np.add.at(out, dual.edges[:, 1], -dual.face_normal)
    half = 0.5 * faces.length[:, None] * faces.normal
    np.add.at(out, faces.nodes[:, 0], half)
    np.add.at(out, faces.nodes[:, 1], half)
    np.testing.assert_allclose(out, 0.0, atol=ROUNDOFF * np.abs(dual.face_normal).max())
    assert faces.parts == mesh.boundary.parts and set(faces.label) == set(range(len(faces.parts)))
