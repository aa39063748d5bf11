"""Running on through an instability: the statistics of the rippling heap (issue 22).

Where a run does not settle — the oscillation watch or the stability check of
:mod:`siloheap.evolution.trackers` says ``"unstable"`` — and the options ask
``unsettled = "statistics"``, :class:`RipplingStatistics` keeps the run going and
measures the state it ripples about, in the frame rising at the mean intensity c:
ũ = u − c t and v, averaged in time with the steps' Δt as weights.

**When the mean has converged.** The measurement is cut into windows of
``WINDOW_PERIODS`` periods of the oscillation (the watch's period) and at least one
relaxation time (:func:`~siloheap.evolution.trackers.relaxation_time`), so that the
frequencies are resolved to about 2π/(2 windows). After each window the mean heap over that window is
compared with the one before: when max |ū_k − ū_{k−1}| < ``tol_mean`` · (max ū_k − min ū_k)
the run ends with reason ``"statistics"``, and the statistics are those of the last two
windows together. ``t_max``, ``max_steps`` and the wall-clock limit still end it
(the statistics then say ``mean_converged: false``).

**What it measures.** The time-mean ū (up to a constant) and v̄; the rms deviations
of ũ and v from them and the range [min ũ − ū, max ũ − ū] at every node (the envelope);
on a disk, annulus or ellipse the amplitude of each angular order of ũ − ū along the
outer wall (the rms in time of its Fourier coefficient, from samples taken every
``SAMPLES_PER_PERIOD``-th of a period) and the frequencies of the leading orders (the
peak of the Fourier transform of its coefficient's time series, evaluated at the
sample times on a fine grid of ω, so that uneven steps are no error).

References
----------
docs/stability.md §7.
"""

import math

import numpy as np

from .trackers import Horizon, Tracker, relaxation_time

__all__ = ["RipplingStatistics", "WINDOW_PERIODS", "MEAN_TOL", "SAMPLES_PER_PERIOD", "LEADING_ORDERS", "REGIME"]

#: A window of the statistics lasts this many periods of the oscillation.
WINDOW_PERIODS = 4.0
#: The mean has converged when two successive windows' means differ by less than this
#: fraction of the mean heap's height.
MEAN_TOL = 1e-2
#: Wall samples per period for the angular spectrum and its frequencies.
SAMPLES_PER_PERIOD = 16
#: Angular orders whose amplitudes and frequencies are reported.
LEADING_ORDERS = 3
#: Frequencies tried, from 0 to the samples' Nyquist frequency.
FREQUENCY_POINTS = 4096
#: The regime of a run that measured its statistics.
REGIME = "oscillating"
#: Silos whose outer wall is a closed curve around a centre: the spectrum is taken there.
ROUND_SILOS = ("disk", "annulus", "ellipse")


