r"""The stop rule of a silo with open edges: the steady state, and the mass that left.

With part of the boundary open the heap stops rising: material that reaches an open
part leaves, and the evolution tends to a steady state (docs/open-edges.md §3),

.. math::

    u_t = 0, \qquad \int_{\Gamma_o} \beta v\, \partial_\nu u \,ds = \int_\Omega f\,dx .

:class:`SteadyStop` accounts for the mass that leaves through each open part after every
accepted step (Δt times the step's outflow rate of :class:`~siloheap.evolution.grid.outlets.Outlets`),
so that poured = stored + out holds to round-off at every stop, and ends the run when

* the standing layer is still: max |u^{n+1} − u^n|/Δt < tol · c (c = Σ|cell| f / |Ω_h|,
  the rate at which the heap would rise in a closed silo), and
* the outflow balances the pouring: |Σ outflow − Σ|cell| f| < tol · Σ|cell| f,

both held without a break for :data:`HOLD_TIMES` relaxation times
(:func:`steady_relaxation_time`). On a transient at least one fails: while the heap
fills, the outflow falls short of the pouring by the rate of filling, and where the
standing layer still moves u_t is not small. A run that ends at ``t_max`` before that is
*unsettled* (``converged`` false): the honest verdict, with the measured u_t and
imbalance in :attr:`SteadyStop.summary`.

References
----------
docs/open-edges.md §3.
"""

import math

import numpy as np

from .trackers import Horizon, Tracker

__all__ = ["SteadyStop", "steady_relaxation_time", "HOLD_TIMES"]

#: Both steady criteria must hold without a break for this many relaxation times.
HOLD_TIMES = 1.0


def steady_relaxation_time(material, length):
    r"""The time scale of the approach to the steady state: the longer of exchange and transport.

    The exchange relaxes the rolling layer at the rate γα; grains roll down a slope α at
    the speed βα, and cross a table of size L in L/(βα). The steady state is reached
    only when both have acted, so the hold time takes the longer of the two.

    Parameters
    ----------
    material : siloheap.problem.material.Material
    length : float
        Size of the table (the diameter of its bounding box).
    """
    return max(1.0 / (material.gamma * material.alpha), length / (material.beta * material.alpha))


class SteadyStop(Tracker):
    """Stop at the steady state of a silo with open edges; account for the mass that leaves.

    Parameters
    ----------
    tol : float
        Tolerance of both criteria (relative to c and to the pouring rate).
    hold : float
        Relaxation times both must hold.

    Attributes
    ----------
    labels : tuple of str
        The open parts.
    out : ndarray, shape (len(labels),)
        Mass that has left through each open part: the state's ``out``, so that a
        checkpoint keeps it and a resumed run goes on from it; the time since which both
        criteria have held is the state's ``similar_since``.
    u_rate, imbalance : float
        max |u_t| / c and |outflow − pouring| / pouring at the last step.
    """

    def __init__(self, tol, hold=HOLD_TIMES):
        self.tol = tol
        self.hold = hold
        self.u_rate = self.imbalance = math.inf

    def initialize(self, evolution, state):
        stepper = evolution.stepper
        self.labels = stepper.outlets.labels
        if state.out.shape != (len(self.labels),):  # a new run (a resumed one keeps its mass out)
            state.out = np.zeros(len(self.labels))
        self.out = state.out
        lower, upper = evolution.case.silo.bounds()
        self.hold_time = self.hold * steady_relaxation_time(evolution.material, float(np.linalg.norm(upper - lower)))
        return "steady" if state.converged else None

    def handle(self, evolution, state):
        stepper = evolution.stepper
        rate = stepper.outlets.rate
        state.out = self.out = state.out + state.dt * rate
        pouring = stepper.mass_rate(state.t)
        c = pouring / stepper.area
        u_before, _ = evolution.previous
        self.u_rate = float(np.abs(state.u - u_before).max()) / (state.dt * c) if c > 0 else math.inf
        self.imbalance = abs(float(rate.sum()) - pouring) / pouring if pouring > 0 else math.inf
        if self.u_rate < self.tol and self.imbalance < self.tol:
            if not state.similar_since <= state.t:
                state.similar_since = state.t
        else:
            state.similar_since = math.nan
        state.converged = bool(state.t - state.similar_since >= self.hold_time)
        return "steady" if state.converged else None

    def horizon(self, evolution, state):
        # The run may stop once both criteria have held for hold_time: not before the time
        # they have held since (now, when they do not hold now) plus hold_time. A stepper
        # without blocks never asks; one with them records what handle_steps reads.
        if not hasattr(evolution.stepper, "block_outflow"):
            return None
        since = state.similar_since if state.similar_since <= state.t else state.t
        return Horizon(t=since + self.hold_time * (1.0 - 1e-9))

    def handle_steps(self, evolution, state, steps):
        # handle's arithmetic, step by step, on the block's records: the outflow per part
        # and max |δu| of each accepted step (the grid's open blocks).
        stepper = evolution.stepper
        rates, changes = stepper.block_outflow, stepper.block_u_change
        pouring = stepper.mass_rate(state.t)  # constant over a block
        c = pouring / stepper.area
        out, since, converged = state.out, state.similar_since, False
        for k in range(len(steps.t)):
            t, dt, rate = float(steps.t[k]), float(steps.dt[k]), rates[k]
            out = out + dt * rate
            self.u_rate = float(changes[k]) / (dt * c) if c > 0 else math.inf
            self.imbalance = abs(float(rate.sum()) - pouring) / pouring if pouring > 0 else math.inf
            if self.u_rate < self.tol and self.imbalance < self.tol:
                if not since <= t:
                    since = t
            else:
                since = math.nan
            converged = bool(t - since >= self.hold_time)
        state.out = self.out = out
        state.similar_since, state.converged = since, converged
        return "steady" if converged else None

    @property
    def outflow(self):
        """Mass out per open part, a dict label → mass."""
        return {label: float(m) for label, m in zip(self.labels, self.out)}

    @property
    def summary(self):
        """The rule's record for the result's meta: outflow per part and the last criteria."""
        return {"outflow": self.outflow, "u_rate": self.u_rate, "imbalance": self.imbalance,
                "hold_time": self.hold_time}  # fmt: skip
