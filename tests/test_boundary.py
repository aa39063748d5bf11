"""The silo's boundary as labelled parts, and the labelled boundary faces of every discretisation.

Exact facts used: the perimeters of the shapes — 2(Lx + Ly) for a rectangle, 2πR for a circle,
4a E(1 − b²/a²) for an ellipse (E the complete elliptic integral of the second kind), 4 size for the
L-shape, the sum of the edge lengths for a polygon, two end points for an interval; a grid whose
walls are cell faces, and a triangulation of a polygon, have exactly the silo's walls as boundary,
so their boundary faces add up to each part's length.
"""

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.special import ellipe

import siloheap as sh
from siloheap.discretisations.dual import DualMesh
from siloheap.discretisations.grid import Grid
from siloheap.discretisations.mesh import mesh_silo
from siloheap.errors import CaseError
from siloheap.problem.boundary import Arc, BoundaryPart, Segment
from siloheap.problem.domains import Silo

DOCS = Path(__file__).resolve().parents[1] / "docs" / "case-files.md"
ROUNDOFF = 1e-12

#: Each shape with its exact perimeter (the counting measure of the two ends in 1D).
PERIMETERS = {
    "interval": (sh.Interval(2.0), 2.0),
    "rectangle": (sh.Rectangle((2.0, 0.5)), 5.0),
    "disk": (sh.Disk(0.7, (0.3, -0.2)), 2 * np.pi * 0.7),
    "ellipse": (sh.Ellipse((1.0, 0.4), (0.1, 0.2)), 4 * 1.0 * ellipe(1 - 0.4**2)),
    "annulus": (sh.Annulus(1.0, 0.35), 2 * np.pi * 1.35),
    "lshape": (sh.LShape(2.0), 8.0),
    "polygon": (sh.Polygon([[0, 0], [3, 0], [3, 4]]), 12.0),
}


#: Points inside each 2D shape, off its walls.
INSIDE = {
    "rectangle": [[1.0, 0.25], [1.9, 0.4]],
    "disk": [[0.3, -0.2], [0.8, -0.2]],
    "ellipse": [[0.1, 0.2], [0.9, 0.3]],
    "annulus": [[0.6, 0.0], [0.0, -0.9]],
    "lshape": [[0.5, 0.5], [0.9, 1.8], [1.8, 0.9], [0.99, 0.99]],
    "polygon": [[2.0, 1.0], [2.9, 3.5]],
}


@pytest.mark.parametrize("name", sorted(PERIMETERS))
def test_the_parts_cover_the_boundary(name):
    """The parts' measures add up to the perimeter (exact), every wall vertex of the mesher's loops lies
    on a part, and no interior point does."""
    silo, perimeter = PERIMETERS[name]
    parts = silo.boundary_parts()
    assert len({part.label for part in parts}) == len(parts)
    assert all(part.kind == "wall" for part in parts)
    assert sum(part.measure for part in parts) == pytest.approx(perimeter, rel=ROUNDOFF)
    if silo.dim == 1:
        ends = np.array([[0.0], [silo.length]])
        np.testing.assert_array_equal(silo.boundary_part_of(ends), [0, 1])
        assert silo.boundary_part_of([[0.3]])[0] == -1
        return
    on_wall = np.concatenate(silo.boundary_loops(0.05))
    assert np.all(silo.boundary_part_of(on_wall) >= 0)
    inside = np.array(INSIDE[name])
    assert silo.contains(inside).all() and np.all(silo.boundary_part_of(inside) == -1)


def test_the_parts_and_their_labels_by_coordinates():
    """Labels name the walls: the L-shape's notch, the annulus's column, a polygon's edge i from the
    given vertex i to i + 1 whatever the orientation given."""
    lshape = sh.LShape(1.0)
    labels = [p.label for p in lshape.boundary_parts()]
    where = {"notch_left": [0.5, 0.8], "notch_bottom": [0.7, 0.5], "top": [0.2, 1.0], "right": [1.0, 0.3],
             "bottom": [0.6, 0.0], "left": [0.0, 0.9]}  # fmt: skip
    for label, point in where.items():
        assert labels[lshape.boundary_part_of([point])[0]] == label
    annulus = sh.Annulus(1.0, 0.3, (1.0, 1.0))
    assert annulus.boundary_part_of([[1.3, 1.0], [1.0, 0.0]]).tolist() == [1, 0]
    given = [[0, 0], [0, 1], [1, 1], [1, 0]]  # clockwise: stored reversed, labelled as given
    clockwise = sh.Polygon(given)
    for i, part in enumerate(clockwise.boundary_parts()):
        assert part.label == f"edge_{i}"
        assert part.geometry == Segment(tuple(map(float, given[i])), tuple(map(float, given[(i + 1) % 4])))
    assert clockwise.params()["vertices"] == given
    assert Silo.from_table(clockwise.params(), "silo") == clockwise


