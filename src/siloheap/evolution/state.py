"""The state of a running evolution: everything needed to continue it exactly."""

from dataclasses import dataclass, field

import numpy as np

__all__ = ["State"]


@dataclass
class State:
    """Everything the loop needs to continue a run exactly.

    Attributes
    ----------
    u, v : ndarray
        The layers, in the stepper's layout ((Ny, Nx) on a grid).
    t : float
    steps : int
    poured : float
        Mass poured so far, Σ Δt Σ |cell| f.
    rate : float
        Stability rate of the last step's starting state (sets the next Δt).
    spread, growth : float
        Similarity criterion and growth rate Σ |cell| δu / (Δt |Ω_h|) at the last step.
    dt : float
        The last step's Δt.
    v_residual : float
        max |v^{n+1} − v^n| / (Δt c) at the last step where the growth was uniform
        (the rolling layer's stationarity, scale-free); inf before.
    similar_since : float
        Time since which both criteria of the run's stop rule (the similarity criteria, or
        on a silo with open parts the steady ones) have held without a break (NaN when
        they do not hold now).
    out : ndarray, shape (open parts,)
        Mass that has left through each open part so far, Σ Δt (outflow rate); empty on a
        closed silo. poured = Σ|cell|(u + v) + Σ out.
    converged : bool
    snapshot_t : list of float
    snapshot_u, snapshot_v : list of ndarray, each (n,)
    """

    u: np.ndarray
    v: np.ndarray
    t: float = 0.0
    steps: int = 0
    poured: float = 0.0
    rate: float = np.nan
    spread: float = np.inf
    growth: float = 0.0
    dt: float = np.nan
    v_residual: float = np.inf
    similar_since: float = np.nan
    converged: bool = False
    out: np.ndarray = field(default_factory=lambda: np.zeros(0))
    snapshot_t: list = field(default_factory=list)
    snapshot_u: list = field(default_factory=list)
    snapshot_v: list = field(default_factory=list)

    def copy(self):
        return State(
            self.u.copy(),
            self.v.copy(),
            self.t,
            self.steps,
            self.poured,
            self.rate,
            self.spread,
            self.growth,
            self.dt,
            self.v_residual,
            self.similar_since,
            self.converged,
            self.out.copy(),
            list(self.snapshot_t),
            list(self.snapshot_u),
            list(self.snapshot_v),
        )
