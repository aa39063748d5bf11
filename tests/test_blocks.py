"""Blocks of steps in one compiled call (docs/performance.md §5): the same run bit for bit as the
per-step loop, with the trackers' horizons honoured and failures reported by the loop."""

import numpy as np
import pytest

import siloheap as sh
from siloheap.evolution.control import TimeStepController
from siloheap.evolution.state import State
from siloheap.evolution.grid.stepper import GridStepper
from siloheap.threads import ThreadPolicy
from siloheap.evolution.trackers import Horizon, Tracker

from .test_threads import FakeMachine


class EveryStep(Tracker):
    """A tracker without a horizon: the loop takes every step on its own (no blocks)."""


class CountBlocks:
    """Counts the calls of GridStepper.block and the steps they take."""

    def __init__(self, monkeypatch):
        self.calls, self.steps = 0, 0
        block = GridStepper.block

        def counted(stepper, *args):
            n, end = block(stepper, *args)
            self.calls += 1
            self.steps += n
            return n, end

        monkeypatch.setattr(GridStepper, "block", counted)


def _interval(terms, h=0.01, material=None, **options):
    return sh.Case(
        silo=sh.Interval(1.0), source=terms, h=h, material=material or sh.Material(),
        evolution=sh.EvolutionOptions(**options),
    )  # fmt: skip


def _square(n, **options):
    return sh.Case(
        silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=1.0 / (n - 1),
        evolution=sh.EvolutionOptions(**options),
    )  # fmt: skip


def _assert_same_run(a, b):
    assert (a.steps, a.t, a.poured, a.spread, a.rise_rate, a.v_residual) == (
        b.steps, b.t, b.poured, b.spread, b.rise_rate, b.v_residual,
    )  # fmt: skip
    assert (a.converged, a.meta["stop"], a.meta["instability"]) == (b.converged, b.meta["stop"], b.meta["instability"])
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.v, b.v)


CASES = {
    "1D central, to similarity": _interval([sh.Box([0.45], [0.55], 1.0)]),
    "1D at a wall, other material": _interval([sh.Box([0.9], [1.0], 1.0)], material=sh.Material(0.7, 1.6, 2.2)),
    "1D unstable (c = 0.5)": _interval([sh.Box([0.45], [0.55], 5.0)], h=0.02),
    "1D oscillating (c = 0.5)": _interval([sh.Box([0.2], [0.3], 5.0)], h=0.02),
    "1D snapshots and t_max": _interval([sh.Box([0.25], [0.35], 1.0)], snapshots=(0.5, 1.0, 2.5), t_max=2.5),
    "1D max_steps": _interval([sh.Box([0.25], [0.35], 1.0)], max_steps=1234),
    "2D square, paper's slope": _square(31, slope="maxabs"),
    "2D square, two threads": _square(129, threads=2, max_steps=600),
    "1D second order, to similarity": _interval([sh.Box([0.45], [0.55], 0.1)], h=0.02, scheme="second"),
    "2D square, second order": _square(21, scheme="second"),
    "2D square, second order, snapshots": _square(21, scheme="second", snapshots=(0.25, 0.5), t_max=0.5),
}


@pytest.mark.parametrize("name", CASES)
def test_blocks_give_the_per_step_run_bit_for_bit(name, monkeypatch):
    """Stop reason, instability figures, time, steps, spread, layers: all equal, with far fewer calls."""
    case = CASES[name]
    count = CountBlocks(monkeypatch)
    blocks = sh.evolve(case)
    steps = sh.evolve(case, trackers=[EveryStep()])
    _assert_same_run(blocks, steps)
    assert count.calls > 0 and count.steps >= 0.9 * blocks.steps
    if case.dim == 1:
        assert count.steps / count.calls > 20  # many steps per compiled call
    if name.startswith("1D unstable"):  # the similarity state is reached, its eigenvalue has σ > 0
        assert blocks.meta["stop"] == "unstable" and blocks.meta["instability"]["source"] == "eigenvalue"
    if name.startswith("1D oscillating"):  # the oscillation watch ends it, its figures the same
        assert blocks.meta["stop"] == "unstable" and "relaxation_time" in blocks.meta["instability"]
    if "snapshots" in name:
        np.testing.assert_array_equal(blocks.snapshot_u, steps.snapshot_u)
        np.testing.assert_array_equal(blocks.snapshot_t, case.evolution.snapshots)


class AtTime(Tracker):
    """A tracker whose horizon is a time: it records the states it sees."""

    def __init__(self, t):
        self.t = t
        self.seen = []

    def horizon(self, evolution, state):
        return Horizon(t=self.t) if state.t < self.t else None

    def handle_steps(self, evolution, state, steps):
        self.seen.append((state.t, steps.t.size, steps.t[-1] - steps.dt[-1]))

    def handle(self, evolution, state):
        self.seen.append((state.t, 1, state.t - state.dt))


