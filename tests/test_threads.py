"""The thread policy of the grid step (docs/performance.md): it keeps the faster of serial and
parallel steps as measured, follows a machine whose load changes, respects NUMBA_NUM_THREADS,
the CPU affinity and the threads option, and never changes a result."""

import os
import subprocess
import sys

import numpy as np
import pytest

import siloheap as sh
from siloheap.errors import CaseError
from siloheap.evolution.grid import kernels
from siloheap import threads
from siloheap.evolution.grid.stepper import GridStepper
from siloheap.threads import ThreadPolicy


def _holed_state(shape, seed):
    """A random state on a disk-like silo with a hole (rows across it have no open span)."""
    rng = np.random.default_rng(seed)
    ny, nx = shape
    y, x = np.mgrid[0:ny, 0:nx]
    r = np.hypot((x - nx / 2) / nx, (y - ny / 2) / ny)
    mask = ((r < 0.48) & (r > 0.1)).astype(np.uint8)
    u, v = mask * rng.random(shape), mask * 0.1 * rng.random(shape)
    f = mask * rng.random(shape) * (rng.random(shape) > 0.7)
    inv_ext_x, inv_ext_y = np.full(nx, 10.0), np.full(ny, 10.0)
    inv_ext_x[[0, -1]] = inv_ext_y[[0, -1]] = 20.0
    return u, v, f, mask, inv_ext_x, inv_ext_y


class FakeMachine:
    """A clock that advances by the cost of each step: cost[threads] seconds, changeable."""

    def __init__(self, cost):
        self.cost = dict(cost)
        self.now = 0.0
        self.calls = []

    def timer(self):
        return self.now

    def step(self, n):
        self.calls.append(n)
        self.now += self.cost[n]


def _drive(policy, machine, steps):
    for _ in range(steps):
        policy.run(machine.step)


def test_policy_picks_serial_when_parallel_is_slower():
    """Parallel 6.5 times slower (a busy core): serial is chosen, and the probes that keep
    checking cost under 5 % of the run."""
    machine = FakeMachine({1: 1.0, 2: 6.5})
    policy = ThreadPolicy(True, timer=machine.timer, limit=lambda: 2)
    _drive(policy, machine, 12_000)
    assert policy.threads == 1
    assert policy.probes >= 3  # re-checked during the run
    assert machine.now <= 1.05 * 12_000 * 1.0


def test_policy_picks_parallel_when_it_is_faster():
    """Two threads at 0.55 of a serial step: parallel is kept, the run costs ≤ 0.6 of serial."""
    machine = FakeMachine({1: 1.0, 2: 0.55})
    policy = ThreadPolicy(True, timer=machine.timer, limit=lambda: 2)
    _drive(policy, machine, 5_000)
    assert policy.threads == 2
    assert machine.now <= 0.6 * 5_000


class NoisyMachine(FakeMachine):
    """Step times that alternate ±3 % around their means: the noise of an idle machine."""

    def step(self, n):
        self.calls.append(n)
        self.now += self.cost[n] * (1.03 if len(self.calls) % 2 else 0.97)


def test_policy_keeps_its_choice_within_the_switch_margin():
    """Parallel 5 % faster and the steps ±3 % noisy (201² on an idle machine): one thread stays
    chosen, the probes back off to REPROBE_MAX (few probes), and a parallel choice made where it
    won by more is kept while serial is only 5 % slower."""
    machine = NoisyMachine({1: 1.0, 2: 0.95})
    policy = ThreadPolicy(True, timer=machine.timer, limit=lambda: 2)
    _drive(policy, machine, 13_000)
    probe_steps = threads.WARMUP_STEPS + threads.PROBE_STEPS
    assert policy.threads == 1 and machine.calls.count(2) <= policy.probes * probe_steps  # only in probes
    assert policy.probes <= 8
    machine = NoisyMachine({1: 1.0, 2: 0.7})
    policy = ThreadPolicy(True, timer=machine.timer, limit=lambda: 2)
    _drive(policy, machine, 500)
    assert policy.threads == 2
    machine.cost[2] = 0.95
    _drive(policy, machine, 13_000)
    assert policy.threads == 2 and policy.probes <= 10


