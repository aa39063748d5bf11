"""The finite-difference evolution (docs/method.md §5) in 1D: convergence, mass, positivity, stopping, restart."""

import numpy as np
import pytest

import siloheap as sh
from siloheap.analyses.compare import observed_orders
from siloheap.evolution.trackers import Checkpoint, Tracker, load_checkpoint

SUPPORTS = {
    "central": [sh.Box([0.45], [0.55], 0.1)],
    "wall": [sh.Box([0.9], [1.0], 0.1)],
    "two": [sh.Box([0.25], [0.35], 1.0), sh.Box([0.65], [0.75], 0.5)],
    "point": [sh.Point([0.3], 0.05)],
}


class MinV(Tracker):
    """Records the smallest v and the largest |Δ mass − Δ poured| over all steps."""

    def initialize(self, evolution, state):
        self.v_min = np.inf
        self.balance = 0.0

    def handle(self, evolution, state):
        self.v_min = min(self.v_min, evolution.stepper.to_nodes(state.v).min())
        self.balance = max(self.balance, abs(evolution.mass(state) - state.poured) / state.poured)


def _case(h, terms, material=None, **options):
    material = material or sh.Material()
    return sh.Case(
        silo=sh.Interval(1.0), source=terms, h=h, material=material, evolution=sh.EvolutionOptions(**options)
    )


@pytest.mark.parametrize("name", SUPPORTS)
@pytest.mark.parametrize("material", [sh.Material(1, 1, 1), sh.Material(0.7, 1.6, 2.2)])
def test_runs_stop_with_mass_conserved_and_v_positive(name, material):
    """Every run reaches the similarity criterion; Σ|cell|(u + v) = poured at every step; v ≥ 0; growth = c."""
    watch = MinV()
    run = sh.evolve(_case(0.01, SUPPORTS[name], material), trackers=[watch])
    assert run.converged and run.meta["stop"] == "similarity"
    assert watch.v_min >= 0.0
    # Round-off of ~10⁴ steps, each exact to a few ulps.
    assert watch.balance < 1e-12
    total = sum(t.intensity * (t.upper[0] - t.lower[0]) if t.kind == "box" else t.mass for t in SUPPORTS[name])
    assert run.c == pytest.approx(total, rel=1e-14)  # Ω = (0, 1) exactly: half cells on the walls
    # The standing layer grows at c up to the change of the rolling layer, which at the stop
    # is of the order of tol (measured: at most 1.2e-3 relative with tol = 1e-3).
    assert run.rise_rate == pytest.approx(run.c, rel=2 * run.meta["options"]["tol"])


def test_node_based_variant_loses_mass():
    """The paper's scheme (node-based transport, maxabs slope) is not conservative: the summit's
    neighbours both lose their outflow. (With the Godunov slope it also drives v negative.)"""
    run = sh.evolve(_case(0.01, SUPPORTS["central"], scheme="node", slope="maxabs", t_max=100.0))
    conservative = sh.evolve(_case(0.01, SUPPORTS["central"], t_max=100.0, tol=1e-12))
    assert conservative.mass == pytest.approx(conservative.poured, rel=1e-12)
    assert run.mass < 0.9 * run.poured  # measured: 34 % of the mass left at t = 100, 12 % at t = 1000


def _errors(hs, **options):
    errors_u, errors_v = [], []
    for h in hs:
        case = _case(h, SUPPORTS["central"], **options)
        run = sh.evolve(case)
        assert run.converged
        exact = sh.similarity(case, "exact")
        errors_u.append(np.abs(exact.U - run.profile).max())
        errors_v.append(np.abs(exact.V - run.v).max())
    return errors_u, errors_v


def test_convergence_to_the_exact_solution():
    """Godunov slope, f = 0.1 on [0.45, 0.55], tol = 1e-5 (so that the stopping criterion is not the
    floor): ‖V − v^d‖∞ falls like h and ‖U − u^d‖∞ at the nodes like h² (measured 1.97, 1.92)."""
    hs = [0.01, 0.005, 0.0025]
    errors_u, errors_v = _errors(hs, tol=1e-5)
    _, order_v = observed_orders(hs, errors_v)
    _, order_u = observed_orders(hs, errors_u)
    assert order_v == pytest.approx(1.0, abs=0.1)
    assert order_u == pytest.approx(2.0, abs=0.15)
    assert errors_u[-1] < 2e-6 and errors_v[-1] < 1.2e-4  # measured 1.5e-6 and 1.1e-4


def test_paper_slope_is_first_order():
    """The paper's maxabs slope: ‖U − u^d‖∞ falls like h (measured fit 0.88). It behaves worse at
    the walls: the run needs t = 80 to meet tol at h = 0.005 and does not by t = 1000 at h = 0.0025,
    which is why Godunov is the default."""
    hs = [0.04, 0.02, 0.01]
    errors_u, _ = _errors(hs, slope="maxabs")
    _, order_u = observed_orders(hs, errors_u)
    assert order_u == pytest.approx(1.0, abs=0.15)


