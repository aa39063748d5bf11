"""Tests of siloheap.problem.geometry against exact mathematics.

Tolerances: "round-off" means a few hundred ulps relative to the quantity
compared (1e-13 relative, or 1e-13 times the geometric scale in absolute
terms) -- the algorithms are closed forms with O(1) operations per piece, or
sums of up to 10^6 such pieces accumulated pairwise by numpy. Discretisation
errors are checked by fitted log-log slopes.
"""

import numpy as np
import pytest
from scipy.integrate import quad

from siloheap.problem import geometry as g

ROUNDOFF = 1e-13


# ---------------------------------------------------------------------------
# helpers (independent of the module under test)
# ---------------------------------------------------------------------------


def square_mesh(n, lower=(0.0, 0.0), upper=(1.0, 1.0)):
    """Structured triangulation of a rectangle: n x n cells, each cut along its diagonal.

    Returns nodes (N, 2) and triangles (M, 3) as node indices (counter-clockwise).
    """
    x = np.linspace(lower[0], upper[0], n + 1)
    y = np.linspace(lower[1], upper[1], n + 1)
    X, Y = np.meshgrid(x, y, indexing="ij")
    nodes = np.stack([X.ravel(), Y.ravel()], axis=1)
    ii, jj = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(n), indexing="ij"))

    def idx(i, j):
        return i * (n + 1) + j

    t1 = np.stack([idx(ii, jj), idx(ii + 1, jj), idx(ii + 1, jj + 1)], axis=1)
    t2 = np.stack([idx(ii, jj), idx(ii + 1, jj + 1), idx(ii, jj + 1)], axis=1)
    return nodes, np.concatenate([t1, t2])


def clip_convex(poly, normal, offset):
    """Sutherland-Hodgman: the part of a convex polygon where normal . x <= offset."""
    out = []
    k = len(poly)
    for i in range(k):
        p, q = poly[i], poly[(i + 1) % k]
        fp, fq = normal @ p - offset, normal @ q - offset
        if fp <= 0:
            out.append(p)
        if fp * fq < 0:
            out.append(p + fp / (fp - fq) * (q - p))
    return np.array(out)


def shoelace(poly):
    """Area and first moment (∫x, ∫y) of a polygon (ccw), by the standard formulas."""
    x, y = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    area = cr.sum() / 2
    return area, np.array([((x + xn) * cr).sum() / 6, ((y + yn) * cr).sum() / 6])


def chord_area_quad(center, radius, x0, x1, y0, y1):
    """∫ (min(y1, cy + s) - max(y0, cy - s))_+ dx by adaptive quadrature, s = sqrt(r^2 - (x - cx)^2)."""
    cx, cy = center

    def chord(t):
        s = np.sqrt(max(radius * radius - (t - cx) ** 2, 0.0))
        return max(0.0, min(y1, cy + s) - max(y0, cy - s))

    lo, hi = max(x0, cx - radius), min(x1, cx + radius)
    if hi <= lo:
        return 0.0
    # The chord length has kinks where the circle crosses y = y0 or y = y1: tell quad.
    kinks = [cx + sgn * np.sqrt(radius**2 - (y - cy) ** 2) for y in (y0, y1) if abs(y - cy) < radius for sgn in (-1, 1)]
    kinks = [t for t in kinks if lo < t < hi]
    return quad(chord, lo, hi, points=kinks or None, epsabs=1e-14, epsrel=1e-13, limit=1000)[0]


def loglog_slope(h, err):
    return np.polyfit(np.log(h), np.log(err), 1)[0]


# ---------------------------------------------------------------------------
# (a), (b) disk / ellipse cut by rectangles
# ---------------------------------------------------------------------------

CENTER = np.array([0.3, -0.2])
RADIUS = 0.7


def test_disk_partition_of_bounding_box_sums_to_pi_r2():
    """A 1000 x 1000 grid over a box containing the disk: Σ areas = π r² (exact).

    10^6 cells also exercise the vectorised path; round-off accumulates to ~1e-14.
    """
    xs = np.linspace(CENTER[0] - RADIUS - 0.05, CENTER[0] + RADIUS + 0.1, 1001)
    ys = np.linspace(CENTER[1] - RADIUS - 0.1, CENTER[1] + RADIUS + 0.02, 1001)
    areas = g.disk_rectangle_area(CENTER, RADIUS, xs[None, :-1], xs[None, 1:], ys[:-1, None], ys[1:, None])
    assert areas.shape == (1000, 1000)
    assert np.all(areas >= 0)
    assert areas.sum() == pytest.approx(np.pi * RADIUS**2, rel=1e-12)


