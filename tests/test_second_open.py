"""The grid's second-order scheme on silos with open edges (docs/open-edges.md §8, docs/method.md §5.7).

Each semi-implicit stage of Heun's step gives the open nodes the open update: u = 0 held, the
outflow o = β Σ_F σ_F |F|/|cell|, σ_F = max((u_in − u_node)/h, α), in the exchange's place; the
mass that leaves in a step is ½Δt(r¹ + r²), the mean of the two stages' outflow. Beside an open
node the ENO2 differences take the stencil without it.

Exact steady states of a uniform rain f₀ (docs/open-edges.md §4, siloheap.solutions.steady):
interval (0, 1) open at both ends u = α min(x, 1 − x), v = f₀|x − 1/2|/(βα); bay (0, 1) × (0, 0.5)
open at y = 0: u = αy, v = f₀(0.5 − y)/(βα); the unit square with every edge open (the pyramid):
u = α min(x, y, 1 − x, 1 − y), v = f₀(ρ − d)/(βα) along the rays.
"""

import json
from functools import partial

import numpy as np
import pytest

from siloheap.analyses.steady import errors_against_exact
from siloheap.discretisations.grid import Grid
from siloheap.evolution.grid.kernels import N_STATS, OUTFLOW_MAX, step_parameters
from siloheap.evolution.grid.outlets import OpenSemiDiscrete, Outlets
from siloheap.evolution.grid.second import SecondOrder, second_rate, step_second_numpy
from siloheap.evolution.grid.second_kernels import OpenSecondKernel
from siloheap.evolution.loop import Evolution, evolve, make_stepper
from siloheap.problem.case import Case
from siloheap.solutions.steady import exact_steady

RAIN = [{"kind": "uniform", "intensity": 1.0}]
INTERVAL = ({"shape": "interval", "length": 1.0}, ["left", "right"])
BAY = ({"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"])
LSHAPE = ({"shape": "lshape"}, ["bottom"])
SQUARE_ONE_EDGE = ({"shape": "rectangle", "size": [1.0, 1.0]}, ["left"])
PYRAMID = ({"shape": "rectangle", "size": [1.0, 1.0]}, ["all"])
MATERIAL = {"alpha": 0.8, "beta": 1.5, "gamma": 2.0}


def case(silo, opened, h, source=RAIN, material=None, **evolution):
    table = {"silo": silo, "source": source, "grid": {"h": h}, "boundary": {"open": opened},
             "evolution": {"backend": "numpy", "scheme": "second", **evolution}}  # fmt: skip
    if material:
        table["material"] = material
    return Case.from_dict(table)


def order(hs, errors):
    """Fitted order: the slope of log error against log h."""
    return float(np.polyfit(np.log(hs), np.log(errors), 1)[0])


def _random_state(grid, outlets, seed):
    rng = np.random.default_rng(seed)
    n = grid.n_active
    u = rng.random(n)
    u[outlets.nodes] = 0.0
    v = 0.3 * rng.random(n) * (rng.random(n) > 0.4)
    f = rng.random(n) * (rng.random(n) > 0.6)
    return grid.from_nodes(u, fill=0.0), grid.from_nodes(v, fill=0.0), grid.from_nodes(f, fill=0.0)


def _step(step, grid, u, v, f, dt, material):
    params = step_parameters(1 / grid.h, 1 / grid.h, material.alpha, material.beta, material.gamma, dt)
    u1, v1 = np.full(grid.shape, np.nan), np.full(grid.shape, np.nan)
    stats = np.empty((grid.shape[0] + 1, N_STATS))
    step(u, v, f, grid.mask.astype(np.uint8), 1 / grid.extents[0], 1 / grid.extents[1], params, u1, v1, stats)
    return u1, v1, stats[-1].copy()