def test_arcs_by_polar_angle():
    """An arc of polar angles [a, b] on a circle has length R (b − a) in radians, holds the points of
    those angles only; two arcs that split the ellipse add up to its perimeter."""
    arc = Arc((1.0, 0.0), (2.0, 2.0), (-45.0, 90.0))
    assert arc.measure == pytest.approx(2.0 * np.radians(135.0), rel=ROUNDOFF)
    theta = np.radians([-30.0, 0.0, 80.0, 120.0, 200.0])
    points = np.array([1.0, 0.0]) + 2.0 * np.column_stack([np.cos(theta), np.sin(theta)])
    part = BoundaryPart("gate", arc)
    assert part.holds(points, 1e-12).tolist() == [True, True, True, False, False]
    ellipse = sh.Ellipse((1.0, 0.4))
    halves = [Arc((0.0, 0.0), (1.0, 0.4), (30.0, 130.0)), Arc((0.0, 0.0), (1.0, 0.4), (130.0, 390.0))]
    assert sum(a.measure for a in halves) == pytest.approx(ellipse.boundary_parts()[0].measure, rel=ROUNDOFF)
    with pytest.raises(CaseError, match=r"^boundary\.angles"):
        Arc((0.0, 0.0), (1.0, 1.0), (10.0, 400.0))


def _documented_parts():
    """Backticked labels in the 'boundary parts' column of the silo table of docs/case-files.md."""
    text = DOCS.read_text(encoding="utf-8")
    part = text.split("## `[silo]`", 1)[1].split("\n## ", 1)[0]
    rows, body = {}, False
    for line in part.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        body = body or cells[0].startswith("---")  # rows below the table's header
        if body and len(cells) == 4 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = re.findall(r"`([a-z_]+)`", cells[3])
    return rows


def test_the_documented_labels_are_the_code_labels():
    """docs/case-files.md names each shape's parts in the code's order (a polygon's as edge_i)."""
    documented = _documented_parts()
    assert set(documented) == set(Silo.registry)
    for name, (silo, _) in PERIMETERS.items():
        labels = [part.label for part in silo.boundary_parts()]
        if name == "polygon":
            assert documented[name] == ["edge_i"] and labels == [f"edge_{i}" for i in range(len(labels))]
        else:
            assert documented[name] == labels, name


GRIDS = {
    "rectangle": (sh.Rectangle((1.0, 0.5)), 0.1),
    "lshape": (sh.LShape(1.0), 0.05),
    "interval": (sh.Interval(1.0), 0.1),
}


@pytest.mark.parametrize("name", sorted(GRIDS))
def test_grid_faces_are_the_walls(name):
    """On a grid whose walls are its faces (half cells on a box, the L-shape's cell layout) every boundary
    face lies on the wall it is labelled with, its normal points out of Ω, and the faces of each part add
    up to the part's length."""
    silo, h = GRIDS[name]
    grid = Grid(silo, h)
    faces = grid.boundary
    assert faces.on_wall.all()
    for k, part in enumerate(faces.parts):
        on = faces.label == k
        assert part.holds(faces.midpoint[on], 1e-12).all()
        assert faces.length[on].sum() == pytest.approx(part.measure, rel=ROUNDOFF)
    outside = faces.midpoint + 1e-6 * faces.normal
    assert not silo.contains(outside, tol=0.0).any()
    assert np.all(grid.mask.ravel()[faces.flat]) and np.array_equal(grid.index[faces.node], faces.flat)


def test_grid_faces_by_coordinates():
    """A few faces checked by hand: on the L-shape at h = 0.1 the cell (0.45, 0.75) has its east face on the
    notch's left wall, the cell (0.75, 0.45) its north face on the notch's floor; on a rectangle the node
    (0, 0) has two faces, left and bottom."""
    grid = Grid(sh.LShape(1.0), 0.1)
    faces = grid.boundary
    labels = faces.labels
    for point, axis, side, label in [((0.45, 0.75), 0, 1, "notch_left"), ((0.75, 0.45), 1, 1, "notch_bottom")]:
        node = np.flatnonzero(np.all(np.isclose(grid.points, point), axis=1))[0]
        face = np.flatnonzero((faces.node == node) & (faces.axis == axis) & (faces.side == side))
        assert len(face) == 1 and labels[face[0]] == label
        np.testing.assert_allclose(faces.midpoint[face[0]], np.array(point) + 0.05 * np.eye(2)[axis], atol=1e-15)
    rect = Grid(sh.Rectangle((1.0, 0.5)), 0.1)
    corner = rect.boundary.node == 0
    assert sorted(rect.boundary.labels[corner]) == ["bottom", "left"]
    np.testing.assert_allclose(rect.boundary.length[corner], [0.05, 0.05], rtol=1e-15)


