"""Blocks of steps on the grid: several steps of the time loop in one compiled call.

The loop's Δt is safety / rate of the previous step, a step whose own rate shows
Δt · rate > 1 is repeated with the smaller Δt, and a step that would pass a target
lands on it (:mod:`siloheap.evolution.control`). A block takes up to ``max_steps``
such steps in one call of :data:`block`, with the same rule — the plain-Python
functions of :mod:`siloheap.evolution.control` and
:func:`~siloheap.evolution.stats.step_measures`, compiled here — the same stability
rate (:func:`~siloheap.evolution.grid.kernels.stability_rate`), the same rows
(:mod:`siloheap.evolution.grid.kernels`) and the same arithmetic as the loop: its
states are the loop's bit for bit, without the loop's Python side at every step. It
stops after a landing, at the trackers' horizon (a time, or a spread below a
threshold), and before any step the loop must take itself: a non-finite value, a
negative v, a collapsing Δt — the loop then repeats that step and reports it with
the last good state.

The scalars cross into the compiled code as two float arrays whose slots are named
once: :class:`BlockControl` (what the block reads, and the loop's state it updates)
and :class:`BlockRecord` (one row per accepted step).

numba caches the compiled blocks by this file alone: after a change to the rows
(kernels.py), the rule (control.py) or the statistics (stats.py, reductions.py,
update.py), clear the cache (``__pycache__/blocks.*.nbi``, ``*.nbc``) or touch this
file.

References
----------
docs/performance.md §5.
"""

import math
from typing import NamedTuple

import numba

from ...threads import Threaded
from .. import control as rule
from .. import stats as measures
from ..reductions import larger
from ..stats import DU_MAX, DU_MIN, DU_SUM, DU_VOLUME, NOT_FINITE, OUTFLOW_MAX, V_MAX, V_MIN
from .kernels import ALPHA, BETA, CHUNKS, DT, GAMMA, INV_HX, INV_HY, _reduce_rows, _rows, stability_rate

__all__ = ["BlockControl", "CONTROL", "BlockRecord", "RECORD", "BLOCK_ENDS", "block"]


class BlockControl(NamedTuple):
    """The scalars a block reads, in its ``control`` array; it updates the first four.

    The loop's state (t, the rates, the mass poured), the rule's constants, what the
    step measures need, and the end of the block.
    """

    t: float  #: time of the state (updated)
    rate: float  #: the stability rate the next Δt is taken at (updated)
    state_rate: float  #: the state's stability rate, NaN before the first step (updated)
    poured: float  #: mass poured so far (updated)
    target: float  #: the next time to land on
    safety: float  #: Δt as a fraction of the stability bound
    time_tol: float  #: times closer than this are equal
    dt_min: float  #: a Δt not above this is a collapse
    first_rate: float  #: the rate of a state that has none (the empty silo)
    mass_rate: float  #: Σ |cell| f, constant over the block
    area: float  #: |Ω_h|
    n_active: float  #: active nodes
    dim: float  #: 1 or 2
    t_until: float  #: the horizon's time: the block ends at the first step at or after it
    spread_below: float  #: the horizon's spread: the block ends at a step whose spread is below it
    v_change_below: float  #: max |Δv| is recorded for steps whose spread is below this
    max_steps: float  #: the most steps in the block


class BlockRecord(NamedTuple):
    """What a block records of each accepted step, one row of its ``records`` array per step."""

    t: float
    dt: float
    state_rate: float
    poured: float
    growth: float  #: the rise rate Σ|cell|δu / (Δt |Ω_h|)
    spread: float
    v_change: float  #: max |v^{n+1} − v^n| where the spread is below ``v_change_below``, NaN elsewhere


#: The slots of a block's ``control`` array.
CONTROL = BlockControl._fields
(
    C_T, C_RATE, C_STATE_RATE, C_POURED, C_TARGET, C_SAFETY, C_TIME_TOL, C_DT_MIN, C_FIRST_RATE,
    C_MASS_RATE, C_AREA, C_N_ACTIVE, C_DIM, C_T_UNTIL, C_SPREAD_BELOW, C_V_CHANGE_BELOW, C_MAX_STEPS,
) = range(len(CONTROL))  # fmt: skip
#: The columns of a block's ``records``.
RECORD = BlockRecord._fields
R_T, R_DT, R_STATE_RATE, R_POURED, R_GROWTH, R_SPREAD, R_V_CHANGE = range(len(RECORD))
#: Why a block ended (the code it returns is the position here).
BLOCK_ENDS = ("steps", "landed", "horizon", "redo")
END_STEPS, END_LANDED, END_HORIZON, END_REDO = range(len(BLOCK_ENDS))
#: The outcome of one try of a step inside a block.
_RETRY = -1
_ACCEPTED = -2

_inline = numba.njit(inline="always", error_model="numpy")
#: The loop's rule (:mod:`siloheap.evolution.control`) and step measures, compiled.
_propose = _inline(rule.propose)
_judge = _inline(rule.judge)
_settled_rate = _inline(rule.settled_rate)
_rate_for_step = _inline(rule.rate_for_step)
_step_measures = _inline(measures.step_measures)


@numba.njit(inline="always", error_model="numpy")
def _block_propose(control):
    """Δt and landing for the next try (the loop's rule); Δt NaN ends the block."""
    return _propose(
        control[C_T], control[C_RATE], control[C_TARGET], control[C_SAFETY], control[C_TIME_TOL], control[C_DT_MIN]
    )


