"""A moving inlet whose path ends is a fixed inlet from then on (docs/method.md §5.6).

For t ≥ t_end, the end of the path, f(·, t) = f(·, t_end): the ball at its last centre.
The evolution must then be the fixed ball's — the same steps, blocks of steps, and the
similarity stop — and settle into the fixed ball's similarity state, which is unique and
attracting below the critical pouring rate (docs/stability.md).
"""

import dataclasses

import numpy as np
import pytest

import siloheap as sh
from siloheap.analyses.compare import fe_at_points
from siloheap.evolution.loop import Evolution
from siloheap.evolution.trackers import ANY_TIME, Checkpoint, Tracker, load_checkpoint
from siloheap.solutions.exact import exact_at

T_END = 5.0
SQUARE = sh.Rectangle((1.0, 1.0))


def _square(moving=True, **options):
    """The ball of radius 0.1 moving from (0.3, 0.5) to (0.5, 0.5) over [0, 5], or held at (0.5, 0.5), h = 0.1."""
    ball = (
        sh.Ball(None, 0.1, 1.0, path=[[0.0, 0.3, 0.5], [T_END, 0.5, 0.5]]) if moving else sh.Ball([0.5, 0.5], 0.1, 1.0)
    )
    return sh.Case(silo=SQUARE, source=[ball], h=0.1, evolution=sh.EvolutionOptions(**options))


class Blocks(Tracker):
    """Records the time of the first step of every block of steps the loop takes."""

    def initialize(self, evolution, state):
        self.starts = []

    def horizon(self, evolution, state):
        return ANY_TIME

    def handle_steps(self, evolution, state, steps):
        self.starts.append(float(steps.t[0]))


def test_after_its_path_the_moving_run_is_the_fixed_balls_run():
    """From t = 5 on, the run of the moving ball is, bit for bit, the run of the ball held at (0.5, 0.5)
    started from the moving run's state at t = 5: a step lands on t = 5, the source is integrated once
    there, the steps run in blocks, and the similarity stop ends the run (measured: t = 31.8, 1111 steps;
    before, the run never stopped)."""
    case = _square()
    assert case.source.constant_after == T_END
    evolution = Evolution(case)
    blocks = Blocks()
    run = evolution.run(trackers=[blocks])
    assert run.converged and run.meta["stop"] == "similarity" and run.t > T_END
    assert run.meta["stability"]["checked"] and run.meta["stability"]["sigma"] < 0
    # Blocks of steps (the fixed source's speed), none before the source is constant.
    assert blocks.starts and min(blocks.starts) > T_END
    sources = evolution.stepper.sources
    assert sources.at(T_END)[0] is sources.at(run.t)[0]

    until = Evolution(case, dataclasses.replace(case.evolution, t_max=T_END))
    state = until.initial_state()
    until.run(state=state)
    assert state.t == T_END
    fixed = Evolution(_square(moving=False)).run(state=state)
    assert (fixed.meta["stop"], fixed.t, fixed.steps) == ("similarity", run.t, run.steps)
    assert fixed.poured == run.poured and fixed.c == run.c
    np.testing.assert_array_equal(fixed.u, run.u)
    np.testing.assert_array_equal(fixed.v, run.v)


@pytest.mark.parametrize("stop_step", [60, 600])
def test_a_resumed_moving_run_arms_its_stop_rules_at_the_same_state(tmp_path, stop_step):
    """A run checkpointed before t = 5 (step 60 of 138) or after it (step 600) and resumed takes the same
    steps as the uninterrupted run: the same stop, time, poured mass and layers, bit for bit."""
    whole = sh.evolve(_square())
    path = tmp_path / "state.npz"
    part = sh.evolve(_square(max_steps=stop_step), trackers=[Checkpoint(path, every=1e9)])
    assert part.meta["stop"] == "max_steps" and (part.t < T_END) == (stop_step == 60)
    saved_case, options, state = load_checkpoint(path)
    options.pop("max_steps")
    resumed = sh.evolve(sh.Case.from_dict(saved_case), sh.EvolutionOptions(**options), state=state)
    assert (resumed.meta["stop"], resumed.t, resumed.steps) == ("similarity", whole.t, whole.steps)
    assert resumed.poured == whole.poured
    np.testing.assert_array_equal(resumed.u, whole.u)
    np.testing.assert_array_equal(resumed.v, whole.v)


def _exact(case, points):
    U, V, _ = exact_at(case, points)
    return U, V


def _fe(case, points):
    return fe_at_points(sh.similarity(case, "fe"), points)


CASES = {
    # 1D: c = 0.1, below the critical c* = 0.188 at h = 0.01 of docs/stability.md (at intensity 1, c = 0.2,
    # the fixed ball's similarity state is unstable, and the moving run, which is not symmetric, shows it).
    "interval": (sh.Interval(1.0), [[0.0, 0.3], [T_END, 0.5]], [0.5], 0.1, 0.5, 0.01, _exact),
    "square": (SQUARE, [[0.0, 0.3, 0.5], [T_END, 0.5, 0.5]], [0.5, 0.5], 0.1, 1.0, 0.1, _fe),
    "disk (mesh)": (sh.Disk(1.0), [[0.0, -0.3, 0.0], [T_END, 0.0, 0.0]], [0.0, 0.0], 0.3, 1.0, 0.1, _exact),
}


@pytest.mark.parametrize("name", CASES)
def test_the_moving_run_settles_into_the_fixed_balls_similarity_state(name):
    """The moving ball's run stops at the similarity state of the ball fixed at the path's end, to the
    stopping tolerance: ‖U_moving − U_fixed‖∞ ≤ 2 tol max U (measured 1.5, 0.56, 0.38 × tol max U at
    tol = 1e-3 for the interval, square and disk; 1.4e-5, 2.7e-6, 5.3e-6 × max U at 1e-5), falling with
    tol; at tol = 1e-5 the moving run is as close to the fixed ball's exact similarity solution (1D, the
    disk's radial solution) or finite-element solution (square) as the fixed ball's own run, within 10 %
    (measured ratios 1.06, 1.00, 1.00)."""
    silo, path, center, radius, intensity, h, reference = CASES[name]
    fixed_case = sh.Case(silo=silo, source=[sh.Ball(center, radius, intensity)], h=h)
    moving_case = sh.Case(silo=silo, source=[sh.Ball(None, radius, intensity, path=path)], h=h)
    differences = []
    for tol in (1e-3, 1e-5):
        options = sh.EvolutionOptions(tol=tol)
        fixed = sh.evolve(dataclasses.replace(fixed_case, evolution=options))
        moving = sh.evolve(dataclasses.replace(moving_case, evolution=options))
        assert moving.meta["stop"] == "similarity" and moving.converged and moving.t > T_END
        assert moving.mass == pytest.approx(moving.poured, rel=1e-12)
        U_ref, _ = reference(fixed_case, moving.points)
        inside = np.isfinite(U_ref)
        U_ref = U_ref - U_ref[inside].min()
        U_moving = moving.u - moving.u[inside].min()
        U_fixed = fixed.u - fixed.u[inside].min()
        differences.append(np.abs(U_moving - U_fixed)[inside].max())
        assert differences[-1] <= 2 * tol * U_ref.max()
    assert differences[1] < differences[0] / 50
    error_moving = np.abs(U_moving - U_ref)[inside].max()
    error_fixed = np.abs(U_fixed - U_ref)[inside].max()
    assert error_moving <= 1.1 * error_fixed
