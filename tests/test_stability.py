"""Linear stability of the discrete similarity state (siloheap.stability; the rate and its Jacobian:
siloheap.evolution.grid.scheme).

The semi-discrete system is d(u, v)/dt = R(u, v), R_u = e(u)v, R_v = G(u, v) + f − e(u)v,
e = γ(α − |Du|) (docs/stability.md). The similarity state solves R(U, V) = (c, 0)
and is scale-free (f → λf: U, λV); the eigenvalues σ ± iω of the Jacobian of R
there, translation mode removed, give the growth of perturbations.

Measured facts the tests hold the code to (α = β = γ = 1, box source on [0.4, 0.6]
in Ω = (0, 1); unit square with f on B((0.5, 0.5), 0.1)): at c = 0.5 the 1D
leading mode has σ = 0.366, ω = 2.498 at h = 0.02 (0.388, 2.494 at h = 0.01);
c* = 0.188 at h = 0.01 (0.197 at h = 0.02, 0.184 at h = 0.005); the square at
h = 0.05 has σ = 0.5575 at c = 0.5 and σ = −0.19 at c = 0.0314.
"""

import numpy as np
import pytest

import siloheap as sh
from siloheap.evolution.grid.scheme import TIES, SemiDiscrete
from siloheap.stability.analysis import stability
from siloheap.stability.scan import scan
from siloheap.stability.state import similarity_state

BOX_1D = (0.4, 0.6)


def box_case(h, intensity=1.0, support=BOX_1D):
    return sh.Case(silo=sh.Interval(1.0), source=[sh.Box([support[0]], [support[1]], intensity)], h=h)


def square_case(h, intensity=1.0):
    return sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, intensity)], h=h)


def disk_case(h, intensity=1.0):
    return sh.Case(silo=sh.Disk(0.5), source=[sh.Ball([0.0, 0.0], 0.1, intensity)], h=h)


@pytest.fixture(scope="module")
def state_1d():
    """The 1D box's similarity state at h = 0.02 (c = 0.2 for intensity 1)."""
    return similarity_state(box_case(0.02))


def _kernel_rate(semi, u, v, dt):
    """(one kernel step − state)/Δt: the kernel's reading of R."""
    from siloheap.evolution.grid import kernels, scheme

    g = semi.grid
    u_out, v_out = np.empty_like(u), np.empty_like(v)
    stats = np.empty((g.shape[0] + 1, kernels.N_STATS))
    params = kernels.step_parameters(1 / g.h, 1 / g.h, semi.alpha, semi.beta, semi.gamma, dt)
    scheme.step_numpy(u, v, semi.f, g.mask, 1 / g.extents[0], 1 / g.extents[1], params, u_out, v_out, stats)
    return (u_out - u) / dt, (v_out - v) / dt


@pytest.mark.parametrize("case", [box_case(0.05), square_case(0.1), disk_case(0.1)], ids=["1d", "square", "disk"])
def test_rate_is_the_kernel_step_as_dt_goes_to_zero(case):
    """(step(x, Δt) − x)/Δt = R(x) + O(Δt) for the kernel's step, on random states.

    The kernel is explicit in the transport and pointwise implicit in the exchange, so
    the difference is Δt·e·(G + f − e v) + O(Δt²): the error must fall tenfold with
    Δt (fitted log-log slope 1) and be below 1e-3 relative at Δt = 1e-5 (measured
    1.5e-4 relative on these states).
    """
    semi = SemiDiscrete.from_case(case)
    rng = np.random.default_rng(1)
    u = rng.random(semi.grid.shape) * semi.grid.mask
    v = rng.random(semi.grid.shape) * semi.grid.mask
    ru, rv = semi.rate(u, v)
    scale = max(np.abs(ru).max(), np.abs(rv).max())
    dts = np.array([1e-3, 1e-4, 1e-5])
    errors = []
    for dt in dts:
        ku, kv = _kernel_rate(semi, u, v, dt)
        errors.append(max(np.abs(ku - ru).max(), np.abs(kv - rv).max()))
    slope = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert slope == pytest.approx(1.0, abs=0.05)
    assert errors[-1] < 1e-3 * scale


