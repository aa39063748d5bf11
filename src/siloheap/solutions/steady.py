r"""Exact steady states of a table with open edges under a uniform rain.

With part Γ_o of the boundary open and a uniform rain f₀ over the whole table, the
evolution tends to the steady state (docs/open-edges.md §4)

.. math::

    u = \alpha\, d, \qquad -\beta\,\nabla\cdot(v\nabla u) = f_0, \qquad v = 0 \text{ on the ridges},

d the distance to Γ_o measured inside Ω (the geodesic distance: walls are obstacles
that the shortest path must go round). Along the rays of d (the lines of steepest
descent of u) the rolling layer carries all the rain that fell upstream on the ray's
tube, so that v is zero on the ridges (where rays start) and largest at the edge. In
closed form:

* interval (0, L), both ends open: u = α min(x, L − x), v = f₀|x − L/2|/(βα);
* interval open at 0 only (wall at L): u = αx, v = f₀(L − x)/(βα) (and its mirror);
* disk of radius R, rim open: u = α(R − r), v = f₀ r/(2βα);
* rectangle (0, a) × (0, b) open on one side only (a bay): u = α d, d the distance to
  that side, v = f₀(ℓ − d)/(βα), ℓ the rectangle's extent across it;
* rectangle with every edge open: u = α min(x, y, a − x, b − y) (the pyramid, a roof
  on a rectangle), v = f₀(ρ − d)/(βα) along the straight rays, ρ the distance from the
  edge to the ridge along the ray: min(x, a − x, b/2) on the rays of the bottom and top
  edges, min(y, b − y, a/2) on those of the left and right.

Anywhere else (a gate in a wall, a bay with an inner wall, a polygon) the distance is
computed by fast marching (scikit-fmm, :func:`geodesic_distance`) on a lattice
:data:`FINE` times finer than the case's h, with the nodes outside Ω masked (the walls
are obstacles), and v by the upwind balance of the rain along the descent of d on the
same lattice (:func:`ray_transport`): first order in the lattice's spacing.

References
----------
Hadeler & Kuttler 1999 (the open table); docs/open-edges.md §4.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import CaseError

__all__ = ["FINE", "SteadyState", "uniform_intensity", "closed_form", "geodesic_distance", "ray_transport",
           "exact_steady"]  # fmt: skip

#: The fast-marching lattice is this many times finer than the case's h.
FINE = 8
#: Lattice nodes this many spacings beyond the bounding box carry the outside of the open parts.
PAD = 3


@dataclass
class SteadyState:
    """An exact steady state: u and v as functions of the point.

    Attributes
    ----------
    u, v : callable
        Points (k, d) → values (k,).
    formula : str
        ``"closed form"`` or ``"fast marching"``.
    f0 : float
        The rain's intensity.
    """

    u: object
    v: object
    formula: str
    f0: float


def uniform_intensity(case):
    """The intensity f₀ of a case whose source is a uniform rain (the sum of its uniform terms).

    Raises
    ------
    CaseError
        A term that is not uniform, or a silo with no open part.
    """
    from ..problem.openings import is_open

    if not is_open(case.silo):
        raise CaseError("boundary", "the exact steady state needs an open part: add [boundary] open = [...]")
    kinds = {term.kind for term in case.source}
    if kinds != {"uniform"}:
        raise CaseError("source", f"the exact steady state is for a uniform rain over the table (got {', '.join(sorted(kinds))}): "
                                  "use --method evolve")  # fmt: skip
    return float(sum(term.intensity for term in case.source))


def closed_form(silo, material, f0):
    """The closed-form steady state of the shapes and openings of the module docstring, or None."""
    a, b = material.alpha, material.beta
    parts = silo.boundary_parts()
    opened = {p.label for p in parts if p.open}
    labels = {p.label for p in parts}
    k = f0 / (b * a)
    if silo.kind == "interval":
        L = float(silo.length)
        if opened == {"left", "right"}:
            return (lambda p: a * np.minimum(p[:, 0], L - p[:, 0]), lambda p: k * np.abs(p[:, 0] - L / 2))
        if opened == {"left"}:
            return (lambda p: a * p[:, 0], lambda p: k * (L - p[:, 0]))
        if opened == {"right"}:
            return (lambda p: a * (L - p[:, 0]), lambda p: k * p[:, 0])
        return None
    if silo.kind == "disk" and labels == {"rim"} and opened == {"rim"}:
        c, R = np.array(silo.center), float(silo.radius)

        def radius(p):
            return np.linalg.norm(p - c, axis=1)

        return (lambda p: a * (R - radius(p)), lambda p: k * radius(p) / 2)
    if silo.kind == "rectangle":
        sx, sy = (float(s) for s in silo.size)
        side = {"bottom": (1, 0.0, sy), "top": (1, sy, sy), "left": (0, 0.0, sx), "right": (0, sx, sx)}
        if len(opened) == 1:
            axis, at, extent = side[next(iter(opened))]
            return (lambda p: a * np.abs(p[:, axis] - at), lambda p: k * (extent - np.abs(p[:, axis] - at)))
        if opened == labels:

            def roof(p):
                x, y = p[:, 0], p[:, 1]
                across = np.minimum(y, sy - y)  # distance to bottom or top
                along = np.minimum(x, sx - x)  # distance to left or right
                d = np.minimum(across, along)
                ridge = np.where(across <= along, np.minimum(along, sy / 2), np.minimum(across, sx / 2))
                return d, ridge

            return (lambda p: a * roof(p)[0], lambda p: k * np.subtract(*roof(p)[::-1]))
    return None


def geodesic_distance(silo, h):
    """The distance to the silo's open parts inside Ω, walls as obstacles, by fast marching.

    Parameters
    ----------
    silo : siloheap.problem.domains.Silo
        A 2D silo with open parts.
    h : float
        The lattice's spacing.

    Returns
    -------
    axes : (ndarray, ndarray)
        The lattice along x and y.
    d : ndarray, shape (Ny, Nx)
        The distance at the lattice's nodes: positive in Ω, negative beyond an open part,
        the nearest unmasked value at the masked nodes (outside Ω behind a wall).
    inside : ndarray of bool, shape (Ny, Nx)
        The nodes in the closed silo.
    """
    try:
        import skfmm
    except ImportError:
        raise CaseError("boundary", "the exact steady state of this silo needs scikit-fmm, which is not installed: "
                                    "pip install 'siloheap[open]' (or use --method evolve)") from None  # fmt: skip
    from scipy import ndimage

    parts = silo.boundary_parts()
    opens = [p for p in parts if p.open]
    walls = [p for p in parts if not p.open]
    lower, upper = silo.bounds()
    axes = [lo + h * np.arange(-PAD, int(np.ceil((hi - lo) / h - 1e-9)) + PAD + 1) for lo, hi in zip(lower, upper)]
    X, Y = np.meshgrid(*axes)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    inside = silo.contains(pts)
    d_open = np.min([p.distance(pts) for p in opens], axis=0)
    d_wall = np.min([p.distance(pts) for p in walls], axis=0) if walls else np.full(len(pts), np.inf)
    beyond = ~inside & (d_open <= d_wall) & (d_open <= PAD * h)
    phi = np.where(inside, d_open, -d_open).reshape(X.shape)
    masked = (~inside & ~beyond).reshape(X.shape)
    if not (inside.any() and beyond.any()):  # no zero level set for the fast marching to start from
        raise CaseError(
            "grid.h",
            f"the lattice of spacing h = {h:g} has no node inside the silo or none beyond its open parts "
            "(the silo is narrower than h): refine grid.h",
        )
    d = skfmm.distance(np.ma.MaskedArray(phi, masked), dx=h, order=2)
    unreached = np.ma.getmaskarray(d)
    values = np.asarray(d.filled(np.nan))
    if (unreached & inside.reshape(X.shape)).any():
        raise CaseError("boundary", "part of the silo is walled off from every open part: it fills without end")
    nearest = ndimage.distance_transform_edt(unreached, return_distances=False, return_indices=True)
    return axes, values[tuple(nearest)], inside.reshape(X.shape)


def ray_transport(d, inside, h, f0, alpha, beta):
    r"""The rolling layer of the steady state on the lattice: the rain carried down the descent of d.

    On each lattice node of Ω the rain f₀h² that falls on its cell and what flows in from
    its higher neighbours leaves towards its lower ones, with the upwind flux
    βαv_i(d_i − d_j) through each face (the conservative upwind transport of
    −β∇·(v∇u) = f with u = αd):

    .. math::

        \beta\alpha\, v_i \sum_{d_j < d_i} (d_i - d_j) - \sum_{d_k > d_i} \beta\alpha\, v_k (d_k - d_i) = f_0 h^2.

    Ordered by d the system is triangular; nodes beyond an open part are sinks.

    Returns
    -------
    ndarray, shape d.shape
        v on the lattice (off Ω, the value at the nearest node of Ω).
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    ny, nx = d.shape
    n = inside.sum()
    number = np.full(d.shape, -1)
    number[inside] = np.arange(n)
    rows, cols, vals = [], [], []
    out = np.zeros(n)
    for sl_a, sl_b in (((slice(None), slice(0, -1)), (slice(None), slice(1, None))),
                       ((slice(0, -1), slice(None)), (slice(1, None), slice(None)))):  # fmt: skip
        ia, ib = number[sl_a].ravel(), number[sl_b].ravel()
        drop = (d[sl_a] - d[sl_b]).ravel()  # > 0: flow from a to b
        for src, dst, s in ((ia, ib, drop), (ib, ia, -drop)):
            flows = (src >= 0) & (s > 0)
            out += np.bincount(src[flows], s[flows], minlength=n)
            into = flows & (dst >= 0)
            rows.append(dst[into])
            cols.append(src[into])
            vals.append(-s[into])
    M = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    M = M + sp.diags(out)
    v = spla.spsolve(M.tocsc(), np.full(n, f0 * h * h / (alpha * beta)))
    from scipy import ndimage

    field = np.zeros(d.shape)
    field[inside] = v
    nearest = ndimage.distance_transform_edt(~inside, return_distances=False, return_indices=True)
    return field[tuple(nearest)]


def exact_steady(case, h=None):
    """The exact steady state of a case with open edges under a uniform rain.

    Parameters
    ----------
    case : siloheap.problem.case.Case
    h : float, optional
        The fast-marching lattice's spacing (default case.h / :data:`FINE`).

    Returns
    -------
    SteadyState
    """
    from scipy.interpolate import RegularGridInterpolator

    f0 = uniform_intensity(case)
    mat = case.material
    closed = closed_form(case.silo, mat, f0)
    if closed is not None:
        return SteadyState(closed[0], closed[1], "closed form", f0)
    if case.dim != 2:
        raise CaseError("boundary", "an interval with no open end has no steady state")
    h = case.h / FINE if h is None else h
    axes, d, inside = geodesic_distance(case.silo, h)
    v = ray_transport(d, inside, h, f0, mat.alpha, mat.beta)
    u_at = RegularGridInterpolator((axes[1], axes[0]), mat.alpha * np.maximum(d, 0.0), bounds_error=False, fill_value=None)
    v_at = RegularGridInterpolator((axes[1], axes[0]), v, bounds_error=False, fill_value=None)
    return SteadyState(lambda p: u_at(p[:, ::-1]), lambda p: v_at(p[:, ::-1]), "fast marching", f0)
