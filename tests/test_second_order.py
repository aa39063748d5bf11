"""The second-order grid scheme (siloheap.evolution.grid.second): its Jacobian, its step, its orders.

The scheme integrates d(u, v)/dt = R(u, v) = (e v, G + f − e v), e = γ(α − |D₂u|), with the
Godunov slope of smoothness-weighted ENO2 differences and the upwind flux −β v_face s with
reconstructed face values, in Heun's SSP Runge–Kutta 2 on the semi-implicit stage
(docs/method.md §5.7).

Exact solutions used: the 1D similarity solution of the paper's Table 1 case (docs/method.md §3:
f = 0.1 on [0.45, 0.55], Ω = (0, 1), α = β = γ = 1; V = F(L)/(γαL) + |G|/(αβ),
U' = αG/(βF(L)/(γL) + |G|), G(x) = xF(L)/L − F(x)); the continuum's critical intensity of the 1D box
[0.4, 0.6], c* = 0.1794 (docs/stability.md §4).
"""

import numpy as np
import pytest

import siloheap as sh
from siloheap.discretisations.grid import Grid
from siloheap.evolution.grid import kernels, second
from siloheap.evolution.grid.scheme import newton_similarity
from siloheap.evolution.grid.second import SecondOrder, step_second_numpy
from siloheap.solutions.exact import exact_at
from siloheap.stability.scan import scan
from siloheap.stability.state import similarity_state

from .helpers import assert_jacobian_is_the_rate_derivative, smooth_state

MATERIAL = sh.Material(0.9, 1.3, 0.7)
SILOS = {
    "interval": (sh.Interval(1.0), 0.05),
    "square": (sh.Rectangle((1.0, 0.8)), 0.1),
    "lshape": (sh.LShape(1.0), 0.125),
}
#: The continuum's critical intensity of the 1D box (docs/stability.md §4).
C_STAR_CONTINUUM = 0.1794


def table1_case(h, **evolution):
    options = sh.EvolutionOptions(**evolution) if evolution else None
    kwargs = {} if options is None else {"evolution": options}
    return sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 0.1)], h=h, **kwargs)


@pytest.mark.parametrize("silo", sorted(SILOS))
def test_jacobian_is_the_derivative_of_the_second_order_rate(silo):
    """The Jacobian assembled from the second-order pieces' partials equals central differences of
    the rate on a smooth random state (Taylor: O(ε²) where no branch ties; ε = 1e-6), to 1e-6 of
    its largest entry, on a vertex-centred interval and rectangle (walls on nodes) and on the
    cell-centred L-shape (walls on faces). The identities wᵀJ = 0 (mass balance) and J(1, 0) = 0
    (translation) hold to round-off (1e-12)."""
    grid = Grid(*SILOS[silo])
    u, v, f = smooth_state(grid, seed=3)
    semi = SecondOrder(grid, MATERIAL, f)
    assert_jacobian_is_the_rate_derivative(semi, np.concatenate([u, v]))


def _step(grid, u, v, f, dt, step=step_second_numpy):
    params = kernels.step_parameters(1 / grid.h, 1 / grid.h, MATERIAL.alpha, MATERIAL.beta, MATERIAL.gamma, dt)
    u_out, v_out = np.full(grid.shape, np.nan), np.full(grid.shape, np.nan)
    stats = np.empty((grid.shape[0] + 1, kernels.N_STATS))
    step(u, v, f, grid.mask.astype(np.uint8), 1 / grid.extents[0], 1 / grid.extents[1], params, u_out, v_out, stats)
    return u_out, v_out, kernels.StepStats(*stats[-1])


