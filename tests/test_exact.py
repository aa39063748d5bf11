"""Exact similarity solutions (docs/method.md §3): the general formulas against closed forms and quadrature."""

import numpy as np
import pytest
from scipy import integrate

import siloheap as sh
from siloheap.solutions.exact import example1, example2, similarity_1d, similarity_radial

ROUNDOFF = 1e-12  # the formulas are evaluated to round-off; quadrature to ~1e-14 relative


@pytest.mark.parametrize("material", [sh.Material(1, 1, 1), sh.Material(0.7, 2.0, 0.5), sh.Material(1.3, 0.4, 3.0)])
@pytest.mark.parametrize("length", [1.0, 2.5])
def test_example1_is_the_general_formula_for_a_point_source(material, length):
    """Example 1: V = 1/(γαL) + min(x, L − x)/(αβL), U = α(x − (β/γ) log(1 + γx/β)) for x ≤ L/2."""
    source = sh.Source([sh.Point([length / 2], 1.0)])
    source.validate(sh.Interval(length))
    x = np.linspace(0, length, 401)
    U, V, c = similarity_1d(source, length, material, x)
    U1, V1 = example1(x, length, material)
    assert c == pytest.approx(1 / length)
    np.testing.assert_allclose(V, V1, rtol=ROUNDOFF, atol=0)
    np.testing.assert_allclose(U, U1, rtol=0, atol=ROUNDOFF * U1.max())


def test_paper_formula_for_example1_holds_only_when_beta_equals_gamma():
    """The paper's U = (αγ/β)(x − log(1 + x)) differs from the correct one when β ≠ γ."""
    x = np.linspace(0, 0.5, 51)
    paper = lambda m: (m.alpha * m.gamma / m.beta) * (x - np.log1p(x))  # noqa: E731
    same = sh.Material(1.0, 1.0, 1.0)
    np.testing.assert_allclose(example1(x, 1.0, same)[0], paper(same), atol=1e-15)
    other = sh.Material(1.0, 2.0, 0.5)
    correct = example1(x, 1.0, other)[0]
    # With β/γ = 4 the two differ by more than a tenth of the heap's height.
    assert np.abs(correct - paper(other)).max() > 0.1 * correct.max()


def _quadrature_solution(f, length, material, x):
    """U and V by scipy quadrature of the docs/method.md §3 definitions, independently of the package."""
    a, b, g = material.alpha, material.beta, material.gamma
    F = lambda s: integrate.quad(f, 0, s, limit=200, points=[0.3, 0.4, 0.7, 0.8], epsabs=1e-14)[0]  # noqa: E731
    FL = F(length)
    G = lambda s: s / length * FL - F(s)  # noqa: E731
    V = np.array([FL / (g * a * length) + abs(G(s)) / (a * b) for s in x])
    slope = lambda s: a * G(s) / (b * FL / (g * length) + abs(G(s)))  # noqa: E731
    U = np.array([integrate.quad(slope, 0, s, limit=200, epsabs=1e-13)[0] for s in x])
    return U - U.min(), V


def test_general_1d_formula_against_quadrature():
    """Two boxes and a ramp-like user function, β ≠ γ: U and V against adaptive quadrature."""
    material = sh.Material(0.8, 1.7, 0.6)
    silo = sh.Interval(1.0)
    box = sh.Source([sh.Box([0.3], [0.4], 1.0), sh.Box([0.7], [0.8], 0.5)])
    box.validate(silo)
    x = np.linspace(0, 1, 23)
    U, V, _ = similarity_1d(box, 1.0, material, x)
    Uq, Vq = _quadrature_solution(lambda s: 1.0 * (0.3 <= s <= 0.4) + 0.5 * (0.7 <= s <= 0.8), 1.0, material, x)
    np.testing.assert_allclose(V, Vq, rtol=1e-11)
    np.testing.assert_allclose(U, Uq, atol=1e-10)

    smooth = sh.Source([sh.Function(lambda p: 1.0 + np.sin(3 * p[:, 0]) ** 2)])
    smooth.validate(silo)
    U, V, _ = similarity_1d(smooth, 1.0, material, x)
    Uq, Vq = _quadrature_solution(lambda s: 1.0 + np.sin(3 * s) ** 2, 1.0, material, x)
    np.testing.assert_allclose(V, Vq, rtol=1e-11)
    np.testing.assert_allclose(U, Uq, atol=1e-10)


