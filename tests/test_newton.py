"""The true similarity solution (docs/true-similarity.md): the P1 minimiser of

    J(U) = ∫ G(|∇U|) − ∫ γ(f − c)/(βc) U,   G(t) = −t − α log(1 − t/α),

with V = c/(γ(α − |∇U|)), against the exact solutions of 1D and radial problems, the
paper's construction, and the residual of the continuous equation on four silos.
"""

import numpy as np
import pytest

import siloheap as sh
from siloheap.discretisations.mesh import Mesh, mesh_silo
from siloheap.solutions import residuals, true as newton
from siloheap.solutions.exact import similarity_1d, similarity_radial
from siloheap.solutions.paper import solve_similarity


def _fitted_order(hs, errors):
    """Least-squares slope of log(error) against log(h)."""
    return float(np.polyfit(np.log(hs), np.log(errors), 1)[0])


def _space(result):
    return Mesh(result.points, result.cells)


def _slopes(result):
    p = _space(result).gradient(result.U)
    return np.linalg.norm(p, axis=1)


def _annulus_case(h, scale=1.0):
    """The annulus of docs/true-similarity.md §6: R = 1, inner 0.3, f = 2 on B((0.6, 0.2), 0.15)."""
    return sh.Case(silo=sh.Annulus(1.0, 0.3), source=[sh.Ball([0.6, 0.2], 0.15, 2.0 * scale)], h=h)


def test_gradient_and_hessian_are_the_derivatives_of_J():
    """J_h(U) = Σ_K |K| G(|∇U_K|) − r·U: its gradient g_i = Σ_K |K| ∇U_K·∇φ_i/(α − t_K) − r_i and
    Hessian H_K = I/(α − t) + t n nᵀ/(α − t)² are the limits of central differences of J and of g,
    whose errors fall as ε² (fitted), and the tensor assembly with q = 0 is
    Mesh.stiffness to round-off."""
    mat = sh.Material(0.8, 1.3, 0.7)
    case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.3, 0.1], 0.2, 1.0)], h=0.1, material=mat)
    space = mesh = mesh_silo(case.silo, case.h)
    load = case.source.load(mesh, case.silo)
    ones = space.basis_integrals()
    c = load.sum() / ones.sum()
    rhs = mat.gamma / (mat.beta * c) * (load - c * ones)
    rng = np.random.default_rng(1)
    x = space.points
    U = 0.3 * np.sin(2 * x[:, 0]) * np.cos(x[:, 1])  # slopes up to 0.6 < α = 0.8
    d = np.cos(3 * x[:, 0] + x[:, 1])  # smooth: the differences' error is ε²|∇d|³ times G‴
    p = space.gradient(U)
    t = np.linalg.norm(p, axis=1)
    assert t.max() < mat.alpha
    gap = mat.alpha - t
    g = (
        np.bincount(
            space.cells.ravel(),
            (space.measure[:, None] * np.einsum("mkd,md->mk", space.grads, p / gap[:, None])).ravel(),
        )
        - rhs
    )
    H = newton.TensorStiffness(space)(1 / gap, t / gap**2, p / t[:, None])

    def J(V):
        return newton.energy(space, V, rhs, mat)

    def grad(V):
        q = space.gradient(V)
        s = mat.alpha - np.linalg.norm(q, axis=1)
        flux = space.measure[:, None] * np.einsum("mkd,md->mk", space.grads, q / s[:, None])
        return np.bincount(space.cells.ravel(), flux.ravel()) - rhs

    epsilons = [1e-2, 1e-3, 1e-4]  # above 1e-5, where round-off (1e-16/ε) takes over
    err_J = [abs((J(U + e * d) - J(U - e * d)) / (2 * e) - g @ d) for e in epsilons]
    err_H = [np.abs((grad(U + e * d) - grad(U - e * d)) / (2 * e) - H @ d).max() for e in epsilons]
    # Measured orders 1.98 and 2.00; relative errors 3.1e-9 and 5.8e-7 at ε = 1e-4.
    assert _fitted_order(epsilons, err_J) > 1.9 and err_J[-1] < 1e-7 * abs(g @ d)
    assert _fitted_order(epsilons, err_H) > 1.9 and err_H[-1] < 1e-5 * np.abs(H @ d).max()
    weight = rng.uniform(0.5, 2.0, len(space.cells))
    K = newton.TensorStiffness(space)(weight)
    assert abs(K - space.stiffness(weight)).max() < 1e-12 * abs(K).max()
    # The energy change computed without cancellation is the difference of the energies, whose own
    # round-off is eps·|J|/|ΔJ| ≈ 1e-14 relative here (measured agreement 2.5e-14).
    change = newton._energy_change(space, p, t, space.gradient(d), 1e-2, rhs @ d, mat.alpha)
    assert change == pytest.approx(J(U + 1e-2 * d) - J(U), rel=1e-12)


