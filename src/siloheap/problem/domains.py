"""Silo cross-sections: the domains Ω in which the heap grows.

A silo is plain data — its shape and size — with the geometric queries the solvers
need: bounds, measure, whether points, balls and boxes lie inside it, its boundary as
labelled parts (:mod:`siloheap.problem.boundary`; the labels are listed in
docs/case-files.md) and (in 2D) boundary loops for a mesher. Meshes and grids are
built from silos elsewhere (:mod:`siloheap.discretisations`).
"""

from abc import ABC, abstractmethod
from dataclasses import dataclass, field, fields
from typing import ClassVar

import numpy as np

from .. import schema
from ..errors import CaseError
from . import geometry, units, validate
from .boundary import ON_BOUNDARY_RTOL, Arc, BoundaryPart, EndPoint, Segment, nearest_part

__all__ = [
    "Silo",
    "Interval",
    "Rectangle",
    "Disk",
    "Ellipse",
    "Annulus",
    "Polygon",
    "LShape",
    "SILO_KINDS",
    "RECTANGLE_LABELS",
    "LSHAPE_LABELS",
]

#: Relative tolerance (times the silo's diameter) of the inside tests: a point on the
#: wall up to round-off counts as inside the closed silo.
INSIDE_RTOL = 1e-9


def _as_point(value, dim, key):
    return units.vector(value, dim, key, kind="length")


def _positive(value, key):
    return units.number(value, key, kind="length")


def _set_length(silo, name):
    """Store the field ``name`` of a frozen silo as a positive length (a quantity with units read into metres)."""
    value = getattr(silo, name)
    if isinstance(value, str):
        object.__setattr__(silo, name, _positive(value, f"silo.{name}"))
    else:
        _positive(value, f"silo.{name}")


class Silo(schema.Table, ABC, family="silo", selector="shape"):
    """A silo cross-section Ω ⊂ ℝ^d (d = 1 or 2), closed: walls belong to it.

    Each shape is a frozen dataclass registered under its ``shape`` name
    (``Silo.registry``); its fields are the keys of the ``[silo]`` table.
    """

    dim: ClassVar[int]
    #: True when every wall lies on a line x = const or y = const (:meth:`wall_lines`),
    #: so that a grid can put every wall on its lines (interval, rectangle, L-shape).
    grid_aligned: ClassVar[bool] = False

    @abstractmethod
    def bounds(self):
        """Bounding box.

        Returns
        -------
        lower, upper : ndarray, shape (d,)
        """

    @property
    def span(self):
        """The silo's size L in the model's groups: its bounding box's longest side."""
        lower, upper = self.bounds()
        return float(np.max(np.asarray(upper, dtype=float) - np.asarray(lower, dtype=float)))

    @property
    @abstractmethod
    def area(self):
        """Measure of Ω (a length in 1D)."""

    @abstractmethod
    def contains(self, points, tol=None):
        """Whether points lie in the closed silo.

        Parameters
        ----------
        points : array_like, shape (n, d)
        tol : float, optional
            Absolute tolerance; default ``INSIDE_RTOL`` times the diameter.

        Returns
        -------
        ndarray of bool, shape (n,)
        """

    @abstractmethod
    def contains_ball(self, center, radius):
        """Whether the closed ball B(center, radius) lies in the closed silo."""

    @abstractmethod
    def contains_box(self, lower, upper):
        """Whether the closed box [lower, upper] lies in the closed silo."""

    def params(self):
        """The case-file keys that describe this silo, as a dict."""
        out = {"shape": self.kind}
        for f in fields(self):
            if f.init:
                value = getattr(self, f.name)
                out[f.name] = [list(v) for v in value] if f.name == "vertices" else (
                    list(value) if isinstance(value, tuple) else float(value)
                )
        return out

    #: The key that places the silo in the plane (refused when the silo lies too far
    #: from the origin for its size: :func:`siloheap.problem.validate.check_scale`).
    placement_key: ClassVar[str] = "silo.center"

    @abstractmethod
    def lengths(self):
        """The silo's given lengths, for the scale check.

        Returns
        -------
        list of (str, float)
            (key, value) pairs.
        """

    def features(self):
        """The smallest features a mesh of the silo must resolve.

        Returns
        -------
        list of (str, float, str)
            (key, size, what it is) triples; empty where the silo is only ever
            discretised on its own lattice (an interval).
        """
        return []

    @property
    def diameter(self):
        """Diameter of the bounding box."""
        lower, upper = self.bounds()
        return float(np.linalg.norm(upper - lower))

    def _tol(self, tol):
        return INSIDE_RTOL * self.diameter if tol is None else tol

    @abstractmethod
    def boundary_parts(self):
        """The labelled parts of the boundary, which together cover it.

        Returns
        -------
        tuple of siloheap.problem.boundary.BoundaryPart
            In 2D the outer wall first, then the walls of holes.
        """

    def boundary_part_of(self, points, rtol=ON_BOUNDARY_RTOL):
        """Which part each boundary point (or segment midpoint) lies on.

        Parameters
        ----------
        points : array_like, shape (k, d)
        rtol : float
            A point lies on a part within rtol times the silo's diameter.

        Returns
        -------
        ndarray of int, shape (k,)
            Position in :meth:`boundary_parts` of the nearest part, −1 where no part
            lies within the tolerance.
        """
        index, distance = nearest_part(self.boundary_parts(), points)
        return np.where(distance <= rtol * self.diameter, index, -1)

    def wall_lines(self):
        """The coordinates of the lines x = const (and y = const) that carry the walls.

        Only for a grid-aligned silo.

        Returns
        -------
        list of ndarray
            Per axis, the sorted coordinates; the first and last are the bounding box.
        """
        raise NotImplementedError(f"the walls of a {self.kind} silo do not lie on grid lines")

    def boundary_loops(self, h):
        """Closed polygonal loops approximating the walls, vertices at most h apart.

        Returns
        -------
        list of ndarray, shape (k, 2)
            The outer wall first (counter-clockwise), then the walls of holes.
        """
        raise NotImplementedError(f"a {self.kind} silo has no boundary loops")

    def hole_points(self):
        """One point inside each hole of the silo (for the mesher), shape (k, 2)."""
        return np.zeros((0, 2))