class RipplingStatistics(Tracker):
    """The stop rules of a run, except that "unstable" starts a measurement instead of a stop.

    Parameters
    ----------
    rules : list of Tracker
        The run's stop rules (the similarity stop, the stability check, the watch).
    tol_mean : float
        :data:`MEAN_TOL`.

    Attributes
    ----------
    statistics : dict or None
        The summary once measured (JSON-ready; the arrays are in :attr:`arrays`).
    arrays : dict
        ``u_mean``, ``v_mean``, ``u_rms``, ``v_rms``, ``u_low``, ``u_high`` at the nodes.
    """

    def __init__(self, rules, tol_mean=MEAN_TOL):
        self.rules = list(rules)
        self.tol_mean = tol_mean
        self.measuring = False
        self.statistics = None
        self.arrays = {}
        self.trigger = None

    def initialize(self, evolution, state):
        reason = None
        for rule in self.rules:
            reason = rule.initialize(evolution, state) or reason
        return self._filter(evolution, state, reason)

    def horizon(self, evolution, state):
        if self.measuring:
            return None  # every step enters the means
        t, spread, change = math.inf, -math.inf, -math.inf
        for rule in self.rules:
            h = rule.horizon(evolution, state)
            if h is None:
                return None
            t, spread, change = min(t, h.t), max(spread, h.spread), max(change, h.v_change_below)
        return Horizon(t, spread, change)

    def handle(self, evolution, state):
        if self.measuring:
            return self._sample(evolution, state)
        reason = None
        for rule in self.rules:
            reason = rule.handle(evolution, state) or reason
        return self._filter(evolution, state, reason)

    def handle_steps(self, evolution, state, steps):
        reason = None
        for rule in self.rules:
            reason = rule.handle_steps(evolution, state, steps) or reason
        return self._filter(evolution, state, reason)

    def finalize(self, evolution, state, reason):
        for rule in self.rules:
            rule.finalize(evolution, state, reason)
        if self.measuring and self.statistics is None:
            self._summarise(evolution, converged=False)

    # -- the measurement -------------------------------------------------------------

    def _filter(self, evolution, state, reason):
        if reason != "unstable":
            return reason
        self.trigger = next((rule.measured for rule in self.rules if getattr(rule, "measured", None)), None)
        state.converged = False
        self._start(evolution, state)
        return None

    def _start(self, evolution, state):
        stepper = evolution.stepper
        self.measuring = True
        self.c = stepper.mass_rate(state.t) / stepper.area
        tau = relaxation_time(evolution.material, self.c, evolution.case.silo.span)
        period = (self.trigger or {}).get("period")
        self.period = float(period) if period and period > 0 else tau
        self.window = max(WINDOW_PERIODS * self.period, tau)
        self.t0 = self.window_start = state.t
        self.starts = []
        self.windows = []  # per window: (weight, Σ w ũ, Σ w ũ², Σ w v, Σ w v², min ũ, max ũ)
        self._new_window(stepper.n_active)
        silo = evolution.case.silo
        self.wall = None
        if silo.kind in ROUND_SILOS:
            points = stepper.points
            on = np.flatnonzero(silo.boundary_part_of(points) == 0)
            center = np.asarray(getattr(silo, "center", np.zeros(2)), dtype=float)
            theta = np.arctan2(points[on, 1] - center[1], points[on, 0] - center[0])
            order = np.argsort(theta)
            self.wall, self.wall_theta = on[order], theta[order]
        self.wall_t, self.wall_u = [], []
        self.next_sample = state.t

    def _new_window(self, n):
        self.current = [0.0, np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, np.inf), np.full(n, -np.inf)]

    def _sample(self, evolution, state):
        stepper = evolution.stepper
        u = stepper.to_nodes(state.u) - self.c * state.t
        v = stepper.to_nodes(state.v)
        w = state.dt
        acc = self.current
        acc[0] += w
        acc[1] += w * u
        acc[2] += w * u * u
        acc[3] += w * v
        acc[4] += w * v * v
        np.minimum(acc[5], u, out=acc[5])
        np.maximum(acc[6], u, out=acc[6])
        if self.wall is not None and state.t >= self.next_sample:
            self.wall_t.append(state.t)
            self.wall_u.append(u[self.wall].copy())
            self.next_sample = state.t + self.period / SAMPLES_PER_PERIOD
        if state.t - self.window_start < self.window:
            return None
        self.windows.append(acc)
        self.starts.append(self.window_start)
        self.window_start = state.t
        self._new_window(stepper.n_active)
        if len(self.windows) < 2:
            return None
        mean_new = self.windows[-1][1] / self.windows[-1][0]
        mean_old = self.windows[-2][1] / self.windows[-2][0]
        # ũ drifts by a constant from window to window (its level is the run's history):
        # the means are compared up to their own averages.
        change = np.abs((mean_new - mean_new.mean()) - (mean_old - mean_old.mean())).max()
        height = float(np.ptp(mean_new))
        self.mean_change = change / height if height > 0 else math.inf
        if self.mean_change < self.tol_mean:
            self._summarise(evolution, converged=True)
            return "statistics"
        return None

    def _summarise(self, evolution, converged):
        windows = self.windows[-2:] if len(self.windows) >= 2 else [*self.windows, self.current]
        weight = sum(w[0] for w in windows)
        if not weight > 0:
            self.statistics = {"mean_converged": False, "reason": "no step was measured"}
            return
        su, suu, sv, svv = (sum(w[k] for w in windows) for k in (1, 2, 3, 4))
        low = np.minimum.reduce([w[5] for w in windows])
        high = np.maximum.reduce([w[6] for w in windows])
        u_mean, v_mean = su / weight, sv / weight
        u_rms = np.sqrt(np.maximum(suu / weight - u_mean**2, 0.0))
        v_rms = np.sqrt(np.maximum(svv / weight - v_mean**2, 0.0))
        offset = u_mean.min()
        self.arrays = {
            "u_mean": u_mean - offset,
            "v_mean": v_mean,
            "u_rms": u_rms,
            "v_rms": v_rms,
            "u_low": low - u_mean,
            "u_high": high - u_mean,
        }
        start = self.starts[-2] if len(self.starts) >= 2 else self.t0
        self.statistics = {
            "regime": REGIME,
            "mean_converged": bool(converged),
            "mean_change": float(getattr(self, "mean_change", math.inf)),
            "tol_mean": self.tol_mean,
            "since": float(self.t0),
            "window": float(self.window),
            "windows": len(self.windows),
            "averaged_from": float(start),
            "period": self.period,
            "u_rms": float(u_rms.max()),
            "u_max_deviation": float(max(np.abs(low - u_mean).max(), np.abs(high - u_mean).max())),
            "v_rms": float(v_rms.max()),
            "height": float(np.ptp(u_mean)),
        }
        self.statistics.update(self._spectrum(u_mean))

    def _spectrum(self, u_mean):
        """Amplitude per angular order of ũ − ū at the wall; the leading orders' frequencies."""
        if self.wall is None or len(self.wall_t) < 8:
            return {}
        t = np.array(self.wall_t)
        dev = np.array(self.wall_u) - u_mean[self.wall][None, :]
        n = max(16, 2 * (len(self.wall) // 2))
        grid = np.linspace(-np.pi, np.pi, n, endpoint=False)
        uniform = np.array([np.interp(grid, self.wall_theta, row, period=2 * np.pi) for row in dev])
        coeff = np.fft.rfft(uniform, axis=1) / n  # (samples, orders)
        coeff[:, 1:] *= 2.0
        amplitude = np.sqrt((np.abs(coeff) ** 2).mean(axis=0))
        lead = np.argsort(-amplitude[1:])[:LEADING_ORDERS] + 1
        frequencies = []
        weights = np.gradient(t)  # the samples' share of the time axis
        omega = np.linspace(0.0, np.pi * SAMPLES_PER_PERIOD / self.period, FREQUENCY_POINTS)[1:]
        phases = np.exp(-1j * np.outer(omega, t))  # (frequencies, samples)
        for m in lead:
            series = coeff[:, m] - np.average(coeff[:, m], weights=weights)
            # a standing wave cos(mθ) cos(ωt) and a travelling one both peak at |ω|
            power = np.abs(phases @ (weights * series)) ** 2 + np.abs(phases.conj() @ (weights * series)) ** 2
            frequencies.append(float(omega[np.argmax(power)]))
        return {
            "orders": [int(m) for m in lead],
            "order_amplitudes": [float(amplitude[m]) for m in lead],
            "frequencies": frequencies,
            "amplitude_by_order": [float(a) for a in amplitude[: min(amplitude.size, 129)]],
        }