def test_disk_irregular_partition_through_special_lines():
    """Partition lines through the centre, the tangent lines x, y = c ± r and random
    abscissae: Σ areas = π r² to round-off, and each cell is at most its own area."""
    rng = np.random.default_rng(3)
    cx, cy = CENTER
    xs = np.unique(np.r_[cx - RADIUS, cx, cx + RADIUS, rng.uniform(cx - 1, cx + 1, 40)])
    ys = np.unique(np.r_[cy - RADIUS, cy, cy + RADIUS, rng.uniform(cy - 1, cy + 1, 37)])
    areas = g.disk_rectangle_area(CENTER, RADIUS, xs[None, :-1], xs[None, 1:], ys[:-1, None], ys[1:, None])
    cell = np.diff(xs)[None, :] * np.diff(ys)[:, None]
    assert areas.sum() == pytest.approx(np.pi * RADIUS**2, rel=ROUNDOFF)
    assert np.all(areas <= cell * (1 + ROUNDOFF))


def test_disk_rectangles_inside_and_outside():
    """Rectangles inside the disk: their own area (round-off); outside: exactly 0."""
    rng = np.random.default_rng(4)
    # Inside: random boxes within the inscribed square of side r*sqrt(2).
    half = RADIUS / np.sqrt(2) * 0.999
    lo = CENTER + rng.uniform(-half, 0, (200, 2))
    hi = lo + rng.uniform(0, 1, (200, 2)) * (CENTER + half - lo)
    inside = g.disk_rectangle_area(CENTER, RADIUS, lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1])
    np.testing.assert_allclose(inside, np.prod(hi - lo, axis=1), rtol=ROUNDOFF)
    # Outside: boxes beyond x = cx + r, or in the corner region beyond the circle.
    x0 = CENTER[0] + RADIUS + rng.uniform(0, 1, 200)
    out = g.disk_rectangle_area(CENTER, RADIUS, x0, x0 + 0.3, -5.0, 5.0)
    assert np.all(out == 0.0)
    corner = CENTER + RADIUS / np.sqrt(2) * (1 + 1e-9)
    assert g.disk_rectangle_area(CENTER, RADIUS, corner[0], corner[0] + 1, corner[1], corner[1] + 1) == 0.0


def test_disk_quarter_half_and_whole():
    """Quadrants give π r²/4, half planes π r²/2, a covering box π r² (round-off)."""
    cx, cy = CENTER
    r = RADIUS
    big = 10.0
    q = np.pi * r * r
    quads = g.disk_rectangle_area(
        CENTER,
        r,
        np.array([cx, cx - big, cx - big, cx]),
        np.array([cx + big, cx, cx, cx + big]),
        np.array([cy, cy, cy - big, cy - big]),
        np.array([cy + big, cy + big, cy, cy]),
    )
    np.testing.assert_allclose(quads, q / 4, rtol=ROUNDOFF)
    assert g.disk_rectangle_area(CENTER, r, cx - r, cx + r, cy - r, cy) == pytest.approx(q / 2, rel=ROUNDOFF)
    assert g.disk_rectangle_area(CENTER, r, cx - r, cx + r, cy - r, cy + r) == pytest.approx(q, rel=ROUNDOFF)


def test_disk_symmetries_and_scaling():
    """Reflections x -> 2cx - x, y -> 2cy - y and swapping x, y leave areas unchanged;
    scaling everything about the centre by λ multiplies them by λ² (round-off)."""
    rng = np.random.default_rng(5)
    cx, cy = CENTER
    x0, y0 = rng.uniform(-0.8, 0.8, (2, 500)) + CENTER[:, None]
    x1, y1 = x0 + rng.uniform(0, 0.8, 500), y0 + rng.uniform(0, 0.8, 500)
    a = g.disk_rectangle_area(CENTER, RADIUS, x0, x1, y0, y1)
    assert np.count_nonzero((a > 0) & (a < (x1 - x0) * (y1 - y0))) > 100  # many cut rectangles
    scale = RADIUS * max(x1.max() - x0.min(), 1.0) * ROUNDOFF
    mirror_x = g.disk_rectangle_area(CENTER, RADIUS, 2 * cx - x1, 2 * cx - x0, y0, y1)
    mirror_y = g.disk_rectangle_area(CENTER, RADIUS, x0, x1, 2 * cy - y1, 2 * cy - y0)
    swapped = g.disk_rectangle_area(CENTER[::-1], RADIUS, y0, y1, x0, x1)
    np.testing.assert_allclose(mirror_x, a, atol=scale)
    np.testing.assert_allclose(mirror_y, a, atol=scale)
    np.testing.assert_allclose(swapped, a, atol=scale)
    lam = 3.7
    scaled = g.disk_rectangle_area(lam * CENTER, lam * RADIUS, lam * x0, lam * x1, lam * y0, lam * y1)
    np.testing.assert_allclose(scaled, lam**2 * a, atol=lam**2 * scale)


