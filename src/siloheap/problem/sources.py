"""Pouring sources f(x) (or f(x, t)) ≥ 0: the inlets above the silo.

A :class:`Source` is a sum of terms — boxes, balls (optionally moving along a path),
Dirac point sources, a uniform rain, and user functions. Every term knows how to
integrate itself exactly (or, for user functions, by quadrature) against what each
method needs:

* the exact 1D solution: the cumulative mass F(x) = ∫_0^x f and its breakpoints;
* the exact radial solution: the mass inside a disk about the silo's centre;
* the finite-difference evolution: the mass in each control volume (a rectangle);
* the finite elements: the P1 load vector ∫ f φ_i;
* the true similarity solution's residual: ∫ f φ for smooth test functions φ and the
  mass ∫ f, to round-off on each term's own support;
* the evolution: the box a term can ever touch, and the time from which it no longer
  changes (:attr:`Source.constant_after`).

A term also answers for its kind: :meth:`~Term.scaled` (f ↦ k f),
:meth:`~Term.frozen` (f(·, t) held fixed), ``singular`` (a point mass, not a function).

References
----------
docs/method.md §3 (exact solutions), §4 (load quadrature), §5 (control-volume means of f), §5.6 (sources that become constant).
"""

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .. import schema
from ..errors import CaseError
from . import geometry, units, validate

__all__ = ["Source", "Term", "Box", "Ball", "Point", "Uniform", "Function", "SOURCE_KINDS"]

#: Gauss–Legendre points per axis used to integrate user functions over a cell or
#: an element (exact for polynomials of degree 2·n − 1).
FUNCTION_GAUSS_POINTS = 4
#: The exact 1D solution integrates user functions adaptively: panels are halved until
#: a panel and its two halves agree to this fraction of the total mass ...
CUMULATIVE_RTOL = 1e-13
#: ... or this many times (a jump is then cornered in a panel of 2^-50 its size).
CUMULATIVE_LEVELS = 50
#: Levels of subdivision of the elements cut by the edge of a ball or a box when the
#: load vector is integrated (docs/method.md §4: the quadrature error must sit well below the
#: mesh error; it falls like 4^-levels relative to h²).
CLIP_LEVELS = 4
#: Gauss points per direction of the exact moments ∫ f φ of a ball or a box
#: (:meth:`Term.moments`): round-off for the smooth test functions of the true
#: similarity solution's residual.
MOMENT_POINTS = 48


_number = units.number  # numbers and vectors may carry units ("0.3 m"): read into SI
_vector = units.vector


def _block(bounds, lower, upper):
    """Index ranges of the cells meeting the closed box [lower, upper], per axis.

    `bounds` is [(lo_x, hi_x), (lo_y, hi_y)] with sorted cell edges. Returns a tuple
    of slices (rows, columns) in the (Ny, Nx) layout of the grid arrays.
    """
    slices = []
    for axis, (lo, hi) in enumerate(bounds):
        if axis < len(lower):
            start = int(np.searchsorted(hi, lower[axis], side="left"))
            stop = int(np.searchsorted(lo, upper[axis], side="right"))
        else:
            start, stop = 0, len(lo)
        slices.append(slice(start, max(start, stop)))
    return slices[1], slices[0]


def _overlap(lo, hi, a, b):
    return np.clip(np.minimum(hi, b) - np.maximum(lo, a), 0.0, None)


def _nodal(mesh, local):
    """Sum cellwise contributions local (m, d + 1) into a nodal vector (n,)."""
    return np.bincount(mesh.cells.ravel(), local.ravel(), minlength=len(mesh.points))


def _interval_load(mesh, a, b, intensity):
    """Exact P1 load of intensity · 1_[a, b] on a 1D mesh."""
    x = mesh.simplices[:, :, 0]
    lo, hi = x.min(axis=1), x.max(axis=1)
    length = _overlap(lo, hi, a, b)
    mid = 0.5 * (np.maximum(lo, a) + np.minimum(hi, b))
    lam_hi = (mid - x[:, 0]) / (x[:, 1] - x[:, 0])
    local = intensity * length[:, None] * np.column_stack([1.0 - lam_hi, lam_hi])
    return _nodal(mesh, local)


