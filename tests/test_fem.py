"""Finite-element similarity solutions (docs/method.md §4) in 1D: orders, exactness at midpoints, assembly."""

import numpy as np
import pytest
import skfem
from skfem.helpers import dot, grad

import siloheap as sh
import siloheap.solutions.paper
from siloheap.discretisations.mesh import mesh_silo
from siloheap.analyses.compare import observed_orders
from siloheap.solutions.exact import example1, similarity_1d
from siloheap.solutions.paper import P1Space, solve_neumann


def _case(h, source=None, material=None):
    material = material or sh.Material()
    return sh.Case(silo=sh.Interval(1.0), source=source or [sh.Box([0.45], [0.55], 0.1)], h=h, material=material)


@pytest.mark.parametrize(
    "mesh", [skfem.MeshLine(np.sort(np.r_[0, np.random.default_rng(1).random(12), 1])), skfem.MeshTri().refined(2)]
)
def test_stiffness_matches_scikit_fem(mesh):
    """Our vectorised P1 assembly is scikit-fem's laplace form, also with a P0 weight."""
    space = P1Space(mesh.p.T, mesh.t.T)
    basis = skfem.Basis(mesh, skfem.ElementLineP1() if mesh.dim() == 1 else skfem.ElementTriP1())
    K = skfem.BilinearForm(lambda u, v, w: dot(grad(u), grad(v))).assemble(basis)
    np.testing.assert_allclose(space.stiffness().toarray(), K.toarray(), atol=1e-12)
    weight = 1.0 + np.arange(mesh.t.shape[1]) % 3
    Kw = skfem.BilinearForm(lambda u, v, w: w.k * dot(grad(u), grad(v))).assemble(
        basis, k=np.tile(weight[:, None], (1, basis.X.shape[-1]))
    )
    np.testing.assert_allclose(space.stiffness(weight).toarray(), Kw.toarray(), atol=1e-12)
    np.testing.assert_allclose(space.basis_integrals(), skfem.LinearForm(lambda v, w: v).assemble(basis), atol=1e-14)


def test_u_order_two_and_v_exact_at_midpoints():
    """f = 0.1 on [0.45, 0.55]: ‖U − u_h‖∞ = O(h²) at the nodes; V_h equals V at the midpoints to round-off."""
    hs = [0.01, 0.005, 0.0025, 0.00125]  # the source's jumps fall on nodes
    errors = []
    for h in hs:
        case = _case(h)
        fe = sh.similarity(case, "fe")
        exact = sh.similarity(case, "exact")
        errors.append(np.abs(fe.U - exact.U).max())
        mid = fe.points[fe.cells, 0].mean(axis=1)
        _, V_mid, c = similarity_1d(case.source, 1.0, case.material, mid)
        np.testing.assert_allclose(fe.V_cells, V_mid, rtol=1e-12)
        assert fe.c == pytest.approx(c, rel=1e-14)
    _, order = observed_orders(hs, errors)
    assert order == pytest.approx(2.0, abs=0.1)
    assert errors[-1] < 4e-7  # measured 3.4e-7 at h = 0.00125


def test_1d_u_is_the_cumulative_sum_of_the_slopes():
    """docs/method.md §4, step 4: in 1D, u_h(x_i) = Σ_{k ≤ i} h z_k with z = w_h / v_h (no off-by-one element)."""
    case = _case(0.01, material=sh.Material(0.9, 1.4, 0.6))
    fe = sh.similarity(case, "fe")
    space = P1Space(fe.points, fe.cells)
    load = case.source.load(mesh_silo(case.silo, case.h), case.silo)
    ones = space.basis_integrals()
    g = (load - fe.c * ones) / case.material.beta
    psi, _ = solve_neumann(space.stiffness(), g, ones, scale=load.sum())
    z = space.gradient(psi)[:, 0] / fe.V_cells
    u = np.concatenate([[0.0], np.cumsum(case.h * z)])
    np.testing.assert_allclose(fe.U, u - u.min(), atol=1e-13)


def test_point_source_converges_to_example1():
    """A Dirac at 1/2 enters through the basis functions; β ≠ γ; U converges at order 2 to Example 1."""
    material = sh.Material(1.0, 2.0, 0.5)
    hs = [0.02, 0.01, 0.005]
    errors = []
    for h in hs:
        fe = sh.similarity(_case(h, [sh.Point([0.5], 1.0)], material), "fe")
        U1, _ = example1(fe.points[:, 0], 1.0, material)
        errors.append(np.abs(fe.U - U1).max())
    _, order = observed_orders(hs, errors)
    assert order == pytest.approx(2.0, abs=0.1)


def test_uniform_source_is_flat_and_bounds_hold():
    """Uniform f: U_h = 0, V_h = c/(γα). Any source: V_h ≥ c_h/(γα), |U_h'| < α on every element."""
    flat = sh.similarity(_case(0.05, [sh.Uniform(0.2)], sh.Material(2.0, 1.0, 0.5)), "fe")
    np.testing.assert_allclose(flat.U, 0.0, atol=1e-14)
    np.testing.assert_allclose(flat.V_cells, 0.2 / 1.0, rtol=1e-13)
    material = sh.Material(0.5, 1.0, 2.0)
    fe = sh.similarity(_case(0.01, [sh.Box([0.0], [0.2], 5.0), sh.Point([0.7], 1.0)], material), "fe")
    assert fe.V_cells.min() >= fe.c / (material.gamma * material.alpha) * (1 - 1e-14)
    slopes = np.abs(P1Space(fe.points, fe.cells).gradient(fe.U))
    assert slopes.max() < material.alpha


def test_solvers_agree_and_constraint_holds():
    """The direct bordered solve and AMG–CG give the same mean-zero solution; an incompatible rhs is refused."""
    mesh = skfem.MeshTri().refined(5)
    space = P1Space(mesh.p.T, mesh.t.T)
    ones = space.basis_integrals()
    b = ones * np.cos(np.pi * mesh.p[0])
    b -= ones * b.sum() / ones.sum()
    x_direct, _ = solve_neumann(space.stiffness(), b, ones, "direct")
    x_amg, info = solve_neumann(space.stiffness(), b, ones, "amg")
    assert abs(ones @ x_direct) < 1e-14 and abs(ones @ x_amg) < 1e-14
    np.testing.assert_allclose(x_amg, x_direct, atol=1e-8 * np.abs(x_direct).max())
    assert info["solver"] == "amg" and info["residual"] <= siloheap.solutions.paper.AMG_RTOL
    with pytest.raises(sh.CaseError, match="not compatible"):
        solve_neumann(space.stiffness(), b + ones, ones)