def test_disk_random_rectangles_against_quadrature():
    """Random rectangles: agrees with adaptive quadrature of the chord length to 1e-10
    (quad's own accuracy on the kinked integrand is ~1e-12)."""
    rng = np.random.default_rng(6)
    lo = CENTER + rng.uniform(-1.0, 0.9, (150, 2))
    hi = lo + rng.uniform(0.0, 1.2, (150, 2))
    got = g.disk_rectangle_area(CENTER, RADIUS, lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1])
    ref = np.array([chord_area_quad(CENTER, RADIUS, a[0], b[0], a[1], b[1]) for a, b in zip(lo, hi)])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)


def test_disk_tiny_cells_accurate():
    """10^4 cells of side h = 1e-6 straddling the circle sum to the area of the
    1e-4 square they tile (computed in one piece). Each cut cell carries an
    absolute error of a few ulps of r*h (the differences of the antiderivative are
    formed with a factor (t1 - t0)), so the sum is within N * 8 eps r h ~ 1e-17;
    differencing the antiderivative naively would give errors ~ N eps r^2 ~ 1e-12."""
    h, n = 1e-6, 100
    x = CENTER[0] + RADIUS * 0.6 + h * np.arange(n + 1)
    y = CENTER[1] + RADIUS * 0.8 + h * (np.arange(n + 1) - n // 2)  # the circle passes through the square
    cells = g.disk_rectangle_area(CENTER, RADIUS, x[None, :-1], x[None, 1:], y[:-1, None], y[1:, None])
    whole = g.disk_rectangle_area(CENTER, RADIUS, x[0], x[-1], y[0], y[-1])
    assert 0 < whole < (n * h) ** 2
    assert np.count_nonzero((cells > 0) & (cells < h * h * (1 - 1e-9))) > n  # many cut cells
    assert abs(cells.sum() - whole) <= n * n * 8 * np.finfo(float).eps * RADIUS * h


def test_disk_broadcasting_and_errors():
    """Result has the broadcast shape and equals the elementwise values; bad input raises."""
    xs = np.array([-1.0, -0.2, 0.4])
    ys = np.array([-0.5, 0.1])
    a = g.disk_rectangle_area((0, 0), 1.0, xs[None, :-1], xs[None, 1:], ys[:-1, None], ys[1:, None])
    assert a.shape == (1, 2)
    assert a[0, 1] == g.disk_rectangle_area((0, 0), 1.0, -0.2, 0.4, -0.5, 0.1)
    assert np.ndim(g.disk_rectangle_area((0, 0), 1.0, 0, 1, 0, 1)) == 0
    with pytest.raises(ValueError, match="radius"):
        g.disk_rectangle_area((0, 0), -1.0, 0, 1, 0, 1)
    with pytest.raises(ValueError, match="x0 <= x1"):
        g.disk_rectangle_area((0, 0), 1.0, 1, 0, 0, 1)
    with pytest.raises(ValueError, match="center"):
        g.disk_rectangle_area((0, 0, 0), 1.0, 0, 1, 0, 1)


def test_ellipse_partition_sums_to_pi_ab():
    """Grid over a box containing the ellipse: Σ areas = π a b; quadrant = π a b / 4."""
    c, (a, b) = np.array([-0.4, 1.1]), (1.3, 0.45)
    xs = np.linspace(c[0] - a - 0.1, c[0] + a + 0.07, 401)
    ys = np.linspace(c[1] - b - 0.03, c[1] + b + 0.2, 301)
    areas = g.ellipse_rectangle_area(c, (a, b), xs[None, :-1], xs[None, 1:], ys[:-1, None], ys[1:, None])
    assert areas.sum() == pytest.approx(np.pi * a * b, rel=1e-12)
    quarter = g.ellipse_rectangle_area(c, (a, b), c[0], c[0] + 5, c[1] - 5, c[1])
    assert quarter == pytest.approx(np.pi * a * b / 4, rel=ROUNDOFF)
    # a = b is the disk.
    rng = np.random.default_rng(7)
    lo = rng.uniform(-1, 1, (50, 2))
    hi = lo + rng.uniform(0, 1, (50, 2))
    np.testing.assert_allclose(
        g.ellipse_rectangle_area((0, 0), (0.8, 0.8), lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1]),
        g.disk_rectangle_area((0, 0), 0.8, lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1]),
        rtol=0,
        atol=ROUNDOFF,
    )
    with pytest.raises(ValueError, match="semi_axes"):
        g.ellipse_rectangle_area(c, (1.0, 0.0), 0, 1, 0, 1)


# ---------------------------------------------------------------------------
# (c) triangles clipped by level sets
# ---------------------------------------------------------------------------

