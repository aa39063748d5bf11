"""The leading growth rate σ(c) over mean intensities c, and the critical intensity c*.

The similarity state is scale-free (f → λf gives (U, λV, λc)), so it is computed once;
the Jacobian splits as J(λ) = [λA | B] (:meth:`siloheap.evolution.grid.scheme.SemiDiscrete.parts`:
A = ∂R/∂u linear in V, B = ∂R/∂v depending on U only), so at each intensity only
J is re-formed and its rightmost eigenvalues found (:func:`siloheap.eigen.rightmost_eigenvalues`).
c* is where σ(c) changes sign: the similarity state loses stability in a Hopf
bifurcation there (docs/stability.md §3).

References
----------
docs/stability.md.
"""

import math
import time

import numpy as np
import scipy.sparse as sp

from ..eigen import SHIFT_REAL, rightmost_eigenvalues
from .analysis import resolve_omega_max
from .state import similarity_state

__all__ = ["scan"]


def scan(case, cs=None, scales=None, modes=1, state=None, h=None, refine=True, xtol=1e-5, report=None, **options):
    """The leading growth rate σ(c) over intensities, and the critical intensity c*.

    The similarity state is computed once (U is the same for every intensity, V
    scales with it); at each c only the Jacobian J(λ) = [λA | B] is re-formed and
    its rightmost eigenvalues found.

    Parameters
    ----------
    case : siloheap.Case
    cs : sequence of float, optional
        Mean intensities c.
    scales : sequence of float, optional
        Or multiples of the case's own intensity.
    modes : int
        Eigenvalues sought at each c (the leading one is reported).
    state : siloheap.stability.state.SimilarityState, optional
    h : float, optional
    refine : bool
        Refine c* by Brent's method on σ(c) within the first bracket where σ changes
        sign (to ``xtol`` in c); otherwise c* is the linear interpolant's root.
    report : callable, optional
        ``report(done, total, what)`` once the state is ready and after each eigenvalue
        solve: solves done and expected (every intensity of the scan, then for Brent's
        refinement the bisection's count log₂(bracket/xtol), a bound it rarely reaches:
        its estimate of the time left errs long), and what has just finished.
    **options
        Passed on as in :func:`siloheap.stability.analysis.stability` (shift,
        frequencies, omega_max).

    Returns
    -------
    dict
        ``{"c_star": float or None, "c_star_interpolated": float or None,
        "rows": [{"c", "sigma", "omega"}, ...], "h", "n", "timings"}``; c* is None
        when σ does not change sign over the c given.
    """
    start = time.perf_counter()
    if state is None:
        state = similarity_state(case, h=h)
    t_state = time.perf_counter() - start
    if cs is None:
        if scales is None:
            raise ValueError("give the intensities: cs or scales")
        cs = [s * state.c for s in scales]
    cs = sorted(float(c) for c in cs)
    A, B = state.semi.parts(state.U, state.V)
    null = state.semi.null_vectors()
    per_c = []
    expected = [len(cs)]

    def tell(what):
        if report is not None:
            report(len(per_c), max(expected[0], len(per_c)), what)

    tell(f"similarity state ready (n = {state.semi.n}); {len(cs)} intensities to scan")

    def leading(c):
        t0 = time.perf_counter()
        J = sp.hstack([(c / state.c) * A, B]).tocsc()
        scaled = state.at(c)
        lam, _, _ = rightmost_eigenvalues(
            J, modes, null=null, shift=options.get("shift", SHIFT_REAL), frequencies=options.get("frequencies"),
            omega_max=resolve_omega_max(options.get("omega_max"), scaled),
        )  # fmt: skip
        per_c.append(time.perf_counter() - t0)
        z = complex(lam[0])
        tell(f"c = {c:.4g}: sigma = {z.real:.3g}")
        return z

    rows = []
    for c in cs:
        z = leading(c)
        rows.append({"c": c, "sigma": z.real, "omega": abs(z.imag)})
    c_lin = None
    bracket = None
    for a, b in zip(rows[:-1], rows[1:]):
        if a["sigma"] < 0 <= b["sigma"] or a["sigma"] >= 0 > b["sigma"]:
            c_lin = a["c"] - a["sigma"] * (b["c"] - a["c"]) / (b["sigma"] - a["sigma"])
            bracket = (a["c"], b["c"])
            break
    c_star = c_lin
    if refine and bracket is not None:
        from scipy.optimize import brentq

        expected[0] += math.ceil(math.log2(max((bracket[1] - bracket[0]) / xtol, 2.0)))
        c_star = brentq(lambda c: leading(c).real, *bracket, xtol=xtol)
        expected[0] = len(per_c)
        tell(f"c* = {c_star:.6g} (Brent's method, {len(per_c) - len(cs)} solves)")
    return {
        "c_star": c_star,
        "c_star_interpolated": c_lin,
        "rows": rows,
        "h": float(state.semi.h),
        "n": int(state.semi.n),
        "timings": {"state": t_state, "per_c": float(np.mean(per_c)) if per_c else 0.0,
                    "total": time.perf_counter() - start},
    }  # fmt: skip