def test_a_block_ends_at_the_first_step_past_a_horizon():
    """A tracker whose horizon is t = 0.5 sees the first state at or after 0.5, and no other until
    it asks for every step."""
    case = _interval([sh.Box([0.45], [0.55], 1.0)], t_max=1.0)
    tracker = AtTime(0.5)
    run = sh.evolve(case, trackers=[tracker])
    (t, n, before), *rest = tracker.seen
    assert n > 20 and before < 0.5 <= t  # one block (of all the steps) up to the step that crosses 0.5
    assert rest and all(n == 1 for _, n, _ in rest) and run.t == 1.0


def test_a_blow_up_inside_a_block_is_reported_by_the_loop_with_the_last_good_state(monkeypatch):
    """A time step that collapses (the threshold raised to 3 times the run's step scale, so the first
    step fails, as a source of 1e300 did before its own step scale was taken: it is now refused
    without max_steps, tests/test_extremes.py): the block stops before the failing step, the loop
    repeats it and raises the error of the per-step run, with the same last good state."""
    from siloheap.evolution import control

    monkeypatch.setattr(control, "DT_MIN_RTOL", 3.0)
    case = _interval([sh.Box([0.45], [0.55], 1.0)], h=0.05)
    errors = []
    for trackers in ([], [EveryStep()]):
        with pytest.raises(sh.EvolutionError) as info:
            sh.evolve(case, trackers=trackers)
        errors.append(info.value)
    a, b = errors
    assert str(a) == str(b)
    assert (a.state.t, a.state.steps) == (b.state.t, b.state.steps)
    np.testing.assert_array_equal(a.state.u, b.state.u)
    assert np.all(np.isfinite(a.state.u)) and np.all(np.isfinite(a.state.v))


def test_a_negative_rolling_layer_is_left_to_the_loop():
    """A state with v < 0 at a node: the compiled block takes no step (it ends with "redo") and the
    loop raises its error on the negative layer."""
    case = _interval([sh.Box([0.45], [0.55], 1.0)], h=0.05)
    evolution = sh.Evolution(case)
    stepper = evolution.stepper
    u = np.zeros(stepper.shape)
    v = np.full(stepper.shape, 0.01)
    v[0, 10] = -0.5
    controller = TimeStepController(0.5, [1e9], 1e9)
    n, steps = stepper.block(u, v, np.empty_like(u), np.empty_like(v), 0.0, 100.0, 0.0, 1e9, controller, Horizon(), 10)
    assert n == 0 and stepper.block_end == "redo" and steps["t"].size == 0
    with pytest.raises(sh.EvolutionError, match="negative rolling layer"):
        evolution.run(state=State(u, v))


def test_only_the_compiled_grid_with_a_static_source_takes_blocks():
    static = _interval([sh.Box([0.45], [0.55], 1.0)])
    assert GridStepper(static, static.evolution).block_steps > 1
    numpy_twin = sh.EvolutionOptions(backend="numpy")
    assert GridStepper(static, numpy_twin).block_steps == 1
    moving = _interval([sh.Function(lambda x, t: np.full(len(x), 0.1 * (1 + np.sin(t))), time_dependent=True)])
    assert GridStepper(moving, moving.evolution).block_steps == 1


def test_a_probe_times_single_steps_and_a_block_stops_at_the_next_probe():
    machine = FakeMachine({1: 1.0, 2: 0.6})
    policy = ThreadPolicy(True, timer=machine.timer, limit=lambda: 2)
    assert policy.block_limit(100) == 1  # the first probe is on
    while policy.block_limit(100) == 1:
        policy.run(machine.step)
    assert policy.threads == 2 and policy.probes == 1
    due = policy._next_probe - policy.steps
    assert policy.block_limit(10**6) == due

    def block(threads):
        machine.now += 50 * machine.cost[threads]
        return 50

    policy.run(block)
    assert policy.steps == policy.history[-1][0] + 50 and policy._window == [(0.6, 50)]  # the time per step


def test_a_machine_that_turns_busy_is_seen_within_a_few_blocks():
    """Blocks of 25 steps on two threads, then parallel steps turn 6.5 times slower: the next
    probe is due after three slow blocks (75 steps), not after WINDOW blocks (400 steps)."""
    machine = FakeMachine({1: 1.0, 2: 0.6})
    policy = ThreadPolicy(True, timer=machine.timer, limit=lambda: 2)

    def block(threads):
        steps = policy.block_limit(25)
        machine.now += steps * machine.cost[threads]
        return steps

    for _ in range(400):
        policy.run(block)
    assert policy.threads == 2
    machine.cost[2] = 6.5
    start = policy.steps
    while policy.block_limit(25) > 1:
        policy.run(block)
    assert policy.steps - start <= 3 * 25
    while policy.block_limit(25) == 1:
        policy.run(block)
    assert policy.threads == 1