def _points(points, dim):
    pts = np.asarray(points, dtype=float)
    return pts.reshape(-1, dim)


@dataclass(frozen=True)
class Interval(Silo, kind="interval"):
    """The interval Ω = (0, length)."""

    length: float
    dim: ClassVar[int] = 1
    grid_aligned: ClassVar[bool] = True

    placement_key: ClassVar[str] = "silo.length"

    def __post_init__(self):
        _set_length(self, "length")
        validate.check_scale(self)

    def lengths(self):
        return [("silo.length", float(self.length))]

    def bounds(self):
        return np.array([0.0]), np.array([float(self.length)])

    @property
    def area(self):
        return float(self.length)

    def contains(self, points, tol=None):
        x = _points(points, 1)[:, 0]
        tol = self._tol(tol)
        return (x >= -tol) & (x <= self.length + tol)

    def contains_ball(self, center, radius):
        return self.contains_box(np.asarray(center) - radius, np.asarray(center) + radius)

    def contains_box(self, lower, upper):
        return bool(self.contains([lower, upper]).all())

    def boundary_parts(self):
        return (BoundaryPart("left", EndPoint((0.0,))), BoundaryPart("right", EndPoint((float(self.length),))))

    def wall_lines(self):
        return [np.array([0.0, float(self.length)])]


@dataclass(frozen=True)
class Rectangle(Silo, kind="rectangle"):
    """The rectangle Ω = (0, Lx) × (0, Ly)."""

    size: tuple
    dim: ClassVar[int] = 2
    grid_aligned: ClassVar[bool] = True

    def __post_init__(self):
        size = _as_point(self.size, 2, "silo.size")
        for k in range(2):
            _positive(size[k], f"silo.size[{k}]")
        object.__setattr__(self, "size", tuple(size.tolist()))
        validate.check_scale(self)

    placement_key: ClassVar[str] = "silo.size"

    def lengths(self):
        return [(f"silo.size[{k}]", float(self.size[k])) for k in range(2)]

    def features(self):
        return [("silo.size", float(min(self.size)), "the rectangle's shorter side")]

    def bounds(self):
        return np.zeros(2), np.array(self.size)

    @property
    def area(self):
        return float(self.size[0] * self.size[1])

    def contains(self, points, tol=None):
        p = _points(points, 2)
        tol = self._tol(tol)
        return np.all((p >= -tol) & (p <= np.array(self.size) + tol), axis=1)

    def contains_ball(self, center, radius):
        c = np.asarray(center, dtype=float)
        return self.contains_box(c - radius, c + radius)

    def contains_box(self, lower, upper):
        return bool(self.contains([lower, upper]).all())


    def boundary_loops(self, h):
        return [_polyline(_rectangle_vertices(np.zeros(2), np.array(self.size)), h)]

    def boundary_parts(self):
        return _polygon_parts(_rectangle_vertices(np.zeros(2), np.array(self.size)), RECTANGLE_LABELS)

    def wall_lines(self):
        return [np.array([0.0, float(self.size[0])]), np.array([0.0, float(self.size[1])])]