@pytest.mark.parametrize("case", [box_case(0.05), square_case(0.1), disk_case(0.1)], ids=["1d", "square", "disk"])
def test_jacobian_matches_central_differences_of_the_rate(case):
    """The assembled sparse Jacobian equals central differences of R away from ties.

    At a random state no two one-sided differences tie, so R is smooth there; the
    central difference with ε = 1e-7 is accurate to ~ε²·R''' + round-off/ε ≈ 1e-7
    relative to the largest entry (measured 7e-10 relative).
    """
    semi = SemiDiscrete.from_case(case)
    rng = np.random.default_rng(2)
    x = np.concatenate([rng.random(semi.n), rng.random(semi.n)])
    J = semi.jacobian(x).toarray()
    eps = 1e-7
    cols = [(semi.rate_vector(x + eps * e) - semi.rate_vector(x - eps * e)) / (2 * eps) for e in np.eye(2 * semi.n)]
    assert np.abs(J - np.column_stack(cols)).max() < 1e-7 * np.abs(J).max()
    # Mass balance: wᵀJ = 0 and the translation mode is in the kernel.
    assert np.abs(semi.weights @ J).max() < 1e-10 * np.abs(J).max()
    assert np.abs(J[:, : semi.n].sum(axis=1)).max() < 1e-10 * np.abs(J).max()


def test_similarity_state_solves_the_steady_equations(state_1d):
    """R(U, V) = (c, 0): e(U)V = c at every node, mass-balanced c, V > 0, |DU| < α.

    Newton's method converges quadratically from the evolution's end state (2
    iterations measured); the residual is at round-off, 1e-12 relative.
    """
    s = state_1d
    semi = s.semi
    assert s.residual < 1e-10
    assert s.c == pytest.approx(0.2, rel=1e-12)
    e = semi.exchange(s.U)
    np.testing.assert_allclose(e * s.V, s.c, rtol=1e-10)
    assert s.V.min() > 0 and e.min() > 0
    assert s.U.min() == 0.0


def test_similarity_state_is_scale_free():
    """f → λf gives (U, λV, λc) exactly: evolutions at two reference intensities agree.

    The reference evolutions at c = 0.01 and c = 0.04 differ (and stop at different
    times), but Newton's solutions, rescaled to the case's c, agree to round-off
    (measured 6e-17 in U, 2e-16 relative in V); the rescaled state's residual stays
    at round-off.
    """
    case = box_case(0.02)
    a = similarity_state(case, c_reference=0.01)
    b = similarity_state(case, c_reference=0.04)
    assert a.evolution_t != b.evolution_t
    np.testing.assert_allclose(a.U, b.U, atol=1e-9)
    np.testing.assert_allclose(a.V, b.V, rtol=1e-9)
    doubled = a.at(2.5 * a.c)
    np.testing.assert_allclose(doubled.V, 2.5 * a.V)
    assert doubled.residual < 1e-10


def test_similarity_state_from_a_coarser_grid_is_the_same():
    """The fine grid's state from the coarse one (interpolated + Newton) equals the
    state from its own evolution: the steady equations have one solution (measured
    agreement 1e-15; Newton takes 4 iterations from the interpolated state)."""
    case = square_case(0.05)
    own = similarity_state(case, max_nodes=10**9)
    chained = similarity_state(case, max_nodes=100)
    assert chained.timings["evolution"] == 0.0
    np.testing.assert_allclose(chained.U, own.U, atol=1e-9)
    np.testing.assert_allclose(chained.V, own.V, rtol=1e-9)