def _clipped_load(mesh, level_set, classify, lower, upper, intensity):
    """P1 load of intensity · 1_R for a region R inside the box [lower, upper] (2D)."""
    simplex = mesh.simplices
    smin, smax = simplex.min(axis=1), simplex.max(axis=1)
    near = np.all((smax >= lower) & (smin <= upper), axis=1)
    local = geometry.clipped_triangle_moments(simplex[near], level_set, levels=CLIP_LEVELS, classify=classify)
    return np.bincount(mesh.cells[near].ravel(), intensity * local.ravel(), minlength=len(mesh.points))


class Term(schema.Table, family="source", selector="kind"):
    """One term of a source. Subclasses implement the integrals listed in the module.

    Each kind that a case file can name is a dataclass registered under it
    (``Term.registry``); its fields are the keys of a ``[[source]]`` table.
    """

    time_dependent = False
    #: True for a measure that is not a function (a Dirac point mass): V is infinite at it.
    singular = False
    #: The key of the term's rate (a point's: mass), which a ``feed`` may replace (problem/units.py).
    rate_key = "intensity"

    @property
    def constant_after(self):
        """The time from which the term no longer changes: 0 for a static term, inf if never known."""
        return 0.0

    def validate(self, silo, key):
        """Raise CaseError unless the term fits the silo (dimension, inside it)."""

    def breakpoints(self):
        """Abscissae where a 1D term is not smooth, shape (k,)."""
        return np.zeros(0)

    def cumulative(self, x):
        """F(x) = ∫_0^x f for a 1D term, x shape (n,)."""
        raise NotImplementedError

    def radial_breakpoints(self):
        """Radii about the silo's centre where a radial term's mass is not smooth, shape (k,)."""
        return np.zeros(0)

    def radial_mass(self, r, center):
        """∫ f over the disk B(center, r), r shape (n,); only for radially symmetric terms."""
        raise CaseError("source", f"a {self.kind} term is not radially symmetric about the silo's centre")

    def cell_masses(self, bounds, t=0.0):
        """Mass of the term in each cell of a tensor grid.

        Parameters
        ----------
        bounds : list of (lo, hi)
            Cell edges per axis (x first), each an ndarray of shape (N_axis,).
        t : float
            Time (for time-dependent terms).

        Returns
        -------
        block : tuple of slice
            (rows, columns) of the cells the term meets.
        masses : ndarray, shape (rows, columns)
            ∫ f over each of those cells.
        """
        raise NotImplementedError

    def load(self, mesh, silo):
        """P1 load vector ∫ f φ_i, shape (n_nodes,), on a :class:`~siloheap.discretisations.mesh.Mesh`."""
        raise NotImplementedError

    def scaled(self, factor):
        """A copy of the term with f replaced by factor · f (its intensity, mass or function)."""
        return dataclasses.replace(self, intensity=factor * self.intensity)

    def frozen(self, t):
        """A time-independent copy of the term: f(·, t) held fixed. A static term returns itself."""
        return self

    def extent(self):
        """The box (lower, upper), each shape (d,), outside which the term is zero at all times.

        None where it may be non-zero anywhere in the silo (a uniform rain, a function).
        """
        return None

    def moments(self, phi, cells):
        """∫ f φ_k for K smooth functions φ_k on a 2D silo, shape (K,), to round-off.

        Parameters
        ----------
        phi : callable
            Points (..., 2) → values (K, ...).
        cells : (ndarray, ndarray)
            A quadrature on the cells of Ω_h: points (m, q, 2) and weights (m, q),
            for the terms with no exact rule of their own (a uniform rain, a function).
        """
        raise CaseError("source", f"no exact moments for a {self.kind} term")

    def total_mass(self, area, cells):
        """∫_{Ω_h} f for a term inside Ω_h, exactly (a function: by the quadrature ``cells``).

        Parameters
        ----------
        area : float
            |Ω_h|.
        cells : (ndarray, ndarray)
            As in :meth:`moments`.
        """
        raise CaseError("source", f"no exact mass for a {self.kind} term")


