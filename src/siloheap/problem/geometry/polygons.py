"""Polygon predicates and distances: area, simplicity, points, boxes and balls inside, distance to the boundary.

Polygons are closed: a point on the boundary, within a tolerance relative to the
polygon's size (``BOUNDARY_RTOL``), counts as inside.
"""

import numpy as np

from ._checks import _as_points, _cross

__all__ = [
    "polygon_area",
    "polygon_is_simple",
    "points_in_polygon",
    "distance_to_polygon_boundary",
    "polygon_signed_distance",
    "box_in_polygon",
    "ball_in_polygon",
    "BOUNDARY_RTOL",
]

#: Default boundary tolerance of the polygon predicates, relative to the
#: diameter of the polygon's bounding box: well above the round-off of the
#: distance computations (~1e-16 relative), far below any geometric feature.
BOUNDARY_RTOL = 1e-12


def _as_polygon(vertices):
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ValueError(f"vertices: must have shape (k, 2) with k >= 3 (got shape {v.shape})")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices: must be finite")
    return v


def _polygon_tol(tol, vertices):
    if tol is None:
        return BOUNDARY_RTOL * float(np.hypot(*np.ptp(vertices, axis=0)))
    tol = float(tol)
    if not np.isfinite(tol) or tol < 0:
        raise ValueError(f"tol: must be a non-negative finite number (got {tol!r})")
    return tol


def polygon_area(vertices):
    """Signed (shoelace) area of a polygon.

    Parameters
    ----------
    vertices : array_like, shape (k, 2)
        The vertices in order, without repeating the first.

    Returns
    -------
    float
        Positive for counter-clockwise, negative for clockwise order.
    """
    v = _as_polygon(vertices)
    w = v - v[0]  # shift for accuracy
    return 0.5 * float(np.sum(_cross(w, np.roll(w, -1, axis=0))))


def _orient(a, b, c):
    return _cross(b - a, c - a)


def _on_segment(a, b, p):
    """p collinear with [a, b]: is it within the segment's bounding box?"""
    return np.all((p >= np.minimum(a, b)) & (p <= np.maximum(a, b)), axis=-1)


def _segments_intersect(p1, p2, q1, q2):
    """Closed segments [p1, p2] and [q1, q2] (broadcast (..., 2)) share a point."""
    d1 = np.sign(_orient(q1, q2, p1))
    d2 = np.sign(_orient(q1, q2, p2))
    d3 = np.sign(_orient(p1, p2, q1))
    d4 = np.sign(_orient(p1, p2, q2))
    proper = (d1 * d2 < 0) & (d3 * d4 < 0)
    touch = (
        ((d1 == 0) & _on_segment(q1, q2, p1))
        | ((d2 == 0) & _on_segment(q1, q2, p2))
        | ((d3 == 0) & _on_segment(p1, p2, q1))
        | ((d4 == 0) & _on_segment(p1, p2, q2))
    )
    return proper | touch


def polygon_is_simple(vertices):
    """Whether a closed polygon is simple.

    Simple means: at least 3 vertices, no repeated vertex, no two
    non-adjacent edges sharing a point, and no two adjacent edges folding back
    onto each other. Predicates are evaluated in floating point.

    Parameters
    ----------
    vertices : array_like, shape (k, 2)
        The vertices in order (either orientation).

    Returns
    -------
    bool
    """
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"vertices: must have shape (k, 2) (got shape {v.shape})")
    k = v.shape[0]
    if k < 3 or not np.all(np.isfinite(v)):
        return False
    if np.unique(v, axis=0).shape[0] < k:
        return False
    a, b = v, np.roll(v, -1, axis=0)
    # Adjacent edges a_i->b_i and b_i->b_{i+1}: collinear and pointing back means overlap.
    e, f = b - a, np.roll(b - a, -1, axis=0)
    if np.any((_cross(e, f) == 0) & (np.einsum("ij,ij->i", e, f) < 0)):
        return False
    for i in range(k - 2):
        j = np.arange(i + 2, k if i > 0 else k - 1)
        if j.size and np.any(_segments_intersect(a[i], b[i], a[j], b[j])):
            return False
    return True


