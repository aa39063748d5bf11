"""Open edges (docs/open-edges.md): the [boundary] table, the grid scheme's open faces, mass and exact steady states.

The exact steady states of a uniform rain f₀ (docs/open-edges.md §4, siloheap.solutions.steady):
interval open both ends u = α min(x, L − x), v = f₀|x − L/2|/(βα); open at 0 only u = αx,
v = f₀(L − x)/(βα); bay (0, a) × (0, b) open at y = 0: u = αy, v = f₀(b − y)/(βα); square
every edge open: the pyramid u = α min(x, y, 1 − x, 1 − y); disk with its rim open:
u = α(R − r), v = f₀r/(2βα); a bay with an inner wall: u = α × the geodesic distance.
"""

import re
from functools import cache, partial
from pathlib import Path

import numpy as np
import pytest

import siloheap as sh
from siloheap.analyses.steady import errors_against_exact, steady
from siloheap.discretisations.grid import Grid
from siloheap.errors import CaseError
from siloheap.evolution.grid.kernels import N_STATS, step_parameters
from siloheap.evolution.grid.outlets import Outlets
from siloheap.evolution.grid.scheme import step_numpy
from siloheap.evolution.loop import Evolution, evolve
from siloheap.evolution.trackers import Checkpoint, Tracker
from siloheap.problem.case import Case
from siloheap.problem.openings import Boundary, is_open
from siloheap.solutions.steady import exact_steady

DOCS = Path(__file__).resolve().parents[1] / "docs" / "case-files.md"
RAIN = [{"kind": "uniform", "intensity": 1.0}]


def case(silo, opened, h, source=RAIN, material=None, **evolution):
    table = {"silo": silo, "source": source, "grid": {"h": h}, "boundary": {"open": opened},
             "evolution": {"backend": "numpy", **evolution}}  # fmt: skip
    if material:
        table["material"] = material
    return Case.from_dict(table)


def order(hs, errors):
    """Fitted order: the slope of log error against log h."""
    return float(np.polyfit(np.log(hs), np.log(errors), 1)[0])


# -- the [boundary] table ---------------------------------------------------------------


def test_the_boundary_table_is_documented_with_its_keys():
    """docs/case-files.md has a [boundary] section whose table lists exactly the dataclass's keys."""
    text = DOCS.read_text(encoding="utf-8")
    section = text.split("## `[boundary]`", 1)[1].split("\n## ", 1)[0]
    keys = re.findall(r"^\| `([a-z_]+)` \|", section, flags=re.M)
    required, optional = Boundary.keys()
    assert keys == [*required, *optional] == ["open"]


@pytest.mark.parametrize(
    "silo, opened, expected",
    [
        ({"shape": "interval", "length": 2.0}, ["right"], {"left": "wall", "right": "open"}),
        ({"shape": "rectangle", "size": [2.0, 1.0]}, ["bottom"], {"bottom": "open", "right": "wall", "top": "wall", "left": "wall"}),
        ({"shape": "rectangle", "size": [2.0, 1.0]}, ["all"], {"bottom": "open", "right": "open", "top": "open", "left": "open"}),
        ({"shape": "polygon", "vertices": [[0, 0], [2, 0], [1, 1]]}, [{"edge": 1}], {"edge_0": "wall", "edge_1": "open", "edge_2": "wall"}),
        ({"shape": "annulus", "radius": 1.0, "inner_radius": 0.3}, ["outer"], {"outer": "open", "inner": "wall"}),
        ({"shape": "lshape"}, ["notch_bottom", "notch_left"], {"bottom": "wall", "right": "wall", "notch_bottom": "open",
                                                              "notch_left": "open", "top": "wall", "left": "wall"}),
    ],
)  # fmt: skip
def test_open_names_the_parts_it_opens(silo, opened, expected):
    """Each label, "all" and {edge = i} open exactly the parts named; the rest stay walls."""
    c = case(silo, opened, 0.1)
    assert {p.label: p.kind for p in c.silo.boundary_parts()} == expected
    assert is_open(c.silo)
    again = Case.from_dict(c.to_dict())  # the case file written back opens the same parts
    assert [(p.label, p.kind) for p in again.silo.boundary_parts()] == [(p.label, p.kind) for p in c.silo.boundary_parts()]