BALL_C = (0.513, 0.487)
BALL_R = 0.31


def test_clipped_disk_area_converges_like_h2():
    """Σ moments -> π r² (r = 0.31 inside the unit square); at levels = 2 the error
    decays like h^2: the fitted log-log slope over h = 1/8 ... 1/64 is 2 ± 0.1
    (the signed distance is convex, so the interpolated disk lies inside the true
    one and the error is one-signed and smooth in h)."""
    exact = np.pi * BALL_R**2
    phi = g.ball_level_set(BALL_C, BALL_R)
    ns = np.array([8, 16, 32, 64])
    err = []
    for n in ns:
        nodes, tris = square_mesh(n)
        err.append(exact - g.clipped_triangle_moments(nodes[tris], phi, levels=2).sum())
    err = np.array(err)
    assert np.all(err > 0)
    assert loglog_slope(1.0 / ns, err) == pytest.approx(2.0, abs=0.1)


def test_clipped_disk_area_levels_reduce_error_by_four():
    """One more level divides the error by ~4 (error ~ C (h 2^-levels)^2); the
    constant C varies by a few percent with how the circle cuts the sub-triangles,
    so each ratio is 4 ± 0.5 and the slope in 2^-levels is 2 ± 0.1."""
    exact = np.pi * BALL_R**2
    phi = g.ball_level_set(BALL_C, BALL_R)
    nodes, tris = square_mesh(12)
    levels = np.arange(5)
    err = np.array([exact - g.clipped_triangle_moments(nodes[tris], phi, levels=int(k)).sum() for k in levels])
    ratios = err[:-1] / err[1:]
    assert np.all(np.abs(ratios - 4) < 0.5), ratios
    assert loglog_slope(2.0**-levels, err) == pytest.approx(2.0, abs=0.1)


def test_clipped_refines_only_cut_children():
    """Work per level grows like 2^levels, not 4^levels: the number of level-set
    evaluations roughly doubles per extra level (cut children lie along a curve:
    their number ~ perimeter / h_level). Ratio of successive counts in [1.6, 2.5]
    at levels 4..6 (4 would mean refining every child)."""
    phi = g.ball_level_set(BALL_C, BALL_R)
    nodes, tris = square_mesh(8)
    counts = []
    for k in (4, 5, 6):
        calls = [0]

        def counted(p, calls=calls):
            calls[0] += len(p)
            return phi(p)

        g.clipped_triangle_moments(nodes[tris], counted, levels=k)
        counts.append(calls[0])
    ratios = np.array(counts[1:]) / np.array(counts[:-1])
    assert np.all((ratios > 1.6) & (ratios < 2.5)), ratios


@pytest.mark.parametrize("levels", [0, 1, 3])
def test_clipped_half_plane_exact_area_and_first_moment(levels):
    """Half-plane n.x < d (n unit) over the unit square: the linear interpolant is
    exact, so the total area equals the clipped square's area, and the nodal
    assembly Σ_j F_j x_j equals ∫_R x dx (P1 interpolates x exactly): round-off."""
    normal = np.array([0.6, 0.8])
    offset = 0.61

    def phi(p):
        return p @ normal - offset

    nodes, tris = square_mesh(9)
    mom = g.clipped_triangle_moments(nodes[tris], phi, levels=levels)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    area, first = shoelace(clip_convex(square, normal, offset))
    assert mom.sum() == pytest.approx(area, rel=ROUNDOFF)
    loads = np.bincount(tris.ravel(), mom.ravel(), minlength=len(nodes))
    np.testing.assert_allclose(loads @ nodes, first, rtol=ROUNDOFF)


def test_clipped_region_containing_everything():
    """A disk containing the whole mesh: moments[k, i] = |T_k| / 3 (round-off),
    random (unstructured) triangles included; a disk far away gives 0."""
    rng = np.random.default_rng(8)
    tri = rng.uniform(-1, 1, (300, 3, 2))
    mom = g.clipped_triangle_moments(tri, g.ball_level_set((0, 0), 10.0))
    np.testing.assert_allclose(mom, np.repeat(g.triangle_areas(tri)[:, None] / 3, 3, axis=1), rtol=ROUNDOFF)
    assert np.all(g.clipped_triangle_moments(tri, g.ball_level_set((50, 0), 1.0)) == 0)


def test_clipped_orientation_and_vertex_order_invariance():
    """Reordering a triangle's vertices permutes its moments the same way (the
    barycentric coordinates follow the vertices); total = area of T ∩ R."""
    rng = np.random.default_rng(9)
    tri = rng.uniform(0, 1, (200, 3, 2))
    phi = g.ball_level_set(BALL_C, BALL_R)
    mom = g.clipped_triangle_moments(tri, phi, levels=3)
    perm = [2, 0, 1]
    mom_p = g.clipped_triangle_moments(tri[:, perm], phi, levels=3)
    np.testing.assert_allclose(mom_p, mom[:, perm], rtol=0, atol=ROUNDOFF)
    assert np.all(mom >= -ROUNDOFF)
    assert np.all(mom.sum(axis=1) <= g.triangle_areas(tri) * (1 + ROUNDOFF))


