"""The compiled reductions of a step's statistics, shared by the grid's and the mesh's kernels.

* :func:`combine_stats` — the statistics (:data:`~siloheap.evolution.stats.STATS`) of
  two sets of nodes into those of their union: the grid's rows into the grid's, the
  mesh's chunks into the mesh's;
* :func:`larger`, :func:`smaller` — bare selects, which the compiler vectorises where
  numba's max() and min() (which must keep NaN) stop the SIMD loop;
* integer order keys (:func:`order_key`, :func:`take_keys`, :func:`write_extremes`) —
  the extremes of a row taken as int64 keys inside the vectorised node loop, which
  also show a NaN or an infinity (no separate check).

Inlined into the kernels (numba ``inline="always"``): no call remains in the
compiled code.

References
----------
docs/performance.md §2.
"""

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .stats import DU_MAX, DU_MIN, DU_SUM, DU_VOLUME, NOT_FINITE, OUTFLOW_MAX, V_MAX, V_MIN

__all__ = [
    "larger",
    "smaller",
    "combine_stats",
    "bits",
    "double",
    "order_key",
    "KEY_NEG_INF",
    "KEY_POS_INF",
    "no_keys",
    "take_keys",
    "write_extremes",
]


@numba.njit(inline="always", error_model="numpy")
def larger(a, b):
    """The larger of a and b, a bare select (floats or integers).

    numba's max() handles NaN with branches that stop the SIMD loop; the compiler
    vectorises a select.
    """
    return a if a > b else b


@numba.njit(inline="always", error_model="numpy")
def smaller(a, b):
    """The smaller of a and b, a bare select (see :func:`larger`)."""
    return a if a < b else b


@numba.njit(inline="always", error_model="numpy")
def combine_stats(total, part):
    """Take the statistics ``part`` (of some rows or nodes) into ``total``, in place.

    Shared by the grid's rows and the mesh's chunks: maxima, minima and sums by the
    columns of :data:`STATS`.
    """
    total[OUTFLOW_MAX] = larger(total[OUTFLOW_MAX], part[OUTFLOW_MAX])
    total[DU_MIN] = smaller(total[DU_MIN], part[DU_MIN])
    total[DU_MAX] = larger(total[DU_MAX], part[DU_MAX])
    total[DU_SUM] += part[DU_SUM]
    total[V_MIN] = smaller(total[V_MIN], part[V_MIN])
    total[NOT_FINITE] = larger(total[NOT_FINITE], part[NOT_FINITE])
    total[DU_VOLUME] += part[DU_VOLUME]
    total[V_MAX] = larger(total[V_MAX], part[V_MAX])


# Extremes as integer order keys: the compiler vectorises integer minima and maxima
# beside a node update, not floating-point ones that must keep NaN.

_LOW_BITS = np.int64(0x7FFFFFFFFFFFFFFF)
_NEG_INF_BITS = np.array(-np.inf).view(np.int64)[()]
_POS_INF_BITS = np.array(np.inf).view(np.int64)[()]


@intrinsic
def bits(typingctx, x):
    """The bits of a double as an int64 (a plain bit cast, free in SIMD code)."""
    if not (isinstance(x, types.Float) and x.bitwidth == 64):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(x), codegen


@intrinsic
def double(typingctx, x):
    """The double whose bits an int64 holds (the inverse of :func:`bits`)."""
    if not (isinstance(x, types.Integer) and x.bitwidth == 64):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(x), codegen


@numba.njit(inline="always", error_model="numpy")
def order_key(bits):
    """An int64 that orders like the double whose bits it is (an involution).

    Positive doubles already order like their bits; flipping the 63 low bits of the
    negative ones reverses theirs.
    """
    return bits ^ ((bits >> 63) & _LOW_BITS)


#: The order keys of −∞ and +∞: the start of every maximum and minimum (an empty
#: row's maximum is −∞, its minimum +∞).
KEY_NEG_INF = np.int64(_NEG_INF_BITS ^ ((_NEG_INF_BITS >> 63) & _LOW_BITS))
KEY_POS_INF = np.int64(_POS_INF_BITS)


@numba.njit(inline="always", error_model="numpy")
def no_keys():
    """The extremes of no node, as (rate bits, δu low, δu high, v low, v high) order keys.

    Rates are ≥ 0 (0 at inactive nodes): their bits order like them and start at 0. An
    empty row's maxima are −∞, its minima +∞, as numpy's.
    """
    return np.int64(0), KEY_POS_INF, KEY_NEG_INF, KEY_POS_INF, KEY_NEG_INF


@numba.njit(inline="always", error_model="numpy")
def take_keys(keys, rate, du, v, active):
    """The extremes ``keys`` with one node's rate, δu and new v taken in (δu and v if active).

    Integer order keys (:func:`order_key`), so that the compiler vectorises the
    extremes beside the node update.
    """
    rate_bits, du_low, du_high, v_low, v_high = keys
    key = order_key(bits(du))
    du_low = smaller(du_low, key if active else KEY_POS_INF)
    du_high = larger(du_high, key if active else KEY_NEG_INF)
    key = order_key(bits(v))
    v_low = smaller(v_low, key if active else KEY_POS_INF)
    v_high = larger(v_high, key if active else KEY_NEG_INF)
    return larger(rate_bits, bits(rate)), du_low, du_high, v_low, v_high


@numba.njit(inline="always", error_model="numpy")
def write_extremes(keys, stats):
    """The extremes of a set of nodes into its stats: max rate, min/max δu and v, and NOT_FINITE.

    Not finite: a NaN's key lies above +∞'s or below −∞'s, so the extremes of δu and v
    show any NaN or infinity among them. That covers the new u = u + δu too: a
    non-finite u makes the node's own drops, hence its transport and new v, NaN or
    infinite (0·∞ is NaN: no wall factor or zero Δt hides it). Not covered: a new u
    that overflows from finite u and δu (|u| near 1.8e308).
    """
    rate_bits, du_low, du_high, v_low, v_high = keys
    stats[OUTFLOW_MAX] = double(rate_bits)
    stats[DU_MIN] = double(order_key(du_low))
    stats[DU_MAX] = double(order_key(du_high))
    stats[V_MIN] = double(order_key(v_low))
    stats[V_MAX] = double(order_key(v_high))
    # A set without active nodes keeps the start keys, +∞ low and −∞ high: finite.
    finite = du_low > KEY_NEG_INF and du_high < KEY_POS_INF and v_low > KEY_NEG_INF and v_high < KEY_POS_INF
    stats[NOT_FINITE] = 0.0 if finite else 1.0
