"""Progress lines with an estimate of the end: ``siloheap evolve`` (from the spread's decay), and
computations of several parts (``table1``'s rows, ``stability --scan``'s solves) from their pace.

An evolution stops when its similarity spread falls below tol, at a time not known in
advance; ``t_max`` (1000 by default) says nothing about it. Near the similarity state
the spread decays like e^{−λt} (the leading stable eigenvalue, docs/stability.md), so
its logarithm falls along a line: fitted over the last :data:`WINDOW` refreshes, the
line reaches log tol at

.. math::

    t_\\text{end} = t + \\frac{\\log s(t) - \\log \\text{tol}}{\\lambda},

and the wall time left is that span at the run's recent pace (simulated time per
second). While the spread does not yet fall (the heap still spreading over the floor),
the line says so instead of guessing.

A computation of parts reports ``(done, total, what)`` in its own units of work (a
table's row weighs its node-steps, a scan's solve one); :class:`PartsProgress` shows the
fraction done and the time left at the pace of the last part, the one least weighed
down by the start (imports, compilation) and, with parts that grow, the best guide to
the next ones.
"""

import math
import sys
import time
from collections import deque

import numpy as np

from ..evolution.trackers import PROGRESS_INTERVAL, ProgressBar

__all__ = ["EstimatingProgressBar", "PartsProgress", "estimate_end", "time_left", "WINDOW"]

#: Refreshes (points of log spread against t) the decay rate is fitted over.
WINDOW = 40


def estimate_end(times, spreads, tol):
    """The time at which a log-linear fit of the spread reaches tol, or None while it does not fall.

    Parameters
    ----------
    times, spreads : sequence of float
        Simulated times and spreads, oldest first (at least three points).
    tol : float

    Returns
    -------
    float or None
        The estimated end time, ≥ the last time.
    """
    t, s = np.asarray(times, dtype=float), np.asarray(spreads, dtype=float)
    keep = np.isfinite(s) & (s > 0)
    if keep.sum() < 3 or np.ptp(t[keep]) <= 0:
        return None
    slope, intercept = np.polyfit(t[keep], np.log(s[keep]), 1)
    if not slope < 0:
        return None
    last = t[keep][-1]
    return max(last, (math.log(tol) - intercept) / slope)


class EstimatingProgressBar(ProgressBar):
    """The progress line with an estimate of when the spread reaches tol (and in how many seconds)."""

    def initialize(self, evolution, state):
        self._history = deque(maxlen=WINDOW)
        super().initialize(evolution, state)

    def handle(self, evolution, state):
        if self.bar is None:
            return
        now = time.monotonic()
        if now - self._last < PROGRESS_INTERVAL:
            return
        self._last = now
        self._history.append((now, state.t, state.spread))
        walls, times, spreads = zip(*self._history)
        end = estimate_end(times, spreads, self._tol)
        line = f"t={state.t:.4g} step {state.steps} spread {state.spread:.2e} → tol {self._tol:g}"
        if end is None:
            line += ": not yet settling (no estimate)"
        else:
            pace = (times[-1] - times[0]) / (walls[-1] - walls[0]) if walls[-1] > walls[0] else 0.0
            seconds = (min(end, self._t_max) - state.t) / pace if pace > 0 else math.inf
            stop = f"ends near t ≈ {end:.4g}" if end <= self._t_max else f"t_max = {self._t_max:g} first"
            line += f": {stop}, about {seconds:.0f} s left" if math.isfinite(seconds) else f": {stop}"
        self.bar.set_description_str(line)


def time_left(done, total, last_work, last_seconds):
    """Seconds left at the pace of the last part: (total − done) · last_seconds / last_work.

    Parameters
    ----------
    done, total : float
        Work done and in all.
    last_work, last_seconds : float
        The last part's work and the seconds it took.

    Returns
    -------
    float or None
        None before a part with work has finished.
    """
    if not last_work > 0:
        return None
    return max(total - done, 0.0) * last_seconds / last_work


class PartsProgress:
    """A progress line on standard error for a computation of parts: ``report(done, total, what)``.

    Parameters
    ----------
    enabled : bool, optional
        Default: only when standard error is a terminal.
    name : str
        The command, at the head of the line.
    warmup : int
        Parts whose pace gives no estimate: the first of ``table1`` carries the imports
        and the loading of the compiled kernels (3 s of a 3.3 s first row at h = 0.02,
        against 0.17 s for the next, four times its work).
    """

    def __init__(self, enabled=None, name="", warmup=0):
        self.enabled = sys.stderr is not None and sys.stderr.isatty() if enabled is None else enabled
        self.name = name
        self.warmup = warmup
        self.bar = None
        self._done = self._clock = None
        self._parts = 0

    def __call__(self, done, total, what):
        if not self.enabled:
            return
        now = time.monotonic()
        seconds = None
        if self._done is not None and done > self._done:
            self._parts += 1
            if self._parts > self.warmup:
                seconds = time_left(done, total, done - self._done, now - self._clock)
        self._done, self._clock = done, now
        line = f"{self.name}: {what}"
        if total > 0:
            line += f": {100.0 * min(done / total, 1.0):.0f} %"
        if seconds is not None and done < total:
            line += f", about {seconds:.0f} s left"
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(desc=line, file=sys.stderr, bar_format="{desc} [{elapsed}]", dynamic_ncols=True)
        else:
            self.bar.set_description_str(line)

    def close(self):
        """End the line (it stays on the terminal)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