@pytest.mark.parametrize("silo", sorted(SILOS))
def test_a_step_conserves_mass_keeps_v_positive_and_follows_the_rate(silo):
    """On a random state (v zero at 40 % of the nodes, a random source): Σ|cell|(u + v) grows by
    exactly Δt Σ|cell| f (1e-12 relative), v stays ≥ 0 at Δt = 1/(outflow-and-erosion rate of both
    stages), and (step − x)/Δt = R(x) + O(Δt): the difference from the second-order rate halves
    with Δt (Heun on the semi-implicit stage is consistent with R). Inactive nodes are unchanged."""
    grid = Grid(*SILOS[silo])
    rng = np.random.default_rng(7)
    n = grid.n_active
    u = grid.from_nodes(rng.random(n), fill=0.0)
    v = grid.from_nodes(0.3 * rng.random(n) * (rng.random(n) > 0.4), fill=0.0)
    f = grid.from_nodes(rng.random(n) * (rng.random(n) > 0.6), fill=0.0)
    vol = grid.volume
    _, _, stats = _step(grid, u, v, f, 1e-9)
    dt = 1.0 / stats.outflow_max
    for _ in range(3):  # the rate of the step taken is reported by the step: shrink until it is met
        u_out, v_out, stats = _step(grid, u, v, f, dt)
        if dt * stats.outflow_max <= 1:
            break
        dt = 1.0 / stats.outflow_max
    mass = (vol * (u + v)).sum()
    assert abs((vol * (u_out + v_out)).sum() - mass - dt * (vol * f).sum()) < 1e-12 * mass
    assert v_out[grid.mask].min() >= 0
    inactive = ~grid.mask
    assert np.array_equal(u_out[inactive], u[inactive]) and np.array_equal(v_out[inactive], v[inactive])
    semi = SecondOrder(grid, MATERIAL, f)
    rate = semi.rate_vector(np.concatenate([grid.to_nodes(u), grid.to_nodes(v)]))
    errors = []
    for dt in (1e-4, 5e-5):
        u_out, v_out, _ = _step(grid, u, v, f, dt)
        got = np.concatenate([grid.to_nodes(u_out - u), grid.to_nodes(v_out - v)]) / dt
        errors.append(np.abs(got - rate).max())
    assert errors[1] / errors[0] == pytest.approx(0.5, abs=0.05)


@pytest.fixture(scope="module")
def table1_states():
    """The second-order scheme's discrete similarity states of the Table 1 case (Newton's method from
    the first-order state) and their errors against the exact solution at the nodes."""
    rows = []
    for h in (0.01, 0.005, 0.0025, 0.00125):
        case = table1_case(h)
        first = similarity_state(case)
        semi = SecondOrder.from_case(case)
        U, V, c, residual, _ = newton_similarity(semi, first.U, first.V)
        U_ex, V_ex, _ = exact_at(case, semi.grid.points)
        rows.append({
            "h": h, "U": U, "V": V, "residual": residual,
            "U_err": np.abs(U - (U_ex - U_ex.min())).max(), "V_err": np.abs(V - V_ex).max(),
            "U_first": np.abs(first.U - (U_ex - U_ex.min())).max(), "V_first": np.abs(first.V - V_ex).max(),
        })  # fmt: skip
    return rows


def test_table1_similarity_state_is_second_order(table1_states):
    """Table 1 case, the discrete similarity state against the exact one at the nodes: ‖U − u‖∞ at
    fitted order ≥ 1.8 and ‖V − v‖∞ at ≥ 1.5 over h = 0.01 … 0.00125 (measured 2.02 and 1.59:
    U 1.81e-5, 4.57e-6, 1.11e-6, 2.73e-7; V 1.60e-5, 4.12e-6, 1.20e-6, 6.08e-7), and ‖V − v‖∞ at
    h = 0.01 at least 10× below the first-order scheme's 4.50e-4 (measured 1.60e-5, 28×). Newton's
    residual below 1e-10 c."""
    hs = np.log([row["h"] for row in table1_states])
    for key, order in (("U_err", 1.8), ("V_err", 1.5)):
        slope = np.polyfit(hs, np.log([row[key] for row in table1_states]), 1)[0]
        assert slope >= order, (key, slope)
    first = table1_states[0]
    assert first["V_first"] == pytest.approx(4.5e-4, rel=1e-3)
    assert first["V_err"] <= first["V_first"] / 10
    assert first["U_err"] < 2.5e-5
    assert max(row["residual"] for row in table1_states) < 1e-10