def test_policy_follows_a_change_of_load():
    """Parallel wins, then a process takes a core (parallel 6.5× slower): the window's drift
    sends the policy back to serial within a few tens of steps, and back to parallel after
    the load leaves."""
    machine = FakeMachine({1: 1.0, 2: 0.55})
    policy = ThreadPolicy(True, timer=machine.timer, limit=lambda: 2)
    _drive(policy, machine, 2_000)
    assert policy.threads == 2
    machine.cost[2] = 6.5
    machine.calls.clear()
    _drive(policy, machine, 100)
    assert policy.threads == 1
    assert machine.calls[-50:].count(2) <= threads.WARMUP_STEPS + 1  # at most one aborted probe
    machine.cost[2] = 0.55
    _drive(policy, machine, threads.REPROBE_MAX + 200)
    assert policy.threads == 2


def test_noisy_timings_keep_the_faster_choice():
    """Step times with ±30 % noise, parallel 20 % faster on average: the median picks parallel."""
    rng = np.random.default_rng(1)
    now = [0.0]

    def step(n):
        now[0] += (1.0 if n == 1 else 0.8) * rng.uniform(0.7, 1.3)

    policy = ThreadPolicy(True, timer=lambda: now[0], limit=lambda: 2)
    for _ in range(3_000):
        policy.run(step)
    assert policy.threads == 2


def test_small_or_fixed_work_is_not_probed():
    machine = FakeMachine({1: 1.0, 2: 0.1})
    for policy in (
        ThreadPolicy(False, timer=machine.timer, limit=lambda: 2),  # too little work
        ThreadPolicy(True, threads=1, timer=machine.timer, limit=lambda: 2),  # the option says serial
        ThreadPolicy(True, timer=machine.timer, limit=lambda: 1),  # one core or NUMBA_NUM_THREADS=1
    ):
        machine.calls.clear()
        _drive(policy, machine, 300)
        assert set(machine.calls) == {1} and policy.probes == 0


def test_threads_option_is_capped_by_the_pool_and_the_affinity():
    assert threads.thread_limit(None, pool=8, cores=2) == 2
    assert threads.thread_limit(None, pool=1, cores=2) == 1
    assert threads.thread_limit(4, pool=8, cores=6) == 4
    assert threads.thread_limit(16, pool=8, cores=12) == 8
    assert threads.available_cores() == len(os.sched_getaffinity(0))
    machine = FakeMachine({1: 1.0, 2: 9.0, 3: 9.0})
    policy = ThreadPolicy(True, threads=3, timer=machine.timer, limit=lambda: 3)
    _drive(policy, machine, 50)
    assert set(machine.calls) == {3}  # fixed: never probed, even when slower
    for bad in (0, -1, 1.5, "2", True):
        with pytest.raises(CaseError, match="threads"):
            threads.check_threads(bad)


def test_numba_num_threads_is_respected():
    """NUMBA_NUM_THREADS=1: the stepper never runs the parallel kernel (checked in a fresh process)."""
    code = (
        "import siloheap as sh\n"
        "from siloheap.evolution.grid import kernels\n"
        "case = sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=1 / 200)\n"
        "ev = sh.Evolution(case, case.evolution.replace(max_steps=30))\n"
        "calls = []\n"
        "kernels.step.parallel = lambda *a: calls.append(a)\n"
        "ev.run()\n"
        "print(ev.stepper.policy.adaptive, ev.stepper.policy.threads, len(calls))\n"
    )
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "1", "0"]


def test_stepper_reads_the_threads_option():
    """``options.threads`` (where the options carry it) fixes the count; absent or None is automatic."""
    case = sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=1 / 200)

    class WithThreads:
        def __init__(self, options, threads):
            self._options, self.threads = options, threads

        def __getattr__(self, name):
            return getattr(self._options, name)

    assert GridStepper(case, case.evolution).policy.adaptive
    fixed = GridStepper(case, WithThreads(case.evolution, 1)).policy
    assert not fixed.adaptive and fixed.threads == 1
    assert GridStepper(case, WithThreads(case.evolution, None)).policy.adaptive
    small = sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=1 / 50)
    assert not GridStepper(small, small.evolution).policy.adaptive  # 51² < PARALLEL_MIN_NODES