@dataclass
class Box(Term, kind="box"):
    """intensity on the box [lower, upper] (an interval in 1D)."""

    lower: np.ndarray
    upper: np.ndarray
    intensity: float | None = None
    feed: float | str | None = None

    def validate(self, silo, key):
        self.lower = _vector(self.lower, silo.dim, f"{key}.lower")
        self.upper = _vector(self.upper, silo.dim, f"{key}.upper")
        self.intensity = _number(self.intensity, f"{key}.intensity")
        if np.any(self.upper <= self.lower):
            raise CaseError(f"{key}.upper", f"must exceed lower in every coordinate (got {self.lower} to {self.upper})")
        if not silo.contains_box(self.lower, self.upper):
            raise CaseError(key, f"the box {self.lower.tolist()}–{self.upper.tolist()} is not inside the silo")

    def breakpoints(self):
        return np.array([self.lower[0], self.upper[0]])

    def extent(self):
        return self.lower, self.upper

    def moments(self, phi, cells):
        g, w = np.polynomial.legendre.leggauss(MOMENT_POINTS)
        lo, hi = self.lower, self.upper
        xs = 0.5 * (lo[0] + hi[0]) + 0.5 * (hi[0] - lo[0]) * g
        ys = 0.5 * (lo[1] + hi[1]) + 0.5 * (hi[1] - lo[1]) * g
        x = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)
        weight = np.outer(0.5 * (hi[0] - lo[0]) * w, 0.5 * (hi[1] - lo[1]) * w)
        return self.intensity * np.einsum("kij,ij->k", phi(x), weight)

    def total_mass(self, area, cells):
        return self.intensity * float(np.prod(self.upper - self.lower))

    def cumulative(self, x):
        return self.intensity * _overlap(0.0 * x, x, self.lower[0], self.upper[0])

    def cell_masses(self, bounds, t=0.0):
        block = _block(bounds, self.lower, self.upper)
        masses = self.intensity * np.ones((1, 1))
        for axis in range(len(self.lower)):
            lo, hi = bounds[axis]
            part = _overlap(lo[block[1 - axis]], hi[block[1 - axis]], self.lower[axis], self.upper[axis])
            masses = masses * (part[None, :] if axis == 0 else part[:, None])
        return block, masses

    def load(self, mesh, silo):
        if silo.dim == 1:
            return _interval_load(mesh, self.lower[0], self.upper[0], self.intensity)
        return _clipped_load(
            mesh,
            geometry.box_level_set(self.lower, self.upper),
            geometry.box_classify(self.lower, self.upper),
            self.lower,
            self.upper,
            self.intensity,
        )