def test_gates_cut_a_rim_into_arcs_that_cover_it():
    """{angles = [a, b]} cuts a disk's rim into open gates and wall arcs; their lengths sum to 2πR."""
    c = case({"shape": "disk", "radius": 2.0}, [{"angles": [-20, 20]}, {"angles": [160, 200]}], 0.2)
    parts = c.silo.boundary_parts()
    assert [(p.label, p.kind) for p in parts] == [("rim[-20,20]", "open"), ("rim[160,200]", "open"), ("rim_1", "wall"),
                                                  ("rim_2", "wall")]  # fmt: skip
    assert sum(p.measure for p in parts) == pytest.approx(4 * np.pi, rel=1e-14)
    assert parts[0].measure == pytest.approx(2.0 * np.radians(40), rel=1e-14)
    # A point of the rim at polar angle 10° lies on the first gate, one at 90° on the wall.
    on_rim = 2.0 * np.array([[np.cos(np.radians(10)), np.sin(np.radians(10))], [0.0, 1.0]])
    assert c.silo.boundary_part_of(on_rim).tolist() == [0, 2]


def test_a_closed_case_is_unchanged():
    """Without [boundary] the silo keeps its own parts (all walls) and the case file has no [boundary] table."""
    c = Case.from_dict({"silo": {"shape": "disk", "radius": 1.0}, "source": RAIN, "grid": {"h": 0.1}})
    assert not is_open(c.silo) and "boundary" not in c.to_dict()
    assert "boundary_parts" not in vars(c.silo)
    reopened = case({"shape": "disk", "radius": 1.0}, ["rim"], 0.1)
    assert not is_open(reopened.replace(boundary=Boundary()).silo)


@pytest.mark.parametrize(
    "silo, opened, key, words",
    [
        ({"shape": "rectangle", "size": [1, 1]}, ["front"], "boundary.open[0]", "unknown part 'front'"),
        ({"shape": "interval", "length": 1}, ["left", "middle"], "boundary.open[1]", "its parts: left, right"),
        ({"shape": "polygon", "vertices": [[0, 0], [1, 0], [0, 1]]}, [{"edge": 3}], "boundary.open[0].edge", "edges 0 to 2"),
        ({"shape": "rectangle", "size": [1, 1]}, [{"angles": [0, 30]}], "boundary.open[0]", "rim"),
        ({"shape": "disk", "radius": 1}, [{"angles": [0, 30]}, {"angles": [20, 40]}], "boundary.open", "overlap"),
        ({"shape": "disk", "radius": 1}, [{"angles": [30, 0]}], "boundary.open[0].angles", "a < b"),
        ({"shape": "disk", "radius": 1}, [{"gate": 1}], "boundary.open[0]", "must be a label"),
        ({"shape": "disk", "radius": 1}, "rim", "boundary.open", "must be an array"),
    ],
)  # fmt: skip
def test_bad_openings_are_refused_with_one_line(silo, opened, key, words):
    with pytest.raises(CaseError) as info:
        case(silo, opened, 0.1)
    message = str(info.value)
    assert message.startswith(f"{key}:") and words in message and "\n" not in message


def test_similarity_refuses_an_open_case_pointing_to_steady():
    with pytest.raises(CaseError, match=r"^boundary: .*no similarity solution.*siloheap steady"):
        sh.similarity(case({"shape": "interval", "length": 1.0}, ["left"], 0.1), "fe")


