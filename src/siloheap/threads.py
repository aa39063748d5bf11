"""How many threads a compiled step uses: chosen from the work and the cores actually free.

A parallel step pays for a barrier at its end: every thread must finish its rows before
the step returns. On an idle machine that costs a few microseconds and two threads beat
one from about 10⁴ nodes on. On a machine whose cores are busy with other processes the
barrier waits for a thread that lost its core: measured on 2 cores with one busy
background process, the 201² run to similarity took 4.6 s on one thread and 30.2 s on
two (docs/performance.md). No fixed rule knows which case holds, nor for how long, so
:class:`ThreadPolicy` measures it:

* **probe** — run a few steps with each candidate thread count (one thread, and as many
  as numba, the CPU affinity and the threads option allow), the first step after each
  switch as warm-up, and keep the count whose median step time is the smallest — more
  threads only when they win by :data:`SWITCH_MARGIN`, one thread again as soon as it is
  faster, the current choice in between; a
  candidate one of whose steps (warm-up included) takes :data:`ABORT_FACTOR` times the
  best median is dropped at once, so a probe costs about one step of the loser;
* **run** — step with the chosen count, timing every step (or every block of steps,
  :meth:`ThreadPolicy.block_limit`; a probe times single steps);
* **re-probe** — after :data:`REPROBE_FIRST` steps, then after twice as many each time
  the probe confirms the choice (up to :data:`REPROBE_MAX`), never sooner than the
  probe's own extra time allows within :data:`PROBE_BUDGET` of the run; and early
  when the median of the last :data:`WINDOW` steps (at least :data:`MIN_SAMPLES` timed
  calls: a block of steps is one) drifts by :data:`DRIFT_FACTOR` from
  the probed one — slower on several threads (a process took a core), faster on one (a
  process left). Each probe re-reads the CPU affinity.

A serial and a parallel step compute the same numbers bit for bit (the rows and their
statistics are the same code, the grid's reduction is serial): the choice changes the
time, never the result, so runs stay deterministic. Every compiled kernel with both builds
is a :class:`Threaded` pair, called with the count the policy chose; work below
:data:`PARALLEL_MIN_NODES` nodes is not worth threads at all (:func:`worth_threads`), on the
grid and on the mesh alike.

References
----------
docs/performance.md.
"""

import functools
import os
import statistics
import time

__all__ = [
    "ThreadPolicy",
    "available_cores",
    "numba_threads",
    "thread_limit",
    "check_threads",
    "serial_blas",
    "with_serial_blas",
    "on_threads",
    "Threaded",
    "worth_threads",
    "PARALLEL_MIN_NODES",
    "PROBE_STEPS",
    "WARMUP_STEPS",
    "ABORT_FACTOR",
    "REPROBE_FIRST",
    "REPROBE_MAX",
    "PROBE_BUDGET",
    "WINDOW",
    "MIN_SAMPLES",
    "DRIFT_FACTOR",
    "SWITCH_MARGIN",
]

#: Work of fewer nodes than this runs the serial kernel: starting threads would cost
#: more than the step (the grid's and the mesh's alike).
PARALLEL_MIN_NODES = 16384
#: Timed steps per candidate in a probe (their median is its time per step).
PROBE_STEPS = 4
#: Untimed steps after each switch of thread count: threads waking up, caches refilling.
WARMUP_STEPS = 1
#: A probe step slower than this multiple of the best median so far ends that
#: candidate's probe: under load a parallel step takes 6.5 times a serial one, and
#: timing more of them would cost more than the probe can win.
ABORT_FACTOR = 2.0
#: Steps between the first probe and the next; the interval doubles each time a probe
#: keeps the choice, up to REPROBE_MAX.
REPROBE_FIRST = 64
REPROBE_MAX = 4096
#: The share of the run's time the probes may take: the steps until the next probe are
#: at least a probe's extra time (over steps at the chosen count) over this share of
#: a chosen step. Under one busy process a parallel 201² step takes 6.5 serial ones.
PROBE_BUDGET = 0.02
#: More threads are taken only when their median step is below this share of one
#: thread's; back to one thread when it is faster at all. Between the two the choice
#: stays: on an idle machine at 201² the two counts are within a few per cent, and
#: without the band each probe's noise flipped the choice and restarted the probing
#: (28–36 probes in a run, 1.06–1.21 × the serial time; docs/performance.md).
SWITCH_MARGIN = 0.9
#: Steps of the chosen count whose median is watched between probes ...
WINDOW = 16
#: ... in at least this many timed calls (a block of steps is one call).
MIN_SAMPLES = 3
#: A window median this many times slower (or faster) than the probed one means the
#: machine changed: probe again now.
DRIFT_FACTOR = 1.5