@dataclass
class Ball(Term, kind="ball"):
    """intensity on the ball |x − center| ≤ radius; optionally moving along a path.

    A ``path`` is a list of rows [t, x] (1D) or [t, x, y] (2D): the centre moves
    linearly between successive rows and stays at the first (last) centre before
    (after) them.
    """

    center: np.ndarray | None = field(metadata={"optional": True})
    radius: float
    intensity: float | None = None
    path: np.ndarray | None = None
    feed: float | str | None = None

    @property
    def time_dependent(self):
        return self.path is not None

    @property
    def constant_after(self):
        """The end of the path (the ball stays at its last centre after it); 0 for a fixed ball."""
        return 0.0 if self.path is None else float(self.path[-1, 0])

    def validate(self, silo, key):
        self.radius = _number(self.radius, f"{key}.radius")
        self.intensity = _number(self.intensity, f"{key}.intensity")
        if (self.center is None) == (self.path is None):
            raise CaseError(key, "a ball needs exactly one of center (fixed) or path (moving)")
        if self.path is None:
            self.center = _vector(self.center, silo.dim, f"{key}.center")
            if not silo.contains_ball(self.center, self.radius):
                raise CaseError(
                    key, f"the ball of radius {self.radius} at {self.center.tolist()} is not inside the silo"
                )
            return
        path = units.points(self.path, 1 + silo.dim, f"{key}.path", least=2, columns=("time",) + ("length",) * silo.dim)
        if np.any(np.diff(path[:, 0]) <= 0):
            raise CaseError(f"{key}.path", "the times must increase strictly")
        self.path = path
        # The ball must stay inside along the whole path (in bounded time).
        validate.check_path_inside(silo, path[:, 1:], self.radius, f"{key}.path")

    def center_at(self, t):
        """The centre at time t, shape (d,)."""
        if self.path is None:
            return self.center
        return np.array([np.interp(t, self.path[:, 0], self.path[:, 1 + k]) for k in range(self.path.shape[1] - 1)])

    def frozen(self, t):
        """The ball fixed at its centre at time t (itself when it does not move)."""
        if self.path is None:
            return self
        return Ball(center=np.asarray(self.center_at(t), dtype=float), radius=self.radius, intensity=self.intensity)

    def extent(self):
        centres = self.center[None, :] if self.path is None else self.path[:, 1:]
        return centres.min(axis=0) - self.radius, centres.max(axis=0) + self.radius

    def moments(self, phi, cells):
        # Polar Gauss–Legendre in r, the trapezoidal rule (spectral) in θ.
        if self.path is not None:
            return super().moments(phi, cells)
        g, w = np.polynomial.legendre.leggauss(MOMENT_POINTS)
        r = 0.5 * self.radius * (g + 1.0)
        theta = 2.0 * np.pi * np.arange(2 * MOMENT_POINTS) / (2 * MOMENT_POINTS)
        x = self.center + np.stack([np.outer(r, np.cos(theta)), np.outer(r, np.sin(theta))], axis=-1)
        weight = np.outer(0.5 * self.radius * w * r, np.full(len(theta), 2.0 * np.pi / len(theta)))
        return self.intensity * np.einsum("kij,ij->k", phi(x), weight)

    def total_mass(self, area, cells):
        return self.intensity * np.pi * self.radius**2

    def breakpoints(self):
        return np.array([self.center[0] - self.radius, self.center[0] + self.radius])

    def cumulative(self, x):
        return self.intensity * _overlap(0.0 * x, x, self.center[0] - self.radius, self.center[0] + self.radius)

    def radial_breakpoints(self):
        return np.array([self.radius])

    def radial_mass(self, r, center):
        if self.path is not None or np.linalg.norm(self.center - center) > 0:
            return super().radial_mass(r, center)
        return self.intensity * np.pi * np.minimum(r, self.radius) ** 2

    def cell_masses(self, bounds, t=0.0):
        c = self.center_at(t)
        block = _block(bounds, c - self.radius, c + self.radius)
        (xlo, xhi) = bounds[0]
        rows, cols = block
        if len(c) == 1:
            masses = self.intensity * _overlap(xlo[cols], xhi[cols], c[0] - self.radius, c[0] + self.radius)[None, :]
        else:
            (ylo, yhi) = bounds[1]
            masses = self.intensity * geometry.disk_rectangle_area(
                c, self.radius, xlo[cols][None, :], xhi[cols][None, :], ylo[rows][:, None], yhi[rows][:, None]
            )
        return block, masses

    def load(self, mesh, silo):
        if silo.dim == 1:
            return _interval_load(mesh, self.center[0] - self.radius, self.center[0] + self.radius, self.intensity)
        return _clipped_load(
            mesh,
            geometry.ball_level_set(self.center, self.radius),
            geometry.ball_classify(self.center, self.radius),
            self.center - self.radius,
            self.center + self.radius,
            self.intensity,
        )


