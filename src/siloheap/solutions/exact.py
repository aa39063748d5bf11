r"""Exact similarity solutions (docs/method.md §2–§3).

All of them come from the flux w = V∇U = ∇ψ of the Neumann problem
−Δψ = (f − c)/β, with c the mean of f, through

.. math::

    V = \frac{c}{\gamma\alpha} + \frac{|w|}{\alpha}, \qquad
    \nabla U = \frac{w}{V} = \frac{\alpha\, w}{c/\gamma + |w|} .

* 1D, Ω = (0, L), any source: w(x) = G(x)/β with F(x) = ∫_0^x f and
  G(x) = (x/L) F(L) − F(x);
* a disk of radius R with a source radially symmetric about its centre:
  w = ψ_r(r) = −(M(r)/(2π) − c r²/2)/(β r), M(r) the mass poured inside radius r.

U is the integral of its slope, computed by composite Gauss–Legendre quadrature on
panels that break at every kink of the slope (where the source switches on or off,
at point sources, and where w changes sign), so it is exact to round-off for the
piecewise-linear G of box sources and to quadrature accuracy otherwise.
Example 1 (1D point source) and Example 2 (point source at the centre of a disk)
are also given in closed form; the tests compare them with the general formulas.

References
----------
Finzi Vita, MASCOT 2015, §2 (Examples 1 and 2); docs/method.md §3.
"""

import numpy as np

from ..errors import CaseError
from ..problem.domains import Disk, Interval
from ..results import SimilarityResult

__all__ = [
    "flux_1d",
    "similarity_1d",
    "similarity_radial",
    "example1",
    "example2",
    "integrate_slope",
    "exact_at",
    "exact_similarity",
]

#: Gauss–Legendre points per panel of the profile quadrature.
GAUSS_POINTS = 16
#: Panels the profile quadrature uses at least over the whole domain.
MIN_PANELS = 1024


def _profile(w, c, material):
    """V and U' from the flux w (any shape), with U' = ±α where |w| = ∞."""
    a, g = material.alpha, material.gamma
    aw = np.abs(w)
    V = c / (g * a) + aw / a
    with np.errstate(invalid="ignore"):
        slope = np.where(np.isinf(w), np.sign(w) * a, a * w / (c / g + aw))
    return V, slope


def integrate_slope(slope, a, b, x, breakpoints=(), flux=None):
    """∫_a^x slope(s) ds at the points x, accurately for a piecewise-smooth slope.

    Parameters
    ----------
    slope : callable
        Vectorised slope, (k,) → (k,).
    a, b : float
        The domain [a, b].
    x : ndarray, shape (n,)
        Evaluation points in [a, b].
    breakpoints : array_like
        Abscissae where the slope is not smooth.
    flux : callable, optional
        Where given, its sign changes (kinks of |w|) are located by bisection and
        added to the breakpoints.

    Returns
    -------
    ndarray, shape (n,)
    """
    x = np.asarray(x, dtype=float)
    bp = np.asarray(breakpoints, dtype=float).reshape(-1)
    knots = np.unique(np.concatenate([np.linspace(a, b, MIN_PANELS + 1), x, bp[(bp > a) & (bp < b)]]))
    if flux is not None:
        knots = np.unique(np.concatenate([knots, _sign_changes(flux, knots)]))
    nodes, weights = np.polynomial.legendre.leggauss(GAUSS_POINTS)
    lo, hi = knots[:-1], knots[1:]
    q = 0.5 * (lo + hi)[:, None] + 0.5 * (hi - lo)[:, None] * nodes
    pieces = (0.5 * (hi - lo)[:, None] * weights * slope(q.ravel()).reshape(q.shape)).sum(axis=1)
    total = np.concatenate([[0.0], np.cumsum(pieces)])
    return total[np.searchsorted(knots, x)]


def _sign_changes(func, knots):
    """Roots of func between successive knots where it changes sign (interior points)."""
    from scipy.optimize import brentq

    # Evaluate just inside each panel, so that jumps at the knots are not mistaken
    # for roots.
    lo, hi = knots[:-1], knots[1:]
    eps = 1e-9 * (hi - lo)
    fa, fb = func(lo + eps), func(hi - eps)
    roots = [
        brentq(func, a + e, b - e, xtol=1e-15, rtol=4 * np.finfo(float).eps)
        for a, b, e, p, q in zip(lo, hi, eps, fa, fb)
        if p * q < 0
    ]
    return np.array(roots)


def flux_1d(source, length, beta):
    """The 1D flux w(x) = G(x)/β and the mean intensity c.

    Returns
    -------
    w : callable, (n,) → (n,)
    c : float
    """
    total = float(source.cumulative(np.array([length]))[0])
    c = total / length

    def w(x):
        x = np.asarray(x, dtype=float)
        flat = x.reshape(-1)
        return ((flat * c - source.cumulative(flat)) / beta).reshape(x.shape)

    return w, c


def similarity_1d(source, length, material, x):
    """Exact similarity solution on (0, L) for any (1D) source.

    Parameters
    ----------
    source : siloheap.sources.Source
    length : float
    material : siloheap.material.Material
    x : ndarray, shape (n,)
        Points of [0, L].

    Returns
    -------
    U : ndarray, shape (n,)
        Normalised so that its minimum over x is 0.
    V : ndarray, shape (n,)
    c : float
    """
    w, c = flux_1d(source, length, material.beta)
    V, _ = _profile(w(x), c, material)
    U = integrate_slope(lambda s: _profile(w(s), c, material)[1], 0.0, length, x, source.breakpoints(), flux=w)
    return U - U.min(), V, c


