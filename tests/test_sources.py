"""Sources: every integral a method needs is exact (or converges) and they agree with each other."""

import numpy as np
import pytest
import skfem

import siloheap as sh
from siloheap.discretisations.grid import Grid
from siloheap.discretisations.mesh import Mesh, mesh_silo


def _validated(terms, silo):
    source = sh.Source(terms)
    source.validate(silo)
    return source


def test_1d_integrals_agree():
    """F(L), the cell masses and the P1 load all equal the poured mass: 0.1·0.1 + 0.05 + 0.2·1."""
    silo = sh.Interval(1.0)
    source = _validated([sh.Box([0.45], [0.55], 0.1), sh.Point([0.3], 0.05), sh.Uniform(0.2)], silo)
    total = 0.01 + 0.05 + 0.2
    assert source.cumulative(np.array([1.0]))[0] == pytest.approx(total, rel=1e-15)
    grid = Grid(silo, 0.03125)
    assert source.cell_masses(grid.bounds).sum() == pytest.approx(total, rel=1e-14)
    mesh = mesh_silo(silo, 0.03125)
    assert source.load(mesh, silo).sum() == pytest.approx(total, rel=1e-14)


def test_point_on_a_face_is_shared():
    """A point source on the face between two control volumes gives each half of its mass."""
    silo = sh.Interval(1.0)
    grid = Grid(silo, 0.1)
    masses = _validated([sh.Point([0.55], 1.0)], silo).cell_masses(grid.bounds)[0]
    np.testing.assert_allclose(masses[[5, 6]], [0.5, 0.5], rtol=1e-15)
    assert masses.sum() == pytest.approx(1.0)
    inside = _validated([sh.Point([0.52], 1.0)], silo).cell_masses(grid.bounds)[0]
    assert inside[5] == 1.0 and inside.sum() == 1.0


def test_2d_cell_masses_are_exact():
    """Σ over the control volumes: ball π r² f, box area·f, point mass, uniform |Ω| f — to round-off."""
    silo = sh.Rectangle((2.0, 1.0))
    grid = Grid(silo, 0.05)
    terms = [
        sh.Ball([0.63, 0.41], 0.177, 2.0),
        sh.Box([1.21, 0.3], [1.77, 0.62], 0.5),
        sh.Point([1.5, 0.5], 0.3),
        sh.Uniform(0.1),
    ]
    expected = [np.pi * 0.177**2 * 2.0, 0.56 * 0.32 * 0.5, 0.3, 0.2]
    for term, value in zip(terms, expected):
        masses = _validated([term], silo).cell_masses(grid.bounds)
        assert masses.shape == grid.shape
        assert masses.sum() == pytest.approx(value, rel=1e-13)
        assert masses.min() >= 0


def test_2d_fe_load_converges_for_a_ball():
    """The P1 load of a ball sums to its mass up to the clipped-element quadrature error, about
    (π/6) h² 4^-levels in area (the edge's chords on sub-elements of size h 2^-levels)."""
    from siloheap.problem.sources import CLIP_LEVELS

    silo = sh.Disk(1.0)
    source = _validated([sh.Ball([0.2, -0.1], 0.3, 1.0)], silo)
    for h in (0.1, 0.05):
        mesh = mesh_silo(silo, h)
        error = abs(source.load(mesh, silo).sum() - np.pi * 0.09)
        assert error < 2 * (np.pi / 6) * h**2 * 4.0**-CLIP_LEVELS
    # The first moment too: Σ_i b_i x_i = ∫ f x (P1 interpolation of x is exact).
    b = source.load(mesh, silo)
    assert (b @ mesh.points[:, 0]) / b.sum() == pytest.approx(0.2, abs=1e-5)


def test_point_load_is_the_basis_at_the_point():
    reference = skfem.MeshTri().refined(3)
    mesh = Mesh(reference.p.T, reference.t.T)
    silo = sh.Rectangle((1.0, 1.0))
    p = np.array([0.3, 0.61])
    b = _validated([sh.Point(p, 2.0)], silo).load(mesh, silo)
    assert b.sum() == pytest.approx(2.0)
    # The weights reproduce the point (barycentric coordinates).
    np.testing.assert_allclose(b @ mesh.points / 2.0, p, atol=1e-14)
    assert np.count_nonzero(b) == 3