def test_clipped_ball_classify_agrees_with_default():
    """ball_classify and the default (Lipschitz) classifier refine different triangles,
    but every triangle that is truly cut is cut for both and the others are integrated
    exactly: the moments agree to round-off."""
    nodes, tris = square_mesh(16)
    phi = g.ball_level_set(BALL_C, BALL_R)
    a = g.clipped_triangle_moments(nodes[tris], phi, levels=3)
    b = g.clipped_triangle_moments(nodes[tris], phi, levels=3, classify=g.ball_classify(BALL_C, BALL_R))
    np.testing.assert_allclose(a, b, rtol=0, atol=ROUNDOFF * a.max())


def test_classifiers_are_conservative():
    """Triangles labelled inside have all of many sample points in the region,
    outside ones none (up to the boundary), for ball_classify and box_classify."""
    rng = np.random.default_rng(10)
    tri = rng.uniform(0, 1, (2000, 3, 2)) * 0.3 + rng.uniform(0, 0.7, (2000, 1, 2))
    w = rng.dirichlet(np.ones(3), 60)  # barycentric sample weights (60, 3)
    pts = np.einsum("sj,mjd->msd", w, tri)  # (m, 60, 2)
    lower, upper = np.array([0.3, 0.25]), np.array([0.62, 0.71])
    cases = [
        (g.ball_classify(BALL_C, BALL_R), g.ball_level_set(BALL_C, BALL_R)),
        (g.box_classify(lower, upper), g.box_level_set(lower, upper)),
    ]
    for classify, phi in cases:
        lab = classify(tri)
        vals = phi(pts.reshape(-1, 2)).reshape(pts.shape[:2])
        assert set(np.unique(lab)) == {-1, 0, 1}
        assert np.all(vals[lab == 1] <= ROUNDOFF)
        assert np.all(vals[lab == -1] >= -ROUNDOFF)


def test_clipped_box_on_mesh_lines_exact():
    """Box [0.2, 0.7] x [0.3, 0.9] with edges on the lines of a 10 x 10 mesh:
    area 0.3 exactly (round-off), with the default and with box_classify, any levels
    (mesh nodes such as 0.7000000000000001 sit one ulp off the box: handled)."""
    nodes, tris = square_mesh(10)
    lower, upper = (0.2, 0.3), (0.7, 0.9)
    phi = g.box_level_set(lower, upper)
    for levels in (0, 2):
        for classify in (None, g.box_classify(lower, upper)):
            total = g.clipped_triangle_moments(nodes[tris], phi, levels=levels, classify=classify).sum()
            assert total == pytest.approx(0.3, rel=ROUNDOFF)


def test_clipped_box_off_mesh_lines_converges():
    """Boxes 0.47 x 0.53 at 16 random offsets: the error comes only from the final
    sub-triangles near the 4 corners (elsewhere the signed distance is linear on each
    cut sub-triangle), so it is O(h^2 4^-levels); the mean error over the offsets has
    fitted slope 2 ± 0.3 in h (the offsets average the corner-position scatter)."""
    rng = np.random.default_rng(1)
    offsets = rng.uniform(0, 0.1, (16, 2))
    exact = 0.47 * 0.53
    ns = np.array([8, 16, 32, 64])
    mean_err = []
    for n in ns:
        nodes, tris = square_mesh(n)
        e = []
        for o in offsets:
            lower = np.array([0.2, 0.3]) + o
            upper = lower + [0.47, 0.53]
            total = g.clipped_triangle_moments(
                nodes[tris], g.box_level_set(lower, upper), levels=2, classify=g.box_classify(lower, upper)
            ).sum()
            e.append(abs(exact - total))
        mean_err.append(np.mean(e))
    assert loglog_slope(1.0 / ns, np.array(mean_err)) == pytest.approx(2.0, abs=0.3)


def test_level_set_helpers_are_signed_distances():
    """ball_level_set = |x - c| - r; box_level_set equals the polygon signed distance
    of the box's outline (two independent formulas), round-off."""
    rng = np.random.default_rng(11)
    p = rng.uniform(-2, 2, (1000, 2))
    np.testing.assert_allclose(
        g.ball_level_set((0.1, 0.2), 0.5)(p), np.hypot(p[:, 0] - 0.1, p[:, 1] - 0.2) - 0.5, atol=ROUNDOFF
    )
    lower, upper = np.array([-0.3, 0.1]), np.array([0.9, 0.5])
    outline = np.array([lower, [upper[0], lower[1]], upper, [lower[0], upper[1]]])
    np.testing.assert_allclose(g.box_level_set(lower, upper)(p), g.polygon_signed_distance(p, outline), atol=ROUNDOFF)