def test_snapshots_land_on_the_requested_times():
    run = sh.evolve(_case(0.02, SUPPORTS["central"], snapshots=(0.5, 1.0, 3.0), t_max=3.0))
    np.testing.assert_array_equal(run.snapshot_t, [0.5, 1.0, 3.0])
    assert run.t == 3.0 and not run.converged and run.meta["stop"] == "t_max"
    np.testing.assert_array_equal(run.snapshot_u[-1], run.u)
    # The heap only grows where grain is: u increases between snapshots.
    assert np.all(np.diff(run.snapshot_u, axis=0) >= 0)


class StopAfter(Tracker):
    """Interrupts a run (as a user would) after a number of steps."""

    def __init__(self, steps):
        self.steps = steps

    def handle(self, evolution, state):
        if state.steps >= self.steps:
            raise KeyboardInterrupt


def test_resume_gives_exactly_the_uninterrupted_run(tmp_path):
    case = _case(0.02, SUPPORTS["two"], snapshots=(1.0, 2.0))
    whole = sh.evolve(case)
    path = tmp_path / "state.npz"
    with pytest.raises(KeyboardInterrupt):
        sh.evolve(case, trackers=[StopAfter(1500), Checkpoint(path, every=1e9)])
    saved_case, options, state = load_checkpoint(path)
    assert state.steps == 1500 and saved_case == case.to_dict()
    resumed = sh.evolve(sh.Case.from_dict(saved_case), sh.EvolutionOptions(**options), state=state)
    assert resumed.steps == whole.steps and resumed.t == whole.t
    np.testing.assert_array_equal(resumed.u, whole.u)
    np.testing.assert_array_equal(resumed.v, whole.v)
    np.testing.assert_array_equal(resumed.snapshot_u, whole.snapshot_u)
    assert resumed.poured == whole.poured


def test_overflow_stops_with_the_last_good_state(tmp_path):
    """A source that bursts to 1e308 at t = 1 makes the layers blow up: the run stops with a message
    (the stability rate explodes and the time step collapses), and the error and the checkpoint hold
    the last finite state."""
    burst = sh.Function(lambda x, t: np.full(len(x), 1e308 if t > 1.0 else 0.1), time_dependent=True)
    case = sh.Case(silo=sh.Interval(1.0), source=[burst], h=0.05)
    path = tmp_path / "state.npz"
    with pytest.raises(sh.EvolutionError, match="non-finite values|the time step fell") as info:
        sh.evolve(case, trackers=[Checkpoint(path, every=1e9)])
    good = info.value.state
    assert good.t > 1.0 and np.all(np.isfinite(good.u)) and np.all(np.isfinite(good.v))
    assert f"last good state t = {good.t:.6g}" in str(info.value)
    _, _, saved = load_checkpoint(path)
    assert saved.steps == good.steps
    np.testing.assert_array_equal(saved.v, good.v)


def test_moving_inlet_pours_exactly_its_mass():
    """A ball of radius r and intensity f moving inside the silo pours 2 r f per unit time; all of it stays."""
    inlet = sh.Ball(None, 0.05, 2.0, path=[[0.0, 0.2], [4.0, 0.8]])
    case = sh.Case(silo=sh.Interval(1.0), source=[inlet], h=0.01, evolution=sh.EvolutionOptions(t_max=5.0))
    run = sh.evolve(case)
    assert run.poured == pytest.approx(2 * 0.05 * 2.0 * 5.0, rel=1e-13)
    assert run.mass == pytest.approx(run.poured, rel=1e-13)
    assert not run.converged  # no similarity criterion for a moving source
    # The heap follows the inlet: its top ends up near the last centre.
    assert abs(run.points[np.argmax(run.u), 0] - 0.8) < 0.1


def test_time_dependent_function_source():
    """f(x, t) = (1 + sin t) · 0.1: poured = 0.1 (t + 1 − cos t) up to the Euler quadrature in time; mass = poured."""
    f = sh.Function(lambda x, t: np.full(len(x), 0.1 * (1 + np.sin(t))), time_dependent=True)
    case = sh.Case(silo=sh.Interval(1.0), source=[f], h=0.05, evolution=sh.EvolutionOptions(t_max=3.0))
    run = sh.evolve(case)
    assert run.mass == pytest.approx(run.poured, rel=1e-13)
    assert run.poured == pytest.approx(0.1 * (3.0 + 1 - np.cos(3.0)), rel=1e-2)


def test_numba_and_numpy_runs_agree():
    case = _case(0.02, SUPPORTS["two"])
    a = sh.evolve(case)
    b = sh.evolve(case, case.evolution.replace(backend="numpy"))
    assert a.steps == b.steps
    np.testing.assert_allclose(a.u, b.u, rtol=1e-11)
    np.testing.assert_allclose(a.v, b.v, rtol=1e-11)