@dataclass
class Point(Term, kind="point"):
    """A Dirac source: mass per unit time poured at the point ``at``."""

    at: np.ndarray
    mass: float | None = None
    feed: float | str | None = None
    singular = True
    rate_key = "mass"

    def validate(self, silo, key):
        self.at = _vector(self.at, silo.dim, f"{key}.at")
        self.mass = _number(self.mass, f"{key}.mass", dim=silo.dim)
        if not silo.contains(self.at[None, :])[0]:
            raise CaseError(f"{key}.at", f"the point {self.at.tolist()} is not inside the silo")

    def breakpoints(self):
        return self.at[:1].copy()

    def cumulative(self, x):
        return self.mass * (x >= self.at[0])

    def radial_mass(self, r, center):
        if np.linalg.norm(self.at - center) > 0:
            return super().radial_mass(r, center)
        return self.mass * (np.asarray(r) > 0)

    def cell_masses(self, bounds, t=0.0):
        # The mass goes into the control volume that contains the point; a point on
        # the face between two (or four) volumes is shared equally.
        block = _block(bounds, self.at, self.at)
        masses = self.mass * np.ones((1, 1))
        for axis in range(len(self.at)):
            lo, hi = bounds[axis]
            sl = block[1 - axis]
            share = ((lo[sl] <= self.at[axis]) & (hi[sl] >= self.at[axis])).astype(float)
            share /= share.sum()
            masses = masses * (share[None, :] if axis == 0 else share[:, None])
        return block, masses

    def load(self, mesh, silo):
        # docs/method.md §4, step 5: a Dirac enters the load vector as the basis functions at the point.
        # A point on a curved wall (or just inside it) may lie outside the inscribed
        # polygon Ω_h: its mass goes to the nearest cell, at the barycentric
        # coordinates clipped to that cell (so it stays on the cell's wall edge).
        cell, lam = mesh.locate(self.at[None, :], outside="nearest")
        return np.bincount(mesh.cells[cell[0]], self.mass * lam[0], minlength=len(mesh.points))

    def scaled(self, factor):
        return dataclasses.replace(self, mass=factor * self.mass)

    def extent(self):
        return self.at, self.at

    def moments(self, phi, cells):
        return self.mass * phi(self.at[None, :])[:, 0]

    def total_mass(self, area, cells):
        return self.mass


@dataclass
class Uniform(Term, kind="uniform"):
    """A uniform rain of the given intensity over the whole silo."""

    intensity: float | None = None
    feed: float | str | None = None

    def validate(self, silo, key):
        self.intensity = _number(self.intensity, f"{key}.intensity")

    def cumulative(self, x):
        return self.intensity * np.asarray(x, dtype=float)

    def radial_mass(self, r, center):
        return self.intensity * np.pi * np.asarray(r) ** 2

    def cell_masses(self, bounds, t=0.0):
        (xlo, xhi) = bounds[0]
        masses = self.intensity * (xhi - xlo)[None, :]
        if len(bounds) > 1:
            (ylo, yhi) = bounds[1]
            masses = masses * (yhi - ylo)[:, None]
        return (slice(None), slice(None)), masses

    def load(self, mesh, silo):
        return self.intensity * mesh.basis_integrals()

    def moments(self, phi, cells):
        xq, wq = cells
        values = phi(xq)
        return self.intensity * (values.reshape(len(values), -1) @ wq.ravel())

    def total_mass(self, area, cells):
        return self.intensity * area