def similarity_radial(source, radius, center, material, r):
    """Exact similarity solution on a disk for a source radially symmetric about its centre.

    Parameters
    ----------
    source : siloheap.sources.Source
    radius : float
    center : array_like, shape (2,)
    material : siloheap.material.Material
    r : ndarray, shape (n,)
        Distances from the centre, in [0, R].

    Returns
    -------
    U : ndarray, shape (n,)
        Normalised so that its minimum over r is 0.
    V : ndarray, shape (n,)
        Infinite at r = 0 for a point source there (Example 2).
    c : float
    """
    r = np.asarray(r, dtype=float)
    beta = material.beta
    c = float(source.radial_mass(np.array([radius]), center)[0]) / (np.pi * radius**2)
    central_mass = float(source.radial_mass(np.array([np.finfo(float).tiny]), center)[0])

    def w(s):
        s = np.asarray(s, dtype=float)
        flat = s.reshape(-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = -(source.radial_mass(flat, center) / (2 * np.pi) - c * flat**2 / 2) / (beta * flat)
        return np.where(flat > 0, out, -np.inf if central_mass > 0 else 0.0).reshape(s.shape)

    V, _ = _profile(w(r), c, material)
    breakpoints = source.radial_breakpoints()
    U = integrate_slope(lambda s: _profile(w(s), c, material)[1], 0.0, radius, r, breakpoints, flux=w)
    return U - U.min(), V, c


def example1(x, length, material):
    """Example 1: f = δ at L/2 on (0, L), in its correct general form.

    V(x) = 1/(γαL) + min(x, L − x)/(αβL), and for x ≤ L/2
    U(x) = α(x − (β/γ) log(1 + γx/β)), mirrored for x > L/2. (The paper's
    (αγ/β)(x − log(1 + x)) agrees only when β = γ.)

    Returns
    -------
    U, V : ndarray, shape (n,)
        U normalised to min 0 over x.
    """
    a, b, g = material.alpha, material.beta, material.gamma
    x = np.asarray(x, dtype=float)
    d = np.minimum(x, length - x)
    V = 1.0 / (g * a * length) + d / (a * b * length)
    U = a * (d - (b / g) * np.log1p(g * d / b))
    return U - U.min(), V


def example2(r, radius, material):
    """Example 2: f = δ at the centre of a disk of radius R.

    c = 1/(πR²), V(r) = (c/(γα))(1 + γ(R² − r²)/(2βr)),
    U_r(r) = −α(R² − r²)/(R² − r² + 2βr/γ); U is integrated exactly in closed form.

    Returns
    -------
    U, V : ndarray, shape (n,)
        U normalised to min 0 over r (its minimum is at the wall), V = ∞ at r = 0.
    """
    a, b, g = material.alpha, material.beta, material.gamma
    r = np.asarray(r, dtype=float)
    R = radius
    c = 1.0 / (np.pi * R**2)
    with np.errstate(divide="ignore"):
        V = (c / (g * a)) * (1.0 + g * (R**2 - r**2) / (2 * b * np.where(r > 0, r, 0.0)))
    # U_r = −α (1 − (2βr/γ) / (R² − r² + 2βr/γ)); with k = β/γ the denominator is
    # (R² + k²) − (r − k)², and ∫ 2kr / ((R² + k²) − (r − k)²) dr has a closed form.
    k = b / g
    s = np.sqrt(R**2 + k**2)

    def primitive(q):
        # ∫_0^q U_r dr
        p = q - k
        # ∫ 2k r / (s² − p²) dr with r = p + k:
        #   = k [ −log|s² − p²| + (k/s) log((s + p)/(s − p)) ]
        term = k * (-np.log(s**2 - p**2) + (k / s) * np.log((s + p) / (s - p)))
        p0 = -k
        term0 = k * (-np.log(s**2 - p0**2) + (k / s) * np.log((s + p0) / (s - p0)))
        return -a * (q - (term - term0))

    U = primitive(r)
    return U - U.min(), V


def exact_at(case, points):
    """The exact similarity solution of a case at given points.

    Available for an interval (any source) and for a disk with a source radially
    symmetric about the disk's centre (uniform; balls and points at the centre).

    Parameters
    ----------
    case : siloheap.case.Case
    points : ndarray, shape (n, d)

    Returns
    -------
    U : ndarray, shape (n,)
        Normalised so that its minimum over the points is 0.
    V : ndarray, shape (n,)
    c : float

    Raises
    ------
    CaseError
        When no closed form is known for the case.
    """
    silo = case.silo
    if isinstance(silo, Interval):
        return similarity_1d(case.source, silo.length, case.material, points[:, 0])
    if isinstance(silo, Disk):
        center = np.array(silo.center)
        r = np.linalg.norm(points - center, axis=1)
        return similarity_radial(case.source, silo.radius, center, case.material, r)
    raise _no_closed_form(silo)


def _no_closed_form(silo):
    return CaseError(
        "method", f"no exact similarity solution is known for a {silo.kind} silo; use the finite elements (fe)"
    )


def exact_similarity(case):
    """The exact similarity solution of a case, at the nodes of its finite-element mesh.

    See :func:`exact_at` for the cases that have one.

    Returns
    -------
    siloheap.results.SimilarityResult
    """
    from ..discretisations.mesh import mesh_silo

    if not isinstance(case.silo, (Interval, Disk)):
        raise _no_closed_form(case.silo)  # before meshing
    mesh = mesh_silo(case.silo, case.h)
    points = mesh.points.copy()
    U, V, c = exact_at(case, points)
    return SimilarityResult(
        points=points, U=U, V=V, c=c, cells=mesh.cells.copy(), meta={"method": "exact", "case": case.to_dict()}
    )
