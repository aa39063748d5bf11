r"""The continuum's L_m by Chebyshev spectral elements in r: the rightmost eigenvalues, resolved.

The operator is that of :mod:`siloheap.stability.continuum` (docs/stability.md §6) on a
disk of radius R with a source radially symmetric about its centre,

.. math::

    λ a &= e_0\, b - γVϖ\, a', \\
    λ b &= \frac{β}{r}\bigl(r\,(U'b + V a')\bigr)' - βV\frac{m^2}{r^2}\,a - e_0\, b + γVϖ\, a',

collocated at the Chebyshev–Gauss–Lobatto points of elements [r_k, r_{k+1}] that break
where the source switches off (the base state's slope has a kink there) and ever closer to
the wall (a geometric grading down to a depth of about 2R/m, where the high orders live).
On each element the base state is smooth, so the eigenvalues converge faster than any
power of the number of points (the finite-volume operator's first-order cells damp the
radially oscillating modes: docs/stability.md §6.2).

Conditions, one row each in place of an equation: at the wall no flux, a' = 0 (U' = 0
there); at the centre regularity, a = b = 0 for m ≥ 1 and, for m = 0, a' = 0 with the
b-equation's limit (1/r)(rF)' → 2F'(0); at an element break a, a' and b continuous, b's
equation taken on the inner side (the rolling layer's perturbations move outward,
downhill). The generalised problem A x = λ B x (B the identity on the equations' rows,
zero on the conditions') is solved densely.

**The resolution test.** An eigenvalue is kept only where it appears, to ``AGREE``
relative (1e-4, else 1e-3, else 1e-2), at three resolutions (the points of every element scaled by
``LEVELS``), and only below the frequency bound :data:`FREQUENCY_FACTOR` times the
wall wave's √(βc)·m/R + 1: unresolved eigenvalues move between resolutions, and the
few collocation artefacts that do not sit at |λ| ~ 10⁵.

References
----------
docs/stability.md §6.
"""

import numpy as np
import scipy.linalg as sla

from ..errors import CaseError

__all__ = ["chebyshev", "layout", "spectral_operator", "spectral_eigenvalues", "rightmost", "LEVELS", "AGREE"]

#: Resolutions of the resolution test: the points of every element times these.
LEVELS = (1.0, 1.25, 1.5)
#: Relative agreement |λ₁ − λ₂| < AGREE (1 + |λ|) of an eigenvalue between resolutions,
#: the first of these that keeps one: the order 1 converges slowly (its summit may move,
#: a(0) ≠ 0, where the collocation asks a(0) = 0: σ = −0.18786, −0.18735, −0.18708,
#: −0.18681 at 1, 1.5, 2, 3 times the points), every other order tested to 1e-6.
AGREE = (1e-4, 1e-3, 1e-2)
#: Eigenvalues with |λ| above this many times √(βc)·m/R + 1 are collocation artefacts
#: (measured: at m = 400 and 800 a pair at |λ| ≈ 9·10⁴ and 6·10⁵ agreed between levels).
FREQUENCY_FACTOR = 50.0
#: Points per element: at least MIN_POINTS, plus POINTS_PER_ORDER · m per unit of the
#: element's length relative to R (measured: at m = 60 and c = 0.018 the oscillating
#: cluster needs about 140 points in all; 24 + 0.6 m found a lower one, −0.0925, agreed
#: at 1e-4 on three resolutions).
MIN_POINTS = 30
POINTS_PER_ORDER = 1.0
#: The wall grading stops at the depth WALL_DEPTH · R / m.
WALL_DEPTH = 2.0


def chebyshev(n, a, b):
    """The n + 1 Chebyshev–Gauss–Lobatto points of [a, b], increasing, and the differentiation matrix.

    Returns
    -------
    r : ndarray, shape (n + 1,)
    D : ndarray, shape (n + 1, n + 1)
        (D f)(r_i) = f'(r_i) exactly for polynomials f of degree ≤ n.
    """
    k = np.arange(n + 1)
    x = -np.cos(np.pi * k / n)
    weight = np.where((k == 0) | (k == n), 2.0, 1.0) * (-1.0) ** k
    X = x[:, None] - x[None, :]
    D = (weight[:, None] / weight[None, :]) / (X + np.eye(n + 1))
    D -= np.diag(D.sum(axis=1))
    return a + (x + 1) * (b - a) / 2, D * (2.0 / (b - a))


def layout(base, order, kinks=()):
    """Element breaks (0 … R) and points per element for an angular order.

    Breaks at the source's kinks inside (0, R) and at R − 0.35R·2^{-k} down to a depth of
    ``WALL_DEPTH`` R/m; the points grow with the order (:data:`POINTS_PER_ORDER`).
    """
    R = base.length
    breaks = {0.0, R, *(float(k) for k in kinks if 0 < k < R)}
    depth = 0.35 * R
    while depth > WALL_DEPTH * R / max(order, 1):
        breaks.add(R - depth)
        depth /= 2
    breaks = np.array(sorted(breaks))
    breaks = breaks[np.r_[True, np.diff(breaks) > 1e-9 * R]]
    points = [max(MIN_POINTS, int(MIN_POINTS + POINTS_PER_ORDER * order * (b - a) / R)) for a, b in zip(breaks, breaks[1:])]
    return breaks, points