@dataclass
class Function(Term):
    """A user function f(x) ≥ 0, or f(x, t) when ``time_dependent``.

    ``func`` takes points of shape (n, d) (and a time) and returns (n,) values.
    It is integrated by Gauss–Legendre quadrature: ``FUNCTION_GAUSS_POINTS`` points
    per axis on each cell or element, so it should be smooth there. Optional
    ``breakpoints`` (1D) tell the exact 1D solution where f jumps.
    """

    func: object
    time_dependent: bool = False
    points_1d: np.ndarray = field(default_factory=lambda: np.zeros(0))
    dim: int = 0
    kind = "function"
    rate_key = None

    def validate(self, silo, key):
        if not callable(self.func):
            raise CaseError(key, "func must be callable")
        lower, upper = silo.bounds()
        probe = lower + (upper - lower) * np.linspace(0.05, 0.95, 7)[:, None]
        self.dim = silo.dim
        values = self(probe, 0.0)
        if values.shape != (len(probe),):
            raise CaseError(key, f"func must return one value per point, shape (n,) (got {values.shape})")
        self.points_1d = np.asarray(self.points_1d, dtype=float).reshape(-1)

    def __call__(self, x, t=0.0):
        values = np.asarray(self.func(x, t) if self.time_dependent else self.func(x), dtype=float)
        if values.ndim == 1 and values.size and not (np.all(np.isfinite(values)) and values.min() >= 0):
            raise CaseError("source", "the source function must return finite values ≥ 0")
        return values

    def breakpoints(self):
        return self.points_1d

    def scaled(self, factor):
        func = self.func
        if self.time_dependent:
            return dataclasses.replace(self, func=lambda x, t: factor * np.asarray(func(x, t)))
        return dataclasses.replace(self, func=lambda x: factor * np.asarray(func(x)))

    @property
    def constant_after(self):
        """0 for f(x); inf for f(x, t), which may change at any time."""
        return np.inf if self.time_dependent else 0.0

    def moments(self, phi, cells):
        if self.time_dependent:
            return super().moments(phi, cells)
        xq, wq = cells
        values = self(xq.reshape(-1, xq.shape[-1])).reshape(xq.shape[:2])
        return np.einsum("kmq,mq->k", phi(xq), values * wq)

    def total_mass(self, area, cells):
        xq, wq = cells
        return float((self(xq.reshape(-1, xq.shape[-1])).reshape(xq.shape[:2]) * wq).sum())

    def frozen(self, t):
        """f(·, t) as a function of x alone (itself when f does not depend on t)."""
        if not self.time_dependent:
            return self
        func = self.func
        return Function(func=lambda x: func(x, t), points_1d=self.points_1d, dim=self.dim)

    def cumulative(self, x):
        """F(x) = ∫_0^x f, adaptively: a jump needs no declared breakpoint.

        Each panel between the points asked for (and the declared breakpoints) is
        integrated by a Gauss rule and by the same rule on its two halves; where the
        two differ by more than ``CUMULATIVE_RTOL`` of the total, the panel is split,
        down to ``CUMULATIVE_LEVELS`` times. A jump inside a panel is cornered by
        bisection, its error halving at every level.
        """
        x = np.asarray(x, dtype=float)
        knots = np.unique(np.concatenate([[0.0], x, self.points_1d[self.points_1d > 0]]))
        nodes, weights = np.polynomial.legendre.leggauss(2 * FUNCTION_GAUSS_POINTS)

        def gauss(a, b):
            q = 0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * nodes[None, :]
            return (0.5 * (b - a)[:, None] * weights * self(q.reshape(-1, 1)).reshape(q.shape)).sum(axis=1)

        owner = np.arange(len(knots) - 1)
        a, b = knots[:-1], knots[1:]
        pieces = np.zeros(len(owner))
        whole = gauss(a, b)
        scale = max(float(np.abs(whole).sum()), np.finfo(float).tiny)
        for _ in range(CUMULATIVE_LEVELS):
            mid = 0.5 * (a + b)
            left, right = gauss(a, mid), gauss(mid, b)
            done = np.abs(left + right - whole) <= CUMULATIVE_RTOL * scale
            np.add.at(pieces, owner[done], (left + right)[done])
            keep = ~done
            if not keep.any():
                break
            owner = np.concatenate([owner[keep], owner[keep]])
            a, b = np.concatenate([a[keep], mid[keep]]), np.concatenate([mid[keep], b[keep]])
            whole = np.concatenate([left[keep], right[keep]])
        else:
            np.add.at(pieces, owner, whole)
        total = np.concatenate([[0.0], np.cumsum(pieces)])
        return total[np.searchsorted(knots, x)]

    def cell_masses(self, bounds, t=0.0):
        nodes, weights = np.polynomial.legendre.leggauss(FUNCTION_GAUSS_POINTS)
        q, w = [], []
        for lo, hi in bounds[: self.dim]:
            q.append(0.5 * (lo + hi)[:, None] + 0.5 * (hi - lo)[:, None] * nodes)
            w.append(0.5 * (hi - lo)[:, None] * weights)
        if self.dim == 1:
            values = self(q[0].reshape(-1, 1), t).reshape(q[0].shape)
            return (slice(None), slice(None)), (w[0] * values).sum(axis=1)[None, :]
        X = np.broadcast_to(q[0][None, :, None, :], (len(q[1]), len(q[0]), len(nodes), len(nodes)))
        Y = np.broadcast_to(q[1][:, None, :, None], X.shape)
        values = self(np.column_stack([X.ravel(), Y.ravel()]), t).reshape(X.shape)
        return (slice(None), slice(None)), np.einsum("jiab,ja,ib->ji", values, w[1], w[0])

    def load(self, mesh, silo):
        simplex = mesh.simplices
        dim = silo.dim
        if dim == 1:
            nodes, weights = np.polynomial.legendre.leggauss(FUNCTION_GAUSS_POINTS)
            lam = np.column_stack([0.5 * (1 - nodes), 0.5 * (1 + nodes)])
            w = 0.5 * weights
        else:
            lam, w = _triangle_rule(FUNCTION_GAUSS_POINTS)
        x = np.einsum("qv,mvd->mqd", lam, simplex)
        values = self(x.reshape(-1, dim), 0.0).reshape(x.shape[:2])
        local = mesh.measure[:, None] * np.einsum("mq,q,qv->mv", values, w, lam)
        return _nodal(mesh, local)