def test_point_triangle_distance():
    """Unit right triangle (0,0),(1,0),(0,1): inside 0; (2, 0) -> 1; (-1, -1) -> √2;
    (1, 1) -> 1/√2 (distance to the hypotenuse)."""
    tri = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    for point, d in [((0.2, 0.2), 0.0), ((2, 0), 1.0), ((-1, -1), np.sqrt(2)), ((1, 1), np.sqrt(0.5))]:
        assert g.point_triangle_distance(point, tri)[0] == pytest.approx(d, abs=ROUNDOFF)
        assert g.point_triangle_distance(point, tri[:, ::-1])[0] == pytest.approx(d, abs=ROUNDOFF)


def test_clipped_bad_arguments():
    """Negative levels, bad shapes and bad classification values raise ValueError."""
    tri = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    phi = g.ball_level_set((0, 0), 0.5)
    with pytest.raises(ValueError, match="levels"):
        g.clipped_triangle_moments(tri, phi, levels=-1)
    with pytest.raises(ValueError, match="shape"):
        g.clipped_triangle_moments(tri[0], phi)
    with pytest.raises(ValueError, match="classify"):
        g.clipped_triangle_moments(tri, phi, classify=lambda v: np.full(len(v), 2))
    with pytest.raises(ValueError, match="radius"):
        g.ball_level_set((0, 0), -0.5)
    with pytest.raises(ValueError, match="lower < upper"):
        g.box_level_set((0, 0), (1, -1))


# ---------------------------------------------------------------------------
# (d) polygons
# ---------------------------------------------------------------------------

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
# L-shape [0,2]^2 minus (1,2]^2, area 3.
L_SHAPE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]])
# U-shape [0,3]x[0,2] minus the notch (1,2)x(1,2], area 5.
U_SHAPE = np.array([[0, 0], [3, 0], [3, 2], [2, 2], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)


def test_polygon_area():
    """Square 1, L-shape 3, U-shape 5; clockwise order negates; regular n-gon of
    circumradius 1 has area n sin(2π/n)/2; translation by 10^3 changes nothing (round-off)."""
    assert g.polygon_area(SQUARE) == 1.0
    assert g.polygon_area(L_SHAPE) == 3.0
    assert g.polygon_area(U_SHAPE) == 5.0
    assert g.polygon_area(L_SHAPE[::-1]) == -3.0
    n = 17
    th = 2 * np.pi * np.arange(n) / n
    ngon = np.stack([np.cos(th), np.sin(th)], axis=1)
    assert g.polygon_area(ngon) == pytest.approx(n * np.sin(2 * np.pi / n) / 2, rel=ROUNDOFF)
    assert g.polygon_area(ngon + 1e3) == pytest.approx(n * np.sin(2 * np.pi / n) / 2, rel=ROUNDOFF)


def test_polygon_is_simple():
    """Simple: square, L, U, 17-gon. Not simple: bow-tie, repeated vertex, two
    vertices, a vertex touching a non-adjacent edge, collinear fold-back."""
    assert g.polygon_is_simple(SQUARE)
    assert g.polygon_is_simple(L_SHAPE[::-1])
    assert g.polygon_is_simple(U_SHAPE)
    bowtie = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], dtype=float)
    assert not g.polygon_is_simple(bowtie)
    assert not g.polygon_is_simple(np.array([[0, 0], [1, 0], [1, 1], [1, 0], [0, 1]], dtype=float))
    assert not g.polygon_is_simple(SQUARE[:2])
    touching = np.array([[0, 0], [2, 0], [2, 2], [1, 0.0], [0, 2]], dtype=float)  # vertex 3 on edge 0
    assert not g.polygon_is_simple(touching)
    assert not g.polygon_is_simple(np.array([[0, 0], [1, 0], [2, 0]], dtype=float))
    assert not g.polygon_is_simple(np.array([[0, 0], [2, 0], [1, 0], [1, 1]], dtype=float))