def test_1d_the_paper_construction_is_the_minimiser():
    """1D, β ≠ γ, a box and a point source on nodes (h = 0.01, 0.005, 0.0025): the paper's u_h
    has slope z = w/v per element, and then z/(α − |z|) = γ w/c solves the discrete Euler–Lagrange
    equation exactly: the first decrement is round-off (measured ≤ 4e-15), Newton stops after at
    most that one step and returns the paper's U. Against the exact formulas (docs/method.md §3)
    U converges at order 2 at the nodes and V is exact to round-off at the cells (the source's
    jumps lie on nodes)."""
    mat = sh.Material(0.8, 1.3, 0.7)
    hs = [0.01, 0.005, 0.0025]
    errors = []
    for h in hs:
        case = sh.Case(
            silo=sh.Interval(1.0), source=[sh.Box([0.3], [0.45], 0.5), sh.Point([0.7], 0.05)], h=h, material=mat
        )
        true = newton.solve_true_similarity(case)
        paper = solve_similarity(case)
        assert true.meta["newton"]["iterations"] <= 1
        assert true.meta["newton"]["decrements"][0] < 1e-13
        np.testing.assert_allclose(true.U, paper.U, atol=1e-13)
        U, _, _ = similarity_1d(case.source, 1.0, mat, true.points[:, 0])
        _, V, _ = similarity_1d(case.source, 1.0, mat, true.points[true.cells].mean(axis=1)[:, 0])
        np.testing.assert_allclose(true.V_cells, V, rtol=1e-12)
        errors.append(np.abs(true.U - U).max())
    # Measured 1.86e-6, 4.65e-7, 1.16e-7: order 2.00.
    assert _fitted_order(hs, errors) > 1.9


def test_radial_data_the_paper_construction_is_already_the_minimiser():
    """Disk R = 1, f = 1 on B(0, 0.3), β ≠ γ: the exact solution is radial (docs/method.md §3:
    ψ_r = −(1/(βr)) ∫_0^r (f − c) s ds, V = c/(γα) + |ψ_r|/α, U_r = ψ_r/V) and is the paper's
    construction. On unstructured meshes the discrete minimiser differs from the paper's u_h only
    by discretisation error: their difference falls at order 1.8 (measured 2.5e-5, 6.6e-6, 2.0e-6),
    ten times below either's distance to the exact U, which both converge to at order 1.7
    (2.8e-4, 7.4e-5, 2.5e-5); Newton needs 2 steps and the final one (decrements 2e-4, 1e-7, 1e-13
    at h = 0.04)."""
    mat = sh.Material(0.8, 1.3, 0.7)
    hs = [0.04, 0.02, 0.01]
    diff, err_true, err_paper, err_v = [], [], [], []
    for h in hs:
        case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0, 0], 0.3, 1.0)], h=h, material=mat)
        true = newton.solve_true_similarity(case)
        paper = solve_similarity(case)
        assert true.meta["newton"]["iterations"] <= 3
        r = np.linalg.norm(true.points, axis=1)
        U, _, _ = similarity_radial(case.source, 1.0, np.zeros(2), mat, r)
        rc = np.linalg.norm(true.points[true.cells].mean(axis=1), axis=1)
        _, Vc, _ = similarity_radial(case.source, 1.0, np.zeros(2), mat, rc)
        diff.append(np.abs(true.U - paper.U).max())
        err_true.append(np.abs(true.U - U).max())
        err_paper.append(np.abs(paper.U - U).max())
        err_v.append(np.abs(true.V_cells - Vc).max())
    assert _fitted_order(hs, diff) > 1.5
    assert max(d / e for d, e in zip(diff, err_true)) < 0.2  # measured ≤ 0.09
    assert _fitted_order(hs, err_true) > 1.5 and _fitted_order(hs, err_paper) > 1.5
    # V is P0, defined from the P1 slope: first order (measured 0.0104, 0.0061, 0.0031: 0.87).
    assert _fitted_order(hs, err_v) > 0.75