@pytest.mark.parametrize("silo, opened", [INTERVAL, BAY, LSHAPE, SQUARE_ONE_EDGE])
def test_the_compiled_open_second_order_step_equals_the_numpy_step(silo, opened):
    """On random states (v zero at 40 % of the nodes, a random source, u = 0 at the open nodes) the
    compiled open step (OpenSecondKernel) equals step_second_numpy(outlets=) to 1e-12 relative to
    the step's change, statistics and outflow per part to 1e-12 relative. Both conserve
    Σ|cell|(u + v) + Δt(out − poured) to 1e-14 relative, hold u = 0 at the open nodes and keep v ≥ 0
    at Δt = 1/(the step's outflow-and-erosion rate)."""
    c = case(silo, opened, 0.1, material=MATERIAL)
    grid = Grid(c.silo, c.h)
    u, v, f = _random_state(grid, Outlets(grid), 17)
    vol = grid.volume
    probe = Outlets(grid)
    dt = 1.0 / _step(partial(step_second_numpy, outlets=probe), grid, u, v, f, 1e-9, c.material)[2][OUTFLOW_MAX]
    results = []
    for make in (lambda o: partial(step_second_numpy, outlets=o),
                 lambda o: OpenSecondKernel(grid.mask, 1 / grid.extents[0], 1 / grid.extents[1], (grid.h, grid.h), o)):
        outlets = Outlets(grid)
        u1, v1, stats = _step(make(outlets), grid, u, v, f, dt, c.material)
        before = (vol * (u + v)).sum() + dt * (vol * f).sum()
        after = (vol * (u1 + v1)).sum() + dt * outlets.rate.sum()
        assert after == pytest.approx(before, rel=1e-14)
        assert np.all(u1.reshape(-1)[grid.index[outlets.nodes]] == 0.0)
        assert v1[grid.mask].min() >= 0.0 and outlets.rate.min() > 0
        results.append((u1, v1, stats, outlets.rate.copy()))
    (ua, va, sa, ra), (ub, vb, sb, rb) = results
    scale = max(np.abs(ua - u).max(), np.abs(va - v).max())
    assert np.abs(ua - ub).max() <= 1e-12 * scale and np.abs(va - vb).max() <= 1e-12 * scale
    np.testing.assert_allclose(sb, sa, rtol=1e-12, atol=1e-14 * scale)
    np.testing.assert_allclose(rb, ra, rtol=1e-12, atol=0)
    assert np.array_equal(ub[~grid.mask], u[~grid.mask]) and np.array_equal(vb[~grid.mask], v[~grid.mask])


@pytest.mark.parametrize("silo, opened", [INTERVAL, BAY, SQUARE_ONE_EDGE])
def test_the_open_second_order_jacobian_equals_central_differences(silo, opened):
    """stepper.linearisation() of an open second-order case is OpenSemiDiscrete(SecondOrder) with the
    ENO2 stencils cut at the open nodes; its Jacobian is the derivative of its rate on a smooth
    state whose slopes to the open edges are steeper than α (∂o/∂u acts): central differences
    miss it by O(ε²) (Taylor) — measured relative misses 1.25e-5, 1.25e-7 at ε = 1e-6, 1e-7 on the
    bay, 6.2e-4, 6.4e-6 on the square (the smoothness weights' curvature is large where u is nearly
    linear, walls or not) — so: below 1e-5 of the largest entry at ε = 1e-7 and falling at least
    30-fold from ε = 1e-6 (100 for ε²) unless already at round-off."""
    c = case(silo, opened, 0.1)
    lin = make_stepper(c, c.evolution).linearisation()
    assert isinstance(lin, OpenSemiDiscrete) and isinstance(lin.semi, SecondOrder)
    assert any(st.cut_prev.any() or st.cut_next.any() for st in lin.semi.stencils)
    pts = lin.semi.grid.points
    if pts.shape[1] == 1:
        x = pts[:, 0]
        u = 0.45 * np.sin(np.pi * x) + 0.01 * np.sin(3 * x)
    else:
        x, y = pts.T
        u = 1.3 * (x + y) + 0.2 * np.sin(2 * x + 0.5) * np.cos(1.5 * y + 0.3)
    u[lin.open] = 0.0
    v = 0.3 + 0.1 * np.cos(pts.sum(axis=1))
    state = np.concatenate([u, v])
    J = lin.jacobian(state).toarray()
    scale = np.abs(J).max()
    misses = []
    for eps in (1e-6, 1e-7):
        numeric = np.column_stack([(lin.rate_vector(state + eps * e) - lin.rate_vector(state - eps * e)) / (2 * eps)
                                   for e in np.eye(len(state))])  # fmt: skip
        misses.append(np.abs(J - numeric).max() / scale)
    assert misses[1] <= 1e-5
    assert misses[0] <= 1e-8 or misses[0] / misses[1] >= 30
    assert lin._outflow_derivative(u)[1].nnz > 0


