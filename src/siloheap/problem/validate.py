r"""What a silo must satisfy to be computed on: scale and placement, and its features against h.

Floating point and the mesher set limits that no single key's range expresses; this
module states them in relative terms, once, and refuses what lies beyond them with a
one-line :class:`~siloheap.errors.CaseError` that names the key, before any grid or
mesh is built:

* **scale** (:func:`check_scale`, when the silo is made): every length lies in
  [MIN_LENGTH, MAX_LENGTH], so that areas, h² and the sources' masses neither
  overflow nor underflow (a disk of radius 1e200 has an area of inf);
* **placement**: the silo lies within MAX_OFFSET_RATIO of its own size from the
  origin, so that its coordinates resolve its walls (a unit disk centred at
  (1e16, 1e16) has coordinates 2 apart: every point of it rounds to a few);
* **features against h** (:func:`check_features`, before the mesher is called): the
  smallest feature of the silo — a hole's radius, the gap between a hole and the wall,
  an ellipse's minor semi-axis, a polygon's shortest edge or narrowest neck — is at
  least MESH_FEATURE_RATIO · h. A quality mesh resolves every feature with triangles
  about as small as the feature, along all of its length: a region of width w needs
  about twice its length over w nodes (measured: an annulus whose hole is 1e-6 from the
  wall, h = 0.1, 8.3·10⁶ nodes and 18 s of meshing; a needle ellipse 1 × 1e-7, 2·10⁷
  nodes), and the evolution's time step shrinks with the smallest triangle;
* **the exchange against round-off** (:func:`check_exchange_resolved`, before a
  similarity solution or a stability analysis): on slopes the similarity state's
  exchange e(U) = γ(α − |∇U|) is α times about β/(γL) (L the silo's size: the rolling
  layer carries the pour across the silo, βαV ≈ cL, and e V = c); heights of size αL
  give slopes rounded to ε·L/h of α, so β/(γL) must exceed that by 1/EXCHANGE_RTOL;
* **the intensity against the exchange** (:func:`check_time_scales`, when the
  evolution's stepper is built): the pour's transport runs at the rate βc/(γL), the
  exchange at γα (docs/stability.md §1: only the similarity pair, not the evolution,
  is invariant under f → λf); an explicit step follows the faster, a verdict waits for
  the slower, so a run without evolution.max_steps whose ratio exceeds
  MAX_RATE_RATIO is refused;
* **size of the description**: a polygon has at most MAX_VERTICES vertices (its
  simplicity test and the feature search compare every pair of edges); a moving
  ball's path at most MAX_PATH_ROWS rows, and its stay inside the silo is checked at
  MAX_PATH_SAMPLES centres at most (:func:`check_path_inside`: a ball of radius 1e-6
  sampled every tenth of its radius hung the check).

Each silo names its own lengths and features (``Silo.lengths()``,
``Silo.features()``); this module judges them.

References
----------
docs/case-files.md (the limits, per key).
"""

import numpy as np

from ..errors import CaseError

__all__ = [
    "MIN_LENGTH",
    "MAX_LENGTH",
    "MAX_OFFSET_RATIO",
    "MESH_FEATURE_RATIO",
    "MAX_VERTICES",
    "MAX_PATH_ROWS",
    "MAX_PATH_SAMPLES",
    "check_scale",
    "check_features",
    "check_vertex_count",
    "polygon_features",
    "check_path_inside",
    "check_inlets_on_mesh",
    "EXCHANGE_RTOL",
    "check_exchange_resolved",
    "MAX_RATE_RATIO",
    "check_time_scales",
]

#: Lengths (sizes, radii, coordinates' spans) at least this: a square of it is a normal
#: float (1e-200), and so are the cell areas and source masses built from it.
MIN_LENGTH = 1e-100
#: Lengths at most this: the square and the product with an intensity stay finite.
MAX_LENGTH = 1e100
#: The largest coordinate at most this many times the silo's size: its rounding
#: (2.2e-16 relative) then stays below 2.2e-8 of the size.
MAX_OFFSET_RATIO = 1e8
#: The smallest feature of a meshed silo at least this fraction of h.
MESH_FEATURE_RATIO = 1e-2
#: The similarity state's exchange α − |∇U| resolved by the slopes' round-off to this
#: relative accuracy at least (measured, 1D box, h = 0.1 and 0.01: Newton on the
#: finite elements converges down to β/(γL) = 1e-9 · L/h and fails below 1e-10 · L/h,
#: where this bound, 2.2e-16 · (L/h) / 1e-6, lies).
EXCHANGE_RTOL = 1e-6
#: The transport's rate βc/(γL) at most this many times the exchange's γα in a run
#: without max_steps (measured, 1D box, h = 0.05: ratio 2e5 (intensity 1e6) ends
#: "does not settle" after 152 075 steps; ratio 2e8 had not reached every wall after
#: 20 000 steps, at t = 9e-4 of an exchange time 1).
MAX_RATE_RATIO = 1e6
#: Vertices of a polygon at most (checking one of 2000 vertices takes about a second).
MAX_VERTICES = 2000
#: A moving ball's path: at most this many rows ...
MAX_PATH_ROWS = 10_000
#: ... and its stay inside the silo checked at this many centres at most.
MAX_PATH_SAMPLES = 20_000


