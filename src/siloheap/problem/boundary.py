r"""The labelled parts of a silo's boundary: what each piece of ∂Ω is called, where it lies, what it is.

The boundary of every silo is a tuple of :class:`BoundaryPart` — a label, a piece of
geometry (an end point in 1D, a straight :class:`Segment` or an elliptic or circular
:class:`Arc` in 2D) and a kind. The parts cover ∂Ω and meet only at their ends, so
that the sum of their measures is the perimeter (the number of end points in 1D).
Every discretisation labels the faces of its control volumes that lie on the
boundary with the part they lie on (:mod:`siloheap.discretisations.boundary`), and the
evolution's steppers read the kinds from there.

A part is a ``"wall"`` (no flux: ∂u/∂n = 0 for the transport) or ``"open"`` (an open
edge: the standing layer is held at the floor, u = 0, and the rolling layer flows out
upwind, docs/open-edges.md §1); the labels are the names a case file uses for the
parts (docs/case-files.md, "Boundary parts"), and its ``[boundary]`` table opens some of
them (:mod:`siloheap.problem.openings`).

References
----------
docs/case-files.md; docs/open-edges.md.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..errors import CaseError

__all__ = [
    "BOUNDARY_KINDS",
    "ON_BOUNDARY_RTOL",
    "BoundaryPart",
    "EndPoint",
    "Segment",
    "Arc",
    "nearest_part",
    "require_kinds",
]

#: The kinds a boundary part can have. A wall lets nothing through; material that
#: reaches an open part leaves the silo.
BOUNDARY_KINDS = ("wall", "open")
#: Relative tolerance (times the silo's diameter) within which a point lies on a part.
ON_BOUNDARY_RTOL = 1e-9


def _points(points, dim):
    return np.asarray(points, dtype=float).reshape(-1, dim)


@dataclass(frozen=True)
class EndPoint:
    """An end of an interval, the point ``at`` (a 1-tuple): a part of a 1D boundary."""

    at: tuple

    dim = 1

    @property
    def measure(self):
        """1: the counting measure of the boundary of an interval."""
        return 1.0

    def distance(self, points):
        """Distance of points (k, 1) to the end point, shape (k,)."""
        return np.abs(_points(points, 1)[:, 0] - self.at[0])


@dataclass(frozen=True)
class Segment:
    """The straight wall from ``start`` to ``end`` (2-tuples)."""

    start: tuple
    end: tuple

    dim = 2

    @property
    def measure(self):
        """Length |end − start|."""
        return float(math.dist(self.start, self.end))

    def distance(self, points):
        """Euclidean distance of points (k, 2) to the segment, shape (k,)."""
        p = _points(points, 2)
        a, b = np.array(self.start), np.array(self.end)
        ab = b - a
        t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
        return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


@dataclass(frozen=True)
class Arc:
    r"""The arc of the ellipse ((x − cx)/a)² + ((y − cy)/b)² = 1 (a circle when a = b) between two polar angles.

    ``angles = (θ₀, θ₁)`` in degrees, θ₀ < θ₁ ≤ θ₀ + 360, counter-clockwise; the polar
    angle of a point is that of x − center (atan2), not the ellipse's parameter.
    ``(0, 360)`` is the whole curve.
    """

    center: tuple
    semi_axes: tuple
    angles: tuple = (0.0, 360.0)

    dim = 2

    def __post_init__(self):
        lo, hi = (float(a) for a in self.angles)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi <= lo + 360.0):
            raise CaseError("boundary.angles", f"must be [a, b] with a < b ≤ a + 360 degrees (got {[lo, hi]})")
        object.__setattr__(self, "angles", (lo, hi))

    @property
    def whole(self):
        """True when the arc is the whole curve."""
        return self.angles[1] - self.angles[0] == 360.0

    def _parameter(self, polar):
        """The ellipse's parameter t (x = a cos t, y = b sin t) at polar angles (radians), continuous in them."""
        a, b = self.semi_axes
        return polar + np.arctan2((a - b) * np.sin(2 * polar), (a + b) - (a - b) * np.cos(2 * polar))

    @property
    def measure(self):
        r"""Arc length: R Δθ on a circle, :math:`\int \sqrt{a^2\sin^2 t + b^2\cos^2 t}\,dt` on an ellipse."""
        a, b = self.semi_axes
        lo, hi = np.radians(self.angles)
        if a == b:
            return float(a * (hi - lo))
        from scipy.integrate import quad

        t0, t1 = self._parameter(np.array([lo, hi]))
        value, _ = quad(lambda t: math.hypot(a * math.sin(t), b * math.cos(t)), t0, t1, epsabs=0.0, epsrel=1e-13,
                        limit=200)  # fmt: skip
        return float(value)

    def polar_angle(self, points):
        """Polar angle of points (k, 2) about the centre, in degrees in [θ₀, θ₀ + 360)."""
        d = _points(points, 2) - np.array(self.center)
        theta = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
        return self.angles[0] + np.mod(theta - self.angles[0], 360.0)

    def _ends(self):
        a, b = self.semi_axes
        t = self._parameter(np.radians(np.array(self.angles)))
        return np.array(self.center) + np.column_stack([a * np.cos(t), b * np.sin(t)])

    def distance(self, points):
        """Distance of points (k, 2) to the arc, shape (k,).

        Exact on a circle. On an ellipse: the distance to the whole curve where the
        point's polar angle lies in the arc's range, else to the nearer end — exact for
        points on the curve and for the whole ellipse.
        """
        p = _points(points, 2)
        c = np.array(self.center)
        a, b = self.semi_axes
        if a == b:
            to_curve = np.abs(np.linalg.norm(p - c, axis=1) - a)
        else:
            from . import geometry

            to_curve = geometry.ellipse_distance(p, c, np.array(self.semi_axes))
        if self.whole:
            return to_curve
        inside = self.polar_angle(p) <= self.angles[1]
        ends = self._ends()
        to_end = np.minimum(np.linalg.norm(p - ends[0], axis=1), np.linalg.norm(p - ends[1], axis=1))
        return np.where(inside, to_curve, to_end)