@pytest.mark.parametrize("silo, opened, h", [(*INTERVAL, 0.05), (*BAY, 0.1)])
def test_an_open_second_order_run_in_compiled_blocks_is_the_run_step_by_step(silo, opened, h):
    """With the compiled backend the open second-order steps run in blocks (second_blocks.open_block):
    the same steps, u, v, mass out and stop as the run one step at a time, bit for bit, and the
    numpy run's within 1e-12."""
    c = case(silo, opened, h, tol=1e-3, t_max=80.0, backend="numba")
    runs = []
    for steps in (None, 1):
        evolution = Evolution(c)
        if steps:
            evolution.stepper.block_steps = steps
        runs.append(evolution.run())
        assert (evolution.stepper.block_end is None) == (steps == 1)
    (blocks, single), numpy = runs, evolve(c, c.evolution.replace(backend="numpy"))
    assert blocks.meta["stop"] == single.meta["stop"] == "steady" and blocks.steps == single.steps
    np.testing.assert_array_equal(blocks.u, single.u)
    np.testing.assert_array_equal(blocks.v, single.v)
    assert blocks.t == single.t and blocks.meta["steady"] == single.meta["steady"]
    out = sum(blocks.meta["steady"]["outflow"].values())
    assert abs(blocks.poured - blocks.mass - out) <= 1e-12 * blocks.poured
    assert numpy.steps == blocks.steps and np.abs(numpy.v - blocks.v).max() <= 1e-12 * blocks.v.max()


@pytest.mark.parametrize(
    "silo, opened, source",
    [
        (*INTERVAL, [{"kind": "box", "lower": [0.2], "upper": [0.4], "intensity": 2.0}]),
        (*BAY, RAIN),
        (*LSHAPE, RAIN),
        (*SQUARE_ONE_EDGE, [{"kind": "ball", "center": [0.6, 0.5], "radius": 0.2, "intensity": 1.0}]),
    ],
)  # fmt: skip
def test_mass_poured_is_stored_or_out_at_the_steady_stop(silo, opened, source):
    """Run the second-order scheme to the steady stop (compiled, tol = 1e-3): poured − stored − out
    ≤ 1e-12 · poured, v ≥ 0, the outflow balances the pouring to tol."""
    c = case(silo, opened, 0.1, source=source, tol=1e-3, t_max=400.0, backend="numba")
    r = evolve(c)
    out = sum(r.meta["steady"]["outflow"].values())
    assert r.meta["stop"] == "steady" and r.converged
    assert abs(r.poured - r.mass - out) <= 1e-12 * r.poured
    assert r.meta["steady"]["imbalance"] < 1e-3 and r.v.min() >= 0.0


@pytest.mark.parametrize("silo, opened", [INTERVAL, BAY])
def test_u_equal_alpha_d_is_the_second_order_steady_u_on_straight_open_edges(silo, opened):
    """On straight open edges u = α d is an exact discrete steady u of the second-order scheme too:
    the ENO2 Godunov slope of the lattice's α d is α at every node that is not open (the
    differences beside the open nodes and at the ridge take the straight stencil), so e = 0 there
    to round-off. The evolution (tol = 1e-5, compiled) stops at it within the stop's tolerance,
    the same on every grid (measured 1.83e-5 on the interval, 1.75e-5 on the bay; first order
    1.2e-5), and v converges at first order in max (the ridge and the wall, where v has a corner:
    measured 1.00, errors 0.025 … 0.00625, half the first order's) and at second order in L¹
    (measured 2.24)."""
    c = case(silo, opened, 0.1, tol=1e-5, t_max=80.0, backend="numba")
    grid = Grid(c.silo, c.h)
    outlets = Outlets(grid)
    u = exact_steady(c).u(grid.points)
    lin = make_stepper(c, c.evolution).linearisation()
    e = lin.semi.exchange(u)
    keep = np.ones(grid.n_active, dtype=bool)
    keep[outlets.nodes] = False
    assert np.abs(e[keep]).max() <= 1e-12
    hs = [0.1, 0.05, 0.025]
    rows = []
    for h in hs:
        sub = c.replace(h=h)
        r = evolve(sub)
        assert r.meta["stop"] == "steady"
        rows.append(errors_against_exact(r, sub))
    err = {k: np.array([row[k] for row in rows]) for k in rows[0]}
    assert err["u_max"].max() < 2e-5  # the stop's tolerance (tol = 1e-5), not h
    assert order(hs, err["v_max"]) >= 0.9 and err["v_max"][-1] < 0.0063 * 1.01
    assert order(hs, err["v_l1"]) >= 2.24 - 0.1


