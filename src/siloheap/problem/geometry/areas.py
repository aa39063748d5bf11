"""Exact areas of disks and ellipses cut by axis-aligned rectangles (the grid's cell means of a ball).

Vectorised over the rectangles; the area of the unit disk in a rectangle is a sum of
integrals of the half-chord √(1 − t²) between the abscissae where the disk's boundary
crosses the rectangle's sides, each in closed form.
"""

import numpy as np

from ._checks import _as_point, _positive

__all__ = ["disk_rectangle_area", "ellipse_rectangle_area"]


def _half_chord(t):
    """s(t) = sqrt(1 - t^2) for the unit circle, clipped to 0 outside [-1, 1]."""
    return np.sqrt(np.maximum((1.0 - t) * (1.0 + t), 0.0))


def _arc_integral(t0, t1):
    """Integral of sqrt(1 - t^2) over [t0, t1] with -1 <= t0 <= t1 <= 1.

    Uses (t s + asin t)/2 with both differences rewritten so that they carry a
    factor (t1 - t0): the absolute error is a few ulps of (t1 - t0), also for
    tiny intervals.
    """
    s0, s1 = _half_chord(t0), _half_chord(t1)
    dt = t1 - t0
    ssum = s0 + s1
    tsum = t0 + t1
    # ssum == 0 only if t0, t1 in {-1, 1}; then dt == 0 or tsum == 0 and q == 0 is exact.
    q = tsum * tsum / (2.0 * np.where(ssum > 0, ssum, 1.0))
    q = np.where(ssum > 0, q, 0.0)
    half = 0.5 * ssum
    ts_diff = dt * (half - q)  # t1 s1 - t0 s0
    sin_diff = dt * (half + q)  # sin(asin t1 - asin t0) = t1 s0 - t0 s1
    cos_diff = s0 * s1 + t0 * t1  # cos(asin t1 - asin t0)
    return 0.5 * (ts_diff + np.arctan2(sin_diff, cos_diff))


def _unit_disk_rectangle_area(x0, x1, y0, y1):
    """Area of the unit disk cut by [x0, x1] x [y0, y1] (1-d arrays, x0 <= x1, y0 <= y1)."""
    area = np.zeros(x0.shape)
    # Cheap exact classification first: most grid cells are entirely inside or outside.
    nx = np.clip(0.0, x0, x1)
    ny = np.clip(0.0, y0, y1)
    outside = nx * nx + ny * ny >= 1.0
    fx = np.maximum(x0 * x0, x1 * x1)
    fy = np.maximum(y0 * y0, y1 * y1)
    inside = fx + fy <= 1.0
    area[inside] = ((x1 - x0) * (y1 - y0))[inside]
    cut = np.flatnonzero(~inside & ~outside)
    if cut.size == 0:
        return area
    x0, x1, y0, y1 = x0[cut], x1[cut], y0[cut], y1[cut]
    a = np.clip(x0, -1.0, 1.0)
    b = np.clip(x1, -1.0, 1.0)
    w0 = _half_chord(y0)  # abscissae where s(t) = |y0|
    w1 = _half_chord(y1)
    breaks = np.stack([a, b, -w0, w0, -w1, w1], axis=-1)
    breaks = np.clip(breaks, a[:, None], b[:, None])
    breaks.sort(axis=-1)
    part = np.zeros(cut.size)
    for j in range(breaks.shape[1] - 1):
        t0, t1 = breaks[:, j], breaks[:, j + 1]
        sm = _half_chord(0.5 * (t0 + t1))
        # On each piece the upper end of the chord is y1 or s(t), the lower end y0 or -s(t),
        # and the sign of the chord length is constant (its zeros are breakpoints).
        upper_arc = sm < y1
        lower_arc = -sm > y0
        chord = np.where(upper_arc, sm, y1) - np.where(lower_arc, -sm, y0)
        const = np.where(upper_arc, 0.0, y1) - np.where(lower_arc, 0.0, y0)
        n_arcs = upper_arc.astype(float) + lower_arc.astype(float)
        piece = const * (t1 - t0) + n_arcs * _arc_integral(t0, t1)
        part += np.where(chord > 0, np.maximum(piece, 0.0), 0.0)
    area[cut] = part
    return area