SHAPES = {
    # silo, ball centre (radius 0.15, intensity 2), mesh sizes (the annulus one level coarser:
    # its h = 0.0125 mesh has 22 000 nodes)
    "annulus": (sh.Annulus(1.0, 0.3), [0.6, 0.2], [0.1, 0.05, 0.025]),
    "lshape": (sh.LShape(1.0), [0.25, 0.7], [0.05, 0.025, 0.0125]),
    "ellipse": (sh.Ellipse((1.0, 0.6)), [0.4, 0.2], [0.05, 0.025, 0.0125]),
    "polygon": (sh.Polygon([[0, 0], [2, 0], [2, 1], [1, 0.4], [0, 1]]), [1.5, 0.5], [0.05, 0.025, 0.0125]),
}


@pytest.mark.parametrize("name", list(SHAPES))
def test_the_true_solution_solves_the_continuous_equation_and_the_paper_does_not(name):
    """Off-centre ball, α = β = γ = 1. The residual of the continuous similarity equation
    −∇·(∇U/(α − |∇U|)) = γ(f − c)/(βc) on Ω_h, tested against 15 smooth functions (cosines of
    the bounding box, cut off near reflex corners) with exact quadrature
    (docs/true-similarity.md §5), does not depend on the mesh U_h lives on. For the minimiser of J
    it falls at order 2 (fitted 2.05, 1.98, 2.01, 2.03 on annulus, L-shape, ellipse, polygon);
    for the paper's u_h it stays at 0.14, 0.02, 0.054, 0.10: its U solves another equation, as
    its V misses the exchange relation by O(1)."""
    silo, centre, hs = SHAPES[name]
    tests = residuals.SmoothTests(silo)
    res_true, res_paper = [], []
    for h in hs:
        case = sh.Case(silo=silo, source=[sh.Ball(centre, 0.15, 2.0)], h=h)
        mesh = mesh_silo(silo, h)
        paper = solve_similarity(case, mesh=mesh)
        load = case.source.load(mesh, case.silo)
        U, _ = newton.minimise(mesh, load, paper.c, case.material, paper.U)  # as solve_true_similarity does
        res_true.append(residuals.smooth_residual(mesh, U, case.source, case.material, tests))
        res_paper.append(residuals.smooth_residual(mesh, paper.U, case.source, case.material, tests))
    assert _fitted_order(hs, res_true) > 1.5
    # Order ≥ 1 would take the paper's residual from its value at the coarsest h to a quarter
    # of it; measured ratios 0.87 (annulus), 0.87, 1.03, 1.00.
    assert res_paper[-1] > 0.5 * res_paper[0]
    # At the finest mesh the paper is 20 to 480 times further from the equation (measured).
    assert res_paper[-1] > 10 * res_true[-1]