@dataclass(frozen=True)
class Disk(Silo, kind="disk"):
    """The disk |x − center| < radius: a cylindrical silo."""

    radius: float
    center: tuple = (0.0, 0.0)
    dim: ClassVar[int] = 2

    def __post_init__(self):
        _set_length(self, "radius")
        object.__setattr__(self, "center", tuple(_as_point(self.center, 2, "silo.center").tolist()))
        validate.check_scale(self)

    def lengths(self):
        return [("silo.radius", float(self.radius))]

    def features(self):
        return [("silo.radius", float(self.radius), "the disk's radius")]

    def bounds(self):
        c = np.array(self.center)
        return c - self.radius, c + self.radius

    @property
    def area(self):
        return float(np.pi * self.radius**2)

    def contains(self, points, tol=None):
        r = np.linalg.norm(_points(points, 2) - np.array(self.center), axis=1)
        return r <= self.radius + self._tol(tol)

    def contains_ball(self, center, radius):
        d = np.linalg.norm(np.asarray(center, dtype=float) - np.array(self.center))
        return bool(d + radius <= self.radius + self._tol(None))

    def contains_box(self, lower, upper):
        return bool(self.contains(_rectangle_vertices(lower, upper)).all())


    def boundary_loops(self, h):
        return [_circle(np.array(self.center), self.radius, h)]

    def boundary_parts(self):
        return (BoundaryPart("rim", Arc(self.center, (float(self.radius),) * 2)),)


@dataclass(frozen=True)
class Ellipse(Silo, kind="ellipse"):
    """The ellipse ((x − cx)/a)² + ((y − cy)/b)² < 1 with axes along x and y."""

    semi_axes: tuple
    center: tuple = (0.0, 0.0)
    dim: ClassVar[int] = 2

    def __post_init__(self):
        axes = _as_point(self.semi_axes, 2, "silo.semi_axes")
        for k in range(2):
            _positive(axes[k], f"silo.semi_axes[{k}]")
        object.__setattr__(self, "semi_axes", tuple(axes.tolist()))
        object.__setattr__(self, "center", tuple(_as_point(self.center, 2, "silo.center").tolist()))
        validate.check_scale(self)

    def lengths(self):
        return [(f"silo.semi_axes[{k}]", float(self.semi_axes[k])) for k in range(2)]

    def features(self):
        return [("silo.semi_axes", float(min(self.semi_axes)), "the ellipse's minor semi-axis")]

    def bounds(self):
        c, ab = np.array(self.center), np.array(self.semi_axes)
        return c - ab, c + ab

    @property
    def area(self):
        return float(np.pi * self.semi_axes[0] * self.semi_axes[1])

    def contains(self, points, tol=None):
        sd = geometry.ellipse_signed_distance(_points(points, 2), np.array(self.center), np.array(self.semi_axes))
        return sd <= self._tol(tol)

    def contains_ball(self, center, radius):
        sd = geometry.ellipse_signed_distance(
            np.asarray(center, dtype=float).reshape(1, 2), np.array(self.center), np.array(self.semi_axes)
        )[0]
        return bool(sd <= -radius + self._tol(None))

    def contains_box(self, lower, upper):
        return bool(self.contains(_rectangle_vertices(lower, upper)).all())


    def boundary_loops(self, h):
        return [_ellipse(np.array(self.center), np.array(self.semi_axes), h)]

    def boundary_parts(self):
        return (BoundaryPart("rim", Arc(self.center, self.semi_axes)),)