def test_the_evolution_settles_at_the_second_order_state():
    """The second-order step, run by the evolution loop with the unchanged stop rule (tol 1e-5) on
    the Table 1 case at h = 0.02, stops at similarity (no chatter of the weights: the first-order
    run stops at t = 39.4 after 1459 steps), mass balanced to 1e-12, v ≥ 0 throughout, at the
    second-order scheme's discrete similarity state within the stop rule's accuracy (max|u − U| below
    20 tol max U, measured 5e-7 relative)."""
    case = table1_case(0.02, tol=1e-5, backend="numpy")
    evolution = sh.Evolution(case)
    evolution.stepper.kernel = step_second_numpy
    result = evolution.run()
    assert result.converged and result.meta["stop"] == "similarity"
    poured = result.t * 0.01
    assert abs(evolution.mass(result) - poured) < 1e-12 * poured
    semi = SecondOrder.from_case(case)
    first = similarity_state(case)
    U, V, _, _, _ = newton_similarity(semi, first.U, first.V)
    u = evolution.stepper.to_nodes(result.u) if np.ndim(result.u) > 1 else np.asarray(result.u)
    u = u - u.min()
    assert np.abs(u - U).max() < 20 * 1e-5 * U.max()


def test_second_order_critical_intensity_of_the_1d_box():
    """The 1D box [0.4, 0.6], α = β = γ = 1: c* of the second-order scheme's own linearisation at
    h = 0.01 within 2e-3 of the continuum's 0.1794 (measured 0.17949: 9e-5 away, the continuum's own
    extrapolation error is ±1e-4; the first-order scheme's is 0.1880), and the same at h = 0.02
    (measured 0.17954) to 1e-4."""
    results = {}
    for h in (0.02, 0.01):
        case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], 1.0)], h=h)
        state = similarity_state(case, order=2)
        assert isinstance(state.semi, SecondOrder)
        results[h] = scan(case, cs=[0.17, 0.19], modes=3, state=state, xtol=1e-9)["c_star"]
    assert results[0.01] == pytest.approx(C_STAR_CONTINUUM, abs=2e-3)
    assert results[0.02] == pytest.approx(results[0.01], abs=1e-4)


def test_van_leer_limiter_is_second_order_on_smooth_data_and_bounded():
    """ψ(a, b) = 2ab/(a + b) where ab > 0: ψ(a, a) = a, ψ(a, a(1 + δ)) = a(1 + δ/2) + O(δ²), and
    0 ≤ ψ/a ≤ 2 min(1, b/a) (so v^L lies between v_a and v_b); 0 where ab ≤ 0."""
    a = np.array([1.0, 1.0, 2.0, -1.0, 1.0])
    b = np.array([1.0, 1.001, 0.1, 3.0, -1.0])
    psi = second.limiter(a, b)
    assert psi[0] == 1.0
    assert psi[1] == pytest.approx(1.0005, abs=1e-6)
    assert 0 < psi[2] <= 2 * 0.1
    assert psi[3] == 0 and psi[4] == 0


@pytest.mark.parametrize("silo", sorted(SILOS))
def test_compiled_step_is_the_numpy_step(silo):
    """The compiled second-order step (second_kernels.SecondKernel) equals the numpy step on random
    states (v zero at 40 % of the nodes, a random source) of the interval, a rectangle and the
    cell-centred L-shape: new u and v to 1e-12 relative to their largest change, the statistics to
    1e-12 relative; inactive nodes unchanged."""
    from siloheap.evolution.grid.second_kernels import second_step

    grid = Grid(*SILOS[silo])
    rng = np.random.default_rng(13)
    n = grid.n_active
    u = grid.from_nodes(rng.random(n), fill=0.0)
    v = grid.from_nodes(0.3 * rng.random(n) * (rng.random(n) > 0.4), fill=0.0)
    f = grid.from_nodes(rng.random(n) * (rng.random(n) > 0.6), fill=0.0)
    compiled = second_step(grid.mask, 1 / grid.extents[0], 1 / grid.extents[1], (grid.h, grid.h))
    u_np, v_np, stats_np = _step(grid, u, v, f, 2e-3)
    u_nb, v_nb, stats_nb = _step(grid, u, v, f, 2e-3, step=compiled)
    scale = max(np.abs(u_np - u).max(), np.abs(v_np - v).max())
    assert np.abs(u_nb - u_np).max() < 1e-12 * scale
    assert np.abs(v_nb - v_np).max() < 1e-12 * scale
    np.testing.assert_allclose(np.array(stats_nb), np.array(stats_np), rtol=1e-12, atol=1e-14 * scale)
    inactive = ~grid.mask
    assert np.array_equal(u_nb[inactive], u[inactive]) and np.array_equal(v_nb[inactive], v[inactive])


