"""Finite-element similarity solutions on 2D silos (docs/method.md §4) against the radial exact ones (§3)."""

import numpy as np
import pytest

import siloheap as sh
from siloheap.discretisations.grid import Grid
from siloheap.analyses.compare import observed_orders
from siloheap.solutions.exact import similarity_radial
from siloheap.solutions.paper import P1Space


def _disk_errors(source, material, hs, far=0.0):
    """‖U − u_h‖∞ at the nodes and ‖V − v_h‖∞ at the centroids, on r > far, for a disk of radius 1."""
    errors_u, errors_v = [], []
    for h in hs:
        case = sh.Case(silo=sh.Disk(1.0), source=source, h=h, material=material)
        fe = sh.similarity(case, "paper")
        r = np.linalg.norm(fe.points, axis=1)
        U, _, _ = similarity_radial(case.source, 1.0, np.zeros(2), material, r)
        rc = np.linalg.norm(fe.points[fe.cells].mean(axis=1), axis=1)
        _, Vc, _ = similarity_radial(case.source, 1.0, np.zeros(2), material, rc)
        keep = r > far
        errors_u.append(np.abs((fe.U - fe.U[keep].min()) - (U - U[keep].min()))[keep].max())
        errors_v.append(np.abs(fe.V_cells - Vc)[rc > far].max())
    return errors_u, errors_v


def test_disk_with_a_central_ball_converges_to_the_radial_solution():
    """Ball of radius 0.3 at the centre, β ≠ γ: ψ_r = −(1/(βr)) ∫_0^r (f − c) s ds, V = c/(γα) + |ψ_r|/α,
    U_r = ψ_r/V. On these unstructured meshes the fitted orders are 1.76 (U, nodes) and 0.86 (V, P0 at
    centroids; the largest error sits on the ball's edge, where |∇ψ| has a kink)."""
    hs = [0.04, 0.02, 0.01]
    errors_u, errors_v = _disk_errors([sh.Ball([0, 0], 0.3, 1.0)], sh.Material(0.8, 1.3, 0.7), hs)
    _, order_u = observed_orders(hs, errors_u)
    _, order_v = observed_orders(hs, errors_v)
    assert order_u > 1.6 and errors_u[-1] < 3e-5  # second order: U is the P1 solution of an elliptic problem
    assert order_v > 0.75 and errors_v[-1] < 3e-3  # first order: V is the P0 gradient of ψ_h


def test_example2_away_from_the_centre():
    """Point source at the centre: U_r = −α(R² − r²)/(R² − r² + 2βr/γ); on r > 0.2 u_h converges (fit 1.71)."""
    hs = [0.04, 0.02, 0.01]
    errors_u, _ = _disk_errors([sh.Point([0, 0], 1.0)], sh.Material(0.8, 1.3, 0.7), hs, far=0.2)
    _, order_u = observed_orders(hs, errors_u)
    assert order_u > 1.5 and errors_u[-1] < 2e-4


SHAPES = [
    sh.Disk(1.0, (0.5, -0.2)),
    sh.Ellipse((1.0, 0.5)),
    sh.Annulus(1.0, 0.3),
    sh.LShape(1.0),
    sh.Polygon([[0, 0], [2, 0], [2, 1], [1, 0.4], [0, 1]]),
    sh.Rectangle((2.0, 1.0)),
]


@pytest.mark.parametrize("silo", SHAPES, ids=lambda s: s.kind)
def test_uniform_source_gives_a_flat_surface(silo):
    """f = const: U = 0 and V = c/(γα) on every silo, curved or not."""
    material = sh.Material(1.5, 0.7, 2.0)
    h = 0.1 if silo.kind != "lshape" else 0.05
    fe = sh.similarity(sh.Case(silo=silo, source=[sh.Uniform(0.3)], h=h, material=material), "fe")
    assert fe.c == pytest.approx(0.3, rel=1e-14)
    np.testing.assert_allclose(fe.U, 0.0, atol=1e-13)
    np.testing.assert_allclose(fe.V_cells, 0.3 / 3.0, rtol=1e-13)