@dataclass(frozen=True)
class BoundaryPart:
    """A labelled part of a silo's boundary.

    Parameters
    ----------
    label : str
        The part's name, unique in its silo (docs/case-files.md).
    geometry : EndPoint, Segment or Arc
        Where the part lies.
    kind : str
        One of :data:`BOUNDARY_KINDS` (``"wall"`` or ``"open"``).
    """

    label: str
    geometry: object
    kind: str = "wall"

    def __post_init__(self):
        if not isinstance(self.label, str) or not self.label:
            raise CaseError("boundary", f"a part's label must be a non-empty string (got {self.label!r})")
        if self.kind not in BOUNDARY_KINDS:
            raise CaseError("boundary", f"kind must be one of {', '.join(BOUNDARY_KINDS)} (got {self.kind!r})")

    @property
    def measure(self):
        """Length of the part (1 for an end point of an interval)."""
        return self.geometry.measure

    def distance(self, points):
        """Distance of points (k, d) to the part, shape (k,)."""
        return self.geometry.distance(points)

    @property
    def open(self):
        """True for an open part (u = 0, free outflow)."""
        return self.kind == "open"

    def holds(self, points, tol):
        """Whether points (k, d) lie on the part, to the absolute tolerance tol; shape (k,)."""
        return self.distance(points) <= tol


def nearest_part(parts, points):
    """The part nearest to each point and the distance to it.

    A point on the boundary lies on the part returned, up to round-off; a point where
    two parts meet (a corner) is given the first of them.

    Parameters
    ----------
    parts : sequence of BoundaryPart
    points : array_like, shape (k, d)

    Returns
    -------
    index : ndarray of int, shape (k,)
        Position of the nearest part in ``parts``.
    distance : ndarray, shape (k,)
    """
    dim = parts[0].geometry.dim
    p = _points(points, dim)
    index = np.zeros(len(p), dtype=np.int64)
    best = np.full(len(p), np.inf)
    segments = [k for k, part in enumerate(parts) if isinstance(part.geometry, Segment)]
    others = [k for k in range(len(parts)) if k not in set(segments)]
    for k in others:
        d = parts[k].distance(p)
        closer = d < best
        index[closer], best[closer] = k, d[closer]
    if segments:
        # All straight parts at once, in chunks of points (polygons with many edges).
        a = np.array([parts[k].geometry.start for k in segments])
        ab = np.array([parts[k].geometry.end for k in segments]) - a
        squared = np.einsum("sd,sd->s", ab, ab)
        chunk = max(1, 2**20 // len(segments))
        for lo in range(0, len(p), chunk):
            q = p[lo : lo + chunk, None, :] - a[None]
            t = np.clip(np.einsum("ksd,sd->ks", q, ab) / squared, 0.0, 1.0)
            d = np.linalg.norm(q - t[..., None] * ab[None], axis=2)
            first = np.argmin(d, axis=1)
            d = d[np.arange(len(d)), first]
            closer = d < best[lo : lo + chunk]
            rows = lo + np.flatnonzero(closer)
            index[rows] = np.array(segments)[first[closer]]
            best[rows] = d[closer]
    return index, best


def require_kinds(parts, labels, kinds, where):
    """Raise unless every part named by ``labels`` has one of ``kinds``.

    Parameters
    ----------
    parts : sequence of BoundaryPart
    labels : array_like of int
        Positions in ``parts`` (of the faces of a discretisation).
    kinds : sequence of str
        The kinds the caller implements.
    where : str
        Who asks, for the message ("the grid evolution").

    Raises
    ------
    CaseError
        Naming the first part of another kind.
    """
    for k in np.unique(np.asarray(labels, dtype=np.int64)):
        part = parts[k]
        if part.kind not in kinds:
            raise CaseError(
                "boundary", f"{where} implements {' and '.join(kinds)} parts only; part {part.label!r} is {part.kind}"
            )
