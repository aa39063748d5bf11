"""The progress line of ``siloheap evolve`` estimates when the run ends, from the spread's decay.

Near the similarity state the spread decays like e^{−λt} (docs/stability.md), so a
log-linear fit reaches tol at t + (log s − log tol)/λ: exact for an exponential, and for
the paper's 1D case (f = 0.1 on [0.45, 0.55], tol = 1e-5, h = 0.01) within a few per cent
of the time the run really stops, from half-way on.
"""

import math

import numpy as np
import pytest

import siloheap as sh
import siloheap.interfaces.progress as progress
from siloheap.evolution.loop import Evolution
from siloheap.interfaces.progress import EstimatingProgressBar, estimate_end
from siloheap.problem.options import EvolutionOptions


def test_the_estimate_is_exact_for_an_exponential_decay():
    """s(t) = 0.5 e^{−0.3 t} reaches tol = 1e-3 at log(500)/0.3."""
    t = np.linspace(0.0, 10.0, 20)
    assert estimate_end(t, 0.5 * np.exp(-0.3 * t), 1e-3) == pytest.approx(math.log(500) / 0.3, rel=1e-12)


def test_no_estimate_while_the_spread_does_not_fall():
    """A growing or flat spread (the heap still spreading) gives no estimate; nor do two points."""
    t = np.linspace(0.0, 1.0, 10)
    assert estimate_end(t, np.exp(t), 1e-3) is None
    assert estimate_end(t, np.ones_like(t), 1e-3) is None
    assert estimate_end(t[:2], np.exp(-t[:2]), 1e-3) is None


class _Recording(EstimatingProgressBar):
    """The estimate at every step, as the line would show it."""

    def handle(self, evolution, state):
        super().handle(evolution, state)
        if self.bar is not None:
            _, times, spreads = zip(*self._history)
            self.estimates.append((state.t, estimate_end(times, spreads, self._tol)))


def test_the_estimate_finds_when_the_papers_1d_run_stops(monkeypatch):
    """The 1D case of Table 1 at h = 0.01: from half-way on, the estimated end is within 5 % of the
    time the run stops (measured: 38.98 at t = 19.7 for a stop at 39.10)."""
    monkeypatch.setattr(progress, "PROGRESS_INTERVAL", 0.0)
    options = EvolutionOptions(tol=1e-5)
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 0.1)], h=0.01, evolution=options)
    bar = _Recording(True)
    bar.estimates = []
    run = Evolution(case, options).run(trackers=[bar])
    assert run.converged
    late = [(t, end) for t, end in bar.estimates if t >= run.t / 2]
    assert late and all(end is not None and abs(end - run.t) < 0.05 * run.t for t, end in late)