@pytest.mark.parametrize("silo", SHAPES, ids=lambda s: s.kind)
def test_mass_speed_and_bounds_on_every_silo(silo):
    """c_h = ∫_{Ω_h} f / |Ω_h| (the ball lies inside Ω_h: c_h |Ω_h| = π r² f + the point's mass);
    V_h ≥ c_h/(γα) on every cell; U ≥ 0 with min 0."""
    material = sh.Material(0.9, 1.2, 0.8)
    lower, upper = silo.bounds()
    special = {"annulus": [0.65, 0.0], "lshape": [0.25, 0.25], "polygon": [0.5, 0.3]}
    center = np.array(special[silo.kind]) if silo.kind in special else 0.5 * (lower + upper)
    h = 0.05
    case = sh.Case(
        silo=silo, source=[sh.Ball(center, 0.12, 2.0), sh.Point(center + 0.15, 0.05)], h=h, material=material
    )
    fe = sh.similarity(case, "paper")
    space = P1Space(fe.points, fe.cells)
    area = space.measure.sum()
    # The ball's edge is integrated on elements subdivided 4 times: an area error of about
    # (π/6) h² 4^-4 = 5e-6 (measured 8.5e-6 on the disk), far below the mesh's error in U.
    assert fe.c * area == pytest.approx(np.pi * 0.12**2 * 2.0 + 0.05, abs=2e-5)
    assert fe.V_cells.min() >= fe.c / (material.gamma * material.alpha) * (1 - 1e-14)
    assert fe.U.min() == 0.0


def test_slope_stays_below_alpha_for_a_ball_source():
    """|∇u_h| ≤ α on every cell for a central ball (measured max 0.61 α at h = 0.02). Near a point source
    the P1 fit of the weighted problem overshoots α on a few cells around the point (see the notes)."""
    material = sh.Material(1.0, 1.0, 1.0)
    fe = sh.similarity(
        sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0, 0], 0.3, 1.0)], h=0.02, material=material), "paper"
    )
    slopes = np.linalg.norm(P1Space(fe.points, fe.cells).gradient(fe.U), axis=1)
    assert slopes.max() <= material.alpha


def test_courant_square_keeps_the_half_turn_symmetry():
    """A centred ball on the Courant triangulation of the unit square: U(x, y) = U(1 − x, 1 − y) to round-off
    (the mesh has this symmetry; it has no mirror symmetry, so U need not be symmetric in x alone)."""
    case = sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.15, 1.0)], h=0.05)
    fe = sh.similarity(case, "fe")
    grid = Grid(case.silo, case.h)
    n = len(grid.axes[0])
    np.testing.assert_allclose(fe.points, grid.points)  # the FE nodes are the FD nodes
    U = fe.U.reshape(n, n)
    np.testing.assert_allclose(U, U[::-1, ::-1], atol=1e-13)
    V = fe.V.reshape(n, n)
    np.testing.assert_allclose(V, V[::-1, ::-1], rtol=1e-12)


def test_function_source_matches_the_built_in_uniform_and_box():
    """A user callable goes through the same P1 load (Gauss rule): f = 0.3 + 1_box gives the box's solution."""
    silo = sh.Rectangle((1.0, 1.0))
    box = [sh.Uniform(0.3), sh.Box([0.25, 0.25], [0.5, 0.75], 1.0)]
    inside = lambda p: 0.3 + ((p[:, 0] >= 0.25) & (p[:, 0] <= 0.5) & (p[:, 1] >= 0.25) & (p[:, 1] <= 0.75))
    built_in = sh.similarity(sh.Case(silo=silo, source=box, h=0.05), "fe")
    # The box's edges lie on mesh lines, so the Gauss points see a piecewise-constant f on every element.
    user = sh.similarity(sh.Case(silo=silo, source=[sh.Function(inside)], h=0.05), "fe")
    np.testing.assert_allclose(user.U, built_in.U, atol=1e-12)
    np.testing.assert_allclose(user.V_cells, built_in.V_cells, rtol=1e-12)


def test_results_save_with_cells_and_as_vtk(tmp_path):
    import meshio

    case = sh.Case(silo=sh.Ellipse((1.0, 0.6)), source=[sh.Ball([0.2, 0.1], 0.2, 1.0)], h=0.1)
    fe = sh.similarity(case, "fe")
    fe.save(tmp_path / "fe.npz")
    again = sh.load_result(tmp_path / "fe.npz")
    assert again.cells.shape == (len(fe.V_cells), 3) and again.V_cells.shape == fe.V_cells.shape
    np.testing.assert_array_equal(again.U, fe.U)
    fe.save(tmp_path / "fe.vtu")
    mesh = meshio.read(tmp_path / "fe.vtu")
    np.testing.assert_allclose(mesh.points[:, :2], fe.points)
    np.testing.assert_array_equal(mesh.cells_dict["triangle"], fe.cells)
    np.testing.assert_allclose(mesh.cell_data["V_cells"][0], fe.V_cells)


def test_exact_method_on_a_disk_behind_the_same_api(tmp_path):
    case = sh.Case(silo=sh.Disk(2.0), source=[sh.Ball([0, 0], 0.5, 1.0), sh.Uniform(0.1)], h=0.1)
    exact = sh.similarity(case, "exact")
    fe = sh.similarity(case, "fe")
    np.testing.assert_array_equal(exact.points, fe.points)
    assert exact.c == pytest.approx(0.1 + 0.25 / 4, rel=1e-14)
    assert np.abs(exact.U - fe.U).max() < 5e-3 * exact.U.max()