def available_cores():
    """Cores this process may run on (its CPU affinity; all cores where it has none)."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):
        return max(os.cpu_count() or 1, 1)


def serial_blas():
    """A context in which numpy's and scipy's BLAS and LAPACK run on one thread.

    The package's linear algebra is sparse (AMG-CG, sparse LU, ARPACK) or small and dense:
    BLAS threads gain nothing there and spin at every call. Measured on 2 cores
    (docs/performance.md §4): a 400 × 400 ``eigvals`` 0.07 s on one thread, 0.89 s on two
    (load average 4); the continuum's scan of 30 angular orders 93 s against 8.6 s; the FE
    similarity solve at 3·10⁵ nodes 4.8 s against 5.8 s idle and 7.9 s against 11.8 s
    beside a busy process.
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def with_serial_blas(function):
    """Decorate a solver so that its whole call runs in :func:`serial_blas`."""

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        with serial_blas():
            return function(*args, **kwargs)

    return wrapper


def on_threads(threads, function, *args):
    """``function(*args)`` with numba's pool at ``threads`` threads for the calling thread.

    For the compiled parallel steps (at most ``NUMBA_NUM_THREADS``); the pool's count is
    restored afterwards.
    """
    import numba

    previous = numba.get_num_threads()
    if previous == threads:
        return function(*args)
    numba.set_num_threads(threads)
    try:
        return function(*args)
    finally:
        numba.set_num_threads(previous)


def worth_threads(nodes, parts):
    """Whether a step over ``nodes`` nodes, in ``parts`` independent parts, is worth threads at all.

    At least :data:`PARALLEL_MIN_NODES` nodes, and more than one part to share out (the
    grid's rows: a 1D grid runs serial; the mesh's nodes).
    """
    return nodes >= PARALLEL_MIN_NODES and parts > 1


class Threaded:
    """A compiled kernel in its serial and its parallel build, called with a thread count.

    ``kernel(threads, *args)`` runs ``serial(*args)`` on the calling thread when
    ``threads`` is 1, else ``parallel(*args)`` on that many threads of numba's pool
    (:func:`on_threads`). The two builds compute the same numbers bit for bit (the same
    chunks, reduced in the same order), so that a :class:`ThreadPolicy` may switch
    between them at any call.

    Parameters
    ----------
    serial, parallel : callable
        The compiled builds (numba dispatchers), with the same arguments.
    """

    __slots__ = ("serial", "parallel")

    def __init__(self, serial, parallel):
        self.serial = serial
        self.parallel = parallel

    def __call__(self, threads, *args):
        if threads == 1:
            return self.serial(*args)
        return on_threads(threads, self.parallel, *args)

    def for_work(self, parallel):
        """The build a call without a thread count takes: the parallel one for work worth threads."""
        return self.parallel if parallel else self.serial


def numba_threads():
    """The size of numba's thread pool (``NUMBA_NUM_THREADS``, the cores by default)."""
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def check_threads(threads):
    """The ``threads`` option checked: None (automatic) or a positive int.

    Raises
    ------
    siloheap.errors.CaseError
    """
    from .errors import CaseError

    if threads is None:
        return None
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise CaseError("evolution.threads", f"must be a positive integer or absent (got {threads!r})")
    return threads


def thread_limit(threads=None, pool=None, cores=None):
    """The most threads a parallel step may use.

    The smallest of numba's pool (``NUMBA_NUM_THREADS``: numba cannot run more), the
    cores of this process's CPU affinity and, when given, the ``threads`` option.
    """
    pool = numba_threads() if pool is None else pool
    cores = available_cores() if cores is None else cores
    limit = min(pool, cores)
    return max(1, limit if threads is None else min(limit, threads))