def check_scale(silo):
    """Refuse a silo whose lengths or placement floating point cannot carry.

    Parameters
    ----------
    silo : siloheap.problem.domains.Silo
        Its ``lengths()`` (key, value) pairs and its ``placement_key``.

    Raises
    ------
    CaseError
        Naming the key of the offending length, or the key that places the silo.
    """
    lengths = silo.lengths()
    for key, value in lengths:
        if not MIN_LENGTH <= value <= MAX_LENGTH:
            raise CaseError(
                key,
                f"{value:.3g} is outside the lengths computed on, {MIN_LENGTH:g} to {MAX_LENGTH:g} (rescale the case)",
            )
    lower, upper = silo.bounds()
    size = max(value for _, value in lengths)
    offset = float(np.max(np.abs(np.concatenate([lower, upper]))))
    if offset > MAX_OFFSET_RATIO * size:
        raise CaseError(
            silo.placement_key,
            f"the silo lies {offset:.3g} from the origin, {offset / size:.3g} times its size "
            f"(at most {MAX_OFFSET_RATIO:g}): its coordinates would not resolve its walls; move it near the origin",
        )


def check_features(silo, h):
    """Refuse a silo with a feature a mesh of size h cannot resolve in a sane number of triangles.

    Parameters
    ----------
    silo : siloheap.problem.domains.Silo
        Its ``features()``: (key, size, what) triples.
    h : float

    Raises
    ------
    CaseError
        Naming the key of the smallest feature below MESH_FEATURE_RATIO · h.
    """
    floor = MESH_FEATURE_RATIO * h
    for key, size, what in sorted(silo.features(), key=lambda item: item[1]):
        if size < floor:
            raise CaseError(
                key,
                f"{what} is {size:.3g}, below h/{1 / MESH_FEATURE_RATIO:g} = {floor:.3g}: a mesh of size h = {h:g} "
                f"would need triangles that small all along it; use grid.h ≤ {size / MESH_FEATURE_RATIO:.3g} "
                "or widen the silo there",
            )


def check_vertex_count(count, key):
    """Refuse a polygon of more than MAX_VERTICES vertices."""
    if count > MAX_VERTICES:
        raise CaseError(key, f"{count} vertices: at most {MAX_VERTICES} are taken (simplify the outline)")


