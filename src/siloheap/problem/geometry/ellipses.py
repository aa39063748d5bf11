"""Distances to an ellipse: the closest point on it, the distance and the signed distance.

The closest point is the root of a monotone function of one variable, bracketed and
bisected until the bracket cannot be split in floating point (``ELLIPSE_MAX_ITERATIONS``).
"""

import numpy as np

from ._checks import _as_point, _as_points, _positive

__all__ = ["ellipse_closest_point", "ellipse_distance", "ellipse_signed_distance", "ELLIPSE_MAX_ITERATIONS"]

#: Default cap on the bisection steps of :func:`ellipse_closest_point`. Each
#: step halves a bracket of the root; the loop stops earlier as soon as the
#: bracket cannot be split in floating point (about 60-120 steps in practice).
ELLIPSE_MAX_ITERATIONS = 1100


def _ellipse_args(points, center, semi_axes):
    p = _as_points(points)
    c = _as_point(center, "center")
    ax = np.asarray(semi_axes, dtype=float)
    if ax.shape != (2,):
        raise ValueError(f"semi_axes: must have shape (2,) (got shape {ax.shape})")
    _positive(ax[0], "semi_axes[0]")
    _positive(ax[1], "semi_axes[1]")
    return p - c, ax


def _ellipse_root(r0, z0, z1, g, max_iterations):
    """Root s > -1 of (r0 z0/(s + r0))^2 + (z1/(s + 1))^2 = 1 by bisection (Eberly)."""
    n0 = r0 * z0
    s0 = z1 - 1.0
    s1 = np.where(g < 0, 0.0, np.hypot(n0, z1) - 1.0)
    s = 0.5 * (s0 + s1)
    active = np.flatnonzero(g != 0)
    s[g == 0] = 0.0
    for _ in range(max_iterations):
        if active.size == 0:
            break
        lo, hi = s0[active], s1[active]
        mid = 0.5 * (lo + hi)
        s[active] = mid
        f = (n0[active] / (mid + r0)) ** 2 + (z1[active] / (mid + 1.0)) ** 2 - 1.0
        s0[active] = np.where(f > 0, mid, lo)
        s1[active] = np.where(f < 0, mid, hi)
        done = (mid == lo) | (mid == hi) | (f == 0)
        active = active[~done]
    return s


def ellipse_closest_point(points, center, semi_axes, *, max_iterations=ELLIPSE_MAX_ITERATIONS):
    """Closest points on an axis-aligned ellipse curve (Eberly's robust method).

    The point is reflected into the first quadrant of the ellipse's frame, the
    major axis put first, and the parametric root equation solved by bisection
    to full floating-point accuracy; points on the axes (including the centre)
    use the closed forms.

    Parameters
    ----------
    points : array_like, shape (n, 2)
    center : array_like, shape (2,)
    semi_axes : array_like, shape (2,)
        ``(a, b)``, both > 0; the curve is ``((x-cx)/a)^2 + ((y-cy)/b)^2 = 1``.
    max_iterations : int, optional
        Cap on bisection steps (default ``ELLIPSE_MAX_ITERATIONS`` = 1100,
        enough to exhaust double precision from any bracket).

    Returns
    -------
    ndarray, shape (n, 2)
        A closest point of the curve for each point (one of them where it is not unique).
    """
    q, ax = _ellipse_args(points, center, semi_axes)
    c = _as_point(center, "center")
    major = 0 if ax[0] >= ax[1] else 1
    minor = 1 - major
    e0, e1 = ax[major], ax[minor]
    y0, y1 = np.abs(q[:, major]), np.abs(q[:, minor])
    x0 = np.empty_like(y0)
    x1 = np.empty_like(y1)

    both = (y0 > 0) & (y1 > 0)
    z0, z1 = y0[both] / e0, y1[both] / e1
    g = z0 * z0 + z1 * z1 - 1.0
    r0 = (e0 / e1) ** 2
    sbar = _ellipse_root(r0, z0, z1, g, int(max_iterations))
    x0[both] = r0 * y0[both] / (sbar + r0)
    x1[both] = y1[both] / (sbar + 1.0)

    on_minor = (y0 == 0) & (y1 > 0)
    x0[on_minor] = 0.0
    x1[on_minor] = e1

    on_major = y1 == 0
    numer = e0 * y0[on_major]
    denom = e0 * e0 - e1 * e1
    interior = numer < denom
    xde = np.where(interior, numer / (denom if denom > 0 else 1.0), 1.0)
    x0[on_major] = e0 * xde
    x1[on_major] = np.where(interior, e1 * np.sqrt(np.maximum(1.0 - xde * xde, 0.0)), 0.0)

    out = np.empty_like(q)
    out[:, major] = np.copysign(x0, q[:, major])
    out[:, minor] = np.copysign(x1, q[:, minor])
    return out + c


def ellipse_distance(points, center, semi_axes, *, max_iterations=ELLIPSE_MAX_ITERATIONS):
    """Unsigned distance from points to an axis-aligned ellipse curve.

    Parameters
    ----------
    points : array_like, shape (n, 2)
    center : array_like, shape (2,)
    semi_axes : array_like, shape (2,)
        ``(a, b)``, both > 0.
    max_iterations : int, optional
        See :func:`ellipse_closest_point`.

    Returns
    -------
    ndarray, shape (n,)
        Distance to the closest point of the curve, accurate to round-off.
    """
    p = _as_points(points)
    d = p - ellipse_closest_point(p, center, semi_axes, max_iterations=max_iterations)
    return np.hypot(d[:, 0], d[:, 1])


def ellipse_signed_distance(points, center, semi_axes, *, max_iterations=ELLIPSE_MAX_ITERATIONS):
    """Signed distance to an axis-aligned ellipse, negative inside.

    Parameters
    ----------
    points : array_like, shape (n, 2)
    center : array_like, shape (2,)
    semi_axes : array_like, shape (2,)
        ``(a, b)``, both > 0.
    max_iterations : int, optional
        See :func:`ellipse_closest_point`.

    Returns
    -------
    ndarray, shape (n,)
        ``-dist`` where ``((x-cx)/a)^2 + ((y-cy)/b)^2 < 1``, else ``+dist``.
    """
    q, ax = _ellipse_args(points, center, semi_axes)
    dist = ellipse_distance(points, center, semi_axes, max_iterations=max_iterations)
    inside = (q[:, 0] / ax[0]) ** 2 + (q[:, 1] / ax[1]) ** 2 < 1.0
    return np.where(inside, -dist, dist)