def _squared_distance_to_edges(p, v, cutoff=np.inf):
    """min over the polygon's edges of the squared distance from the points (n, 2).

    Only points whose distance to an edge's bounding box is below ``cutoff``
    are examined for that edge (values >= cutoff**2 may be reported as inf).
    """
    px, py = p[:, 0], p[:, 1]
    d2 = np.full(p.shape[0], np.inf)
    for a, b in zip(v, np.roll(v, -1, axis=0)):
        if np.isfinite(cutoff):
            lo, hi = np.minimum(a, b) - cutoff, np.maximum(a, b) + cutoff
            sel = np.flatnonzero((px >= lo[0]) & (px <= hi[0]) & (py >= lo[1]) & (py <= hi[1]))
            qx, qy = px[sel], py[sel]
        else:
            sel = slice(None)
            qx, qy = px, py
        ex, ey = b[0] - a[0], b[1] - a[1]
        len2 = ex * ex + ey * ey
        dx, dy = qx - a[0], qy - a[1]
        t = np.clip((dx * ex + dy * ey) / len2, 0.0, 1.0) if len2 > 0 else 0.0
        rx, ry = dx - t * ex, dy - t * ey
        d2[sel] = np.minimum(d2[sel], rx * rx + ry * ry)
    return d2


def distance_to_polygon_boundary(points, vertices):
    """Unsigned distance from points to the boundary of a polygon.

    Parameters
    ----------
    points : array_like, shape (n, 2)
    vertices : array_like, shape (k, 2)
        The polygon's vertices in order.

    Returns
    -------
    ndarray, shape (n,)
        Distance to the nearest edge.
    """
    p = _as_points(points)
    v = _as_polygon(vertices)
    return np.sqrt(_squared_distance_to_edges(p, v))


def _crossing_parity(p, v):
    """Even-odd rule: True where the points (n, 2) are inside the polygon (k, 2)."""
    inside = np.zeros(p.shape[0], dtype=bool)
    for a, b in zip(v, np.roll(v, -1, axis=0)):
        if a[1] == b[1]:
            continue  # a horizontal edge never straddles
        straddle = np.flatnonzero((a[1] > p[:, 1]) != (b[1] > p[:, 1]))
        q = p[straddle]
        x_cross = a[0] + (q[:, 1] - a[1]) * ((b[0] - a[0]) / (b[1] - a[1]))
        inside[straddle] ^= q[:, 0] < x_cross
    return inside


