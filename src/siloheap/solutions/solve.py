"""Similarity solutions of a case: the exact formulas, the true finite-element solution, the paper's.

A similarity solution u = U(x) + c t, v = V(x) keeps the heap's shape while it rises
at the mean pouring intensity c (docs/method.md §2). :func:`similarity` dispatches:

* ``exact`` — the closed forms of :mod:`siloheap.solutions.exact` (1D, radial disks);
* ``fe`` — the true similarity solution, the minimiser of a convex functional on P1
  elements (:mod:`siloheap.solutions.true`, docs/true-similarity.md);
* ``paper`` — the paper's finite-element construction (:mod:`siloheap.solutions.paper`),
  exact in 1D and for radial data, and the Newton method's warm start.
"""

from ..errors import CaseError

__all__ = ["similarity", "METHODS"]

METHODS = ("exact", "fe", "paper")


def similarity(case, method="fe", **options):
    """The similarity solution of a case.

    Parameters
    ----------
    case : siloheap.problem.case.Case
    method : {"exact", "fe", "paper"}
    **options
        For ``fe`` and ``paper``: ``solver`` ("auto", "direct", "amg") and ``mesh``.

    Returns
    -------
    siloheap.results.SimilarityResult
    """
    if case.source.time_dependent:
        raise CaseError("source", "a similarity solution needs a source that does not change with time")
    from ..problem.openings import is_open

    if is_open(case.silo):
        raise CaseError("boundary", "a silo with an open edge has no similarity solution: its heap tends to a steady "
                                    "state (siloheap steady CASE)")  # fmt: skip
    if method == "exact":
        if options:
            raise CaseError("method", f"the exact method takes no options (got {', '.join(options)})")
        from .exact import exact_similarity

        return exact_similarity(case)
    from ..problem.validate import check_exchange_resolved, check_inlets_on_mesh
    from .scaling import scaled_similarity  # sources far from unit size: f/λ solved, (U, λV, λc) returned

    check_inlets_on_mesh(case.source, case.h)
    check_exchange_resolved(case.silo, case.material, case.h)

    if method == "fe":
        from .true import solve_true_similarity

        return scaled_similarity(case, lambda scaled: solve_true_similarity(scaled, **options))
    if method == "paper":
        from .paper import solve_similarity

        return scaled_similarity(case, lambda scaled: solve_similarity(scaled, **options))
    raise CaseError("method", f"must be one of {', '.join(METHODS)} (got {method!r})")
