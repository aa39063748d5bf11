"""Similarity solutions of a case, by the exact formulas or by finite elements.

A similarity solution u = U(x) + c t, v = V(x) keeps the heap's shape while it rises
at the mean pouring intensity c (docs/method.md §2). :func:`similarity` dispatches to the exact
formulas of :mod:`siloheap.exact` or to the finite elements of :mod:`siloheap.fem`.
"""

from ..errors import CaseError

__all__ = ["similarity", "METHODS"]

METHODS = ("exact", "fe")


def similarity(case, method="fe", **options):
    """The similarity solution of a case.

    Parameters
    ----------
    case : siloheap.case.Case
    method : {"exact", "fe"}
        ``exact``: the closed forms (1D any source; disks with radial sources);
        ``fe``: the P1/P0 finite-element characterisation on ``case.silo.mesh``.
    **options
        Passed to :func:`siloheap.fem.solve_similarity` (e.g. ``solver``).

    Returns
    -------
    siloheap.results.SimilarityResult
    """
    if case.source.time_dependent:
        raise CaseError("source", "a similarity solution needs a source that does not change with time")
    if method == "exact":
        from .exact import exact_similarity

        return exact_similarity(case)
    if method == "fe":
        from .fem import solve_similarity

        return solve_similarity(case, **options)
    raise CaseError("method", f"must be one of {', '.join(METHODS)} (got {method!r})")