def points_in_polygon(points, vertices, tol=None):
    """Whether points lie in a closed polygon.

    Parameters
    ----------
    points : array_like, shape (n, 2)
    vertices : array_like, shape (k, 2)
        A simple polygon's vertices, either orientation.
    tol : float, optional
        Points within ``tol`` of the boundary count as inside. Default
        ``BOUNDARY_RTOL`` (1e-12) times the diameter of the polygon's bounding box.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    p = _as_points(points)
    v = _as_polygon(vertices)
    tol = _polygon_tol(tol, v)
    return _crossing_parity(p, v) | (_squared_distance_to_edges(p, v, cutoff=tol) <= tol * tol)


def polygon_signed_distance(points, vertices):
    """Signed distance to the boundary of a polygon, negative inside.

    Parameters
    ----------
    points : array_like, shape (n, 2)
    vertices : array_like, shape (k, 2)
        A simple polygon's vertices, either orientation.

    Returns
    -------
    ndarray, shape (n,)
        ``-dist`` inside, ``+dist`` outside (0 on the boundary).
    """
    p = _as_points(points)
    v = _as_polygon(vertices)
    d = distance_to_polygon_boundary(p, v)
    return np.where(_crossing_parity(p, v), -d, d)


def _boxes(lower, upper):
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    single = lo.ndim == 1 and hi.ndim == 1
    lo, hi = np.broadcast_arrays(np.atleast_2d(lo), np.atleast_2d(hi))
    if lo.ndim != 2 or lo.shape[1] != 2:
        raise ValueError(f"lower, upper: must have shape (2,) or (n, 2) (got shape {lo.shape})")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("lower, upper: must be finite")
    if np.any(hi < lo):
        raise ValueError("lower, upper: need lower <= upper componentwise")
    return lo, hi, single


def box_in_polygon(lower, upper, vertices, tol=None):
    """Whether closed axis-aligned boxes lie in a closed simple polygon.

    True iff the four corners and the centre lie in the closed polygon and no
    polygon edge meets the interior of the box shrunk by ``tol`` (which covers
    polygon vertices strictly inside the box). The centre test rules out boxes
    whose corners touch the boundary while the box lies outside (e.g. in the
    notch of a U-shaped polygon).

    Parameters
    ----------
    lower, upper : array_like, shape (2,) or (n, 2)
        Opposite corners of the boxes, ``lower <= upper``.
    vertices : array_like, shape (k, 2)
        The polygon.
    tol : float, optional
        Boundary tolerance; default ``BOUNDARY_RTOL`` times the polygon's
        bounding-box diameter.

    Returns
    -------
    bool or ndarray of bool, shape (n,)
        A bool for a single box.
    """
    lo, hi, single = _boxes(lower, upper)
    v = _as_polygon(vertices)
    tol = _polygon_tol(tol, v)
    n = lo.shape[0]
    corners = np.stack(
        [lo, np.stack([hi[:, 0], lo[:, 1]], axis=1), hi, np.stack([lo[:, 0], hi[:, 1]], axis=1), 0.5 * (lo + hi)],
        axis=1,
    )
    ok = points_in_polygon(corners.reshape(-1, 2), v, tol=tol).reshape(n, 5).all(axis=1)
    slo, shi = lo + tol, hi - tol
    has_interior = np.all(shi > slo, axis=1)
    for a, b in zip(v, np.roll(v, -1, axis=0)):
        d = b - a
        t_lo = np.zeros(n)
        t_hi = np.ones(n)
        for ax in range(2):
            if d[ax] == 0:
                strictly = (slo[:, ax] < a[ax]) & (a[ax] < shi[:, ax])
                t_lo = np.where(strictly, t_lo, np.inf)
            else:
                u0 = (slo[:, ax] - a[ax]) / d[ax]
                u1 = (shi[:, ax] - a[ax]) / d[ax]
                t_lo = np.maximum(t_lo, np.minimum(u0, u1))
                t_hi = np.minimum(t_hi, np.maximum(u0, u1))
        # The open box meets the closed segment iff the open parameter interval meets [0, 1].
        crosses = has_interior & (t_lo < t_hi)
        ok &= ~crosses
    return bool(ok[0]) if single else ok


def ball_in_polygon(center, radius, vertices, tol=None):
    """Whether closed disks lie in a closed simple polygon.

    Parameters
    ----------
    center : array_like, shape (2,) or (n, 2)
        Centres.
    radius : float or array_like, shape (n,)
        Radii, >= 0.
    vertices : array_like, shape (k, 2)
        The polygon.
    tol : float, optional
        Boundary tolerance; default ``BOUNDARY_RTOL`` times the polygon's
        bounding-box diameter.

    Returns
    -------
    bool or ndarray of bool, shape (n,)
        Centre in the polygon and distance to the boundary >= radius - tol.
        A bool for a single centre.
    """
    c = np.asarray(center, dtype=float)
    single = c.ndim == 1
    c = _as_points(np.atleast_2d(c), "center")
    r = np.broadcast_to(np.asarray(radius, dtype=float), (c.shape[0],))
    if not np.all(np.isfinite(r)) or np.any(r < 0):
        raise ValueError(f"radius: must be non-negative and finite (got {radius!r})")
    v = _as_polygon(vertices)
    tol = _polygon_tol(tol, v)
    ok = points_in_polygon(c, v, tol=tol) & (distance_to_polygon_boundary(c, v) >= r - tol)
    return bool(ok[0]) if single else ok