def test_scaling_and_bounds():
    """U_x does not change when f is scaled; V scales with f; V ≥ c/(γα); |U_x| < α."""
    material = sh.Material(1.2, 0.9, 1.1)
    silo = sh.Interval(1.0)
    x = np.linspace(0, 1, 1001)
    results = []
    for k in (1.0, 7.0):
        src = sh.Source([sh.Box([0.1], [0.3], k), sh.Point([0.8], 0.2 * k)])
        src.validate(silo)
        results.append(similarity_1d(src, 1.0, material, x))
    (U1, V1, c1), (U7, V7, c7) = results
    np.testing.assert_allclose(U7, U1, atol=1e-13)
    np.testing.assert_allclose(V7, 7 * V1, rtol=1e-13)
    assert c7 == pytest.approx(7 * c1, rel=1e-14)
    assert V1.min() >= c1 / (material.gamma * material.alpha) * (1 - 1e-14)
    assert np.abs(np.diff(U1) / np.diff(x)).max() < material.alpha


def test_uniform_source_gives_a_flat_surface():
    """f = const: U = 0 and V = c/(γα)."""
    material = sh.Material(1.5, 1.0, 2.0)
    src = sh.Source([sh.Uniform(0.3)])
    src.validate(sh.Interval(2.0))
    x = np.linspace(0, 2, 11)
    U, V, c = similarity_1d(src, 2.0, material, x)
    assert c == pytest.approx(0.3)
    np.testing.assert_allclose(U, 0.0, atol=1e-15)
    np.testing.assert_allclose(V, 0.3 / 3.0, rtol=1e-14)


@pytest.mark.parametrize("material", [sh.Material(1, 1, 1), sh.Material(0.6, 2.0, 0.7)])
def test_example2_is_the_radial_formula_for_a_central_point(material):
    """Example 2: V = (c/(γα))(1 + γ(R² − r²)/(2βr)), U_r = −α(R² − r²)/(R² − r² + 2βr/γ)."""
    R = 1.5
    src = sh.Source([sh.Point([0.0, 0.0], 1.0)])
    src.validate(sh.Disk(R))
    r = np.linspace(0, R, 301)
    U, V, c = similarity_radial(src, R, np.zeros(2), material, r)
    U2, V2 = example2(r, R, material)
    assert c == pytest.approx(1 / (np.pi * R**2))
    assert np.isinf(V[0]) and np.isinf(V2[0])
    np.testing.assert_allclose(V[1:], V2[1:], rtol=1e-12)
    np.testing.assert_allclose(U, U2, atol=1e-12)
    # The maximal slope, α, is reached at the centre.
    slope = np.diff(U2) / np.diff(r)
    assert abs(slope[0]) == pytest.approx(material.alpha, rel=2e-2) and np.abs(slope).max() <= material.alpha


def test_radial_ball_against_quadrature():
    """Central ball source on a disk: ψ_r = −(1/(βr)) ∫_0^r (f − c) s ds by quadrature."""
    material = sh.Material(1.0, 1.3, 0.8)
    R, rho, f0 = 1.0, 0.3, 2.0
    src = sh.Source([sh.Ball([0.0, 0.0], rho, f0)])
    src.validate(sh.Disk(R))
    r = np.linspace(0, R, 41)
    U, V, c = similarity_radial(src, R, np.zeros(2), material, r)
    assert c == pytest.approx(f0 * rho**2 / R**2, rel=1e-14)
    f = lambda s: f0 * (s <= rho)  # noqa: E731
    psi_r = lambda s: (
        -integrate.quad(lambda q: (f(q) - c) * q, 0, s, points=[rho])[0] / (material.beta * s) if s > 0 else 0.0
    )  # noqa: E731
    Vq = np.array([c / (material.gamma * material.alpha) + abs(psi_r(s)) / material.alpha for s in r])
    np.testing.assert_allclose(V, Vq, rtol=1e-11)
    slope = lambda s: psi_r(s) / (c / (material.gamma * material.alpha) + abs(psi_r(s)) / material.alpha)  # noqa: E731
    Uq = np.array([integrate.quad(slope, 0, s, points=[rho] if s > rho else None, epsabs=1e-13)[0] for s in r])
    np.testing.assert_allclose(U, Uq - Uq.min(), atol=1e-10)


def test_exact_method_refuses_silos_without_a_closed_form():
    case = sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=0.1)
    with pytest.raises(sh.CaseError, match="no exact similarity solution is known for a rectangle"):
        sh.similarity(case, "exact")
    off = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.3, 0.0], 0.1, 1.0)], h=0.1)
    with pytest.raises(sh.CaseError, match="not radially symmetric"):
        sh.similarity(off, "exact")
