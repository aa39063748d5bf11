"""Exact and accurate planar geometry primitives for sources and silo shapes.

The module's one job is planar geometry, vectorised with numpy over the first
axis: exact areas of disks and ellipses cut by axis-aligned rectangles, P1 load
moments of triangles clipped by a level-set region, polygon predicates and
distances, and distances to an ellipse.

Conventions
-----------
Points are arrays of shape ``(n, 2)``. Level sets are negative inside their
region. Regions and polygons are closed where a predicate says so (a point on
the boundary counts as inside).
"""

import numpy as np

__all__ = [
    "disk_rectangle_area",
    "ellipse_rectangle_area",
    "clipped_triangle_moments",
    "ball_level_set",
    "box_level_set",
    "ball_classify",
    "box_classify",
    "triangle_areas",
    "point_triangle_distance",
    "polygon_area",
    "polygon_is_simple",
    "points_in_polygon",
    "distance_to_polygon_boundary",
    "polygon_signed_distance",
    "box_in_polygon",
    "ball_in_polygon",
    "ellipse_closest_point",
    "ellipse_distance",
    "ellipse_signed_distance",
    "BOUNDARY_RTOL",
    "INSIDE",
    "OUTSIDE",
    "CUT",
    "CLIP_ZERO_RTOL",
    "ELLIPSE_MAX_ITERATIONS",
]

#: Default boundary tolerance of the polygon predicates, relative to the
#: diameter of the polygon's bounding box: well above the round-off of the
#: distance computations (~1e-16 relative), far below any geometric feature.
BOUNDARY_RTOL = 1e-12

#: Classification labels of triangles against a region (see
#: :func:`clipped_triangle_moments`).
INSIDE, OUTSIDE, CUT = 1, -1, 0

#: Default relative tolerance below which level-set values at the vertices of
#: a sub-triangle are taken as 0 (on the boundary) by
#: :func:`clipped_triangle_moments`, relative to the sub-triangle's largest
#: coordinate or diameter: a few hundred ulps, the round-off of evaluating a
#: signed distance at a mesh node that lies on the boundary.
CLIP_ZERO_RTOL = 1e-13

#: Default cap on the bisection steps of :func:`ellipse_closest_point`. Each
#: step halves a bracket of the root; the loop stops earlier as soon as the
#: bracket cannot be split in floating point (about 60-120 steps in practice).
ELLIPSE_MAX_ITERATIONS = 1100


# --------------------------------------------------------------------------
# argument checks
# --------------------------------------------------------------------------


def _as_points(points, name="points"):
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name}: must have shape (n, 2) (got shape {pts.shape})")
    return pts


def _as_point(point, name):
    p = np.asarray(point, dtype=float)
    if p.shape != (2,):
        raise ValueError(f"{name}: must have shape (2,) (got shape {p.shape})")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: must be finite (got {p})")
    return p


def _positive(value, name):
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name}: must be a positive finite number (got {value!r})")
    return v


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