class ThreadPolicy:
    """Chooses the thread count of each step by timing them (see the module docstring).

    Parameters
    ----------
    parallel : bool
        Whether the work is worth threads at all (a large enough 2D grid); False
        gives one thread always.
    threads : int, optional
        The ``threads`` option: a fixed count (1 = serial), capped by
        :func:`thread_limit`; None chooses automatically.
    timer : callable, optional
        Seconds as a float (default :func:`time.perf_counter`); tests pass a fake.
    limit : callable, optional
        Returns the most threads a step may use now (default :func:`thread_limit`);
        called again at every probe.

    Attributes
    ----------
    threads : int
        The count the next step runs with outside a probe.
    probes : int
        Probes made so far.
    history : list of (step, dict)
        Each probe's median seconds per step, by thread count.
    """

    def __init__(self, parallel, threads=None, timer=None, limit=None):
        self.fixed = check_threads(threads)
        self.parallel = bool(parallel)
        self.timer = time.perf_counter if timer is None else timer
        self._limit = (lambda: thread_limit(self.fixed)) if limit is None else limit
        self.steps = 0
        self.probes = 0
        self.history = []
        self.threads = 1
        self._plan = []
        self._samples = {}
        self._spent = []
        self._probed = None
        self._last_probe = 0
        self._window = []
        self._interval = REPROBE_FIRST
        self._next_probe = 0
        if not self.parallel:
            self.threads = 1
        elif self.fixed is not None:
            self.threads = self._limit() if self.fixed > 1 else 1
        else:
            self._start_probe()

    @property
    def adaptive(self):
        """Whether the count is chosen by timing (automatic, parallel work, > 1 thread possible)."""
        return self.parallel and self.fixed is None

    def run(self, call):
        """Run ``call(threads)`` with the count chosen now, timed.

        ``call`` returns the number of steps it took (a block of steps), or None for
        one; the policy accounts the time per step.

        Returns
        -------
        The value of ``call``.
        """
        if not self.adaptive:
            return call(self.threads)
        threads, timed = self._next()
        start = self.timer()
        result = call(threads)
        steps = 1 if result is None else max(int(result), 1)
        self.record(threads, (self.timer() - start) / steps, timed, steps)
        return result

    def block_limit(self, steps):
        """How many of ``steps`` the next call may take: one while a probe is on or due.

        A probe times single steps, and a block never runs past the step at which the
        next probe is due.
        """
        if not self.adaptive:
            return steps
        if self._plan or self.steps >= self._next_probe:
            return 1
        return max(1, min(steps, self._next_probe - self.steps))

    def _next(self):
        if not self._plan and self.steps >= self._next_probe:
            self._start_probe()
        if self._plan:
            return self._plan[0]
        return self.threads, True

    def record(self, threads, seconds, timed=True, steps=1):
        """Account ``steps`` steps of ``threads`` that took ``seconds`` each (``timed``: not a warm-up)."""
        self.steps += steps
        if self._plan:
            self._plan.pop(0)
            self._spent.append((threads, seconds))
            if timed:
                self._samples.setdefault(threads, []).append(seconds)
            others = [statistics.median(s) for t, s in self._samples.items() if t != threads and s]
            if others and seconds > ABORT_FACTOR * min(others):
                self._plan = [p for p in self._plan if p[0] != threads]
                self._samples.setdefault(threads, []).append(seconds)
            if not self._plan:
                self._finish_probe()
            return
        # The newest samples that cover WINDOW steps: WINDOW single steps, or a few blocks
        # (each already the mean of its steps), so that a block of 25 steps does not stretch
        # the watch over 400.
        self._window.append((seconds, steps))
        while len(self._window) > MIN_SAMPLES and sum(n for _, n in self._window[1:]) >= WINDOW:
            self._window.pop(0)
        covered = sum(n for _, n in self._window)
        if covered >= WINDOW and len(self._window) >= MIN_SAMPLES and self._probed is not None:
            median = statistics.median(t for t, _ in self._window)
            slower = median > DRIFT_FACTOR * self._probed and self.threads > 1
            faster = median < self._probed / DRIFT_FACTOR and self.threads == 1
            if (slower or faster) and self.steps - self._last_probe >= REPROBE_FIRST:
                self._interval = REPROBE_FIRST
                self._next_probe = self.steps

    def _candidates(self):
        most = self._limit()
        return [1] if most <= 1 else [1, most]

    def _start_probe(self):
        candidates = self._candidates()
        if len(candidates) == 1:
            self.threads = candidates[0]
            self._next_probe = self.steps + REPROBE_MAX
            return
        # The current choice first: the others are measured against it.
        order = [self.threads] + [c for c in candidates if c != self.threads]
        self._plan = [(c, k >= WARMUP_STEPS) for c in order for k in range(WARMUP_STEPS + PROBE_STEPS)]
        self._samples = {}
        self._spent = []
        self.probes += 1

    def _choose(self, medians):
        """The count to keep after a probe: more threads only by SWITCH_MARGIN, with hysteresis."""
        serial = medians.get(1)
        several = [t for t in medians if t > 1]
        if serial is None or not several:
            return min(medians, key=medians.get)
        most = min(several, key=medians.get)
        margin = 1.0 if self.threads > 1 else SWITCH_MARGIN
        return most if medians[most] < margin * serial else 1

    def _finish_probe(self):
        medians = {t: statistics.median(s) for t, s in self._samples.items() if s}
        chosen = self._choose(medians)
        best = medians[chosen]
        self._interval = min(2 * self._interval, REPROBE_MAX) if chosen == self.threads else REPROBE_FIRST
        extra = sum(seconds - best for threads, seconds in self._spent if threads != chosen)
        if best > 0:
            self._interval = max(self._interval, min(int(extra / (PROBE_BUDGET * best)), REPROBE_MAX))
        self.threads = chosen
        self._probed = best
        self._window = []
        self._last_probe = self.steps
        self._next_probe = self.steps + self._interval
        self.history.append((self.steps, medians))
