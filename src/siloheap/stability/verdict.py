"""The stability statement a converged run carries: the continuum's verdict, or the check's.

A run that stops "converged" has settled on its discretisation; whether the model's
similarity state is stable is another question (docs/stability.md §6). Where the case
is radial or 1D, :func:`continuum_verdict` scans the continuum's angular orders cheaply
(first-order cells, :data:`VERDICT_CELLS`, orders upward within a time budget) and
returns the lowest unstable order with its σ and ω; elsewhere :func:`run_verdict` takes
the discrete check the run made at its stop (the grid's Jacobian, up to
``STABILITY_CHECK_MAX_NODES`` nodes), or says "not checked" with the reason.
:func:`statement` writes the one line a user reads.

This module sits in the stability layer so that the evolution need not import it:
the CLI (or any caller above) attaches the verdict to the evolution's result.

References
----------
docs/stability.md §6–§7.
"""

import time

from ..errors import CaseError
from ..evolution.trackers import STABILITY_CHECK_MAX_NODES

__all__ = ["continuum_verdict", "run_verdict", "statement", "VERDICT_CELLS", "VERDICT_ORDERS", "VERDICT_BUDGET"]

#: Cells of the verdict's continuum operator (first order, extrapolated from the two):
#: coarse, so that orders up to 100 take about 0.05 s each.
VERDICT_CELLS = (100, 200)
#: Orders scanned, upward.
VERDICT_ORDERS = tuple(range(0, 101))
#: Seconds the scan may take: it stops at the first order past the budget.
VERDICT_BUDGET = 20.0


def continuum_verdict(case, orders=VERDICT_ORDERS, cells=VERDICT_CELLS, budget=VERDICT_BUDGET):
    """The continuum's verdict on a radial or 1D case, or None where there is no continuum operator.

    Returns
    -------
    dict or None
        ``checked``: True; ``source``: "continuum"; ``stable``; ``lowest_unstable_order``
        (None when stable); ``sigma``, ``omega``, ``order`` of the fastest order scanned;
        ``orders_scanned`` [first, last]; ``complete`` (False when the budget cut the scan).
    """
    from .continuum import continuum_stability

    if case.dim == 1:
        orders = (0,)
    start = time.monotonic()
    rows = []
    try:
        for m in orders:
            result = continuum_stability(case, orders=(m,), cells=cells, method="cells")
            rows.append(result.rows[0])
            if result.rows[0].sigma > 0 or time.monotonic() - start > budget:
                break
    except CaseError as exc:
        if not rows and exc.key in ("silo", "source"):
            return None
        if not rows:
            raise
    unstable = [row.order for row in rows if row.sigma > 0]
    lead = max(rows, key=lambda row: row.sigma)
    return {
        "checked": True,
        "source": "continuum",
        "stable": not unstable,
        "lowest_unstable_order": unstable[0] if unstable else None,
        "sigma": lead.sigma,
        "omega": lead.omega,
        "order": lead.order,
        "orders_scanned": [rows[0].order, rows[-1].order],
        "complete": rows[-1].order == orders[-1] or bool(unstable),
    }


def run_verdict(case, result):
    """The stability statement for an evolution's result: the continuum's where it has one, else the run's check.

    Returns
    -------
    dict
        A verdict (``checked`` True) or ``{"checked": False, "reason": ...}``.
    """
    try:
        verdict = continuum_verdict(case)
    except CaseError as exc:
        verdict = {"checked": False, "reason": f"no continuum verdict: {exc}"}
    if verdict is not None:
        return verdict
    meta = result.meta or {}
    check = meta.get("stability") or {}
    if check.get("checked"):
        return {"checked": True, "source": "jacobian", "stable": check["sigma"] <= check.get("resolution", 0.0), **check}
    if meta.get("discretisation") == "mesh":
        reason = "no continuum operator for this silo or source, and the mesh scheme has no Jacobian"
    elif len(result.points) > STABILITY_CHECK_MAX_NODES:
        reason = f"more than {STABILITY_CHECK_MAX_NODES} nodes: `siloheap stability CASE` checks the grid's Jacobian"
    else:
        reason = "no continuum operator, and this scheme has no Jacobian"
    return {"checked": False, "reason": f"not checked: {reason}"}


def statement(verdict, converged):
    """The one line a user reads about a run's stability verdict."""
    if not verdict.get("checked"):
        return verdict.get("reason", "not checked")
    if verdict.get("source") == "continuum":
        if verdict["stable"]:
            first, last = verdict["orders_scanned"]
            return f"the continuum similarity state is stable at the orders {first}–{last}"
        order = verdict["lowest_unstable_order"]
        head = "converged on this mesh, but the" if converged else "the"
        return (
            f"{head} continuum similarity state is unstable from order {order}"
            + (": the scheme's damping held it; refine or run with --unsettled statistics" if converged else "")
        )
    sigma, resolution = verdict.get("sigma"), verdict.get("resolution", 0.0)
    if abs(sigma) <= resolution:
        kind = f" (marginal: |sigma| is below the eigen-solver's resolution {resolution:.2g})"
    else:
        kind = " (stable)" if sigma < 0 else " (unstable)"
    return f"the discrete Jacobian's rightmost eigenvalue has sigma = {sigma:.3g}" + kind