def test_the_pyramid_of_an_open_square_in_second_order():
    """Square, every edge open (compiled, tol = 1e-5): measured at h = 0.1, 0.05, 0.025 u max 0.0466,
    0.0233, 0.0116 (order 1.00: the kinks of u along the diagonals), u L¹ order 2.15, v max 0.98,
    v L¹ 2.02 (first order: 1.00, 1.86, 0.98, 1.04; docs/open-edges.md §8). Run here on h = 0.1, 0.05,
    whose orders were measured 1.00, 2.19, 0.98, 1.99: each asserted ≥ measured − 0.1, and v max at
    h = 0.05 below the first order's error there (0.0701)."""
    c = case(*PYRAMID, 0.1, tol=1e-5, t_max=80.0, backend="numba")
    hs = [0.1, 0.05]
    rows = []
    for h in hs:
        sub = c.replace(h=h)
        r = evolve(sub)
        out = sum(r.meta["steady"]["outflow"].values())
        assert r.meta["stop"] == "steady" and abs(r.poured - r.mass - out) <= 1e-12 * r.poured
        rows.append(errors_against_exact(r, sub))
    err = {k: np.array([row[k] for row in rows]) for k in rows[0]}
    for key, measured in (("u_max", 1.00), ("u_l1", 2.19), ("v_max", 0.98), ("v_l1", 1.99)):
        assert order(hs, err[key]) >= measured - 0.1, key
    assert err["v_max"][-1] < 0.0701


def test_the_open_nodes_cut_the_eno2_stencils_beside_them():
    """Beside an open node the ENO2 differences take the stencil without it: with the walled mirror
    instead (u even about the open node, a kink of height 2u₁/h there) the numpy rate differs from
    the cut one only at the open nodes' neighbours, and on the straight profile u = α d not at all
    (the smoothness weights already give the kink weight 0 there)."""
    c = case(*BAY, 0.1)
    grid = Grid(c.silo, c.h)
    outlets = Outlets(grid)
    semi_cut = make_stepper(c, c.evolution).linearisation().semi
    semi_wall = SecondOrder(grid, c.material, semi_cut.f)
    straight = exact_steady(c).u(grid.points)
    assert np.array_equal(semi_cut.exchange(straight), semi_wall.exchange(straight))
    rng = np.random.default_rng(3)
    u = straight + 0.02 * rng.random(grid.n_active)
    u[outlets.nodes] = 0.0
    differs = semi_cut.exchange(u) != semi_wall.exchange(u)
    beside = np.zeros(grid.n_active, dtype=bool)
    for st in semi_cut.stencils:
        beside |= st.cut_prev | st.cut_next
    assert differs.any() and not (differs & ~beside).any()
    # The numpy step's rate uses the same cut stencils.
    e, _, _ = second_rate(semi_cut.stencils, u, np.ones(grid.n_active), np.zeros(grid.n_active),
                          c.material.alpha, c.material.beta, c.material.gamma)
    assert np.array_equal(e, semi_cut.exchange(u))


def test_siloheap_steady_runs_the_second_order_scheme(tmp_path, capsys):
    """``siloheap steady CASE --method evolve --json`` with ``[evolution] scheme = "second"`` on the bay
    under a uniform rain: converged, stored + out = poured to 1e-12, the outflow the pouring to tol."""
    from siloheap.interfaces.cli import main

    path = tmp_path / "bay.toml"
    path.write_text(
        '[silo]\nshape = "rectangle"\nsize = [1.0, 0.5]\n\n[boundary]\nopen = ["bottom"]\n\n'
        '[[source]]\nkind = "uniform"\nintensity = 1.0\n\n[grid]\nh = 0.1\n\n'
        '[evolution]\nscheme = "second"\ntol = 1e-3\nt_max = 200.0\n',
        encoding="utf-8",
    )
    assert main(["steady", str(path), "--method", "evolve", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["converged"] and summary["method"] == "evolve"
    assert abs(summary["mass_error"]) <= 1e-12 * summary["poured"]
    assert summary["imbalance"] < 1e-3
