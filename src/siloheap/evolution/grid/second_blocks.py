"""Blocks of second-order steps on the grid: the loop's steps in one compiled call.

The block of :mod:`siloheap.evolution.grid.blocks` with the second-order step of
:mod:`siloheap.evolution.grid.second_kernels` in place of the first-order rows: the
same Δt rule, the same judgement of each try and the same records
(:func:`~siloheap.evolution.grid.blocks._block_propose`, ``_block_judge``,
``_block_record_change``, ``_block_end``, taken from there), so that its states are the
per-step loop's bit for bit. Only the call that takes one step differs: the Heun step of
the second-order rate on the flat arrays of the active nodes, on one thread.
:data:`open_block` is the same block with the open second-order step
(:func:`~siloheap.evolution.grid.second_kernels._open_step`) recording, per accepted step,
the outflow per open part and max |u^{n+1} − u^n|, as
:data:`siloheap.evolution.grid.open_kernels.open_block` does for the first order.

numba caches this file's block by this file alone: after a change to the second-order
kernels or to the pieces taken from blocks.py, touch this file.

References
----------
docs/performance.md §5; docs/method.md §5.7.
"""

import math

import numba

from ...threads import Threaded
from .blocks import (
    _ACCEPTED, _RETRY, END_REDO, _block_end, _block_judge, _block_propose, _block_record_change, _largest_change,
)  # fmt: skip
from .kernels import ALPHA, BETA, DT, GAMMA
from .second_kernels import _open_step, _step

__all__ = ["block", "open_block"]


@numba.njit(cache=True, error_model="numpy")
def _block_serial(u, v, u_next, v_next, f, kernel, params, stats, control, records):
    """The block's second-order steps; ``kernel`` the tuple of :meth:`.second_kernels.SecondKernel.arrays`."""
    index, row, volume, prev, nxt, left, right, inv, hs, smooth, cut, rows, nodes, work = kernel
    n, code = 0, _RETRY
    while code == _RETRY:
        dt, landing = _block_propose(control)
        if math.isnan(dt):
            code = END_REDO
            break
        params[DT] = dt
        _step(
            u, v, f, index, row, volume, prev, nxt, left, right, inv, hs, smooth, cut, rows,
            params[ALPHA], params[BETA], params[GAMMA], dt, u_next, v_next, stats, nodes, work,
        )  # fmt: skip
        verdict = _block_judge(control, params, stats, records, n, dt, landing)
        if verdict == _ACCEPTED:
            u, v, u_next, v_next = u_next, v_next, u, v
            n += 1
            _block_record_change(control, records, n, v, v_next)
            code = _block_end(control, records, n, landing)
        else:
            code = verdict
    return n, code


#: Up to ``control[C_MAX_STEPS]`` second-order steps of the loop from (u, v):
#: ``block(threads, u, v, u_next, v_next, f, kernel, params, stats, control, records)``
#: with u, v, u_next, v_next and f the flat (C-order) grid arrays and ``kernel`` the step's
#: arrays (:meth:`.second_kernels.SecondKernel.arrays`); otherwise as
#: :data:`siloheap.evolution.grid.blocks.block`. One thread whatever ``threads``: the
#: second-order step has no parallel build.
block = Threaded(_block_serial, _block_serial)


@numba.njit(cache=True, error_model="numpy")
def _open_block_serial(u, v, u_next, v_next, f, kernel, faces, params, stats, control, records, outflow, u_change):
    """The block's open second-order steps; ``faces`` the tuple of
    :attr:`.second_kernels.OpenSecondKernel.open_arrays`."""
    index, row, volume, prev, nxt, left, right, inv, hs, smooth, cut, _, nodes, work = kernel
    onodes, fnode, finner, coef, length, part, h, sigma, rates, rate = faces
    n, code = 0, _RETRY
    while code == _RETRY:
        dt, landing = _block_propose(control)
        if math.isnan(dt):
            code = END_REDO
            break
        params[DT] = dt
        _open_step(
            u, v, f, index, row, volume, prev, nxt, left, right, inv, hs, smooth, cut,
            params[ALPHA], params[BETA], params[GAMMA], dt, u_next, v_next, stats, nodes, work,
            onodes, fnode, finner, coef, length, part, h, sigma, rates, rate,
        )  # fmt: skip
        verdict = _block_judge(control, params, stats, records, n, dt, landing)
        if verdict == _ACCEPTED:
            outflow[n, :] = rate
            u_change[n] = _largest_change(u_next, u)
            u, v, u_next, v_next = u_next, v_next, u, v
            n += 1
            _block_record_change(control, records, n, v, v_next)
            code = _block_end(control, records, n, landing)
        else:
            code = verdict
    return n, code


#: Up to ``control[C_MAX_STEPS]`` open second-order steps from (u, v), on one thread:
#: ``open_block(u, v, u_next, v_next, f, kernel, faces, params, stats, control, records, outflow, u_change)``,
#: the arguments of :data:`block` (without the thread count), the open faces
#: (:attr:`.second_kernels.OpenSecondKernel.open_arrays`) and two outputs with a row per accepted
#: step: ``outflow`` (steps, parts), the outflow rate per open part, and ``u_change`` (steps,),
#: max |u^{n+1} − u^n|. Returns (n, end) as a block does.
open_block = _open_block_serial