def test_siloheap_similarity_refuses_an_open_case_with_one_line_pointing_to_steady(capsys):
    """`siloheap similarity examples/cases/bay.toml`: exit 2 before any computation, one line on
    stderr naming the boundary and pointing to `siloheap steady`, nothing on stdout."""
    from siloheap.interfaces.cli import main

    bay = Path(__file__).resolve().parents[1] / "examples" / "cases" / "bay.toml"
    assert main(["similarity", str(bay)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert re.match(r"^siloheap: error: boundary: .*no similarity solution.*siloheap steady", captured.err)


# -- the open faces of the grid scheme --------------------------------------------------


def _random_step(c, seed):
    """One numpy step with open faces from a random state; the state, the new state and the outlets."""
    rng = np.random.default_rng(seed)
    grid = Grid(c.silo, c.h)
    outlets = Outlets(grid)
    u = grid.from_nodes(rng.uniform(0.0, 0.05, grid.n_active), fill=0.0)  # slopes below α
    u.reshape(-1)[grid.index[outlets.nodes]] = 0.0
    v = grid.from_nodes(rng.uniform(0.0, 0.2, grid.n_active), fill=0.0)
    f = np.where(grid.mask, rng.uniform(0.0, 1.0, grid.shape), 0.0)
    mat = c.material
    dt = 0.1 * grid.h / (mat.alpha * mat.beta)  # within the stability bound of such a state
    params = step_parameters(1 / grid.h, 1 / grid.h, mat.alpha, mat.beta, mat.gamma, dt, 0, 0)
    u1, v1 = np.empty_like(u), np.empty_like(v)
    step_numpy(u, v, f, grid.mask.astype(np.uint8), 1 / grid.extents[0], 1 / grid.extents[1], params, u1, v1,
               np.empty((grid.shape[0] + 1, N_STATS)), outlets=outlets)  # fmt: skip
    return grid, outlets, (u, v, f, dt), (u1, v1)


@pytest.mark.parametrize(
    "silo, opened",
    [
        ({"shape": "interval", "length": 1.0}, ["left"]),
        ({"shape": "rectangle", "size": [1.0, 0.5]}, ["all"]),
        ({"shape": "disk", "radius": 1.0}, [{"angles": [-30, 60]}]),
        ({"shape": "lshape"}, ["notch_left"]),
    ],
)
def test_one_step_with_open_faces_balances_its_mass(silo, opened):
    """Σ|cell|(u + v) after a step = before + Δt Σ|cell| f − Δt (outflow), to round-off; u = 0 held at open nodes; v ≥ 0."""
    c = case(silo, opened, 0.1)
    grid, outlets, (u, v, f, dt), (u1, v1) = _random_step(c, 7)
    vol = grid.volume
    before = (vol * (u + v)).sum() + dt * (vol * f).sum()
    after = (vol * (u1 + v1)).sum() + dt * outlets.rate.sum()
    assert after == pytest.approx(before, rel=1e-14)
    assert np.all(u1.reshape(-1)[grid.index[outlets.nodes]] == 0.0)
    assert v1[grid.mask].min() >= 0.0
    assert outlets.rate.min() > 0 and len(outlets.rate) == len(outlets.labels)


@pytest.mark.parametrize("slope", [0, 1])
@pytest.mark.parametrize(
    "silo, opened",
    [
        ({"shape": "interval", "length": 1.0}, ["left", "right"]),
        ({"shape": "rectangle", "size": [1.0, 0.5]}, ["all"]),
        ({"shape": "disk", "radius": 1.0}, [{"angles": [-30, 60]}]),
        ({"shape": "lshape"}, ["notch_left", "bottom"]),
    ],
)
def test_the_compiled_open_step_equals_the_numpy_step(silo, opened, slope):
    """The compiled walled step followed by the compiled correction (compiled_open_step), and by
    its numpy twin Outlets.correct, equal step_numpy(outlets=) on random states to 1e-13 (both
    slopes), statistics and outflow per part included."""
    from siloheap.evolution.grid.kernels import numba_step
    from siloheap.evolution.grid.outlets import compiled_open_step

    def numpy_correction(*args):
        numba_step((1, 1))(*args)
        outlets.correct(*args[:2], *args[7:9], args[6], args[9], *args[4:6])

    c = case(silo, opened, 0.1)
    grid = Grid(c.silo, c.h)
    rng = np.random.default_rng(11)
    u = grid.from_nodes(rng.uniform(0.0, 0.05, grid.n_active), fill=0.0)
    outlets = Outlets(grid)
    u.reshape(-1)[grid.index[outlets.nodes]] = 0.0
    v = grid.from_nodes(rng.uniform(0.0, 0.2, grid.n_active), fill=0.0)
    f = np.where(grid.mask, rng.uniform(0.0, 1.0, grid.shape), 0.0)
    mat = c.material
    params = step_parameters(1 / grid.h, 1 / grid.h, mat.alpha, mat.beta, mat.gamma, 0.01, 0, slope)
    args = (u, v, f, grid.mask.astype(np.uint8), 1 / grid.extents[0], 1 / grid.extents[1], params)
    results = []
    for step in (partial(step_numpy, outlets=outlets), compiled_open_step(numba_step((1, 1)), outlets),
                 numpy_correction):  # fmt: skip
        u1, v1, stats = np.empty_like(u), np.empty_like(v), np.empty((grid.shape[0] + 1, N_STATS))
        step(*args, u1, v1, stats)
        results.append((u1, v1, stats[-1].copy(), outlets.rate.copy()))
    (ua, va, sa, ra), *compiled = results
    scale = max(np.abs(va).max(), 1.0)
    for ub, vb, sb, rb in compiled:
        assert np.abs(ua - ub).max() <= 1e-13 * scale and np.abs(va - vb).max() <= 1e-13 * scale
        np.testing.assert_allclose(sb, sa, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(rb, ra, rtol=1e-12, atol=0)


@pytest.mark.parametrize(
    "silo, opened, h",
    [
        ({"shape": "interval", "length": 1.0}, ["left", "right"], 0.02),
        ({"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"], 0.05),
        ({"shape": "disk", "radius": 1.0}, [{"angles": [-60, 60]}], 0.1),
    ],
)  # fmt: skip
def test_an_open_run_in_compiled_blocks_is_the_run_step_by_step(silo, opened, h):
    """With the compiled backend an open grid run takes its steps in blocks (open_kernels.open_block):
    the same steps, u, v, mass out and stop as the same run one step at a time, bit for bit, and
    within 1e-12 of the numpy run."""
    c = case(silo, opened, h, tol=1e-4, t_max=80.0, discretisation="grid", backend="numba")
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


def test_the_compiled_open_mesh_step_equals_the_numpy_step():
    """On the triangulation of a disk with a gate: the compiled walled step and MeshOutlets.correct
    equal the mesh's step_numpy(outlets=) on a random state to 1e-13, statistics and outflow included."""
    from siloheap.discretisations.dual import DualMesh
    from siloheap.discretisations.mesh import mesh_silo
    from siloheap.evolution.mesh import kernels as mk
    from siloheap.evolution.mesh.outlets import MeshOutlets, compiled_open_step

    c = case({"shape": "disk", "radius": 1.0}, [{"angles": [-40, 40]}], 0.15)
    dual = DualMesh.from_mesh(mesh_silo(c.silo, c.h))
    outlets, arrays = MeshOutlets(dual), mk.DualArrays.from_dual(dual)
    rng = np.random.default_rng(5)
    n = dual.n_nodes
    u, v, f = rng.uniform(0, 0.05, n), rng.uniform(0, 0.2, n), rng.uniform(0, 1, n)
    u[outlets.nodes] = 0.0
    results = []
    for step in (partial(mk.step_numpy, outlets=outlets), compiled_open_step(mk.numba_step(1), outlets)):
        u1, v1, stats = np.empty(n), np.empty(n), np.empty(mk.N_STATS)
        step(u, v, f, arrays, 1.0, 1.0, 1.0, 0.01, u1, v1, stats)
        results.append((u1, v1, stats.copy(), outlets.rate.copy()))
    (ua, va, sa, ra), (ub, vb, sb, rb) = results
    assert np.abs(ua - ub).max() <= 1e-13 and np.abs(va - vb).max() <= 1e-13
    np.testing.assert_allclose(sb, sa, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rb, ra, rtol=1e-12, atol=0)
    assert len(outlets.labels) == 1 and ra[0] > 0


@pytest.mark.parametrize(
    "silo, opened",
    [
        ({"shape": "interval", "length": 1.0}, ["left", "right"]),
        ({"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"]),
        ({"shape": "rectangle", "size": [1.0, 1.0]}, ["left", "bottom"]),
    ],
)
def test_the_open_jacobian_equals_central_differences(silo, opened):
    """OpenSemiDiscrete (stepper.linearisation on an open grid): the Jacobian of the rate with its
    open faces equals central differences of the rate on smooth states whose slopes to the open
    edges are steeper than α (so that ∂o/∂u acts), to 1e-9 of its largest entry."""
    from siloheap.evolution.loop import make_stepper

    c = case(silo, opened, 0.1)
    lin = make_stepper(c, c.evolution).linearisation()
    pts = lin.semi.grid.points
    if pts.shape[1] == 1:
        x = pts[:, 0]
        u = 1.4 * np.minimum(x, 1 - x) + 0.01 * np.sin(3 * x)
    else:
        x, y = pts.T
        u = 1.3 * (x + y) + 0.02 * np.sin(2 * x) * np.cos(y)
    u[lin.open] = 0.0
    v = 0.3 + 0.1 * np.cos(pts.sum(axis=1))
    state = np.concatenate([u, v])
    J = lin.jacobian(state).toarray()
    eps = 1e-6
    numeric = np.column_stack([(lin.rate_vector(state + eps * e) - lin.rate_vector(state - eps * e)) / (2 * eps)
                               for e in np.eye(len(state))])  # fmt: skip
    assert np.abs(J - numeric).max() <= 1e-9 * np.abs(J).max()
    assert lin._outflow_derivative(u)[1].nnz > 0


def test_a_compiled_open_run_reaches_the_numpy_runs_steady_state():
    """The bay to its steady state with both backends: the same stop, u and v within 1e-9, mass to 1e-12."""
    c = case({"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"], 0.05, tol=1e-5, t_max=80.0)
    runs = [evolve(c, c.evolution.replace(backend=backend)) for backend in ("numpy", "numba")]
    for r in runs:
        out = sum(r.meta["steady"]["outflow"].values())
        assert r.meta["stop"] == "steady" and abs(r.poured - r.mass - out) <= 1e-12 * r.poured
    assert np.abs(runs[0].u - runs[1].u).max() < 1e-9 and np.abs(runs[0].v - runs[1].v).max() < 1e-9


@pytest.mark.parametrize(
    "silo, opened, source",
    [
        ({"shape": "interval", "length": 1.0}, ["right"], [{"kind": "box", "lower": [0.2], "upper": [0.4], "intensity": 2.0}]),
        ({"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"], RAIN),
        ({"shape": "disk", "radius": 1.0}, [{"angles": [-20, 20]}], [{"kind": "ball", "center": [0.2, 0.1], "radius": 0.3, "intensity": 1.0}]),
        ({"shape": "ellipse", "semi_axes": [1.0, 0.6]}, [{"angles": [80, 100]}], RAIN),
        ({"shape": "annulus", "radius": 1.0, "inner_radius": 0.3}, ["inner"], RAIN),
        ({"shape": "lshape"}, ["bottom", "left"], RAIN),
        ({"shape": "polygon", "vertices": [[0, 0], [1, 0], [1.2, 0.8], [0, 1]]}, [{"edge": 0}, {"edge": 2}], RAIN),
    ],
)  # fmt: skip
def test_mass_poured_is_stored_or_out_at_every_stop(silo, opened, source):
    """poured − stored − out ≤ 1e-12 · poured, stopped by t_max and by max_steps, on every shape
    (at the steady stop: the next test)."""
    c = case(silo, opened, 0.1, source=source, t_max=0.6)
    for options in (c.evolution, c.evolution.replace(max_steps=37)):
        r = evolve(c, options)
        out = sum(r.meta["steady"]["outflow"].values())
        assert abs(r.poured - r.mass - out) <= 1e-12 * r.poured
        assert r.v.min() >= 0.0
    assert out > 0


@pytest.mark.parametrize(
    "silo, opened, source, h",
    [
        ({"shape": "interval", "length": 1.0}, ["right"], [{"kind": "box", "lower": [0.2], "upper": [0.4], "intensity": 2.0}], 0.1),
        ({"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"], RAIN, 0.1),
        ({"shape": "ellipse", "semi_axes": [1.0, 0.6]}, [{"angles": [80, 100]}], RAIN, 0.2),
        ({"shape": "annulus", "radius": 1.0, "inner_radius": 0.3}, ["inner"], RAIN, 0.1),
        ({"shape": "lshape"}, ["bottom", "left"], RAIN, 0.1),
        ({"shape": "polygon", "vertices": [[0, 0], [1, 0], [1.2, 0.8], [0, 1]]}, [{"edge": 0}, {"edge": 2}], RAIN, 0.1),
    ],
)  # fmt: skip
def test_mass_poured_is_stored_or_out_at_the_steady_stop(silo, opened, source, h):
    """Run to the steady stop (compiled backend, tol = 1e-3): poured − stored − out ≤ 1e-12 · poured
    on every shape (the disk: the resume test above and the orders below), and the outflow rate
    then balances the pouring to tol."""
    c = case(silo, opened, h, source=source, tol=1e-3, t_max=400.0, backend="numba")
    r = evolve(c)
    out = sum(r.meta["steady"]["outflow"].values())
    assert r.meta["stop"] == "steady" and r.converged
    assert abs(r.poured - r.mass - out) <= 1e-12 * r.poured
    assert r.meta["steady"]["imbalance"] < 1e-3 and r.v.min() >= 0.0


# -- the exact steady states, reproduced at a fitted order ------------------------------


def _errors(c, hs, interior=0.0):
    rows = []
    for h in hs:
        sub = c.replace(h=h)
        r = evolve(sub)
        assert r.meta["stop"] == "steady"
        out = sum(r.meta["steady"]["outflow"].values())
        assert abs(r.poured - r.mass - out) <= 1e-12 * r.poured
        rows.append(errors_against_exact(r, sub, interior=interior))
    return {k: np.array([row[k] for row in rows]) for k in rows[0]}


@pytest.mark.parametrize(
    "silo, opened",
    [
        ({"shape": "interval", "length": 1.0}, ["left", "right"]),
        ({"shape": "interval", "length": 1.0}, ["left"]),
        ({"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"]),
    ],
)
def test_straight_rays_are_reproduced_u_exactly_and_v_at_first_order(silo, opened):
    """Interval (both ends, one end) and bay: u = α d on the grid (|Du| = α holds exactly on the
    lattice: the error is the stop's, below 10·tol), v = f₀(ℓ − d)/(βα) at order 1 (max and L¹)."""
    c = case(silo, opened, 0.1, material={"alpha": 0.8, "beta": 1.5, "gamma": 2.0}, tol=1e-6, t_max=80.0)
    hs = [0.1, 0.05, 0.025]
    e = _errors(c, hs)
    assert e["u_max"].max() < 1e-5
    for key in ("v_max", "v_l1"):
        assert order(hs, e[key]) == pytest.approx(1.0, abs=0.1), key
    assert e["v_max"][-1] < 0.06


def test_the_pyramid_of_an_open_square_is_reproduced_at_first_order():
    """Square, every edge open: u = α min(x, y, 1 − x, 1 − y), v = f₀(ρ − d)/(βα) along the rays;
    u and v, max and L¹, at order ≥ 0.9."""
    c = case({"shape": "rectangle", "size": [1.0, 1.0]}, ["all"], 0.1, tol=1e-5, t_max=80.0)
    hs = [0.1, 0.05, 0.025]
    e = _errors(c, hs)
    for key in ("u_max", "u_l1", "v_max", "v_l1"):
        assert order(hs, e[key]) > 0.9, key
    assert e["u_max"][-1] < 0.01 and e["v_max"][-1] < 0.04


@cache  # the two tests below share the run at h = 0.05 with u = 0 held
def _disk_on_the_grid(h, held):
    """The grid disk's steady state with its open nodes held at 0 (the scheme) or, as a diagnosis,
    at α times their distance to the rim; the errors of u and v over the disk and of v on
    K = {r ≤ 0.8, |x|, |y| ≥ 0.1}."""
    c = case({"shape": "disk", "radius": 1.0}, ["rim"], h, tol=1e-5, t_max=80.0, discretisation="grid",
             backend="numba")  # fmt: skip
    evolution = Evolution(c)
    grid, nodes = evolution.stepper.grid, evolution.stepper.outlets.nodes
    x, y = grid.points.T
    r = np.hypot(x, y)
    u0 = np.zeros(grid.n_active)
    if held:
        u0[nodes] = 1.0 - r[nodes]
    result = evolution.run(state=sh.State(grid.from_nodes(u0, fill=0.0), np.zeros(grid.shape)))
    assert result.meta["stop"] == "steady"
    exact = exact_steady(c)
    eu, ev = np.abs(result.u - exact.u(grid.points)), np.abs(result.v - exact.v(grid.points))
    vol = grid.to_nodes(grid.volume)
    K = (r <= 0.8) & (np.abs(x) >= 0.1) & (np.abs(y) >= 0.1)
    return {"u_max": eu.max(), "u_l1": vol @ eu, "v_max": ev.max(), "v_l1": vol @ ev, "K_max": ev[K].max(),
            "K_l1": vol[K] @ ev[K]}  # fmt: skip


def test_an_open_disk_on_the_grid_has_its_cone_and_its_rolling_layer_in_l1():
    """Disk, rim open, on the grid: u = α(R − r) to first order on the staircase (max and L¹ at
    order ≥ 0.7); v = f₀r/(2βα) in L¹ (order > 0.3 over the disk, > 0.7 on K), not pointwise
    (docs/open-edges.md §5, "the disk on the grid": the staircase's deepest open nodes gather the
    rolling layer into channels, and its max error grows: measured 0.53, 0.62, 0.70)."""
    hs = [0.2, 0.1, 0.05]
    e = [_disk_on_the_grid(h, held=False) for h in hs]
    e = {k: np.array([row[k] for row in e]) for k in e[0]}
    for key in ("u_max", "u_l1"):
        assert order(hs, e[key]) > 0.7, key
    assert e["u_max"][-1] < 0.08
    assert order(hs, e["v_l1"]) > 0.3 and order(hs, e["K_l1"]) > 0.7
    assert e["v_max"][-1] > e["v_max"][0] > 0.5  # the channels: the max error does not fall


def test_the_grid_disks_staircase_is_what_keeps_v_from_converging_away_from_the_axes():
    """The diagnosis of docs/open-edges.md §5: with the open nodes held at α times their distance to
    the rim (the Dirichlet datum on the rim itself, not on the staircase) v converges pointwise on
    K at order > 0.5 (measured 0.107, 0.068, 0.044), where with u = 0 on the staircase its error on
    K at h = 0.05 is three times as large (0.139)."""
    hs = [0.2, 0.1, 0.05]
    held = [_disk_on_the_grid(h, held=True)["K_max"] for h in hs]
    assert order(hs, held) > 0.5
    assert _disk_on_the_grid(0.05, held=False)["K_max"] > 2.5 * held[-1]


def test_an_open_disk_on_the_mesh_has_its_cone_and_its_rolling_layer():
    """Disk, rim open, on the triangulation (the rim is the mesh's boundary): u = α(R − r) and
    v = f₀r/(2βα), max and L¹, at a fitted order (measured at h = 0.2, 0.1, 0.05: u max 0.068,
    0.041, 0.019; v L¹ 0.141, 0.077, 0.040; docs/open-edges.md §5)."""
    c = case({"shape": "disk", "radius": 1.0}, ["rim"], 0.2, tol=1e-5, t_max=80.0, discretisation="mesh")
    hs = [0.2, 0.141, 0.1]
    rows = []
    for h in hs:
        sub = c.replace(h=h)
        evolution = Evolution(sub)
        r = evolution.run()
        assert r.meta["stop"] == "steady" and r.meta["discretisation"] == "mesh"
        out = sum(r.meta["steady"]["outflow"].values())
        assert abs(r.poured - r.mass - out) <= 1e-12 * r.poured
        exact = exact_steady(sub)
        vol = evolution.stepper.volume
        eu, ev = np.abs(r.u - exact.u(r.points)), np.abs(r.v - exact.v(r.points))
        rows.append((eu.max(), vol @ eu, ev.max(), vol @ ev))
    rows = np.array(rows)
    for k, name in enumerate(("u_max", "u_l1", "v_max", "v_l1")):
        assert order(hs, rows[:, k]) > (0.4 if name == "v_max" else 0.7), name
    assert rows[-1, 0] < 0.05 and rows[-1, 3] < 0.09


def test_a_bay_with_an_inner_wall_fills_to_the_geodesic_distance():
    """Bay (0, 2) × (0, 1) open at y = 0 with a wall (0.8 ≤ x ≤ 1.2, y ≤ 0.6) standing out of the
    front (a notch of the polygon): material behind the wall must flow round it, and the steady
    u is α times the geodesic distance to the open front (fast marching), converging; it
    differs from α times the straight distance by more than the error. The corner of the wall
    is the apex of a fan of rays, where the first-order eikonal of the scheme converges at
    about h^½ (measured: max 0.063, 0.045, 0.031 at h = 0.2, 0.1, 0.05; docs/open-edges.md §5);
    v is not compared: behind the wall the rain gathers at the corner and runs down along
    the wall, a line concentration of the continuum's v."""
    notch = [[0, 0], [0.8, 0], [0.8, 0.6], [1.2, 0.6], [1.2, 0], [2, 0], [2, 1], [0, 1]]
    c = case({"shape": "polygon", "vertices": notch}, [{"edge": 0}, {"edge": 4}], 0.1, tol=1e-4, t_max=80.0,
             discretisation="grid")  # fmt: skip
    hs = [0.2, 0.1, 0.05]
    e = _errors(c, hs)
    assert order(hs, e["u_max"]) > 0.4 and order(hs, e["u_l1"]) > 0.3
    assert e["u_max"][-1] < 0.04
    sub = c.replace(h=0.05)
    r = evolve(sub)
    exact = exact_steady(sub)
    straight = np.min([p.distance(r.points) for p in sub.silo.boundary_parts() if p.open], axis=0)
    behind = (np.abs(r.points[:, 0] - 1.0) < 0.2) & (r.points[:, 1] >= 0.6)
    gap = np.abs(exact.u(r.points) - straight)[behind].max()
    assert gap > 3 * e["u_max"][-1]
    assert exact.formula == "fast marching"


def test_steady_exact_and_evolve_agree_on_a_bay():
    """steady() by both methods on the bay: stored volumes agree to the grid's first-order error;
    the exact state stores ∫(u + v) = αab²/2 + f₀ab²/(2βα)."""
    c = case({"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"], 0.025, tol=1e-6, t_max=80.0)
    exact, _ = steady(c, "exact")
    run, result = steady(c, "evolve")
    assert exact.stored == pytest.approx(1.0 * 0.25 / 2 + 1.0 * 0.25 / 2, rel=1e-12)
    assert run.converged and run.verdict == "steady"
    assert abs(run.mass_error) < 1e-12
    assert run.stored == pytest.approx(exact.stored, rel=0.05)
    assert run.outflow_parts.keys() == {"bottom"}


# -- checkpoints of an open run ---------------------------------------------------------


class _StopAfter(Tracker):
    """Interrupts a run (as Ctrl-C would) after a number of steps."""

    def __init__(self, steps):
        self.steps = steps

    def handle(self, evolution, state):
        if state.steps >= self.steps:
            raise KeyboardInterrupt


@pytest.mark.parametrize(
    "silo, opened, discretisation",
    [
        ({"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"], "grid"),
        ({"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"], "grid-blocks"),
        ({"shape": "disk", "radius": 1.0}, [{"angles": [-40, 40]}, {"angles": [140, 220]}], "mesh"),
    ],
)  # fmt: skip
def test_a_resumed_open_run_keeps_its_mass_out_and_equals_the_uninterrupted_run(tmp_path, silo, opened, discretisation):
    """Interrupted while the steady criteria are being held (5 steps before the stop) and resumed
    from its checkpoint (grid, grid with compiled blocks, mesh): the same steps, the same u, v and mass out per open part, bit for bit,
    and poured − stored − out ≤ 1e-12 · poured at the checkpoint and at the end."""
    h = 0.2 if discretisation == "mesh" else 0.1
    compiled = {"backend": "numba"} if discretisation == "grid-blocks" else {}  # uninterrupted and resumed in blocks
    c = case(silo, opened, h, tol=1e-4, t_max=80.0, discretisation=discretisation.split("-")[0], **compiled)
    whole = evolve(c)
    assert whole.meta["stop"] == "steady"
    path = tmp_path / "state.npz"
    with pytest.raises(KeyboardInterrupt):
        evolve(c, trackers=[_StopAfter(whole.steps - 5), Checkpoint(path, every=1e9)])
    evolution = Evolution(c)
    state = evolution.resume(path)  # the checks of a checkpoint, its mass out included
    assert state.out.shape == (len(opened),) and state.out.min() > 0 and state.similar_since <= state.t
    stored = evolution.stepper.mass(state.u, state.v)
    assert abs(state.poured - stored - state.out.sum()) <= 1e-12 * state.poured
    resumed = evolution.run(state=state)
    assert resumed.meta["stop"] == "steady" and resumed.steps == whole.steps and resumed.t == whole.t
    np.testing.assert_array_equal(resumed.u, whole.u)
    np.testing.assert_array_equal(resumed.v, whole.v)
    assert resumed.meta["steady"]["outflow"] == whole.meta["steady"]["outflow"]
    out = sum(resumed.meta["steady"]["outflow"].values())
    assert abs(resumed.poured - resumed.mass - out) <= 1e-12 * resumed.poured


def test_a_checkpoint_of_an_open_run_without_its_mass_out_is_refused(tmp_path):
    """The mass out removed, or one part's doubled: one line naming resume, before any step."""
    c = case({"shape": "interval", "length": 1.0}, ["left", "right"], 0.1, max_steps=30)
    path = tmp_path / "state.npz"
    evolve(c, trackers=[Checkpoint(path, every=1e9)])
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    for out, words in ((np.zeros(0), "mass out of 0 open parts, the case has 2"), (arrays["out"] * [2, 1], "mass out"),
                       (-arrays["out"], "≥ 0")):  # fmt: skip
        np.savez(tmp_path / "bad.npz", **{**arrays, "out": out})
        with pytest.raises(CaseError, match=r"^resume: ") as info:
            Evolution(c).resume(tmp_path / "bad.npz")
        assert words in str(info.value) and "\n" not in str(info.value)
