"""P1 load moments of triangles clipped by a level-set region (the finite elements' load of a ball or a box).

Triangles are classified against the region (inside, outside, cut), the cut ones
subdivided a given number of levels, and the region is linearised in the cut
sub-triangles. Also the triangles' areas and a point's distance to them.
"""

import numpy as np

from ._checks import _as_point, _as_points, _cross, _positive

__all__ = [
    "clipped_triangle_moments",
    "ball_level_set",
    "box_level_set",
    "ball_classify",
    "box_classify",
    "triangle_areas",
    "point_triangle_distance",
    "INSIDE",
    "OUTSIDE",
    "CUT",
    "CLIP_ZERO_RTOL",
]

#: Classification labels of triangles against a region (see
#: :func:`clipped_triangle_moments`).
INSIDE, OUTSIDE, CUT = 1, -1, 0

#: Default relative tolerance below which level-set values at the vertices of
#: a sub-triangle are taken as 0 (on the boundary) by
#: :func:`clipped_triangle_moments`, relative to the sub-triangle's largest
#: coordinate or diameter: a few hundred ulps, the round-off of evaluating a
#: signed distance at a mesh node that lies on the boundary.
CLIP_ZERO_RTOL = 1e-13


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