@dataclass(frozen=True)
class Annulus(Silo, kind="annulus"):
    """The annulus inner_radius < |x − center| < radius: a silo with a central column."""

    radius: float
    inner_radius: float
    center: tuple = (0.0, 0.0)
    dim: ClassVar[int] = 2

    def __post_init__(self):
        _set_length(self, "radius")
        _set_length(self, "inner_radius")
        if self.inner_radius >= self.radius:
            raise CaseError(
                "silo.inner_radius", f"must be smaller than silo.radius = {self.radius} (got {self.inner_radius})"
            )
        object.__setattr__(self, "center", tuple(_as_point(self.center, 2, "silo.center").tolist()))
        validate.check_scale(self)

    def lengths(self):
        return [("silo.radius", float(self.radius)), ("silo.inner_radius", float(self.inner_radius))]

    def features(self):
        return [
            ("silo.inner_radius", float(self.inner_radius), "the hole's radius"),
            ("silo.inner_radius", float(self.radius - self.inner_radius), "the gap between the hole and the wall"),
        ]

    def bounds(self):
        c = np.array(self.center)
        return c - self.radius, c + self.radius

    @property
    def area(self):
        return float(np.pi * (self.radius**2 - self.inner_radius**2))

    def contains(self, points, tol=None):
        r = np.linalg.norm(_points(points, 2) - np.array(self.center), axis=1)
        tol = self._tol(tol)
        return (r <= self.radius + tol) & (r >= self.inner_radius - tol)

    def contains_ball(self, center, radius):
        d = np.linalg.norm(np.asarray(center, dtype=float) - np.array(self.center))
        tol = self._tol(None)
        return bool(d + radius <= self.radius + tol and d - radius >= self.inner_radius - tol)

    def contains_box(self, lower, upper):
        lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        if not self.contains(_rectangle_vertices(lower, upper)).all():
            return False
        # The box must also keep clear of the central column: its nearest point to
        # the centre is at least inner_radius away.
        nearest = np.clip(np.array(self.center), lower, upper)
        return bool(np.linalg.norm(nearest - np.array(self.center)) >= self.inner_radius - self._tol(None))


    def boundary_loops(self, h):
        c = np.array(self.center)
        return [_circle(c, self.radius, h), _circle(c, self.inner_radius, h)[::-1]]

    def hole_points(self):
        return np.array([self.center])

    def boundary_parts(self):
        return (
            BoundaryPart("outer", Arc(self.center, (float(self.radius),) * 2)),
            BoundaryPart("inner", Arc(self.center, (float(self.inner_radius),) * 2)),
        )


@dataclass(frozen=True)
class Polygon(Silo, kind="polygon"):
    """A simple polygon given by its vertices (either orientation).

    The vertices are kept counter-clockwise; a clockwise list is reversed, and
    ``clockwise`` remembers it, so that edge i is always the one from the given
    vertex i to vertex i + 1 (its label ``edge_i``) and :meth:`params` gives the
    vertices back in their given order.
    """

    vertices: tuple
    clockwise: bool = field(init=False, default=False, repr=False)
    dim: ClassVar[int] = 2

    placement_key: ClassVar[str] = "silo.vertices"

    def __post_init__(self):
        if isinstance(self.vertices, (list, tuple, np.ndarray)):
            validate.check_vertex_count(len(self.vertices), "silo.vertices")
        verts = units.points(self.vertices, 2, "silo.vertices", least=3)
        if not geometry.polygon_is_simple(verts):
            raise CaseError("silo.vertices", "the polygon must be simple (its edges may not cross or touch)")
        clockwise = bool(geometry.polygon_area(verts) < 0)
        if clockwise:
            verts = verts[::-1]
        object.__setattr__(self, "vertices", tuple(map(tuple, verts.tolist())))
        object.__setattr__(self, "clockwise", clockwise)
        validate.check_scale(self)

    def lengths(self):
        lower, upper = self.bounds()
        return [("silo.vertices", float(span)) for span in upper - lower]

    def features(self):
        edge, neck = validate.polygon_features(self._verts)
        return [
            ("silo.vertices", edge, "the polygon's shortest edge"),
            ("silo.vertices", neck, "the polygon's narrowest neck (a vertex's distance to the nearest other edge)"),
        ]

    def params(self):
        out = super().params()
        if self.clockwise and "vertices" in out:
            out["vertices"] = out["vertices"][::-1]
        return out

    @property
    def _verts(self):
        return np.array(self.vertices)

    def bounds(self):
        return self._verts.min(axis=0), self._verts.max(axis=0)

    @property
    def area(self):
        return float(geometry.polygon_area(self._verts))

    def contains(self, points, tol=None):
        return geometry.points_in_polygon(_points(points, 2), self._verts, tol=self._tol(tol))

    def contains_ball(self, center, radius):
        return bool(geometry.ball_in_polygon(np.asarray(center, dtype=float), radius, self._verts, tol=self._tol(None)))

    def contains_box(self, lower, upper):
        return bool(
            geometry.box_in_polygon(
                np.asarray(lower, dtype=float), np.asarray(upper, dtype=float), self._verts, tol=self._tol(None)
            )
        )


    def boundary_loops(self, h):
        return [_polyline(self._verts, h)]

    def boundary_parts(self):
        """Edge i, from the given vertex i to vertex i + 1, labelled ``edge_i``."""
        given = self._verts[::-1] if self.clockwise else self._verts
        return _polygon_parts(given, [f"edge_{i}" for i in range(len(given))])