def _cross(u, v):
    """z-component of u x v for arrays of shape (..., 2)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


# --------------------------------------------------------------------------
# (a), (b) disk and ellipse cut by rectangles
# --------------------------------------------------------------------------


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


# --------------------------------------------------------------------------
# (c) triangles clipped by a level-set region
# --------------------------------------------------------------------------


def _as_triangles(vertices, name="vertices"):
    tri = np.asarray(vertices, dtype=float)
    if tri.ndim != 3 or tri.shape[1:] != (3, 2):
        raise ValueError(f"{name}: must have shape (m, 3, 2) (got shape {tri.shape})")
    if not np.all(np.isfinite(tri)):
        raise ValueError(f"{name}: must be finite")
    return tri


def triangle_areas(vertices):
    """Unsigned areas of triangles.

    Parameters
    ----------
    vertices : array_like, shape (m, 3, 2)
        The triangles' vertices.

    Returns
    -------
    ndarray, shape (m,)
        ``|det(v1 - v0, v2 - v0)| / 2``.
    """
    tri = _as_triangles(vertices)
    return 0.5 * np.abs(_cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))


def _segment_distance(points, a, b):
    """Distance from points (..., 2) to segments [a, b] (broadcasting (..., 2))."""
    d = b - a
    w = points - a
    dd = np.einsum("...i,...i->...", d, d)
    t = np.einsum("...i,...i->...", w, d) / np.where(dd > 0, dd, 1.0)
    t = np.clip(np.where(dd > 0, t, 0.0), 0.0, 1.0)
    diff = w - t[..., None] * d
    return np.hypot(diff[..., 0], diff[..., 1])


def point_triangle_distance(point, vertices):
    """Euclidean distance from one point to each of m (closed, filled) triangles.

    Parameters
    ----------
    point : array_like, shape (2,)
        The point.
    vertices : array_like, shape (m, 3, 2)
        The triangles' vertices, either orientation.

    Returns
    -------
    ndarray, shape (m,)
        0 where the point lies in the triangle, else the distance to its nearest edge.
    """
    p = _as_point(point, "point")
    tri = _as_triangles(vertices)
    e = np.roll(tri, -1, axis=1) - tri  # edges v_i -> v_{i+1}
    side = _cross(e, p - tri)  # (m, 3)
    inside = np.all(side >= 0, axis=1) | np.all(side <= 0, axis=1)
    dist = _segment_distance(p, tri, np.roll(tri, -1, axis=1)).min(axis=1)
    return np.where(inside, 0.0, dist)


def ball_level_set(center, radius):
    """Signed distance to a disk, as a level-set callable.

    Parameters
    ----------
    center : array_like, shape (2,)
        Centre of the disk.
    radius : float
        Radius, > 0.

    Returns
    -------
    callable
        ``phi(points)`` with points of shape (k, 2), returning shape (k,):
        ``|p - center| - radius`` (negative inside; Lipschitz constant 1).
    """
    c = _as_point(center, "center")
    r = _positive(radius, "radius")

    def phi(points):
        d = _as_points(points) - c
        return np.hypot(d[:, 0], d[:, 1]) - r

    return phi


def _as_box(lower, upper):
    lo = _as_point(lower, "lower")
    hi = _as_point(upper, "upper")
    if np.any(hi <= lo):
        raise ValueError(f"box: need lower < upper in every coordinate (got lower={lo}, upper={hi})")
    return lo, hi


def box_level_set(lower, upper):
    """Signed distance to an axis-aligned box, as a level-set callable.

    Parameters
    ----------
    lower, upper : array_like, shape (2,)
        Opposite corners of the box, ``lower < upper`` componentwise.

    Returns
    -------
    callable
        ``phi(points)`` with points of shape (k, 2), returning shape (k,): the
        exact signed Euclidean distance to the box boundary, ``|max(q, 0)| +
        min(max_i q_i, 0)`` with ``q = |p - c| - half``. Negative inside,
        Lipschitz constant 1.
    """
    lo, hi = _as_box(lower, upper)
    c = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)

    def phi(points):
        q = np.abs(_as_points(points) - c) - half
        qp = np.maximum(q, 0.0)
        return np.hypot(qp[:, 0], qp[:, 1]) + np.minimum(q.max(axis=1), 0.0)

    return phi


def ball_classify(center, radius):
    """Exact classification of triangles against a closed disk.

    Parameters
    ----------
    center : array_like, shape (2,)
        Centre of the disk.
    radius : float
        Radius, > 0.

    Returns
    -------
    callable
        ``classify(vertices)`` with vertices of shape (m, 3, 2), returning an
        int array (m,): ``INSIDE`` (+1) if all three vertices lie in the disk
        (the disk is convex, so the triangle does), ``OUTSIDE`` (-1) if the
        distance from the centre to the triangle is >= radius (interiors
        disjoint), else ``CUT`` (0).
    """
    c = _as_point(center, "center")
    r = _positive(radius, "radius")

    def classify(vertices):
        tri = _as_triangles(vertices)
        d = tri - c
        inside = np.all(np.hypot(d[..., 0], d[..., 1]) <= r, axis=1)
        outside = point_triangle_distance(c, tri) >= r
        return np.where(inside, INSIDE, np.where(outside, OUTSIDE, CUT))

    return classify


def box_classify(lower, upper):
    """Exact classification of triangles against an axis-aligned box.

    Parameters
    ----------
    lower, upper : array_like, shape (2,)
        Opposite corners of the box, ``lower < upper``.

    Returns
    -------
    callable
        ``classify(vertices)`` with vertices of shape (m, 3, 2), returning an
        int array (m,): ``INSIDE`` (+1) if all vertices lie in the closed box,
        ``OUTSIDE`` (-1) if triangle and box have disjoint interiors (a
        separating axis exists among the two box axes and the three edge
        normals: both are convex, so this test is exact), else ``CUT`` (0).
    """
    lo, hi = _as_box(lower, upper)
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])

    def classify(vertices):
        tri = _as_triangles(vertices)
        inside = np.all((tri >= lo) & (tri <= hi), axis=(1, 2))
        separated = np.any(tri.max(axis=1) <= lo, axis=1) | np.any(tri.min(axis=1) >= hi, axis=1)
        for i in range(3):
            a, b, opp = tri[:, i], tri[:, (i + 1) % 3], tri[:, (i + 2) % 3]
            e = b - a
            s_opp = _cross(e, opp - a)  # the triangle lies on this side of the edge line
            s_box = _cross(e[:, None, :], corners[None, :, :] - a[:, None, :])  # (m, 4)
            sep = np.where(s_opp > 0, np.all(s_box <= 0, axis=1), np.all(s_box >= 0, axis=1))
            separated |= sep & (s_opp != 0)
        return np.where(inside, INSIDE, np.where(separated, OUTSIDE, CUT))

    return classify


def _default_classify(tri, level_set):
    """Classify triangles (n, 3, 2) for a level set with Lipschitz constant <= 1.

    At a sample point q of a triangle T, every point of T lies within
    R(q) = max_j |q - v_j| of q, so phi(q) < -R(q) proves T inside and
    phi(q) > R(q) proves T outside. The samples are the vertices and the centroid.

    Returns the labels (n,) and the values (n, 4) at the vertices and the centroid.
    """
    n = tri.shape[0]
    cen = tri.mean(axis=1)
    samples = np.concatenate([tri, cen[:, None, :]], axis=1)  # (n, 4, 2)
    values = np.asarray(level_set(samples.reshape(-1, 2)), dtype=float).reshape(n, 4)
    diff = samples[:, :, None, :] - tri[:, None, :, :]  # (n, 4, 3, 2)
    reach = np.hypot(diff[..., 0], diff[..., 1]).max(axis=2)  # (n, 4)
    inside = np.any(values < -reach, axis=1)
    outside = np.any(values > reach, axis=1)
    labels = np.where(inside, INSIDE, np.where(outside, OUTSIDE, CUT))
    return labels, values


def _clip_linear(tri, phi, phi_centroid, zero_tol):
    """Area and centroid of {linear interpolant of phi < 0} in each triangle.

    Parameters: tri (n, 3, 2), vertex values phi (n, 3), centroid values
    phi_centroid (n,), relative zero tolerance. Returns area (n,), centroid (n, 2).

    Vertex values within ``zero_tol * scale`` of 0 (scale: the triangle's
    largest coordinate or diameter) are round-off and set to 0. If the vertex
    values take both strict signs, the piece is a triangle at the one negative
    vertex or the whole triangle minus a triangle at the one positive vertex.
    Otherwise the interpolant does not separate the vertices and the sign at
    the centroid decides between the whole triangle and nothing (this handles
    triangles whose vertices all lie on the boundary, e.g. at a box corner).
    """
    area_full = 0.5 * np.abs(_cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    cen_full = tri.mean(axis=1)
    extent = np.maximum(np.abs(tri).max(axis=(1, 2)), np.ptp(tri, axis=1).max(axis=1))
    phi = np.where(np.abs(phi) <= zero_tol * extent[:, None], 0.0, phi)
    neg = phi < 0
    pos = phi > 0
    mixed = neg.any(axis=1) & pos.any(axis=1)
    count = neg.sum(axis=1)
    # The "odd" vertex: the negative one when count == 1, the non-negative one when count == 2.
    odd = np.where(count == 1, np.argmax(neg, axis=1), np.argmax(~neg, axis=1))
    rows = np.arange(tri.shape[0])
    i, j, k = odd, (odd + 1) % 3, (odd + 2) % 3
    vi, vj, vk = tri[rows, i], tri[rows, j], tri[rows, k]
    fi, fj, fk = phi[rows, i], phi[rows, j], phi[rows, k]
    # In mixed triangles fi is < 0 and fj, fk >= 0 or the reverse, so fi - f != 0.
    tij = np.where(mixed, fi / np.where(mixed, fi - fj, 1.0), 0.0)
    tik = np.where(mixed, fi / np.where(mixed, fi - fk, 1.0), 0.0)
    pij = vi + tij[:, None] * (vj - vi)
    pik = vi + tik[:, None] * (vk - vi)
    area_small = tij * tik * area_full
    cen_small = (vi + pij + pik) / 3.0
    full = ~mixed & (phi_centroid < 0)
    area = np.select(
        [full, mixed & (count == 1), mixed & (count == 2)], [area_full, area_small, area_full - area_small], 0.0
    )
    area = np.maximum(area, 0.0)
    moment = np.where(
        (count == 2)[:, None],
        area_full[:, None] * cen_full - area_small[:, None] * cen_small,
        area_small[:, None] * cen_small,
    )
    moment = np.where(full[:, None], area_full[:, None] * cen_full, moment)
    cen = np.where(area[:, None] > 0, moment / np.where(area > 0, area, 1.0)[:, None], cen_full)
    return area, cen


def _subdivide(tri):
    """Split triangles (n, 3, 2) into 4 each by their edge midpoints: shape (4n, 3, 2)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
    children = np.stack(
        [
            np.stack([a, ab, ca], axis=1),
            np.stack([ab, b, bc], axis=1),
            np.stack([ca, bc, c], axis=1),
            np.stack([ab, bc, ca], axis=1),
        ],
        axis=1,
    )
    return children.reshape(-1, 3, 2)


