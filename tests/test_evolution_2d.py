"""The evolution on 2D silos (docs/method.md §5): against the finite elements and the radial exact solution,
mass balance and positivity on every shape, moving inlets, restart."""

import numpy as np
import pytest

import siloheap as sh
from siloheap.discretisations.grid import Grid
from siloheap.discretisations.mesh import mesh_silo
from siloheap.analyses.compare import compare_runs, observed_orders
from siloheap.solutions.exact import exact_at
from siloheap.evolution.trackers import Checkpoint, load_checkpoint

from .test_evolution import MinV, StopAfter


def test_fd_against_fe_on_the_square_is_first_order():
    """Central ball on the unit square, N × N nodes shared by both methods (the Courant triangulation):
    ‖u^e − u^d‖∞ and ‖v^e − v^d‖∞ fall like h (fitted orders 0.91 and 0.93 on N = 26, 51, 101)."""
    hs = [0.04, 0.02, 0.01]
    u_err, v_err = [], []
    for h in hs:
        case = sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=h)
        fe, fd, errors = compare_runs(case)
        assert fd.converged and errors.compared_nodes == Grid(case.silo, case.h).n_active
        u_err.append(errors.U_fd_vs_fe)
        v_err.append(errors.V_fd_vs_fe)
    _, order_u = observed_orders(hs, u_err)
    _, order_v = observed_orders(hs, v_err)
    assert order_u == pytest.approx(1.0, abs=0.2)
    assert order_v == pytest.approx(1.0, abs=0.2)


def test_fd_on_a_disk_against_the_radial_exact_solution():
    """A cylindrical silo on the masked grid (staircase walls), central ball: V converges at order ≈ 1
    to V = c/(γα) + |ψ_r|/α, and U's error falls with h."""
    hs = [0.05, 0.025, 0.0125]
    errors_u, errors_v = [], []
    for h in hs:
        case = sh.Case(
            silo=sh.Disk(1.0),
            source=[sh.Ball([0, 0], 0.3, 1.0)],
            h=h,
            evolution=sh.EvolutionOptions(discretisation="grid"),
        )
        run = sh.evolve(case)
        assert run.converged
        U, V, _ = exact_at(case, run.points)
        errors_u.append(np.abs(U - run.profile).max())
        errors_v.append(np.abs(V - run.v).max())
    _, order_v = observed_orders(hs, errors_v)
    assert order_v == pytest.approx(1.0, abs=0.15)
    assert errors_u[2] < errors_u[1] < errors_u[0]
    assert errors_u[-1] < 2e-3 and errors_v[-1] < 6e-3


SHAPES = {
    "rectangle": (sh.Rectangle((1.0, 0.5)), [sh.Ball([0.3, 0.25], 0.1, 1.0), sh.Point([0.8, 0.4], 0.02)]),
    "disk": (sh.Disk(1.0, (0.2, 0.1)), [sh.Ball([0.5, 0.1], 0.15, 2.0)]),
    "ellipse": (sh.Ellipse((1.0, 0.5)), [sh.Box([-0.6, -0.1], [-0.3, 0.1], 1.0), sh.Uniform(0.05)]),
    "annulus": (sh.Annulus(1.0, 0.35), [sh.Ball([0.0, 0.65], 0.15, 1.0)]),
    "lshape": (sh.LShape(1.0), [sh.Ball([0.25, 0.75], 0.1, 1.0)]),
    "polygon": (sh.Polygon([[0, 0], [1, 0], [1, 1], [0.5, 0.4], [0, 1]]), [sh.Ball([0.2, 0.2], 0.1, 1.0)]),
}


@pytest.mark.parametrize("name", SHAPES)
@pytest.mark.parametrize("material", [sh.Material(1, 1, 1), sh.Material(0.6, 1.7, 2.5)])
@pytest.mark.parametrize("discretisation", ["grid", "mesh"])
def test_mass_positivity_and_stop_on_every_shape(name, material, discretisation):
    """Masked grids and triangulations: Σ|cell|(u + v) = poured at every step (round-off), v ≥ 0,
    the run stops; the poured mass is the exact integral of f over the control volumes (on the
    triangulation: the P1 load, Σ_i ∫ f φ_i)."""
    silo, terms = SHAPES[name]
    options = sh.EvolutionOptions(discretisation=discretisation)
    case = sh.Case(silo=silo, source=terms, h=0.05 if name != "lshape" else 0.025, material=material, evolution=options)
    watch = MinV()
    run = sh.evolve(case, trackers=[watch])
    assert run.converged
    assert watch.v_min >= 0.0
    assert watch.balance < 1e-12
    if discretisation == "grid":
        grid = Grid(case.silo, case.h)
        rate = case.source.cell_masses(grid.bounds).ravel()[grid.index].sum()
    else:
        rate = case.source.load(mesh_silo(case.silo, case.h), case.silo).sum()
    assert run.poured == pytest.approx(rate * run.t, rel=1e-12)
    # Points are the grid nodes inside the silo.
    assert np.all(silo.contains(run.points))


