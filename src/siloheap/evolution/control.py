"""The time-step rule of the evolution: Δt from the stability rate, rejected steps, landing on targets.

Δt = ``safety`` / rate, where rate is the stability rate the previous step measured
(:meth:`siloheap.evolution.stepper.Stepper.stability_rate`), or the stepper's
``first_rate`` from the empty silo, which has none. A step whose own rate shows
Δt · rate > 1 is rejected, and repeated with the smaller Δt; a step with a
non-finite value fails. A step that would pass a target time (a snapshot, t_max) is
shortened to land on it exactly. A Δt below ``DT_MIN_RTOL`` of the time scale means
the layers are blowing up.

The rule is written once, here, in plain Python on floats: :func:`rate_for_step`,
:func:`propose`, :func:`judge` and :func:`settled_rate`. The loop
(:mod:`siloheap.evolution.loop`) calls them through :class:`TimeStepController`; a
block of steps (:mod:`siloheap.evolution.grid.blocks`) compiles the same functions
with numba, so that both take the same Δt bit for bit. This module does not import
numba.

References
----------
docs/method.md §5.4; docs/performance.md §5.
"""

import math

__all__ = [
    "TimeStepController",
    "TIME_RTOL",
    "DT_MIN_RTOL",
    "VERDICTS",
    "ACCEPTED",
    "REJECTED",
    "FAILED",
    "rate_for_step",
    "propose",
    "judge",
    "settled_rate",
]

#: Times closer than this (relative to the time scale) count as equal.
TIME_RTOL = 1e-12
#: A time step below this (relative to the time scale) is a failure.
DT_MIN_RTOL = 1e-12
#: What :func:`judge` says of a try of a step (its code is the position here): kept;
#: to repeat with a smaller Δt; a non-finite value (the loop reports it).
VERDICTS = ("accepted", "rejected", "failed")
ACCEPTED, REJECTED, FAILED = range(len(VERDICTS))


def rate_for_step(state_rate, first_rate):
    """The stability rate that sets the next Δt: the state's, or ``first_rate`` where it has none (NaN)."""
    return state_rate if math.isfinite(state_rate) else first_rate


def propose(t, rate, target, safety, time_tol, dt_min):
    """Δt from t at a stability rate, and whether the step lands on ``target``.

    Δt = safety / rate, shortened to land on the target when it would reach it within
    ``time_tol``; NaN when it is not above ``dt_min`` (the layers are blowing up).

    Returns
    -------
    dt : float
    landing : bool
    """
    dt = safety / rate
    if not dt > dt_min:
        return math.nan, False
    if t + dt >= target - time_tol:
        return target - t, True
    return dt, False


def judge(dt, rate_now, not_finite, poured):
    """The verdict on a try of a step of dt: :data:`ACCEPTED`, :data:`REJECTED` or :data:`FAILED`.

    Failed where a new value or the mass poured is not finite; rejected where the rate
    of the try's own starting state shows Δt · rate_now > 1 (it is repeated at that
    rate); accepted otherwise. A negative v is judged by the caller (the loop raises,
    a block leaves the step to the loop).

    Parameters
    ----------
    dt : float
    rate_now : float
        The stability rate from the try's statistics.
    not_finite : float
        The try's ``not_finite`` statistic (> 0: a new value is not finite).
    poured : float
        The mass poured up to the end of the try.
    """
    if not_finite > 0 or not math.isfinite(poured):
        return FAILED
    if not dt * rate_now <= 1.0:
        return REJECTED
    return ACCEPTED


def settled_rate(rate, rate_now, state_rate):
    """The state's stability rate after an accepted step.

    The rate the step measured where it measured one (> 0), else the rate its Δt was
    taken at, else the state's before (the empty silo measures none).
    """
    rate = rate_now if rate_now > 0 else rate
    return rate if rate > 0 else state_rate


class TimeStepController:
    """Chooses each Δt and the time it lands on.

    Parameters
    ----------
    safety : float
        Δt as a fraction of the stability bound, in (0, 1].
    targets : iterable of float
        Times the steps must land on exactly (snapshots and t_max).
    scale : float
        Time scale of the run, its t_max (for the relative tolerances).
    step : float, optional
        The run's own step scale, its first stable Δt (safety / first rate): a Δt
        DT_MIN_RTOL of it is a collapse, whatever t_max is (with t_max = 1e9 a collapse
        threshold of DT_MIN_RTOL · t_max = 1e-3 failed the first step at h = 0.01).

    Raises
    ------
    CaseError
        ``evolution.snapshots`` for a target time closer to 0 than the time tolerance
        (it would be passed unseen).
    """

    def __init__(self, safety, targets, scale, step=None):
        from ..errors import CaseError

        self.safety = safety
        self.targets = sorted(set(targets))
        self.scale = float(scale) if scale > 0 else 1.0
        #: The tolerances in time units: times closer than time_tol are equal, a Δt not
        #: above dt_min is a collapse (dt_min ≤ time_tol: a step shortened to land on a
        #: target never collapses).
        self.time_tol = TIME_RTOL * self.scale
        self.dt_min = DT_MIN_RTOL * (self.scale if step is None or not step > 0 else min(self.scale, step))
        early = [s for s in self.targets if s <= self.time_tol]
        if early:
            raise CaseError(
                "evolution.snapshots",
                f"{early[0]:g} is below the time resolution {self.time_tol:.3g} of a run to t_max = {self.scale:g}",
            )

    def next_target(self, t):
        """The first target after t."""
        return next((s for s in self.targets if s > t + self.time_tol), self.targets[-1])

    def propose(self, t, rate, target):
        """Δt for a step from t at this stability rate, and whether it lands on target (:func:`propose`).

        Returns
        -------
        dt : float
            NaN when the step has collapsed below ``DT_MIN_RTOL`` of the time scale.
        landing : bool
        """
        return propose(float(t), float(rate), float(target), self.safety, self.time_tol, self.dt_min)

    @staticmethod
    def judge(dt, rate_now, not_finite, poured):
        """The verdict on a try of a step (:func:`judge`)."""
        return judge(dt, rate_now, not_finite, poured)

    def reached(self, t, t_end):
        """Whether t has reached t_end (up to the time tolerance)."""
        return t >= t_end * (1 - TIME_RTOL)