def spectral_operator(case, order, breaks, points, base):
    """The collocated L_m as a dense pair (A, B) of the generalised problem A x = λ B x.

    Unknowns: a at every element's points, then b likewise (an element break is a point
    of both its elements).

    Returns
    -------
    A : ndarray, shape (2K, 2K)
    B : ndarray, shape (2K,)
        1 on the rows of equations, 0 on the rows of conditions.
    """
    if not base.radial:
        raise CaseError("method", "the spectral operator is for the disk: use method = \"cells\" in 1D")
    mat = case.material
    al, be, ga = mat.alpha, mat.beta, mat.gamma
    m2 = float(order) ** 2
    E = len(points)
    offsets = np.cumsum([0] + [n + 1 for n in points])
    K = offsets[-1]
    A = np.zeros((2 * K, 2 * K))
    B = np.zeros(2 * K)
    nodes = [chebyshev(n, breaks[e], breaks[e + 1]) for e, n in enumerate(points)]
    for e, (r, D) in enumerate(nodes):
        w = base.flux(r)
        if e == 0:
            w[0] = 0.0  # the centre
        if e == E - 1:
            w[-1] = 0.0  # the wall
        V = base.c / (ga * al) + np.abs(w) / al
        S = al * w / (base.c / ga + np.abs(w))  # U'
        S1, V1 = D @ S, D @ V  # smooth on each element
        e0 = ga * (al - np.abs(S))
        sign = np.where(w > 0, 1.0, -1.0)
        D2 = D @ D
        ia = np.arange(r.size) + offsets[e]
        ib = ia + K
        inner = np.arange(1, r.size - 1)
        rows_b = np.r_[inner, r.size - 1]  # b's equation: interior points and the outer end
        for j in inner:
            A[ia[j], ib[j]] += e0[j]
            A[ia[j], ia] -= ga * V[j] * sign[j] * D[j]
            B[ia[j]] = 1.0
        for j in rows_b:
            row = ib[j]
            A[row, ib[j]] += be * (S1[j] + S[j] / r[j]) - e0[j]
            A[row, ib] += be * S[j] * D[j]
            A[row, ia] += be * (V1[j] * D[j] + V[j] * D2[j] + V[j] * D[j] / r[j]) + ga * V[j] * sign[j] * D[j]
            A[row, ia[j]] -= be * V[j] * m2 / r[j] ** 2
            B[row] = 1.0
        if e == 0:
            if order > 0:  # regular at the centre: a(0) = b(0) = 0
                A[ia[0], ia[0]] = A[ib[0], ib[0]] = 1.0
            else:  # a'(0) = 0; b_t = 2βF'(0) − e₀b with F = U'b + Va'
                A[ia[0], ia] = D[0]
                A[ib[0], ib[0]] += 2 * be * S1[0] - e0[0]
                A[ib[0], ib] += 2 * be * S[0] * D[0]
                A[ib[0], ia] += 2 * be * (V1[0] * D[0] + V[0] * D2[0])
                B[ib[0]] = 1.0
        if e == E - 1:
            A[ia[-1], ia] = D[-1]  # the wall: no flux, a' = 0
        else:  # the break with element e + 1: a, a' and b continuous
            _, D_next = nodes[e + 1]
            ja = np.arange(points[e + 1] + 1) + offsets[e + 1]
            A[ia[-1], ia[-1]], A[ia[-1], ja[0]] = 1.0, -1.0
            A[ja[0], ia] = D[-1]
            A[ja[0], ja] -= D_next[0]
            A[ja[0] + K, ib[-1]], A[ja[0] + K, ja[0] + K] = 1.0, -1.0
    return A, B


def spectral_eigenvalues(case, order, breaks, points, base):
    """The finite eigenvalues with ω ≥ 0 of one collocation, unsorted."""
    A, B = spectral_operator(case, order, breaks, points, base)
    lam = sla.eigvals(A, np.diag(B))
    lam = lam[np.isfinite(lam)]
    return lam[lam.imag >= -1e-9 * np.maximum(1.0, np.abs(lam))]


def rightmost(case, order, base, kinks=(), levels=LEVELS, agree=AGREE):
    """The rightmost eigenvalue of L_m that the resolution test keeps.

    Returns
    -------
    lam : complex
        At the finest resolution.
    sigmas : list of float
        Its σ at each resolution, coarsest first.
    points : list of int
        The collocation points in all, per resolution.

    Raises
    ------
    CaseError
        If no eigenvalue agrees between the resolutions.
    """
    breaks, points = layout(base, order, kinks)
    sets, totals = [], []
    for scale in levels:
        n = [max(4, int(round(scale * p))) for p in points]
        sets.append(spectral_eigenvalues(case, order, breaks, n, base))
        totals.append(int(sum(n) + len(n)))
    bound = FREQUENCY_FACTOR * (np.sqrt(case.material.beta * base.c) * order / base.length + 1.0)
    fine = sets[-1]
    fine = fine[np.abs(fine) < bound]
    if order == 0:
        fine = fine[np.abs(fine) > 1e-8]  # the translation mode u + const
    for tol in agree:
        kept = [z for z in fine if all(np.abs(s - z).min() < tol * (1 + abs(z)) for s in sets[:-1])]
        if kept:
            break
    else:
        raise CaseError("orders", f"no eigenvalue of order {order} agrees between {totals} collocation points")
    lam = max(kept, key=lambda z: z.real)
    sigmas = [float(s[np.argmin(np.abs(s - lam))].real) for s in sets]
    return complex(lam), sigmas, totals