def test_points_in_polygon_matches_indicator():
    """Random points in the L-shape versus its exact indicator (x, y in [0,2], not both
    > 1), for both orientations; boundary points (vertices, edge midpoints) count as inside,
    points 1e-6 outside do not."""
    rng = np.random.default_rng(12)
    p = rng.uniform(-0.5, 2.5, (5000, 2))
    exact = np.all((p >= 0) & (p <= 2), axis=1) & ~np.all(p > 1, axis=1)
    np.testing.assert_array_equal(g.points_in_polygon(p, L_SHAPE), exact)
    np.testing.assert_array_equal(g.points_in_polygon(p, L_SHAPE[::-1]), exact)
    mids = 0.5 * (L_SHAPE + np.roll(L_SHAPE, -1, axis=0))
    assert np.all(g.points_in_polygon(np.vstack([L_SHAPE, mids]), L_SHAPE))
    assert not np.any(g.points_in_polygon(np.array([[-1e-6, 0.5], [1.5, 1 + 1e-6], [2 + 1e-6, 0.0]]), L_SHAPE))
    assert np.all(g.points_in_polygon(np.array([[-1e-6, 0.5], [1.5, 1 + 1e-6]]), L_SHAPE, tol=2e-6))


def test_distance_and_signed_distance_to_polygon():
    """Unit square: inside min(x, 1-x, y, 1-y); outside the Euclidean distance to the
    box (closed forms), sign negative inside; orientation does not matter."""
    rng = np.random.default_rng(13)
    p = rng.uniform(-1, 2, (3000, 2))
    inside = np.all((p > 0) & (p < 1), axis=1)
    d_in = np.minimum(np.minimum(p[:, 0], 1 - p[:, 0]), np.minimum(p[:, 1], 1 - p[:, 1]))
    gap = np.maximum(np.maximum(-p, p - 1), 0)
    d_out = np.hypot(gap[:, 0], gap[:, 1])
    exact = np.where(inside, d_in, d_out)
    np.testing.assert_allclose(g.distance_to_polygon_boundary(p, SQUARE), exact, atol=ROUNDOFF)
    np.testing.assert_allclose(
        g.polygon_signed_distance(p, SQUARE[::-1]), np.where(inside, -d_in, d_out), atol=ROUNDOFF
    )


def test_box_in_polygon():
    """L-shape: boxes in an arm (touching walls) are in; a box over the re-entrant
    corner is not; U-shape: the notch box (corners on the boundary, interior outside)
    is not; a box straddling a polygon vertex is not; vectorised over boxes."""
    assert g.box_in_polygon((0, 0), (2, 1), L_SHAPE)
    assert g.box_in_polygon((0, 0), (1, 2), L_SHAPE)
    assert not g.box_in_polygon((0.5, 0.5), (1.5, 1.5), L_SHAPE)
    assert not g.box_in_polygon((1, 1), (2, 2), U_SHAPE)  # the notch
    assert g.box_in_polygon((0, 0), (3, 1), U_SHAPE)
    assert not g.box_in_polygon((0.5, 0.5), (2.5, 1.5), U_SHAPE)  # corners inside, edges cross
    assert g.box_in_polygon((0.2, 0.2), (0.2, 0.2), SQUARE)  # a degenerate box is a point
    lower = np.array([[0, 0], [0.5, 0.5], [0.1, 1.2], [1.1, 0.1]], dtype=float)
    upper = np.array([[1, 1], [1.5, 1.5], [0.9, 1.9], [1.9, 1.0]], dtype=float)
    np.testing.assert_array_equal(g.box_in_polygon(lower, upper, L_SHAPE), [True, False, True, True])
    with pytest.raises(ValueError, match="lower <= upper"):
        g.box_in_polygon((1, 1), (0, 0), SQUARE)


def test_ball_in_polygon():
    """Unit square: the inscribed disk (r = 1/2) is in, r = 1/2 + 1e-6 is not;
    L-shape near the re-entrant corner (1, 1): centre (0.5, 1.5) with r = 0.5 is in,
    centre (1.3, 0.7) is in iff r <= 0.3 (its distance to the edge y = 1; the other
    walls are 0.7 away, the corner (1, 1) 0.3√2); a centre outside is never in."""
    assert g.ball_in_polygon((0.5, 0.5), 0.5, SQUARE)
    assert not g.ball_in_polygon((0.5, 0.5), 0.5 + 1e-6, SQUARE)
    assert g.ball_in_polygon((0.5, 1.5), 0.5, L_SHAPE)
    np.testing.assert_array_equal(
        g.ball_in_polygon(np.array([[1.3, 0.7], [1.3, 0.7], [3.0, 3.0]]), np.array([0.3, 0.31, 0.1]), L_SHAPE),
        [True, False, False],
    )
    with pytest.raises(ValueError, match="radius"):
        g.ball_in_polygon((0.5, 0.5), -0.1, SQUARE)


# ---------------------------------------------------------------------------
# (e) ellipses
# ---------------------------------------------------------------------------