def _triangle_rule(n):
    """Collapsed Gauss (Duffy) rule on the reference triangle with n² points.

    Returns barycentric coordinates (n², 3) and weights (n²,) summing to 1.
    """
    g, w = np.polynomial.legendre.leggauss(n)
    s, ws = 0.5 * (g + 1), 0.5 * w
    a, b = np.meshgrid(s, s, indexing="ij")
    wa, wb = np.meshgrid(ws, ws, indexing="ij")
    x, y = a.ravel(), (b * (1 - a)).ravel()
    weights = (wa * wb * (1 - a)).ravel() * 2.0
    return np.column_stack([1 - x - y, x, y]), weights


#: The kinds a case file can name (functions are given from Python).
SOURCE_KINDS = Term.registry


class Source:
    """The pouring intensity f: a sum of terms.

    Parameters
    ----------
    terms : list
        :class:`Box`, :class:`Ball`, :class:`Point`, :class:`Uniform` or :class:`Function` terms.
    """

    def __init__(self, terms):
        self.terms = list(terms)

    def __iter__(self):
        return iter(self.terms)

    def __len__(self):
        return len(self.terms)

    @property
    def time_dependent(self):
        """True when some term changes with time (a moving ball, a function of t)."""
        return any(term.time_dependent for term in self.terms)

    @property
    def constant_after(self):
        """The time from which f no longer changes: 0 for a static source, the latest end of a
        moving ball's path, inf with a function of t (docs/method.md §5.6)."""
        return max([0.0, *(term.constant_after for term in self.terms)])

    def frozen(self, t):
        """The time-independent source f(·, t)."""
        return Source([term.frozen(t) for term in self.terms])

    def validate(self, silo):
        """Check every term against the silo; raise CaseError with the term's key."""
        if not self.terms:
            raise CaseError("source", "the source is zero: give at least one [[source]] term")
        for k, term in enumerate(self.terms):
            term.validate(silo, f"source[{k}]")

    def breakpoints(self):
        """Abscissae where the 1D source is not smooth, sorted, shape (k,)."""
        pts = [term.breakpoints() for term in self.terms]
        return np.unique(np.concatenate(pts)) if pts else np.zeros(0)

    def radial_breakpoints(self):
        """Radii where the mass of a source radial about the silo's centre is not smooth, shape (k,)."""
        return np.unique(np.concatenate([np.zeros(0), *(term.radial_breakpoints() for term in self.terms)]))

    def cumulative(self, x):
        """F(x) = ∫_0^x f for a 1D source, x shape (n,)."""
        x = np.asarray(x, dtype=float)
        return sum(term.cumulative(x) for term in self.terms)

    def radial_mass(self, r, center):
        """∫ f over the disk B(center, r) for a source radially symmetric about center."""
        r = np.asarray(r, dtype=float)
        return sum(term.radial_mass(r, np.asarray(center, dtype=float)) for term in self.terms)

    def cell_masses(self, bounds, t=0.0, terms=None):
        """∫ f over each cell of a tensor grid, shape (Ny, Nx) (Ny = 1 in 1D)."""
        shape = (len(bounds[1][0]) if len(bounds) > 1 else 1, len(bounds[0][0]))
        masses = np.zeros(shape)
        for term in self.terms if terms is None else terms:
            block, part = term.cell_masses(bounds, t)
            masses[block] += part
        return masses

    def load(self, mesh, silo):
        """P1 load vector ∫ f φ_i on a mesh, shape (n_nodes,)."""
        if self.time_dependent:
            raise CaseError("source", "a similarity solution needs a source that does not change with time")
        return sum(term.load(mesh, silo) for term in self.terms)
