"""The time-step controller of the evolution: Δt from the stability rate, landing on targets.

Δt = ``safety`` / rate, where rate is the stability rate the previous step measured
(:meth:`siloheap.evolution.stepper.Stepper.stability_rate`). A step whose own rate
shows Δt · rate > 1 is rejected, and repeated with the smaller Δt. A step that would
pass a target time (a snapshot, t_max) is shortened to land on it exactly. A Δt
below ``DT_MIN_RTOL`` of the time scale means the layers are blowing up. The rule
itself is compiled (:func:`siloheap.evolution.grid.kernels.propose_step`), so that a block
of steps taken inside the grid's compiled code follows it bit for bit.

References
----------
docs/method.md §5.4.
"""

__all__ = ["TimeStepController", "TIME_RTOL", "DT_MIN_RTOL"]

#: Times closer than this (relative to the time scale) count as equal.
TIME_RTOL = 1e-12
#: A time step below this (relative to the time scale) is a failure.
DT_MIN_RTOL = 1e-12


class TimeStepController:
    """Chooses each Δt and the time it lands on.

    Parameters
    ----------
    safety : float
        Δt as a fraction of the stability bound, in (0, 1].
    targets : iterable of float
        Times the steps must land on exactly (snapshots and t_max).
    scale : float
        Time scale of the run (for the relative tolerances).
    """

    def __init__(self, safety, targets, scale):
        from .grid.kernels import propose_step  # numba is loaded by the first run, not by the import

        self._propose = propose_step
        self.safety = safety
        self.targets = sorted(set(targets))
        self.scale = max(scale, 1.0)
        #: The tolerances in time units: times closer than time_tol are equal, a Δt not
        #: above dt_min is a collapse.
        self.time_tol = TIME_RTOL * self.scale
        self.dt_min = DT_MIN_RTOL * self.scale

    def next_target(self, t):
        """The first target after t."""
        return next(s for s in self.targets if s > t + self.time_tol)

    def propose(self, t, rate, target):
        """Δt for a step from t at this stability rate, and whether it lands on target.

        Returns
        -------
        dt : float
            NaN when the step has collapsed below ``DT_MIN_RTOL`` of the time scale.
        landing : bool
        """
        return self._propose(float(t), float(rate), float(target), self.safety, self.time_tol, self.dt_min)

    @staticmethod
    def accepts(dt, rate_now):
        """Whether a step of dt is stable at the rate its own starting state shows."""
        return dt * rate_now <= 1.0

    def reached(self, t, t_end):
        """Whether t has reached t_end (up to the time tolerance)."""
        return t >= t_end * (1 - TIME_RTOL)