def test_ellipse_distance_of_circle():
    """a = b = r: signed distance = |x - c| - r (round-off), centre included (-r)."""
    rng = np.random.default_rng(14)
    c, r = np.array([0.4, -1.2]), 0.8
    p = np.vstack([c + rng.uniform(-2, 2, (2000, 2)), c, c + [r, 0], c + [0, -0.3]])
    exact = np.hypot(*(p - c).T) - r
    np.testing.assert_allclose(g.ellipse_signed_distance(p, c, (r, r)), exact, atol=ROUNDOFF)
    np.testing.assert_allclose(g.ellipse_distance(p, c, (r, r)), np.abs(exact), atol=ROUNDOFF)


@pytest.mark.parametrize("axes", [(2.0, 1.0), (1.0, 2.0)])
def test_ellipse_distance_on_axes(axes):
    """Points on the axes against the closed forms: on the major axis at offset x,
    d = b sqrt(1 - x²/(a²-b²)) if |x| < (a²-b²)/a else ||x| - a|; on the minor axis
    d = ||y| - b|; the centre gives b. (a, b) and its transpose."""
    a, b = max(axes), min(axes)
    c = np.array([0.3, 0.7])
    major = int(np.argmax(axes))
    t = np.linspace(-3.0, 3.0, 601)
    along = np.zeros((t.size, 2))
    along[:, major] = t
    d_major = np.where(
        np.abs(t) < (a * a - b * b) / a, b * np.sqrt(np.maximum(1 - t**2 / (a * a - b * b), 0)), np.abs(np.abs(t) - a)
    )
    np.testing.assert_allclose(g.ellipse_distance(c + along, c, axes), d_major, atol=ROUNDOFF)
    across = np.zeros((t.size, 2))
    across[:, 1 - major] = t
    np.testing.assert_allclose(g.ellipse_distance(c + across, c, axes), np.abs(np.abs(t) - b), atol=ROUNDOFF)


def test_ellipse_distance_against_sampled_curve():
    """Random points against 10^5 sampled curve points (step in arc length
    s <= a Δθ = 2 * 2π/10^5 ~ 1.3e-4): the distance is <= the sampled one (+ round-off);
    a sample lies within s/2 of the true closest point, so the excess is <= s/2 for
    every point; for points at distance >= 0.05 the excess is second order,
    <= (s/2)^2 (1/d + κ_max)/2 ~ 5e-8 (κ_max = a/b^2), and we check 1e-6.
    The closest point lies on the curve and p - x is normal to it (round-off)."""
    rng = np.random.default_rng(15)
    c, (a, b) = np.array([-0.2, 0.5]), (2.0, 0.7)
    p = c + rng.uniform(-3, 3, (200, 2))
    th = np.linspace(0, 2 * np.pi, 100_000, endpoint=False)
    curve = c + np.stack([a * np.cos(th), b * np.sin(th)], axis=1)
    sampled = np.array([np.hypot(*(curve - q).T).min() for q in p])
    d = g.ellipse_distance(p, c, (a, b))
    step = a * (th[1] - th[0])
    assert np.all(d <= sampled + ROUNDOFF)
    assert np.all(sampled - d <= step / 2)
    far = d >= 0.05
    assert far.sum() > 150
    assert np.all(sampled[far] - d[far] < 1e-6)
    x = g.ellipse_closest_point(p, c, (a, b))
    u = (x - c) / (a, b)
    np.testing.assert_allclose(np.hypot(u[:, 0], u[:, 1]), 1.0, rtol=ROUNDOFF)
    normal = (x - c) / np.array([a * a, b * b])
    cross = (p - x)[:, 0] * normal[:, 1] - (p - x)[:, 1] * normal[:, 0]
    # |p - x| <= 4 here, so round-off in the cross product is ~ 4 * 1e-13.
    np.testing.assert_allclose(cross / np.hypot(*normal.T), 0.0, atol=4 * ROUNDOFF)


def test_ellipse_signed_distance_sign_and_symmetry():
    """Negative exactly inside ((x/a)² + (y/b)² < 1); swapping coordinates and axes,
    and reflecting about the centre, leave the distance unchanged (round-off)."""
    rng = np.random.default_rng(16)
    c, (a, b) = np.array([1.0, 2.0]), (1.5, 0.6)
    q = rng.uniform(-2.5, 2.5, (3000, 2))
    sd = g.ellipse_signed_distance(c + q, c, (a, b))
    np.testing.assert_array_equal(sd < 0, (q[:, 0] / a) ** 2 + (q[:, 1] / b) ** 2 < 1)
    np.testing.assert_allclose(g.ellipse_signed_distance(c[::-1] + q[:, ::-1], c[::-1], (b, a)), sd, atol=ROUNDOFF)
    np.testing.assert_allclose(g.ellipse_signed_distance(c - q, c, (a, b)), sd, atol=ROUNDOFF)
    with pytest.raises(ValueError, match="semi_axes"):
        g.ellipse_distance(q, c, (-1.0, 1.0))