@pytest.mark.parametrize("transport", range(len(kernels.TRANSPORTS)))
def test_serial_and_parallel_steps_are_identical(transport):
    """Bit for bit, on a masked grid with a hole: the policy's choice never changes a result."""
    shape = (190, 211)
    u, v, f, mask, iex, iey = _holed_state(shape, seed=5)
    params = kernels.step_parameters(10.0, 10.0, 0.9, 1.3, 0.7, 1e-3, transport, 0)
    spans = kernels.open_spans(mask)
    outs = []
    for threads in (1, 2):
        u1, v1, stats = np.empty(shape), np.empty(shape), np.empty((shape[0] + 1, kernels.N_STATS))
        kernels.step(threads, u, v, f, mask, iex, iey, params, u1, v1, stats, spans)
        outs.append((u1, v1, stats))
    for a, b in zip(*outs):
        assert np.array_equal(a, b)


def test_adaptive_run_equals_serial_run():
    """A run whose thread count changes (forced alternation) takes the same steps to the same
    numbers as a serial one."""
    case = sh.Case(silo=sh.LShape(1.0), source=[sh.Ball([0.25, 0.75], 0.1, 1.0)], h=1 / 160)
    options = case.evolution.replace(max_steps=200)
    serial = sh.Evolution(case, options)
    assert isinstance(serial.stepper, GridStepper) and serial.stepper.policy.parallel
    serial.stepper.policy = ThreadPolicy(True, threads=1)
    alternating = sh.Evolution(case, options)
    count = [0]

    class Alternate(ThreadPolicy):
        def run(self, call):
            count[0] += 1
            return call(1 + count[0] % 2)

    alternating.stepper.policy = Alternate(True)
    a, b = serial.run(), alternating.run()
    assert count[0] >= 200 and a.steps == b.steps == 200
    assert np.array_equal(a.u, b.u) and np.array_equal(a.v, b.v) and a.t == b.t


@pytest.mark.parametrize("solver", ["fem", "newton", "stability"])
def test_the_sparse_solvers_run_blas_on_one_thread(solver, monkeypatch):
    """BLAS threads spin in sparse and small dense solves and lose under load (docs/performance.md §4):
    the similarity solvers and the stability analysis run them on one thread, and restore the pool."""
    from threadpoolctl import threadpool_limits

    from siloheap.solutions import paper as fem, true as newton
    from siloheap import eigen
    from siloheap.stability import analysis as stability

    seen = []
    solve = fem._solve_neumann

    def spy(*args, **kwargs):
        seen.append(_blas_threads())
        return solve(*args, **kwargs)

    monkeypatch.setattr(fem, "_solve_neumann", spy)
    disk = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.2, 0.1], 0.3, 1.0)], h=0.2)
    with threadpool_limits(limits=2, user_api="blas"):  # the tests' own setting is one thread
        before = _blas_threads()
        if solver == "fem":
            fem.solve_similarity(disk)
        elif solver == "newton":
            newton.solve_true_similarity(disk)
        else:
            square = sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.2, 1.0)], h=0.125)
            monkeypatch.setattr(eigen.spla, "eigs", _recording(eigen.spla.eigs, seen))
            monkeypatch.setattr(eigen, "DENSE_SIZE", 16)  # its 162 unknowns by ARPACK's windows, not LAPACK
            stability.stability(square, modes=1, frequencies=[0.0])
        after = _blas_threads()
    assert 2 in before and after == before
    assert seen and all(threads == [1] * len(threads) for threads in seen)


def _blas_threads():
    from threadpoolctl import threadpool_info

    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def _recording(function, seen):
    def recorded(*args, **kwargs):
        seen.append(_blas_threads())
        return function(*args, **kwargs)

    return recorded