def _rk4_signal(semi, x0, c, t_end, dt, node):
    """Classical RK4 on the nonlinear R; returns the times and δu(t) at one node,
    δu = u − (U + ct)."""
    x = x0.copy()
    times, signal = [], []
    for k in range(1, int(round(t_end / dt)) + 1):
        k1 = semi.rate_vector(x)
        k2 = semi.rate_vector(x + 0.5 * dt * k1)
        k3 = semi.rate_vector(x + 0.5 * dt * k2)
        k4 = semi.rate_vector(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        times.append(k * dt)
        signal.append(x[node] - x0[node] - c * k * dt)
    return np.array(times), np.array(signal)


def test_leading_eigenvalue_is_the_growth_of_a_seeded_evolution(state_1d):
    """σ, ω of `stability` match a perturbed similarity state integrated in time.

    1D box, h = 0.02, c = 0.5: the eigen-solver gives σ = 0.366, ω = 2.498; the next
    mode has σ = −0.018, so by t = 10 a random seed (amplitude 1e-9, no mass) is
    the leading mode to ~2 %. Classical RK4 (Δt = 0.005, well inside its stability
    limit on this grid) integrates the nonlinear R; δu at the wall then behaves like
    e^{σt} cos(ωt + φ): its extrema over t ∈ [10, 30] grow like e^{σt} and are π/ω
    apart. Required: σ within 5 %, ω within 2 % (measured 0.9 % and 0.3 %: the
    rest of the second mode and the finite sampling of the extrema).
    """
    state = state_1d.at(0.5)
    result = stability(None, modes=3, state=state)
    assert result.sigma == pytest.approx(0.366, abs=0.002)
    semi = state.semi
    rng = np.random.default_rng(3)
    seed = rng.standard_normal(2 * semi.n)
    seed[: semi.n] -= (semi.weights @ seed) / semi.weights[: semi.n].sum()
    x0 = np.concatenate([state.U, state.V])
    times, signal = _rk4_signal(semi, x0 + 1e-9 * seed, state.c, 30.0, 0.005, node=0)
    a = np.abs(signal)
    peaks = np.flatnonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:])) + 1
    peaks = peaks[times[peaks] > 10.0]
    sigma_fit = np.polyfit(times[peaks], np.log(a[peaks]), 1)[0]
    omega_fit = np.pi / np.mean(np.diff(times[peaks]))
    assert sigma_fit == pytest.approx(result.sigma, rel=0.05)
    assert omega_fit == pytest.approx(result.omega, rel=0.02)


def test_eigenpairs_are_mass_free_and_exact(state_1d):
    """Each returned (λ, x) satisfies Jx = λx to 1e-10 relative, carries no mass, and
    the translation mode (λ = 0, x = (1, 0)) is absent even at c*, where the leading
    σ is ~0 (its ω = 1.6 there)."""
    result = stability(None, modes=6, state=state_1d.at(0.197))
    semi = state_1d.semi
    assert result.info["residual"] < 1e-10
    assert abs(result.sigma) < 0.005 and result.omega > 1.0
    assert np.all(np.abs(result.eigenvalues) > 0.1)
    vol = semi.grid.volume
    for mode in result.modes:
        du, dv = mode
        assert abs((vol * (du + dv)).sum()) < 1e-10 * np.abs(du).max() * vol.sum()


def test_krylov_windows_find_the_rightmost_of_the_dense_spectrum():
    """On a masked disk (h = 1/16, c = 0.5) the 8 rightmost eigenvalues from the
    shift-invert windows are the 8 rightmost of a dense eigen-solve of the same J.

    Some of them are staircase wall modes far from the real axis (measured 0.497 +
    11.36i, second only to the quadrupole-like 0.502 + 4.44i), which the window at
    the real shift alone misses: the scan up the imaginary axis is needed
    (docs/stability.md). Agreement measured 5e-13.
    """
    case = disk_case(1 / 16)
    state = similarity_state(case).at(0.5)
    result = stability(None, modes=8, state=state)
    J = state.semi.jacobian(np.concatenate([state.U, state.V])).toarray()
    lam = np.linalg.eigvals(J)
    lam = lam[(np.abs(lam) > 1e-8) & (lam.imag >= -1e-9)]
    lam = np.sort_complex(lam[np.argsort(-lam.real)][:8])
    np.testing.assert_allclose(np.sort_complex(result.eigenvalues), lam, atol=1e-8)
    real_only = stability(None, modes=8, state=state, frequencies=(0.0,))
    assert np.abs(np.sort_complex(real_only.eigenvalues) - lam).max() > 0.1


