"""The progress line of ``siloheap evolve``: when the run should end, estimated from the spread's decay.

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
"""

import math
import time
from collections import deque

import numpy as np

from ..evolution.trackers import PROGRESS_INTERVAL, ProgressBar

__all__ = ["EstimatingProgressBar", "estimate_end", "WINDOW"]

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