def test_exchange_relation_exact_weak_form_to_tolerance_paper_fails_by_order_one():
    """Annulus case: the true pair satisfies γ(α − |∇U|)V = c on every cell to round-off (V is
    defined by it) and the weak form ∫ βV∇U·∇φ_i = ∫ (f − c)φ_i to the Newton tolerance
    (measured 1.5e-12 and 5.5e-12 relative at the nodes, after the final Newton step); the
    paper's pair satisfies the weak form but misses the exchange relation by 0.76 c on some cell
    and 0.099 c on average, at every h (measured 0.764, 0.766; 0.0992, 0.0992)."""
    for h in (0.05, 0.025):
        case = _annulus_case(h)
        true = newton.solve_true_similarity(case)
        res = true.meta["residuals"]
        assert res["exchange"]["max"] < 1e-14
        assert res["weak"]["max"] < 1e-9
        assert 0.7 < res["paper_exchange"]["max"] < 0.8
        assert 0.09 < res["paper_exchange"]["l1"] < 0.11


def test_newton_decreases_J_at_every_step_and_keeps_slopes_below_alpha():
    """Annulus, h = 0.05, from the paper's start: every accepted step lowers J by at least
    Armijo's 1e-4·s·|gᵀd| (the decrease is computed without cancellation); the energies
    accumulated from those decreases end at J of the returned U evaluated directly (to its
    round-off, eps·Σ|K|G ≈ 1e-16 here); the decrements fall quadratically to below the
    tolerance (measured 6.4e-2, 1.8e-2, 2.6e-3, 9.4e-5, 1.6e-7, 7e-13: 5 steps and the
    final one) and every iterate has |∇U_h| < α on every cell."""
    case = _annulus_case(0.05)
    true = newton.solve_true_similarity(case)
    info = true.meta["newton"]
    assert 4 <= info["iterations"] <= 7
    assert all(change < 0 for change in info["decreases"])
    space = _space(true)
    load = case.source.load(space, case.silo)
    rhs = (load - true.c * space.basis_integrals()) / true.c  # γ(f − c)/(βc), α = β = γ = 1
    assert newton.energy(space, true.U, rhs, case.material) == pytest.approx(info["energies"][-1], abs=1e-14)
    assert info["decrement"] <= newton.NEWTON_TOL
    assert max(info["max_slopes"]) < 1.0  # α = 1
    assert _slopes(true).max() < 1.0


def test_point_source_near_a_curved_wall():
    """Disk R = 1, unit point source at r = 0.9. The exact solution has slope α at the point
    (as in Example 2); the paper's u_h overshoots α (measured 1.12, 1.21 at h = 0.05, 0.025),
    which makes its pair inadmissible. Newton starts from it scaled below α and converges, the
    barrier keeping |∇U_h| < α on every cell at every iterate; the largest slope approaches α from
    below as h falls (measured 0.957, 0.992). c_h = 1/|Ω_h|, and the weak form
    ∫ βV∇U·∇φ_i = ∫ (f − c)φ_i holds to the Newton tolerance (measured 2e-11 and 1e-9 relative
    at the nodes: the node next to the point carries the largest residual)."""
    top = []
    for h in (0.05, 0.025):
        case = sh.Case(silo=sh.Disk(1.0), source=[sh.Point([0.9, 0.0], 1.0)], h=h)
        true = newton.solve_true_similarity(case)
        paper = solve_similarity(case)
        info = true.meta["newton"]
        assert info["decrement"] <= newton.NEWTON_TOL
        assert max(info["max_slopes"]) < 1.0
        assert _slopes(paper).max() > 1.0
        assert true.c == pytest.approx(1.0 / true.meta["area"], rel=1e-14)
        assert true.meta["residuals"]["weak"]["max"] < 1e-7
        top.append(_slopes(true).max())
    assert top[0] < top[1] < 1.0