def test_tie_rule_does_not_move_eigenvalues_on_a_symmetric_grid():
    """The summit node of a symmetric state ties D⁻U = −D⁺U. The one-sided Jacobians
    differ from the mean by a map from antisymmetric to symmetric perturbations only,
    so J is block-triangular in the (symmetric, antisymmetric) split and the
    eigenvalues of all three rules are the same (measured 4e-12 apart, the dense
    solver's round-off)."""
    case = box_case(0.02)
    base = similarity_state(case).at(0.5)
    x = np.concatenate([base.U, base.V])
    assert any(np.any(np.abs(minus + plus) < 1e-9) for _, plus, minus in base.semi._differences(base.U))
    spectra = []
    for tie in TIES:
        semi = SemiDiscrete(base.grid, sh.Material(), base.semi.f, tie=tie)
        spectra.append(np.sort_complex(np.linalg.eigvals(semi.jacobian(x).toarray())))
    assert np.abs(spectra[1] - spectra[0]).max() < 1e-8
    assert np.abs(spectra[2] - spectra[0]).max() < 1e-8


@pytest.mark.parametrize(
    "case, sigma",
    [(box_case(0.02, 0.1, (0.45, 0.55)), -0.16), (square_case(0.05), -0.19)],
    ids=["1d-paper", "square-paper"],
)
def test_the_papers_intensities_are_stable(case, sigma):
    """The paper's cases (c = 0.01 in 1D, 0.0314 on the square) have σ < 0.

    Measured σ = −0.161 (1D, f = 0.1 on [0.45, 0.55], h = 0.02) and −0.189 (square,
    h = 0.05); required: σ < 0 and within 0.05 of those.
    """
    result = stability(case, modes=1)
    assert result.c < 0.035
    assert result.sigma < 0
    assert result.sigma == pytest.approx(sigma, abs=0.05)


@pytest.mark.parametrize(
    "case, sigma, omega",
    [(box_case(0.02), 0.366, 2.50), (square_case(0.05), 0.557, 3.36)],
    ids=["1d", "square"],
)
def test_half_intensity_is_unstable(case, sigma, omega):
    """At c = 0.5 the similarity state is unstable: a growing oscillation.

    Measured: 1D box σ = 0.366, ω = 2.50 (h = 0.02; 0.39, 2.5 at h = 0.01 as
    independently measured); square σ = 0.557, ω = 3.36, the diagonal quadrupole
    (h = 0.05). Required within 0.01 (the eigen-solver is exact to ~1e-12; the
    tolerance only allows for the reference state's round-off).
    """
    result = stability(case, modes=4, c=0.5)
    assert result.sigma > 0
    assert result.sigma == pytest.approx(sigma, abs=0.01)
    assert result.omega == pytest.approx(omega, abs=0.02)
    if case.silo.dim == 2:
        # The diagonal quadrupole: like (x − ½)(y − ½), odd under x → 1 − x and even
        # under the swap x ↔ y.
        du = result.modes[0, 0]
        assert np.abs(du + du[:, ::-1]).max() < 1e-6
        assert np.abs(du - du.T).max() < 1e-6


def test_scan_finds_the_critical_intensity_of_the_1d_box():
    """σ(c) crosses 0 at c* = 0.188 for the 1D box at h = 0.01 (independently
    measured ≈ 0.19; 0.197 at h = 0.02, 0.184 at h = 0.005): required within 0.005.
    σ(c) increases through the rows (−0.115 at c = 0.1, +0.145 at 0.3)."""
    out = scan(box_case(0.01), cs=[0.1, 0.15, 0.2, 0.25, 0.3], modes=3)
    assert out["c_star"] == pytest.approx(0.188, abs=0.005)
    sigmas = [row["sigma"] for row in out["rows"]]
    assert np.all(np.diff(sigmas) > 0)
    assert sigmas[0] == pytest.approx(-0.115, abs=0.01)
    assert sigmas[-1] == pytest.approx(0.145, abs=0.01)
    assert set(out["rows"][0]) >= {"c", "sigma", "omega"}


def test_summaries_are_json_ready(state_1d):
    """The summaries are plain JSON (keys c, sigma, omega; c_star and rows for scans)."""
    import json

    result = stability(None, modes=2, state=state_1d)
    summary = json.loads(json.dumps(result.to_dict()))
    assert {"c", "sigma", "omega"} <= set(summary)
    assert summary["sigma"] == pytest.approx(result.sigma)
    out = json.loads(json.dumps(scan(None, cs=[0.1, 0.3], modes=2, state=state_1d)))
    assert {"c_star", "rows"} <= set(out)
