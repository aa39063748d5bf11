r"""Linear stability of the continuum model's similarity solution, one angular order at a time.

Where the exact similarity solution depends on one coordinate — a 1D silo with any
source, a disk with a source radially symmetric about its centre — the model
linearised about it separates into Fourier modes: a perturbation
(δu, δv) = (a(x), b(x)) e^{imθ} (m = 0 in 1D) evolves by a 1D operator L_m, and the
eigenvalues σ + iω of L_m are the growth rates and frequencies of the continuum, with
no grid, mesh or staircase in them (docs/stability.md §6).

With s = |U'|, V, e₀ = γ(α − s) = c/V and ϖ = sign U' of the exact solution
(:mod:`siloheap.solutions.exact`), ρ = 1 in 1D and ρ = r on the disk, |∇u| ≈ s + ϖ δu_x
to first order, and

.. math::

    δu_t &= e_0\, δv - γVϖ\, δu_x, \\
    δv_t &= \frac{β}{ρ}\bigl(ρ\,(U'δv + V δu_x)\bigr)_x - βV\frac{m^2}{r^2}\,δu
            - e_0\, δv + γVϖ\, δu_x,

with no flux through the walls and regularity at r = 0. The standing layer's
perturbations travel uphill at speed γV, the rolling layer's downhill at βs; the term
β(U'δv)_x contains βU''δv, which at a wall (U' = 0, U'' = c/(βV) = e₀/β) cancels the
exchange's damping −e₀δv exactly: there the two layers form an undamped wave of
frequency √(βc)·m/r, and the advection can make it grow.

Two discretisations (``method``): on the disk, by default, Chebyshev spectral elements
in r with a resolution test (:mod:`siloheap.stability.spectral`: the rightmost
eigenvalue, to 4–5 digits, at every order up to ≈ 10³); in 1D, and on request on the
disk (``method="cells"``), finite volumes on N equal cells, first-order upwind in both
advections (δv with the rolling layer's velocity −βU', δu with γVϖ): in 1D this is the
linearisation of the package's own grid scheme, up to its node-centred cells. Its
eigenvalues converge at first order in 1/N (measured), so one Richardson step from N
and 2N cells gives the continuum's to O(1/N²) — for the modes it follows: the three
rightmost of the coarsest operator, whose first-order damping can hide a cluster of
radially oscillating modes (the disk at c = 0.018, docs/stability.md §6.2). In 1D the
heap's summit is an interior point where the standing layer's perturbations converge
from both sides; the spectral elements do not treat it, so 1D keeps the cells.

References
----------
docs/stability.md §6.
"""

import numbers
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import CaseError, EvolutionError
from ..problem.domains import Disk, Interval
from ..solutions.exact import flux_1d
from ..threads import with_serial_blas

__all__ = [
    "ModeRow",
    "ContinuumStability",
    "operator",
    "continuum_stability",
    "DEFAULT_CELLS",
    "DEFAULT_ORDERS",
    "METHODS",
    "SPECTRAL_ORDERS",
    "SPECTRAL_MAX_ORDER",
]

#: Cells of the successive discretisations: the first is solved densely (all its
#: eigenvalues), the rightmost ones are followed to the others by shift-invert, and the
#: last two give the Richardson estimate.
DEFAULT_CELLS = (100, 200, 400, 800)
#: Angular orders scanned on a disk by default: every one by cells, the table's by spectral
#: elements (a few seconds per order).
DEFAULT_ORDERS = tuple(range(0, 101))
SPECTRAL_ORDERS = (0, 1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 18, 20, 25, 30, 40, 50, 60, 80, 100)
#: Eigenvalues followed from the coarsest discretisation to the finer ones, per order.
TRACKED = 3
#: The coarsest discretisation may have at most this many cells (a dense eigen-solve).
DENSE_MAX_CELLS = 400
#: Discretisations of L_m: "auto" is "spectral" on the disk and "cells" in 1D.
METHODS = ("auto", "spectral", "cells")