def test_moving_inlet_in_a_cylindrical_silo():
    """A ball moving along a path inside the disk pours exactly π r² f per unit time (cells integrate the
    disk exactly), all of which stays in the silo; the heap is highest under the inlet's last position."""
    inlet = sh.Ball(None, 0.15, 1.0, path=[[0.0, -0.5, 0.0], [3.0, 0.5, 0.0], [6.0, 0.0, 0.5]])
    options = sh.EvolutionOptions(t_max=8.0, discretisation="grid")
    case = sh.Case(silo=sh.Disk(1.0), source=[inlet], h=0.05, evolution=options)
    run = sh.evolve(case)
    assert run.poured == pytest.approx(np.pi * 0.15**2 * 8.0, rel=1e-12)
    assert run.mass == pytest.approx(run.poured, rel=1e-12)
    top = run.points[np.argmax(run.u)]
    assert np.linalg.norm(top - [0.0, 0.5]) < 0.2


def test_time_dependent_function_source_2d():
    """f(x, t) = 0.2 (1 + x) (t < 1) on the square: the Euler sum of the poured mass, and mass = poured."""
    f = sh.Function(lambda p, t: 0.2 * (1 + p[:, 0]) * (t < 1.0), time_dependent=True)
    case = sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[f], h=0.05, evolution=sh.EvolutionOptions(t_max=2.0))
    run = sh.evolve(case)
    assert run.mass == pytest.approx(run.poured, rel=1e-12)
    # ∫∫ f = 0.3 per unit time for t < 1; explicit Euler samples f at the start of each step.
    assert run.poured == pytest.approx(0.3, rel=0.05)


def test_resume_in_2d_equals_the_uninterrupted_run(tmp_path):
    inlet = sh.Ball(None, 0.1, 2.0, path=[[0.0, 0.5, 0.0], [1.0, 0.0, 0.5], [2.0, -0.5, 0.0]])
    case = sh.Case(
        silo=sh.Annulus(1.0, 0.2),
        source=[inlet],
        h=0.05,
        evolution=sh.EvolutionOptions(t_max=3.0, snapshots=(1.0, 2.0)),
    )
    whole = sh.evolve(case)
    path = tmp_path / "state.npz"
    with pytest.raises(KeyboardInterrupt):
        sh.evolve(case, trackers=[StopAfter(whole.steps // 2), Checkpoint(path, every=1e9)])
    saved_case, options, state = load_checkpoint(path)
    resumed = sh.evolve(sh.Case.from_dict(saved_case), sh.EvolutionOptions(**options), state=state)
    assert resumed.steps == whole.steps and resumed.t == whole.t and resumed.poured == whole.poured
    np.testing.assert_array_equal(resumed.u, whole.u)
    np.testing.assert_array_equal(resumed.v, whole.v)
    np.testing.assert_array_equal(resumed.snapshot_v, whole.snapshot_v)


def test_numba_and_numpy_runs_agree_in_2d():
    silo, terms = SHAPES["annulus"]
    case = sh.Case(silo=silo, source=terms, h=0.05, evolution=sh.EvolutionOptions(max_steps=300))
    a = sh.evolve(case)
    b = sh.evolve(case, case.evolution.replace(backend="numpy"))
    assert a.steps == b.steps == 300
    np.testing.assert_allclose(a.u, b.u, rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(a.v, b.v, rtol=1e-11, atol=1e-14)


def test_paper_scheme_is_not_positive_in_2d():
    """The node-based transport (the paper's scheme, with its maxabs slope) in 2D: not conservative —
    mass is lost — and not positivity-preserving at any Δt, since a neighbour's term may be an outflow.
    The run stops with a message and keeps the last state with v ≥ 0."""
    case = sh.Case(
        silo=sh.Rectangle((1.0, 1.0)),
        source=[sh.Ball([0.5, 0.5], 0.1, 1.0)],
        h=0.05,
        evolution=sh.EvolutionOptions(scheme="node", slope="maxabs", t_max=20.0),
    )
    evolution = sh.Evolution(case)
    with pytest.raises(sh.EvolutionError, match="negative rolling layer") as info:
        evolution.run()
    last = info.value.state
    assert last.v.min() >= 0.0
    assert evolution.mass(last) < 0.999 * last.poured