def polygon_features(vertices):
    """The shortest edge and the narrowest neck of a closed polygon.

    The neck at a vertex is its distance to the nearest edge not incident to it: the
    width of the polygon there, or of the gap between two of its parts.

    Parameters
    ----------
    vertices : ndarray, shape (k, 2)

    Returns
    -------
    shortest_edge, narrowest_neck : float
    """
    a = np.asarray(vertices, dtype=float)
    b = np.roll(a, -1, axis=0)
    k = len(a)
    edge = b - a
    length2 = np.einsum("ij,ij->i", edge, edge)
    neck2 = np.inf
    chunk = max(1, 2**20 // k)
    for start in range(0, k, chunk):
        p = a[start : start + chunk]
        d = p[:, None, :] - a[None, :, :]
        s = np.clip(np.einsum("pki,ki->pk", d, edge) / length2, 0.0, 1.0)
        gap = d - s[..., None] * edge
        dist2 = np.einsum("pki,pki->pk", gap, gap)
        rows = np.arange(start, start + len(p))
        dist2[np.arange(len(p)), rows] = np.inf  # edge i starts at vertex i
        dist2[np.arange(len(p)), (rows - 1) % k] = np.inf  # edge i − 1 ends there
        neck2 = min(neck2, float(dist2.min()))
    return float(np.sqrt(length2.min())), float(np.sqrt(neck2))


def check_path_inside(silo, centres, radius, key):
    """Refuse a moving ball that leaves the silo along its piecewise linear path.

    The ball is checked at centres no further apart than a tenth of its radius; when
    that would take more than MAX_PATH_SAMPLES centres, at MAX_PATH_SAMPLES centres
    spread over the path's length, each ball widened by half their spacing, so that
    every ball between two checked centres lies inside a checked one.

    Parameters
    ----------
    silo : siloheap.problem.domains.Silo
    centres : ndarray, shape (k, d)
        The path's centres, in order.
    radius : float
    key : str
        The path's key, for the message.

    Raises
    ------
    CaseError
        Naming ``key``: too many rows, or the centre near which the ball leaves.
    """
    if len(centres) > MAX_PATH_ROWS:
        raise CaseError(key, f"{len(centres)} rows: at most {MAX_PATH_ROWS} are taken")
    lengths = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    total = float(lengths.sum())
    capped = total > 0 and 10 * total / radius > MAX_PATH_SAMPLES
    for a, b, length in zip(centres[:-1], centres[1:], lengths):
        n = MAX_PATH_SAMPLES * length / total if capped else 10 * length / radius
        n = max(1, int(np.ceil(n)))
        widen = 0.5 * length / n if capped else 0.0
        for s in np.linspace(0.0, 1.0, n + 1):
            c = (1 - s) * a + s * b
            if not silo.contains_ball(c, radius + widen):
                raise CaseError(key, f"the ball leaves the silo near the centre {c.round(6).tolist()}")


def check_inlets_on_mesh(source, h):
    """Refuse a ball or a box smaller than MESH_FEATURE_RATIO · h for the finite elements.

    Their load integrates each inlet over the elements it cuts, subdivided a few times
    (docs/method.md §4); an inlet far smaller than an element falls between the
    subdivision's points and loads nothing (a ball of radius 1e-8 at h = 0.1: a zero
    load, a singular system). Such an inlet is a point mass at the mesh's scale.

    Parameters
    ----------
    source : siloheap.problem.sources.Source
    h : float

    Raises
    ------
    CaseError
        Naming the term's radius (or its box), with the point source to use instead.
    """
    floor = MESH_FEATURE_RATIO * h
    for k, term in enumerate(source):
        if term.kind == "ball":
            size, key = float(term.radius), f"source[{k}].radius"
        elif term.kind == "box":
            size, key = float(np.min(np.asarray(term.upper) - np.asarray(term.lower))), f"source[{k}].upper"
        else:
            continue
        if size < floor:
            raise CaseError(
                key,
                f"the inlet's size {size:.3g} is below h/{1 / MESH_FEATURE_RATIO:g} = {floor:.3g}: the finite elements "
                'cannot integrate it; at this h it is a point source (kind = "point", its mass)',
            )


def check_exchange_resolved(silo, material, h):
    r"""Refuse a rolling layer so thin against the silo that the similarity state's exchange is round-off.

    In the similarity state the rolling layer carries the pour to the walls along
    slopes close to α: βα V ≈ c L and γ(α − |∇U|) V = c give a relative gap
    (α − |∇U|)/α ≈ β/(γL), the model's own dimensionless group (docs/stability.md §1:
    it is invariant under x → λx, t → t/μ and the scaling of f). The heights, of size
    αL, carry the slopes (differences over h) to ε·L/h of α; the gap is then known to
    ε·(L/h)/(β/(γL)) of itself, and V = c/(γ gap) no better. Where that exceeds
    :data:`EXCHANGE_RTOL` no solver in double precision can find the state (measured:
    Newton's decrement stalls at about 0.015 ε (L/h)/(β/(γL)), 4e-8 for β = 1e-9,
    L = 1, h = 0.1).

    Parameters
    ----------
    silo : siloheap.problem.domains.Silo
    material : siloheap.problem.material.Material
    h : float

    Raises
    ------
    CaseError
        Naming ``material.beta``, with the group and the bound.
    """
    size = silo.span
    group = float(material.beta) / (float(material.gamma) * size)
    floor = np.finfo(float).eps * (size / h) / EXCHANGE_RTOL
    if not group >= floor:
        raise CaseError(
            "material.beta",
            f"the group β/(γL) = {group:.3g} (L = {size:.3g}, the silo's size) is below ε·(L/h)/{EXCHANGE_RTOL:g} = "
            f"{floor:.3g}: the similarity state's exchange α − |∇U| ≈ αβ/(γL) is lost to the slopes' round-off "
            "at this h (raise β against γL, or coarsen h)",
        )


def check_time_scales(material, c, length, max_steps):
    r"""Refuse an unbounded evolution whose pour is so fast against the exchange that it cannot end.

    Rolling grains cross the heap at the rate βc/(γL) (:func:`siloheap.evolution.trackers.
    relaxation_time`), the layers exchange at the rate γα. The explicit step follows the
    transport (Δt ∝ 1/c on the similarity state), and the approach to similarity, or the
    oscillation's verdict, waits for the exchange: the steps a run needs grow like the
    ratio Π = βc/(γ²αL). The similarity pair scales exactly with c (U, λV, λc), the
    evolution does not: Π is the model's own group (c* itself is a value of it). A run
    without ``evolution.max_steps`` whose Π exceeds :data:`MAX_RATE_RATIO` is refused;
    with it, it runs its steps.

    Raises
    ------
    CaseError
        Naming ``source``, with Π and the bound.
    """
    if max_steps is not None or not c > 0:
        return
    ratio = float(material.beta) * c / (float(material.gamma) ** 2 * float(material.alpha) * length)
    if ratio > MAX_RATE_RATIO:
        raise CaseError(
            "source",
            f"its mean intensity c = {c:.3g} makes the transport's rate βc/(γL) {ratio:.3g} times the exchange's γα "
            f"(at most {MAX_RATE_RATIO:g} without evolution.max_steps): the explicit steps follow the transport and "
            "the run's end waits for the exchange, about that many times more steps; give evolution.max_steps, or "
            "siloheap similarity for the similarity pair, which scales exactly with c",
        )