@dataclass(frozen=True)
class _Base:
    """The exact similarity solution on the cells of [0, L]: what the operator needs."""

    length: float
    radial: bool
    c: float
    flux: object  # callable: the signed flux w = V U' at points of [0, L]
    kinks: tuple = ()  # radii where the source switches on or off (the base state's kinks)


def _base(case):
    silo, material = case.silo, case.material
    if case.source.time_dependent:
        raise CaseError("source", "a moving or time-dependent source has no similarity state to linearise about")
    if isinstance(silo, Interval):
        w, c = flux_1d(case.source, silo.length, material.beta)
        return _Base(silo.length, False, c, w)
    if isinstance(silo, Disk):
        center = np.array(silo.center, dtype=float)
        if any(term.singular for term in case.source):
            raise CaseError("source", "a point source makes V infinite at the centre: no continuum operator")
        mass = case.source.radial_mass  # raises for a term that is not radial about the centre
        R = silo.radius
        c = float(mass(np.array([R]), center)[0]) / (np.pi * R**2)

        def w(r):
            r = np.asarray(r, dtype=float)
            with np.errstate(divide="ignore", invalid="ignore"):
                out = -(mass(r, center) / (2 * np.pi) - c * r**2 / 2) / (material.beta * r)
            return np.where(r > 0, out, 0.0)

        return _Base(R, True, c, w, tuple(float(r) for r in case.source.radial_breakpoints()))
    raise CaseError(
        "silo",
        f"the continuum analysis needs a 1D silo or a disk with a radially symmetric source, not a {silo.kind} silo",
    )


def operator(case, order, cells, base=None):
    """The discretised L_m on ``cells`` equal cells, as a sparse (2N, 2N) matrix.

    Unknowns are (δu, δv) at the cell centres, δu first.

    Parameters
    ----------
    case : siloheap.problem.case.Case
        A 1D silo, or a disk with a source radially symmetric about its centre.
    order : int
        The angular order m (0 in 1D).
    cells : int
        N.

    Returns
    -------
    scipy.sparse.csr_matrix
    """
    base = base or _base(case)
    if not base.radial and order != 0:
        raise CaseError("orders", "a 1D silo has only the order 0")
    mat = case.material
    a, b, g = mat.alpha, mat.beta, mat.gamma
    n = int(cells)
    dx = base.length / n
    xf = np.arange(n + 1) * dx
    xc = xf[:-1] + dx / 2
    wf, wc = base.flux(xf), base.flux(xc)
    wf[[0, -1]] = 0.0  # walls (and the disk's centre): no flux
    Vf = base.c / (g * a) + np.abs(wf) / a
    Vc = base.c / (g * a) + np.abs(wc) / a
    slope_f = a * wf / (base.c / g + np.abs(wf))  # U' at the faces
    slope_c = a * wc / (base.c / g + np.abs(wc))
    e0 = g * (a - np.abs(slope_c))
    rho_f = xf if base.radial else np.ones(n + 1)
    rho_c = xc if base.radial else np.ones(n)

    k = np.arange(1, n)  # interior faces, between cells k − 1 and k
    left, right = k - 1, k
    # Face flux ρ (U' δv_up + V δu_x): the rolling layer moves downhill (velocity −βU'),
    # so its upwind cell is the right one where U' > 0.
    up = np.where(slope_f[k] > 0, right, left)
    flux_u = sp.csr_matrix(
        (np.r_[rho_f[k] * Vf[k] / dx, -rho_f[k] * Vf[k] / dx], (np.r_[k, k], np.r_[right, left])), shape=(n + 1, n)
    )
    flux_v = sp.csr_matrix((rho_f[k] * slope_f[k], (k, up)), shape=(n + 1, n))
    div = sp.diags([-1 / (rho_c * dx), 1 / (rho_c * dx)], [0, 1], shape=(n, n + 1))

    # γVϖ δu_x, upwind with the velocity γVϖ of the standing layer's perturbations;
    # a missing upwind neighbour (a wall) contributes nothing: δu_x = 0 there.
    speed = g * Vc * np.sign(slope_c)
    i = np.arange(n)
    back = (speed > 0) & (i > 0)
    fwd = (speed < 0) & (i < n - 1)
    rows = np.r_[i[back], i[back], i[fwd], i[fwd]]
    cols = np.r_[i[back], i[back] - 1, i[fwd] + 1, i[fwd]]
    vals = np.r_[speed[back], -speed[back], speed[fwd], -speed[fwd]] / dx
    advect = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))

    exchange = sp.diags(e0)
    transverse = sp.diags(b * Vc * (order / xc) ** 2) if base.radial else sp.csr_matrix((n, n))
    A_uu = -advect
    A_uv = exchange
    A_vu = b * (div @ flux_u) - transverse + advect
    A_vv = b * (div @ flux_v) - exchange
    return sp.bmat([[A_uu, A_uv], [A_vu, A_vv]], format="csr")


