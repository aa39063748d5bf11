r"""Similarity solutions of sources far from unit size, through the model's scale invariance in f.

The similarity equations are homogeneous of degree one in (V, f, c) for fixed U: the
transport is linear in v and the exchange e(U) does not depend on V, so

.. math::

    R(U, \lambda V; \lambda f) = \lambda R(U, V; f),

and the source λf has the similarity pair (U, λV) rising at λc (docs/stability.md §1).
The finite-element solvers' tolerances are set for sources near unit size: a mean
intensity of 5e-324 or 1e300 made their factorisation "exactly singular". Where the
source's size lies outside UNSCALED_SOURCE, :func:`scaled_similarity` solves the case
with f/λ, λ a power of two (so that the scaling and its inverse are exact, barring
overflow), and returns (U, λV, λc). Sources inside the range are solved as they are,
bit for bit as before.

References
----------
docs/stability.md §1 (the scale invariance).
"""

import dataclasses
import math

import numpy as np

from ..errors import CaseError

__all__ = ["UNSCALED_SOURCE", "source_scale", "scaled_similarity"]

#: Sizes of the source (its mean intensity c = ∫f/|Ω|) solved as they are.
UNSCALED_SOURCE = (2.0**-30, 2.0**30)


def source_scale(case):
    """The exponent k of the power of two λ = 2^k by which the source is divided before it is solved.

    0 when the mean intensity c = Σ mass / |Ω| lies in UNSCALED_SOURCE (a term given as
    a function counts as unit mass: its mass needs a quadrature).
    """
    area = case.silo.area
    for shift in (0, 600, -600):  # a mass that underflows (5e-324 · 0.2) or overflows is measured shifted
        with np.errstate(over="ignore", under="ignore"):
            masses = [
                _scaled_term(term, shift).total_mass(area, None) if term.kind != "function" else area
                for term in case.source
            ]
            c = float(sum(masses)) / area
        if c > 0 and math.isfinite(c):
            break
    else:
        return 0
    exponent = math.floor(math.log2(c)) - shift
    if not -1022 <= exponent <= 1023:
        raise CaseError(
            "source",
            f"its mean intensity c = 2^{exponent} is not a normal floating-point number "
            "(2^-1022 to 2^1023): the similarity pair's V = c/e(U) cannot be written; rescale the case's units",
        )
    if UNSCALED_SOURCE[0] <= math.ldexp(c, -shift) <= UNSCALED_SOURCE[1]:
        return 0
    return exponent


def _scaled_term(term, exponent):
    """The term times 2^exponent, in steps of at most 2^±1000 (2^1074 itself is not a float)."""
    while exponent:
        step = max(-1000, min(1000, exponent))
        term = term.scaled(math.ldexp(1.0, step))
        exponent -= step
    return term


def scaled_similarity(case, solve):
    """``solve(case)``, through the source divided by :func:`source_scale` where it is far from unit size.

    Parameters
    ----------
    case : siloheap.problem.case.Case
    solve : callable
        case ↦ :class:`~siloheap.results.SimilarityResult`.

    Returns
    -------
    siloheap.results.SimilarityResult
        (U, λV, λc); ``meta["source_scale"]`` records λ (inf beyond 2^1023; its
        residuals are relative, hence the same for both).
    """
    from ..problem.sources import Source

    k = source_scale(case)
    if k == 0:
        return solve(case)
    result = solve(case.replace(source=Source([_scaled_term(term, -k) for term in case.source])))
    with np.errstate(over="ignore", under="ignore"):
        changes = {"V": np.ldexp(result.V, k), "c": math.ldexp(result.c, k)}
        if result.V_cells is not None:
            changes["V_cells"] = np.ldexp(result.V_cells, k)
    if not (math.isfinite(changes["c"]) and np.all(np.isfinite(changes["V"][np.isfinite(result.V)]))):
        largest = float(np.nanmax(result.V))
        raise CaseError("source", f"the similarity pair's V = 2^{k} × {largest:.3g} overflows: rescale the case's units")
    meta = dict(result.meta)
    meta["source_scale"] = math.ldexp(1.0, k)
    return dataclasses.replace(result, **changes, meta=meta)