def clipped_triangle_moments(vertices, level_set, *, levels=4, classify=None, zero_rtol=CLIP_ZERO_RTOL):
    """P1 moments of triangles clipped by a region given by a level set.

    ``moments[k, i] = ∫_{T_k ∩ R} λ_i dx`` with ``R = {level_set < 0}`` and
    ``λ_i`` the barycentric coordinates of triangle ``T_k``; the row sums are
    the areas of ``T_k ∩ R``. This is the P1 load vector of the indicator of R.

    Every triangle is classified inside / outside / cut. Inside (sub-)triangles
    contribute ``area * λ(centroid)`` (exact: λ is linear), outside ones nothing.
    Cut triangles are split into 4 by their edge midpoints and the children are
    re-classified, ``levels`` times, so that only cut children are refined
    (work ~ 2^levels per cut triangle for a smooth boundary). At the last level
    each remaining cut sub-triangle is clipped exactly by the zero line of the
    linear interpolant of the level set at its vertices; where the vertex
    values do not take both signs (e.g. all vertices on the boundary), the
    sign at the centroid decides between all and nothing. For a level set that
    is linear on each cut sub-triangle (a half-plane, a box with edges on mesh
    lines) the result is exact to round-off; for a smooth boundary the area
    error is O(h^2 4^-levels), h the mesh size.

    Parameters
    ----------
    vertices : array_like, shape (m, 3, 2)
        The triangles.
    level_set : callable
        ``level_set(points)`` with points (k, 2) returns (k,) values, negative
        inside R.
    levels : int, optional
        Number of refinement levels of cut triangles, >= 0 (default 4).
    classify : callable, optional
        ``classify(vertices)`` with vertices (n, 3, 2) returns ints (n,):
        ``INSIDE`` (+1) if the triangle certainly lies in R, ``OUTSIDE`` (-1) if
        certainly outside (up to a null set), ``CUT`` (0) otherwise. The default
        assumes that the level set is Lipschitz with constant <= 1 (a signed
        distance or a max/min of signed distances): a triangle is inside
        (outside) if at a vertex or at the centroid ``phi < -R`` (``phi > R``)
        where R is the largest distance from that point to the triangle's
        vertices. Callers with other level sets must pass ``classify``
        (see :func:`ball_classify`, :func:`box_classify`).
    zero_rtol : float, optional
        Vertex values of a final-level sub-triangle within ``zero_rtol`` times
        its largest coordinate (or diameter) of 0 count as 0, i.e. on the
        boundary (default ``CLIP_ZERO_RTOL`` = 1e-13, a few hundred ulps).

    Returns
    -------
    ndarray, shape (m, 3)
        The moments. Degenerate (zero-area) triangles get zeros.

    Raises
    ------
    ValueError
        On a bad shape, negative ``levels``, or classification values other
        than -1, 0, +1.
    """
    tri = _as_triangles(vertices)
    levels = int(levels)
    if levels < 0:
        raise ValueError(f"levels: must be >= 0 (got {levels})")
    m = tri.shape[0]
    moments = np.zeros((m, 3))
    # Barycentric coordinates of the parents: λ1 = cross(w, e2)/d, λ2 = cross(e1, w)/d, λ0 = 1 - λ1 - λ2.
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    det = _cross(e1, e2)
    parent = np.flatnonzero(det != 0)
    sub = tri[parent]

    def accumulate(par, area, point):
        w = point - tri[par, 0]
        l1 = _cross(w, e2[par]) / det[par]
        l2 = _cross(e1[par], w) / det[par]
        for i, lam in enumerate((1.0 - l1 - l2, l1, l2)):
            moments[:, i] += np.bincount(par, weights=area * lam, minlength=m)

    for level in range(levels + 1):
        if sub.shape[0] == 0:
            break
        if classify is None:
            labels, values = _default_classify(sub, level_set)
        else:
            labels = np.asarray(classify(sub))
            values = None
            if labels.shape != (sub.shape[0],) or not np.all(np.isin(labels, (INSIDE, OUTSIDE, CUT))):
                raise ValueError("classify: must return one of -1, 0, +1 per triangle")
        ins = labels == INSIDE
        if np.any(ins):
            t_in = sub[ins]
            area = 0.5 * np.abs(_cross(t_in[:, 1] - t_in[:, 0], t_in[:, 2] - t_in[:, 0]))
            accumulate(parent[ins], area, t_in.mean(axis=1))
        cut = labels == CUT
        if level < levels:
            sub = _subdivide(sub[cut])
            parent = np.repeat(parent[cut], 4)
        elif np.any(cut):
            t_cut = sub[cut]
            if values is None:
                samples = np.concatenate([t_cut, t_cut.mean(axis=1)[:, None, :]], axis=1)
                phi = np.asarray(level_set(samples.reshape(-1, 2)), dtype=float).reshape(-1, 4)
            else:
                phi = values[cut]
            area, cen = _clip_linear(t_cut, phi[:, :3], phi[:, 3], zero_rtol)
            accumulate(parent[cut], area, cen)
    return moments


# --------------------------------------------------------------------------
# (d) polygons
# --------------------------------------------------------------------------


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


# --------------------------------------------------------------------------
# (e) ellipses
# --------------------------------------------------------------------------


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