def _upper(lam, order):
    """Representatives with ω ≥ 0, without the translation mode u + const of order 0."""
    lam = lam[lam.imag >= -1e-12 * max(1.0, np.abs(lam).max())]
    if order == 0:
        lam = lam[np.abs(lam) > 1e-9 * max(1.0, np.abs(lam).max())]
    return lam


def _track(case, order, cells, base):
    """σ + iω of the TRACKED rightmost eigenvalues of the coarsest operator, followed to the finer ones."""
    lam = _upper(sla.eigvals(operator(case, order, cells[0], base).toarray()), order)
    paths = [[z] for z in lam[np.argsort(-lam.real)[:TRACKED]]]
    for level in range(1, len(cells)):
        A = operator(case, order, cells[level], base).tocsc().astype(complex)
        start = np.ones(A.shape[0], dtype=complex)  # a fixed start: the same digits every run
        for path in paths:
            guess = path[-1]
            if level > 1:  # λ(N) ≈ λ∞ + C/N through the last two values
                n2, n1, n = cells[level - 2], cells[level - 1], cells[level]
                guess += (path[-1] - path[-2]) * (1 / n - 1 / n1) / (1 / n1 - 1 / n2)
            try:
                near = spla.eigs(A, k=1, sigma=guess, v0=start, return_eigenvectors=False)
            except spla.ArpackNoConvergence as exc:
                message = f"continuum stability: no eigenvalue converged near {guess:.4g} (order {order})"
                raise EvolutionError(message) from exc
            path.append(near[0])
    return paths


@dataclass
class ModeRow:
    """The leading mode of one angular order."""

    order: int
    sigma: float  #: growth rate: Richardson estimate from the two finest cells, or the finest collocation
    omega: float  #: frequency (≥ 0), likewise
    sigmas: list  #: σ on each discretisation, coarsest first

    def to_dict(self):
        return {"order": self.order, "sigma": self.sigma, "omega": self.omega, "sigmas": list(self.sigmas)}


@dataclass
class ContinuumStability:
    """The continuum's leading growth rate per angular order (docs/stability.md §6)."""

    c: float
    cells: tuple  #: cells per discretisation ("cells"), or the first order's collocation points ("spectral")
    rows: list = field(default_factory=list)
    method: str = "cells"

    @property
    def leading(self):
        """The row of largest σ."""
        return max(self.rows, key=lambda row: row.sigma)

    @property
    def unstable_orders(self):
        """The orders whose σ > 0."""
        return [row.order for row in self.rows if row.sigma > 0]

    @property
    def stable(self):
        """True when no scanned order grows (say which orders were scanned)."""
        return not self.unstable_orders

    def to_dict(self):
        lead = self.leading
        return {
            "c": self.c,
            "method": self.method,
            "cells": list(self.cells),
            "stable": self.stable,
            "orders_scanned": [self.rows[0].order, self.rows[-1].order],
            "unstable_orders": self.unstable_orders,
            "sigma": lead.sigma,
            "omega": lead.omega,
            "order": lead.order,
            "rows": [row.to_dict() for row in self.rows],
        }