@numba.njit(inline="always", error_model="numpy")
def _block_judge(control, params, stats, records, n, dt, landing):
    """Judge one try of a block's step n: _RETRY, _ACCEPTED, or the code that ends the block.

    The loop's order: a non-finite value or poured mass first, then the stability of
    the try (a rejected try is repeated at the rate it showed), then a negative v. An
    accepted step updates t, the rates and the mass poured in ``control``, and its record.
    """
    total = stats[stats.shape[0] - 1]
    rate_now = stability_rate(
        total[OUTFLOW_MAX], total[V_MAX], params[INV_HX], params[INV_HY], int(control[C_DIM]),
        params[ALPHA], params[BETA], params[GAMMA],
    )  # fmt: skip
    poured = control[C_POURED] + dt * control[C_MASS_RATE]
    verdict = _judge(dt, rate_now, total[NOT_FINITE], poured)
    if verdict == rule.FAILED:
        return END_REDO
    if verdict == rule.REJECTED:
        control[C_RATE] = rate_now
        return _RETRY
    if total[V_MIN] < 0:
        return END_REDO
    state_rate = _settled_rate(control[C_RATE], rate_now, control[C_STATE_RATE])
    t = control[C_TARGET] if landing else control[C_T] + dt
    growth, spread = _step_measures(
        total[DU_SUM], total[DU_MIN], total[DU_MAX], total[DU_VOLUME], dt, control[C_N_ACTIVE], control[C_AREA]
    )
    row = records[n]
    row[R_T] = t
    row[R_DT] = dt
    row[R_STATE_RATE] = state_rate
    row[R_POURED] = poured
    row[R_GROWTH] = growth
    row[R_SPREAD] = spread
    control[C_T] = t
    control[C_POURED] = poured
    control[C_STATE_RATE] = state_rate
    control[C_RATE] = _rate_for_step(state_rate, control[C_FIRST_RATE])
    return _ACCEPTED


@numba.njit(inline="always", error_model="numpy")
def _largest_change(a, b):
    """max |a − b| over two arrays of one shape (0 where both are the same: inactive nodes)."""
    a, b = a.ravel(), b.ravel()
    largest = 0.0
    for k in range(a.size):
        largest = larger(largest, abs(a[k] - b[k]))
    return largest


@numba.njit(inline="always", error_model="numpy")
def _block_record_change(control, records, n, v, v_before):
    """Record max |Δv| of the accepted step n − 1 where its spread asks for it."""
    row = records[n - 1]
    row[R_V_CHANGE] = _largest_change(v, v_before) if row[R_SPREAD] < control[C_V_CHANGE_BELOW] else math.nan


@numba.njit(inline="always", error_model="numpy")
def _block_end(control, records, n, landing):
    """The code that ends the block after its accepted step n − 1, or _RETRY to go on."""
    if landing:
        return END_LANDED
    row = records[n - 1]
    if row[R_T] >= control[C_T_UNTIL] or row[R_SPREAD] < control[C_SPREAD_BELOW]:
        return END_HORIZON
    if n >= control[C_MAX_STEPS]:
        return END_STEPS
    return _RETRY


@numba.njit(inline="always", error_model="numpy")
def _block_loop(u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records, chunks):
    """The block's steps, each over ``chunks`` row chunks (a parallel loop where the caller is parallel)."""
    ny = u.shape[0]
    n, code = 0, _RETRY
    while code == _RETRY:
        dt, landing = _block_propose(control)
        if math.isnan(dt):
            code = END_REDO
            break
        params[DT] = dt
        for c in numba.prange(chunks):
            start, stop = c * ny // chunks, (c + 1) * ny // chunks
            _rows(start, stop, u, v, f, mask, inv_ext_x, inv_ext_y, params, u_next, v_next, stats, spans)
        _reduce_rows(stats)
        verdict = _block_judge(control, params, stats, records, n, dt, landing)
        if verdict == _ACCEPTED:
            u, v, u_next, v_next = u_next, v_next, u, v
            n += 1
            _block_record_change(control, records, n, v, v_next)
            code = _block_end(control, records, n, landing)
        else:
            code = verdict
    return n, code


@numba.njit(cache=True, error_model="numpy")
def _block_serial(u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records):
    return _block_loop(u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records, 1)


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _block_parallel(u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records):
    chunks = min(u.shape[0], CHUNKS)
    return _block_loop(
        u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records, chunks
    )


#: Up to ``control[C_MAX_STEPS]`` steps of the loop from (u, v):
#: ``block(threads, u, v, u_next, v_next, f, mask, inv_ext_x, inv_ext_y, params, stats, spans, control, records)``,
#: each step on ``threads`` threads (:class:`~siloheap.threads.Threaded`: the same numbers on any count).
#:
#: The states alternate between (u, v) and (u_next, v_next): after n accepted steps
#: the last is in (u_next, v_next) when n is odd, in (u, v) when it is even, and the
#: one before it in the other pair. ``control`` (the slots of :class:`BlockControl`)
#: carries the loop's scalars in and the first four out; ``records`` (rows of
#: :class:`BlockRecord`, at least max_steps of them) receives each accepted step;
#: ``f``, ``mask``, the extents, ``params``, ``stats`` and ``spans`` are those of a step
#: (:mod:`siloheap.evolution.grid.kernels`). Returns (n, end): the accepted steps, and
#: why the block ended (a position in :data:`BLOCK_ENDS`).
block = Threaded(_block_serial, _block_parallel)