def test_scale_invariance():
    """f → λf: the right-hand side γ(f − c)/(βc) does not change, so U is the same and
    V = c/(γ(α − |∇U|)) scales with λ (docs/method.md §2), for λ = 1e-4 … 1e4, to round-off (measured
    differences 2e-16 in U, 2e-14 relative in V: the whole computation is scale-free)."""
    reference = newton.solve_true_similarity(_annulus_case(0.05))
    for scale in (1e-4, 1e-2, 1e2, 1e4):
        scaled = newton.solve_true_similarity(_annulus_case(0.05, scale))
        np.testing.assert_allclose(scaled.U, reference.U, rtol=0, atol=1e-12)
        np.testing.assert_allclose(scaled.V_cells, scale * reference.V_cells, rtol=1e-11)
        assert scaled.meta["newton"]["iterations"] == reference.meta["newton"]["iterations"]


def test_uniform_source_is_flat():
    """f = const: U = 0 and V = c/(γα) on every cell; the first decrement is round-off."""
    mat = sh.Material(1.5, 0.7, 2.0)
    true = newton.solve_true_similarity(
        sh.Case(silo=sh.Annulus(1.0, 0.3), source=[sh.Uniform(0.3)], h=0.1, material=mat)
    )
    assert true.meta["newton"]["iterations"] <= 1 and true.meta["newton"]["decrements"][0] < 1e-13
    np.testing.assert_allclose(true.U, 0.0, atol=1e-13)
    np.testing.assert_allclose(true.V_cells, 0.3 / 3.0, rtol=1e-12)


def test_amg_and_nested_start_reach_the_same_minimiser():
    """The minimiser is unique (J is strictly convex on mean-zero functions): inexact Newton with
    AMG-preconditioned CG from the paper's start, and direct Newton from the true solution of a
    4× coarser mesh (interpolated), agree with direct Newton from the paper's start to the Newton
    tolerance (δ ≤ 1e-8 before the last step bounds the RMS slope error by 1e-8 α and the final
    step squares it; measured differences in U 1.3e-13 and 1e-16, annulus h = 0.05)."""
    case = _annulus_case(0.05)
    mesh = mesh_silo(case.silo, case.h)
    reference = newton.solve_true_similarity(case, mesh=mesh, solver="direct", start="paper")
    paper = solve_similarity(case, mesh=mesh, solver="direct")
    load = case.source.load(mesh, case.silo)
    U_amg, info = newton.minimise(mesh, load, reference.c, case.material, paper.U, solver="amg")
    nested = newton.solve_true_similarity(case, mesh=mesh, solver="direct", start="coarse")
    assert info["solver"] == "amg" and info["decrement"] <= newton.NEWTON_TOL
    assert nested.meta["start"]["kind"] == "coarse" and nested.meta["newton"]["decrement"] <= newton.NEWTON_TOL
    np.testing.assert_allclose(U_amg - U_amg.min(), reference.U, atol=1e-9)
    np.testing.assert_allclose(nested.U, reference.U, atol=1e-9)


def test_result_is_a_similarity_result_that_saves(tmp_path):
    """The result has U ≥ 0 with min 0, V the area-weighted nodal means of V_cells, c_h the load
    vector's sum over |Ω_h| (the ball's mass π r² f to the load's quadrature error, O(h²):
    measured 2.2e-4 relative at h = 0.1), and its metadata survives .npz (JSON)."""
    case = _annulus_case(0.1)
    true = newton.solve_true_similarity(case)
    space = _space(true)
    assert true.U.min() == 0.0
    np.testing.assert_allclose(true.V, space.to_nodes(true.V_cells), rtol=1e-15)
    assert true.c == pytest.approx(case.source.load(space, case.silo).sum() / space.area, rel=1e-14)
    assert true.c == pytest.approx(np.pi * 0.15**2 * 2.0 / space.area, rel=1e-3)
    true.save(tmp_path / "true.npz")
    back = sh.load_result(tmp_path / "true.npz")
    np.testing.assert_array_equal(back.U, true.U)
    assert back.meta["newton"]["iterations"] == true.meta["newton_iterations"]
    assert back.meta["residuals"]["paper_exchange"]["max"] > 0.5