@dataclass(frozen=True)
class LShape(Polygon, kind="lshape"):
    """The L-shaped silo (0, size)² minus its upper-right quarter [size/2, size]².

    Its walls, counter-clockwise from the origin: ``bottom``, ``right``, ``notch_bottom``
    and ``notch_left`` (the two walls of the removed quarter), ``top``, ``left``.
    """

    size: float = 1.0
    vertices: tuple = field(init=False, default=())
    grid_aligned: ClassVar[bool] = True

    def __post_init__(self):
        _set_length(self, "size")
        s = _positive(self.size, "silo.size")
        verts = ((0, 0), (s, 0), (s, s / 2), (s / 2, s / 2), (s / 2, s), (0, s))
        object.__setattr__(self, "vertices", verts)
        super().__post_init__()

    placement_key: ClassVar[str] = "silo.size"

    def lengths(self):
        return [("silo.size", float(self.size))]

    def features(self):
        return [("silo.size", float(self.size) / 2, "the L-shape's arm (half its size)")]

    def boundary_parts(self):
        return _polygon_parts(self._verts, LSHAPE_LABELS)

    def wall_lines(self):
        s = float(self.size)
        return [np.array([0.0, s / 2, s]), np.array([0.0, s / 2, s])]



SILO_KINDS = Silo.registry

#: The rectangle's sides, counter-clockwise from the x-axis.
RECTANGLE_LABELS = ("bottom", "right", "top", "left")
#: The L-shape's six walls, counter-clockwise from the origin (edges 0 to 5 of its polygon).
LSHAPE_LABELS = ("bottom", "right", "notch_bottom", "notch_left", "top", "left")


def _polygon_parts(vertices, labels):
    """One straight part per edge, vertex i to vertex i + 1, labelled labels[i]."""
    vertices = [tuple(map(float, v)) for v in vertices]
    ends = vertices[1:] + vertices[:1]
    return tuple(BoundaryPart(label, Segment(a, b)) for label, a, b in zip(labels, vertices, ends))


def _rectangle_vertices(lower, upper):
    (x0, y0), (x1, y1) = lower, upper
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _polyline(vertices, h):
    """Closed loop through `vertices`, each edge cut into pieces no longer than h."""
    pieces = []
    for a, b in zip(vertices, np.roll(vertices, -1, axis=0)):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / h - 1e-9)))
        pieces.append(a + np.outer(np.arange(n) / n, b - a))
    return np.concatenate(pieces)


def _circle(center, radius, h):
    n = max(8, int(np.ceil(2 * np.pi * radius / h)))
    theta = 2 * np.pi * np.arange(n) / n
    return center + radius * np.column_stack([np.cos(theta), np.sin(theta)])


def _ellipse(center, semi_axes, h):
    """Vertices on the ellipse equally spaced in arc length, at most about h apart."""
    fine = 2 * np.pi * np.arange(64 * 1024 + 1) / (64 * 1024)
    a, b = semi_axes
    speed = np.hypot(a * np.sin(fine), b * np.cos(fine))
    arc = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(fine))])
    n = max(8, int(np.ceil(arc[-1] / h)))
    theta = np.interp(arc[-1] * np.arange(n) / n, arc, fine)
    return center + np.column_stack([a * np.cos(theta), b * np.sin(theta)])