def _rectangles(x0, x1, y0, y1):
    x0, x1, y0, y1 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x0, x1, y0, y1)))
    if not (
        np.all(np.isfinite(x0)) and np.all(np.isfinite(x1)) and np.all(np.isfinite(y0)) and np.all(np.isfinite(y1))
    ):
        raise ValueError("rectangle bounds: must be finite")
    if np.any(x1 < x0) or np.any(y1 < y0):
        raise ValueError("rectangle bounds: need x0 <= x1 and y0 <= y1 for every rectangle")
    return x0, x1, y0, y1


def disk_rectangle_area(center, radius, x0, x1, y0, y1):
    """Exact area of a disk intersected with axis-aligned rectangles.

    Integrates the chord length of the disk inside each rectangle in closed
    form, piece by piece between the abscissae where the circle crosses the
    rectangle's horizontal sides. Rectangles entirely inside or outside the
    disk are recognised first and cost almost nothing.

    Parameters
    ----------
    center : array_like, shape (2,)
        Centre of the disk.
    radius : float
        Radius of the disk, > 0.
    x0, x1, y0, y1 : array_like
        Bounds of the rectangles ``[x0, x1] x [y0, y1]``; broadcast together
        to a common shape ``S``; ``x0 <= x1`` and ``y0 <= y1``.

    Returns
    -------
    ndarray, shape S
        Area of ``{|p - center| <= radius} ∩ [x0, x1] x [y0, y1]``, exact up to
        an absolute round-off of a few ulps of ``radius * (x1 - x0)``.

    Raises
    ------
    ValueError
        If the radius is not positive, or a rectangle has ``x1 < x0`` or ``y1 < y0``.
    """
    c = _as_point(center, "center")
    r = _positive(radius, "radius")
    x0, x1, y0, y1 = _rectangles(x0, x1, y0, y1)
    shape = x0.shape
    unit = _unit_disk_rectangle_area(
        ((x0 - c[0]) / r).ravel(), ((x1 - c[0]) / r).ravel(), ((y0 - c[1]) / r).ravel(), ((y1 - c[1]) / r).ravel()
    )
    return (r * r * unit).reshape(shape)


def ellipse_rectangle_area(center, semi_axes, x0, x1, y0, y1):
    """Exact area of an axis-aligned ellipse intersected with axis-aligned rectangles.

    The affine map ``(x, y) -> ((x - cx)/a, (y - cy)/b)`` sends the ellipse to
    the unit disk and rectangles to rectangles; areas scale by ``a * b``.

    Parameters
    ----------
    center : array_like, shape (2,)
        Centre ``(cx, cy)`` of the ellipse ``((x-cx)/a)^2 + ((y-cy)/b)^2 <= 1``.
    semi_axes : array_like, shape (2,)
        Semi-axes ``(a, b)``, both > 0.
    x0, x1, y0, y1 : array_like
        Bounds of the rectangles, broadcast together to a common shape ``S``.

    Returns
    -------
    ndarray, shape S
        Area of the ellipse inside each rectangle, exact to round-off.

    Raises
    ------
    ValueError
        If a semi-axis is not positive or a rectangle is inverted.
    """
    c = _as_point(center, "center")
    ax = np.asarray(semi_axes, dtype=float)
    if ax.shape != (2,):
        raise ValueError(f"semi_axes: must have shape (2,) (got shape {ax.shape})")
    a = _positive(ax[0], "semi_axes[0]")
    b = _positive(ax[1], "semi_axes[1]")
    x0, x1, y0, y1 = _rectangles(x0, x1, y0, y1)
    shape = x0.shape
    unit = _unit_disk_rectangle_area(
        ((x0 - c[0]) / a).ravel(), ((x1 - c[0]) / a).ravel(), ((y0 - c[1]) / b).ravel(), ((y1 - c[1]) / b).ravel()
    )
    return (a * b * unit).reshape(shape)