ROW_GRIDS = {
    "interval (wall nodes)": (sh.Interval(1.0), 0.02),
    "rectangle (wall nodes)": (sh.Rectangle((1.0, 0.7)), 0.05),
    "L-shape (wall faces)": (sh.LShape(1.0), 0.05),
    "L-shape, arms of 4 cells": (sh.LShape(1.0), 0.125),
}


@pytest.mark.parametrize("name", ROW_GRIDS)
def test_the_padded_lines_give_the_node_maps_rate_bit_for_bit(name):
    """The rate on padded lines (second_rows: the stencils at fixed offsets, the standing layer
    mirrored three deep beyond each wall, NaN for the rolling layer) equals the rate through the
    node maps (second_kernels._rate) to the last bit, e, G + f and the outflow rate, on random
    states of grids with walls through nodes and walls on faces; and a whole compiled step taken
    either way is the same step."""
    from siloheap.evolution.grid import second_kernels
    from siloheap.evolution.grid.second_rows import RowLayout, rate_rows

    grid = Grid(*ROW_GRIDS[name])
    kernel = second_kernels.second_step(grid.mask, 1 / grid.extents[0], 1 / grid.extents[1], (grid.h, grid.h))
    assert kernel.layout is not None
    n = len(kernel.index)
    rng = np.random.default_rng(23)
    u, v = rng.random(n), 0.3 * rng.random(n) * (rng.random(n) > 0.4)
    f = rng.random(n) * (rng.random(n) > 0.6)
    a, b, g = MATERIAL.alpha, MATERIAL.beta, MATERIAL.gamma
    maps = [np.empty(n) for _ in range(3)]
    rows = [np.empty(n) for _ in range(3)]
    second_kernels._rate(
        u, v, f, kernel.prev, kernel.next, kernel.left, kernel.right, kernel.inv, kernel.hs, kernel.smooth,
        kernel.cut, a, b, g, *maps, kernel.work,
    )  # fmt: skip
    rate_rows(kernel.layout, u, v, f, kernel.hs, kernel.smooth, a, b, g, *rows)
    for x, y in zip(maps, rows):
        np.testing.assert_array_equal(x, y)
    state = [grid.from_nodes(x, fill=0.0) for x in (u, v, f)]
    by_rows = _step(grid, *state, 2e-3, step=kernel)
    kernel.rows = second_kernels.row_arrays(None, len(kernel.hs), n)
    by_maps = _step(grid, *state, 2e-3, step=kernel)
    for x, y in zip(by_rows, by_maps):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert RowLayout.build(grid.mask, 1 / grid.extents[0], 1 / grid.extents[1], (grid.h, grid.h)) is not None


def test_lines_too_short_for_the_mirror_take_the_node_maps():
    """A grid with a run of fewer than RUN_MIN active nodes along a line (the L-shape at h = 1/4, a
    strip three nodes high) has no padded layout: its compiled step goes through the node maps and
    still equals the numpy step."""
    from siloheap.evolution.grid.second_kernels import second_step

    for silo, h in ((sh.LShape(1.0), 0.25), (sh.Rectangle((1.0, 0.2)), 0.1)):
        grid = Grid(silo, h)
        kernel = second_step(grid.mask, 1 / grid.extents[0], 1 / grid.extents[1], (grid.h, grid.h))
        assert kernel.layout is None and not kernel.rows[0]
        rng = np.random.default_rng(3)
        state = [grid.from_nodes(rng.random(grid.n_active), fill=0.0) for _ in range(3)]
        u_nb, v_nb, _ = _step(grid, *state, 1e-3, step=kernel)
        u_np, v_np, _ = _step(grid, *state, 1e-3)
        scale = max(np.abs(u_np - state[0]).max(), np.abs(v_np - state[1]).max())
        assert np.abs(u_nb - u_np).max() < 1e-12 * scale and np.abs(v_nb - v_np).max() < 1e-12 * scale