def test_function_source_quadrature():
    """A smooth user function: cell masses and loads against the exact integrals of f = 1 + x y²."""
    silo = sh.Rectangle((1.0, 1.0))
    f = sh.Function(lambda p: 1.0 + p[:, 0] * p[:, 1] ** 2)
    source = _validated([f], silo)
    grid = Grid(silo, 0.1)
    exact_total = 1.0 + 0.5 / 3.0
    assert source.cell_masses(grid.bounds).sum() == pytest.approx(exact_total, rel=1e-14)
    mesh = mesh_silo(silo, 0.1, grid)
    assert source.load(mesh, silo).sum() == pytest.approx(exact_total, rel=1e-14)
    one_d = _validated([sh.Function(lambda p: 3 * p[:, 0] ** 2)], sh.Interval(1.0))
    np.testing.assert_allclose(one_d.cumulative(np.array([0.2, 0.5, 1.0])), [0.008, 0.125, 1.0], rtol=1e-14)


def test_negative_function_is_refused():
    with pytest.raises(sh.CaseError, match="must return finite values ≥ 0"):
        _validated([sh.Function(lambda p: p[:, 0] - 0.5)], sh.Interval(1.0))


def test_moving_ball_path():
    """The centre moves linearly between the rows of the path and stays at the ends outside it."""
    ball = sh.Ball(None, 0.1, 1.0, path=[[0.0, 0.2, 0.5], [2.0, 0.8, 0.5], [3.0, 0.8, 0.2]])
    ball.validate(sh.Rectangle((1.0, 1.0)), "source[0]")
    np.testing.assert_allclose(ball.center_at(1.0), [0.5, 0.5])
    np.testing.assert_allclose(ball.center_at(2.5), [0.8, 0.35])
    np.testing.assert_allclose(ball.center_at(-1.0), [0.2, 0.5])
    np.testing.assert_allclose(ball.center_at(9.0), [0.8, 0.2])
    leaving = sh.Ball(None, 0.1, 1.0, path=[[0.0, 0.5, 0.5], [1.0, 0.95, 0.5]])
    with pytest.raises(sh.CaseError, match=r"^source\[0\]\.path: the ball leaves the silo"):
        leaving.validate(sh.Rectangle((1.0, 1.0)), "source[0]")
    backwards = sh.Ball(None, 0.1, 1.0, path=[[1.0, 0.5, 0.5], [0.0, 0.6, 0.5]])
    with pytest.raises(sh.CaseError, match="increase strictly"):
        backwards.validate(sh.Rectangle((1.0, 1.0)), "source[0]")


def test_scaled_terms_pour_factor_times_the_mass():
    """term.scaled(k) pours k times the mass in every control volume (f ↦ k f is linear): exact to round-off."""
    silo = sh.Rectangle((2.0, 1.0))
    grid = Grid(silo, 0.05)
    terms = [
        sh.Ball([0.63, 0.41], 0.177, 2.0),
        sh.Box([1.21, 0.3], [1.77, 0.62], 0.5),
        sh.Point([1.5, 0.5], 0.3),
        sh.Uniform(0.1),
        sh.Function(lambda p: 1.0 + p[:, 0] * p[:, 1]),
        sh.Function(lambda p, t: 1.0 + t * p[:, 0], time_dependent=True),
    ]
    for term in terms:
        base = _validated([term], silo).cell_masses(grid.bounds, t=0.5)
        scaled = term.scaled(2.5)
        assert type(scaled) is type(term) and scaled.time_dependent == term.time_dependent
        np.testing.assert_allclose(
            _validated([scaled], silo).cell_masses(grid.bounds, t=0.5), 2.5 * base, rtol=1e-14, atol=0
        )


def test_frozen_terms_are_the_term_at_that_time():
    """frozen(t) is time-independent and pours, at every time, what the term pours at t (exactly)."""
    silo = sh.Rectangle((1.0, 1.0))
    grid = Grid(silo, 0.05)
    ball = sh.Ball(None, 0.1, 1.0, path=[[0.0, 0.3, 0.5], [5.0, 0.5, 0.5]])
    func = sh.Function(lambda p, t: 1.0 + t * p[:, 0], time_dependent=True)
    for term in (ball, func):
        term.validate(silo, "source[0]")
        frozen = term.frozen(2.0)
        assert term.time_dependent and not frozen.time_dependent
        np.testing.assert_array_equal(
            sh.Source([frozen]).cell_masses(grid.bounds, t=7.0), sh.Source([term]).cell_masses(grid.bounds, t=2.0)
        )
    np.testing.assert_array_equal(ball.frozen(9.0).center, [0.5, 0.5])
    box = sh.Box([0.2, 0.2], [0.4, 0.4], 1.0)
    assert box.frozen(3.0) is box