def test_staircase_faces_take_the_nearest_part():
    """A disk and an annulus on the grid: the staircase faces lie within h of the part they are labelled
    with, off the wall itself; the annulus's faces near the column are "inner"."""
    h = 0.1
    grid = Grid(sh.Annulus(1.0, 0.35), h)
    faces = grid.boundary
    for k, part in enumerate(faces.parts):
        on = faces.label == k
        assert on.any() and (part.distance(faces.midpoint[on]) < h).all()
    r = np.linalg.norm(faces.midpoint, axis=1)
    assert (faces.labels[r < 0.6] == "inner").all() and (faces.labels[r > 0.6] == "outer").all()


MESHES = {
    "rectangle": (sh.Rectangle((1.0, 0.5)), 0.1),
    "lshape_courant": (sh.LShape(1.0), 0.05),
    "lshape_triangle": (sh.LShape(1.0), 0.04),
    "polygon": (sh.Polygon([[0, 0], [1, 0], [1, 1], [0.5, 0.4], [0, 1]]), 0.1),
}


@pytest.mark.parametrize("name", sorted(MESHES))
def test_mesh_boundary_edges_are_labelled_with_their_wall(name):
    """The triangulation of a polygonal silo (Courant or Triangle's, whose segment markers carry the labels)
    keeps every boundary edge: each lies on its part, the edges of a part add up to its length, and the
    dual mesh's outward normals leave Ω."""
    silo, h = MESHES[name]
    dual = DualMesh.from_mesh(mesh_silo(silo, h))
    faces = dual.boundary
    assert len(faces) == dual.wall_edge.sum()
    ends = dual.points[faces.nodes]
    for k, part in enumerate(faces.parts):
        on = faces.label == k
        assert part.holds(ends[on].reshape(-1, 2), 1e-12).all()
        assert faces.length[on].sum() == pytest.approx(part.measure, rel=ROUNDOFF)
    assert not silo.contains(faces.midpoint + 1e-6 * faces.normal, tol=0.0).any()


def test_curved_mesh_walls_keep_their_labels():
    """The annulus's triangulation: the edges marked "inner" are chords of the column, the "outer" ones of
    the wall (their ends on the circles); each circle's chords add up to its perimeter to O(h²)."""
    dual = DualMesh.from_mesh(mesh_silo(sh.Annulus(1.0, 0.35), 0.1))
    faces = dual.boundary
    r = np.linalg.norm(dual.points[faces.nodes], axis=2)
    for label, radius in (("inner", 0.35), ("outer", 1.0)):
        on = faces.of(label)
        np.testing.assert_allclose(r[on], radius, rtol=1e-12)
        assert 0 < 2 * np.pi * radius - faces.length[on].sum() < 2 * np.pi * radius * 0.1**2


def test_a_mesh_of_points_and_triangles_has_one_unnamed_wall():
    """A dual mesh built from raw arrays has all its boundary edges on one part, a wall."""
    points = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    dual = DualMesh(points, [[0, 1, 2], [0, 2, 3]])
    assert len(dual.boundary) == 4 and set(dual.boundary.kind) == {"wall"}
    assert dual.boundary.measure() == pytest.approx(4.0, rel=ROUNDOFF)


@pytest.mark.parametrize("discretisation", ["grid", "mesh"])
def test_the_steppers_refuse_a_boundary_kind_their_kernel_lacks(monkeypatch, discretisation):
    """Every kernel implements walls only: a part of another kind is refused when the stepper is built,
    with one line naming the part."""
    parts = sh.Rectangle((1.0, 1.0)).boundary_parts()
    opened = BoundaryPart("top", parts[2].geometry)
    object.__setattr__(opened, "kind", "open")  # no such kind exists yet: forced past the validation
    monkeypatch.setattr(sh.Rectangle, "boundary_parts", lambda self: parts[:2] + (opened,) + parts[3:])
    case = sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=0.1,
                   evolution=sh.EvolutionOptions(discretisation=discretisation))  # fmt: skip
    with pytest.raises(CaseError, match=rf"^boundary: the {discretisation} evolution implements wall parts only; "
                                        r"part 'top' is open$"):  # fmt: skip
        sh.evolve(case)