def test_scheme_second_in_the_evolution_table():
    """``scheme = "second"`` runs the compiled second-order step on the grid: the Table 1 case at
    h = 0.01 (tol 1e-5) stops at similarity with ‖V − v‖∞ against the exact V below 4.5e-5 (measured
    1.59e-5; first order 4.50e-4), the stepper's linearisation is the second-order rate; the
    second-order scheme with the paper's slope is refused; on the triangulation it runs the mesh's
    compiled second-order step (tests/test_mesh_second.py), on a curved silo with open edges (the
    mesh) it is refused; a bay with an open edge on the grid linearises the second-order rate with
    its open faces (tests/test_second_open.py)."""
    case = table1_case(0.01, tol=1e-5, scheme="second")
    evolution = sh.Evolution(case)
    assert isinstance(evolution.stepper.linearisation(), SecondOrder)
    result = evolution.run()
    assert result.converged
    _, V_ex, _ = exact_at(case, evolution.stepper.grid.points)
    assert np.abs(evolution.stepper.to_nodes(result.v) - V_ex).max() < 4.5e-5
    with pytest.raises(sh.CaseError):
        sh.EvolutionOptions(scheme="second", slope="maxabs")
    disk = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.0, 0.0], 0.3, 1.0)], h=0.2,
                   evolution=sh.EvolutionOptions(scheme="second"))  # fmt: skip
    from siloheap.evolution.mesh import second_kernels

    assert sh.Evolution(disk).stepper._threaded.serial.__module__ == second_kernels.__name__
    open_disk = sh.Case.from_dict({
        "silo": {"shape": "disk", "radius": 1.0}, "boundary": {"open": [{"angles": [0, 90]}]},
        "source": [{"kind": "ball", "center": [0.0, 0.0], "radius": 0.3, "intensity": 1.0}],
        "grid": {"h": 0.2}, "evolution": {"scheme": "second"},
    })  # fmt: skip
    with pytest.raises(sh.CaseError, match="open edges"):
        sh.Evolution(open_disk)
    from siloheap.evolution.grid.outlets import OpenSemiDiscrete

    open_bay = sh.Case.from_dict({
        "silo": {"shape": "rectangle", "size": [1.0, 0.5]}, "boundary": {"open": [{"edge": 0}]},
        "source": [{"kind": "uniform", "intensity": 1.0}], "grid": {"h": 0.1}, "evolution": {"scheme": "second"},
    })  # fmt: skip
    linearised = sh.Evolution(open_bay).stepper.linearisation()
    assert isinstance(linearised, OpenSemiDiscrete) and isinstance(linearised.semi, SecondOrder)