@with_serial_blas
def continuum_stability(case, orders=None, cells=DEFAULT_CELLS, method="auto"):
    """The continuum's leading eigenvalue for each angular order.

    Parameters
    ----------
    case : siloheap.problem.case.Case
        A 1D silo with any steady source, or a disk with a steady source radially
        symmetric about its centre (no point source at the centre).
    orders : iterable of int, optional
        Angular orders m (default :data:`SPECTRAL_ORDERS` or :data:`DEFAULT_ORDERS` on a
        disk, (0,) in 1D), by cells at most half the finest number of cells, by spectral
        elements at most :data:`SPECTRAL_MAX_ORDER`.
    cells : tuple of int
        Increasing numbers of cells, each at least 8; σ and ω are extrapolated from the
        last two (which should double). Only for ``method="cells"``.
    method : {"auto", "spectral", "cells"}
        Chebyshev spectral elements with a resolution test (the disk's default:
        :func:`siloheap.stability.spectral.rightmost`) or finite volumes (1D's).

    Returns
    -------
    ContinuumStability

    Raises
    ------
    CaseError
        For another silo, a source that is not radially symmetric, a point source at
        the centre, a moving source, or bad orders or cells.
    """
    base = _base(case)
    if method not in METHODS:
        raise CaseError("method", f"expected one of {', '.join(METHODS)}, got {method!r}")
    if method == "auto":
        method = "spectral" if base.radial else "cells"
    default = SPECTRAL_ORDERS if method == "spectral" else DEFAULT_ORDERS
    orders = (default if base.radial else (0,)) if orders is None else tuple(orders)
    if not orders or any(
        not isinstance(m, numbers.Real) or isinstance(m, bool) or int(m) != m or m < 0 for m in orders
    ):
        raise CaseError("orders", f"expected non-negative integers, got {list(orders)}")
    if not base.radial and any(m != 0 for m in orders):
        raise CaseError("orders", "a 1D silo has only the order 0")
    cells = tuple(int(n) for n in cells)
    if len(cells) < 2 or cells[0] < 8 or cells[0] > DENSE_MAX_CELLS or any(b <= a for a, b in zip(cells, cells[1:])):
        raise CaseError(
            "cells", f"expected increasing numbers of cells, the first in [8, {DENSE_MAX_CELLS}], got {list(cells)}"
        )
    if method == "spectral":
        return _spectral(case, orders, base)
    resolved = cells[-1] // 2
    if max(orders) > resolved:
        raise CaseError("orders", f"an order above {resolved} is not resolved on {cells[-1]} cells (got {max(orders)})")
    result = ContinuumStability(c=base.c, cells=cells)
    ratio = cells[-1] / cells[-2]
    for m in orders:
        best = None
        paths = _track(case, int(m), cells, base)
        for path in paths:
            # First order in 1/N: λ(N) ≈ λ∞ + C/N.
            limit = (ratio * path[-1] - path[-2]) / (ratio - 1)
            if best is None or limit.real > best[0].real:
                best = (limit, path)
        limit, path = best
        result.rows.append(ModeRow(int(m), float(limit.real), float(abs(limit.imag)), [float(z.real) for z in path]))
    return result


#: The highest order the spectral elements take (a dense solve of about 2000 unknowns).
SPECTRAL_MAX_ORDER = 1600


def _spectral(case, orders, base):
    """continuum_stability by spectral elements: the rightmost kept eigenvalue per order."""
    from .spectral import rightmost

    if max(orders) > SPECTRAL_MAX_ORDER:
        raise CaseError("orders", f"the spectral elements go up to order {SPECTRAL_MAX_ORDER} (got {max(orders)})")
    result = None
    for m in orders:
        lam, sigmas, points = rightmost(case, int(m), base, base.kinks)
        if result is None:
            result = ContinuumStability(c=base.c, cells=tuple(points), method="spectral")
        result.rows.append(ModeRow(int(m), float(lam.real), float(abs(lam.imag)), sigmas))
    return result
