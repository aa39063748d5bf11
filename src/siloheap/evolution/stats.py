r"""What a step reports about its nodes: the named statistics, and the measures the loop takes from them.

Every step, on the grid or on the mesh, returns the same eight numbers
(:class:`StepStats`), computed in the pass over memory that updates the layers: the
largest outflow-and-erosion rate of the starting state (v^{n+1} ≥ 0 when Δt times
it is ≤ 1), the min, max and sum of the growth δu = u^{n+1} − u^n and Σ|cell| δu,
the min and max of v^{n+1}, and whether a new value is not finite. The time loop
reads them by name; a compiled kernel writes them into a float array whose columns
are :data:`STATS`.

:func:`step_measures` gives the rise rate and the spread of a step from them: the
loop calls it, and a compiled block of steps compiles it, so that both take the same
numbers. Plain Python, without numba: the compiled reductions of the statistics are in
:mod:`siloheap.evolution.reductions`.

References
----------
docs/method.md §5.
"""

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "reduce_rows",
    "record_step",
    "StepStats",
    "STATS",
    "N_STATS",
    "OUTFLOW_MAX",
    "DU_MIN",
    "DU_MAX",
    "DU_SUM",
    "V_MIN",
    "NOT_FINITE",
    "DU_VOLUME",
    "V_MAX",
    "step_measures",
]


class StepStats(NamedTuple):
    """What one step reports about its nodes (the last row of a grid kernel's ``stats``)."""

    outflow_max: float  #: largest outflow-and-erosion rate of the starting state
    du_min: float  #: smallest growth δu = u^{n+1} − u^n over the active nodes
    du_max: float  #: largest growth
    du_sum: float  #: Σ δu over the active nodes
    v_min: float  #: smallest new v over the active nodes
    not_finite: float  #: 1 when a new value is not finite, else 0
    du_volume: float  #: Σ |cell| δu
    v_max: float  #: largest new v over the active nodes


#: The statistics a step writes (per row, per chunk, for the whole discretisation):
#: the column of each is its position here.
STATS = StepStats._fields
N_STATS = len(STATS)
OUTFLOW_MAX, DU_MIN, DU_MAX, DU_SUM, V_MIN, NOT_FINITE, DU_VOLUME, V_MAX = range(N_STATS)


def step_measures(du_sum, du_min, du_max, du_volume, dt, n_active, area):
    r"""The rise rate and the spread of a step, from its statistics.

    .. math::

        \text{rise rate} = \frac{\sum_i |C_i|\,\delta u_i}{\Delta t\,|\Omega_h|}, \qquad
        \text{spread} = \frac{\max \delta u - \min \delta u}{\overline{\delta u}}
        \quad (\infty \text{ where the mean } \overline{\delta u} \le 0);

    the spread falls below ``tol`` in the similarity state, which rises uniformly.
    Plain Python, called by the loop after each step and compiled into a block of steps
    (:mod:`siloheap.evolution.grid.blocks`): the same numbers bit for bit.

    Returns
    -------
    rise_rate, spread : float
    """
    mean = du_sum / n_active
    rise_rate = du_volume / (dt * area)
    spread = (du_max - du_min) / mean if mean > 0 else math.inf
    return rise_rate, spread


def reduce_rows(stats):
    """Combine the per-row statistics stats[:-1] into the last row, stats[-1]."""
    rows = stats[:-1]
    total = stats[-1]
    for k in (OUTFLOW_MAX, DU_MAX, NOT_FINITE, V_MAX):
        total[k] = rows[:, k].max()
    for k in (DU_MIN, V_MIN):
        total[k] = rows[:, k].min()
    for k in (DU_SUM, DU_VOLUME):
        total[k] = rows[:, k].sum()


def record_step(stats, m, u, du, v_new, out, inv_ext_x, inv_ext_y):
    """A numpy step's statistics: per row of the grid, then reduced into ``stats[-1]``.

    ``m`` the mask, ``du`` the standing layer's increment, ``v_new`` the new rolling layer,
    ``out`` the outflow per node; the rows and the reduction of the compiled kernels.
    """
    big = np.inf
    rows = stats[:-1]
    rows[:, OUTFLOW_MAX] = out.max(axis=1)
    rows[:, DU_MIN] = np.where(m, du, big).min(axis=1)
    rows[:, DU_MAX] = np.where(m, du, -big).max(axis=1)
    rows[:, DU_SUM] = du.sum(axis=1)
    rows[:, V_MIN] = np.where(m, v_new, big).min(axis=1)
    rows[:, NOT_FINITE] = (m & ~(np.isfinite(v_new) & np.isfinite(u + du))).any(axis=1)
    rows[:, DU_VOLUME] = (du / (inv_ext_y[:, None] * inv_ext_x[None, :])).sum(axis=1)
    rows[:, V_MAX] = np.where(m, v_new, -big).max(axis=1)
    reduce_rows(stats)