def test_stability_command_linearises_the_second_order_scheme(tmp_path, capsys):
    """``siloheap stability --scheme second --scan`` on the 1D box [0.4, 0.6] at h = 0.01 finds the
    second-order scheme's c* within 2e-3 of the continuum's 0.1794 (measured 0.179494; the default,
    first-order scheme's is 0.1880, measured 0.187975, as docs/method.md §5.7 gives); the case's
    ``[evolution] scheme = "second"`` linearises the same scheme (the same leading eigenvalue to
    round-off); a transport the analysis has no Jacobian of, and ``--scheme`` with ``--continuum``,
    are refused with one line naming the option (exit 2)."""
    import json

    from siloheap.interfaces.cli import main

    box = (
        '[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "box"\nlower = [0.4]\nupper = [0.6]\n'
        "intensity = 1.0\n[grid]\nh = 0.01\n"
    )
    path, second_path = tmp_path / "box.toml", tmp_path / "second.toml"
    path.write_text(box)
    second_path.write_text(box + '[evolution]\nscheme = "second"\n')

    def run(*args):
        assert main(["stability", *args, "--json", "--modes", "2"]) == 0
        return json.loads(capsys.readouterr().out)

    second = run(str(path), "--scheme", "second", "--scan")
    assert second["c_star"] == pytest.approx(C_STAR_CONTINUUM, abs=2e-3)
    first = run(str(path), "--scan")
    assert first["c_star"] == pytest.approx(0.1880, abs=5e-4)
    from_case = run(str(second_path))
    assert from_case["sigma"] == pytest.approx(second["sigma"], rel=1e-9, abs=1e-12)
    assert abs(from_case["sigma"] - first["sigma"]) > 1e-3
    for args, option in ((["--scheme", "node"], "--scheme"), (["--scheme", "second", "--continuum"], "--scheme")):
        assert main(["stability", str(path), *args]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and option in err


def test_second_order_decay_rate_is_the_continuums():
    """Why second-order runs stop later than first-order ones: the transient's leading decay rate.
    Table 1 case (c = 0.01), the leading eigenvalue σ + iω of each scheme's own linearisation at its
    similarity state against the continuum's (docs/stability.md §4, extrapolated from 200…1600
    cells: σ = −0.15123, ω = 0.28408). The second-order σ at h = 0.02 and 0.01 is within 1e-3 of
    it (measured −0.1507, −0.1511), the first-order one 5e-3 and more away (measured −0.1612,
    −0.1562: damped faster by O(h), approaching the continuum's at first order), and ω within 2e-3
    for the second order. So the second-order run's longer transient is the model's, not the
    scheme's or the stop rule's."""
    from siloheap.stability.analysis import stability
    from siloheap.stability.continuum import continuum_stability

    case = table1_case(0.01)
    lead = continuum_stability(case).leading
    for h in (0.02, 0.01):
        sigmas = {}
        for order in (1, 2):
            state = similarity_state(table1_case(h), order=order)
            z = stability(None, modes=2, state=state).eigenvalues[0]
            sigmas[order] = z
        assert abs(sigmas[2].real - lead.sigma) < 1e-3
        assert abs(abs(sigmas[2].imag) - lead.omega) < 2e-3
        assert sigmas[1].real < lead.sigma - 5e-3


def test_second_order_stopping_times_are_converged_in_h():
    """The Table 1 case from the empty silo (tol 1e-5, compiled): the second-order runs stop at
    t = 41.95, 42.43 at h = 0.02, 0.01 (within 1.5 % of each other), the first-order ones at 39.39,
    41.71 at h = 0.02, 0.0025, rising towards the second-order time as h → 0 (42.43 − 41.71 less
    than a third of 42.43 − 39.39). Same Δt rule (steps per unit time within 1 %): the first-order
    scheme's extra damping of the model's slow modes (the test above) is what stops it earlier."""
    runs = {}
    for scheme, h in (("second", 0.02), ("second", 0.01), ("conservative", 0.02), ("conservative", 0.0025)):
        run = sh.evolve(table1_case(h, tol=1e-5, scheme=scheme))
        assert run.converged and run.meta["stop"] == "similarity"
        runs[scheme, h] = run
    t2 = runs["second", 0.01].t
    assert abs(runs["second", 0.02].t - t2) < 0.015 * t2
    early, late = runs["conservative", 0.02].t, runs["conservative", 0.0025].t
    assert early < late < t2 and t2 - late < (t2 - early) / 3
    rate = {key: run.steps / run.t for key, run in runs.items() if key[1] == 0.02}
    assert rate["second", 0.02] == pytest.approx(rate["conservative", 0.02], rel=0.01)


def test_source_edge_between_nodes_keeps_u_second_order_and_v_first_order_there():
    """The 1D box with its edges half a cell off the nodes at every h (f = 0.1 on
    [0.45 + h/2, 0.55 + h/2]: the edges on faces, as a ball's edge falls anywhere on a 2D grid),
    against the exact solution: ‖U − u‖∞ at fitted order ≥ 1.9 (measured 2.00: 6.12e-5, 1.53e-5,
    3.78e-6, 9.42e-7 at h = 0.01 … 0.00125), ‖V − v‖∞ first order (measured 1.00: 4.96e-4 …
    6.20e-5) with its maximum at a node beside an edge. There u has a jump of u'' between the node
    and its neighbour, which both upwind stencils of D⁺₂ (or D⁻₂) straddle: the slope there, and
    so V = c/e, is O(h) off; with the edges on nodes (the Table 1 case) V is second order."""
    rows = []
    for h in (0.01, 0.005, 0.0025, 0.00125):
        lower, upper = 0.45 + 0.5 * h + 1e-12, 0.55 + 0.5 * h + 1e-12
        case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([lower], [upper], 0.1)], h=h)
        first = similarity_state(case, order=1)
        semi = SecondOrder.from_case(case)
        U, V, _, residual, _ = newton_similarity(semi, first.U, first.V)
        assert residual < 1e-10
        U_ex, V_ex, _ = exact_at(case, semi.grid.points)
        x = semi.grid.points[:, 0]
        dv = np.abs(V - V_ex)
        assert min(abs(x[dv.argmax()] - lower), abs(x[dv.argmax()] - upper)) < h
        rows.append((np.abs(U - (U_ex - U_ex.min())).max(), dv.max()))
    logs = np.log(np.array(rows))
    hs = np.log([0.01, 0.005, 0.0025, 0.00125])
    assert np.polyfit(hs, logs[:, 0], 1)[0] >= 1.9
    assert np.polyfit(hs, logs[:, 1], 1)[0] == pytest.approx(1.0, abs=0.05)