def test_constant_after_is_when_the_source_stops_changing():
    """f(·, t) = f(·, constant_after) for every later t (a ball stays at its path's last centre), and not
    just before it; 0 for a static source, inf with a function of t."""
    silo = sh.Rectangle((1.0, 1.0))
    grid = Grid(silo, 0.05)
    source = _validated(
        [
            sh.Box([0.1, 0.1], [0.2, 0.2], 1.0),
            sh.Ball(None, 0.1, 1.0, path=[[0.0, 0.3, 0.5], [5.0, 0.5, 0.5]]),
            sh.Ball(None, 0.1, 1.0, path=[[1.0, 0.7, 0.3], [3.0, 0.7, 0.7]]),
        ],
        silo,
    )
    assert source.constant_after == 5.0
    final = source.cell_masses(grid.bounds, t=5.0)
    for t in (5.0 + 1e-12, 7.0, 1e6):
        np.testing.assert_array_equal(source.cell_masses(grid.bounds, t=t), final)
    assert not np.array_equal(source.cell_masses(grid.bounds, t=4.9), final)
    np.testing.assert_array_equal(source.frozen(5.0).cell_masses(grid.bounds), final)
    assert _validated([sh.Ball([0.5, 0.5], 0.1, 1.0), sh.Uniform(0.1)], silo).constant_after == 0.0
    rain = sh.Function(lambda p, t: np.full(len(p), 1.0 + t), time_dependent=True)
    assert _validated([sh.Uniform(0.1), rain], silo).constant_after == np.inf


def test_extent_holds_every_cell_a_term_ever_pours_into():
    """The cells with mass lie in the term's extent at every time (a moving ball: its whole path swept)."""
    silo = sh.Rectangle((1.0, 1.0))
    grid = Grid(silo, 0.05)
    terms = [
        sh.Ball(None, 0.1, 1.0, path=[[0.0, 0.3, 0.5], [2.0, 0.6, 0.4], [5.0, 0.5, 0.8]]),
        sh.Ball([0.4, 0.6], 0.15, 1.0),
        sh.Box([0.2, 0.3], [0.5, 0.45], 2.0),
        sh.Point([0.55, 0.5], 0.3),
    ]
    (xlo, xhi), (ylo, yhi) = grid.bounds
    for term in terms:
        term.validate(silo, "source[0]")
        lower, upper = term.extent()
        for t in np.linspace(-1.0, 6.0, 29):
            rows, cols = np.nonzero(sh.Source([term]).cell_masses(grid.bounds, t=t))
            assert np.all((xhi[cols] >= lower[0]) & (xlo[cols] <= upper[0]))
            assert np.all((yhi[rows] >= lower[1]) & (ylo[rows] <= upper[1]))
    assert sh.Uniform(1.0).extent() is None


def test_total_mass_and_singular():
    """Each term's exact mass inside Ω_h: π r² f, the box's area · f, the point's mass, |Ω_h| f; only the
    point mass is singular (a measure, not a function)."""
    cells = (np.zeros((1, 1, 2)), np.zeros((1, 1)))
    terms = [
        sh.Ball([0.5, 0.5], 0.2, 2.0),
        sh.Box([0.1, 0.2], [0.4, 0.7], 0.5),
        sh.Point([0.5, 0.5], 0.3),
        sh.Uniform(0.1),
    ]
    masses = [np.pi * 0.04 * 2.0, 0.3 * 0.5 * 0.5, 0.3, 0.1 * 0.9]
    for term, mass in zip(terms, masses):
        term.validate(sh.Rectangle((1.0, 1.0)), "source[0]")
        assert term.total_mass(0.9, cells) == pytest.approx(mass, rel=1e-15)
        assert term.singular == (term.kind == "point")
