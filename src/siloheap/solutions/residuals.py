r"""How far a similarity pair (U, V) is from solving the model: the residuals of the true solution.

* the exchange residual |γ(α − |∇U|)V − c|/c per cell (zero for the true solution, by
  construction; O(1) for the paper's pair off 1D and radial data);
* the weak residual of ∫ βV∇U·∇φ = ∫ (f − c)φ on the P1 space;
* the residual against smooth test functions that vanish near the reflex corners, where the
  P1 residual would be dominated by the corner singularity.

References
----------
docs/true-similarity.md §2, §5.
"""

import numpy as np

from ..errors import CaseError

__all__ = [
    "cell_slopes",
    "exchange_residual",
    "weak_residual",
    "smooth_residual",
    "SmoothTests",
    "reflex_corners",
    "TEST_QUADRATURE_DEGREE",
]


def cell_slopes(space, U):
    """Cell gradients p (m, d) of a P1 function U and their lengths t (m,)."""
    p = space.gradient(U)
    return p, np.sqrt(np.einsum("md,md->m", p, p))


def exchange_residual(space, U, V_cells, c, material):
    r"""How far a pair (U, V) is from the exchange relation :math:`\gamma(\alpha - |\nabla U|)V = c`.

    Parameters
    ----------
    space : siloheap.discretisations.mesh.Mesh
    U : ndarray, shape (n,)
    V_cells : ndarray, shape (m,)
    c : float
    material : siloheap.problem.material.Material

    Returns
    -------
    dict
        ``max``: the largest cell value of :math:`|\gamma(\alpha - |\nabla U|)V - c|/c`;
        ``l1``: its mean over Ω_h, :math:`\sum_K |K|\,|\cdot|/|\Omega_h|`.

    References
    ----------
    docs/true-similarity.md §2.
    """
    _, t = cell_slopes(space, U)
    r = np.abs(material.gamma * (material.alpha - t) * V_cells - c) / c
    return {"max": float(r.max()), "l1": float(space.measure @ r / space.measure.sum())}


def weak_residual(space, U, V_cells, load, c, material):
    r"""How far a pair (U, V) is from the weak transport balance :math:`-\beta\nabla\cdot(V\nabla U) = f - c`.

    The nodal residual :math:`r_i = \sum_K |K| \beta V_K \nabla U_K\cdot\nabla\varphi_i
    - \int (f - c)\varphi_i` is measured against the grain the node's patch receives
    and takes up, :math:`\int f\varphi_i + c\int\varphi_i` (a point source's node
    receives far more than c per unit area).

    Parameters
    ----------
    space : siloheap.discretisations.mesh.Mesh
    U : ndarray, shape (n,)
    V_cells : ndarray, shape (m,)
    load : ndarray, shape (n,)
        ∫ f φ_i.
    c : float
    material : siloheap.problem.material.Material

    Returns
    -------
    dict
        ``max``: :math:`\max_i |r_i| / (\int f\varphi_i + c\int\varphi_i)`;
        ``l1``: :math:`\sum_i |r_i| / (2c|\Omega_h|)`.

    References
    ----------
    docs/true-similarity.md §2.
    """
    ones = space.basis_integrals()
    flux = material.beta * V_cells[:, None] * space.gradient(U)
    r = np.bincount(
        space.cells.ravel(),
        (space.measure[:, None] * np.einsum("mkd,md->mk", space.grads, flux)).ravel(),
        minlength=space.n,
    ) - (load - c * ones)
    patch = load + c * ones
    return {"max": float(np.max(np.abs(r) / patch)), "l1": float(np.abs(r).sum() / patch.sum())}


def _cutoff(r, radius):
    """A C^∞ function of r: 0 for r ≤ radius, 1 for r ≥ 2 radius; value and derivative."""
    s = np.clip(r / radius - 1.0, 0.0, 1.0)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        a = np.where(s > 0, np.exp(-1.0 / s), 0.0)
        b = np.where(s < 1, np.exp(-1.0 / (1.0 - s)), 0.0)
        da = np.where(s > 0, a / s**2, 0.0)
        db = np.where(s < 1, -b / (1.0 - s) ** 2, 0.0)
    value = a / (a + b)
    slope = (da * (a + b) - a * (da + db)) / (a + b) ** 2 / radius
    return value, np.where((s > 0) & (s < 1), slope, 0.0)


def reflex_corners(silo):
    """Vertices of a polygonal silo with an interior angle above π, shape (k, 2)."""
    vertices = np.asarray(getattr(silo, "vertices", ()), dtype=float).reshape(-1, 2)
    if len(vertices) < 3:
        return np.zeros((0, 2))
    before = vertices - np.roll(vertices, 1, axis=0)
    after = np.roll(vertices, -1, axis=0) - vertices
    turn = before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0]  # < 0: a right turn
    return vertices[turn < 0]


class SmoothTests:
    r"""Smooth test functions on a 2D silo: cosines of its bounding box, cut off near reflex corners.

    .. math::

        \varphi_{jk}(x, y) = \chi(x, y)\cos\frac{j\pi(x - x_0)}{L_x}\cos\frac{k\pi(y - y_0)}{L_y},
        \qquad 0 \le j, k \le \text{modes},\ (j, k) \ne (0, 0),

    with χ = 1 except within 2·corner_radius of a reflex corner (C^∞, 0 within
    corner_radius). Near such a corner |∇U| tends to α and V is unbounded (for the
    paper's construction |∇U_h| even exceeds α there), so the residual of the
    equation is measured away from it. docs/true-similarity.md §5.

    Parameters
    ----------
    silo : siloheap.problem.domains.Silo
        A 2D silo.
    modes : int
    corner_radius : float
    """

    def __init__(self, silo, modes=3, corner_radius=0.1):
        if silo.dim != 2:
            raise CaseError("silo", "smooth test functions are defined on 2D silos")
        self.lower, upper = (np.asarray(b, dtype=float) for b in silo.bounds())
        self.length = upper - self.lower
        self.pairs = [(j, k) for j in range(modes + 1) for k in range(modes + 1) if (j, k) != (0, 0)]
        self.corners = reflex_corners(silo)
        self.corner_radius = corner_radius

    def __call__(self, x):
        """Values (K, ...) and gradients (K, ..., 2) of the K test functions at points x (..., 2)."""
        values, grads = [], []
        y = x - self.lower
        for j, k in self.pairs:
            a, b = j * np.pi / self.length[0], k * np.pi / self.length[1]
            cx, sx, cy, sy = np.cos(a * y[..., 0]), np.sin(a * y[..., 0]), np.cos(b * y[..., 1]), np.sin(b * y[..., 1])
            values.append(cx * cy)
            grads.append(np.stack([-a * sx * cy, -b * cx * sy], axis=-1))
        values, grads = np.array(values), np.array(grads)
        for corner in self.corners:
            d = x - corner
            r = np.sqrt((d * d).sum(axis=-1))
            chi, dchi = _cutoff(r, self.corner_radius)
            gchi = (dchi / np.where(r > 0, r, 1.0))[..., None] * d
            grads = grads * chi[..., None] + values[..., None] * gchi
            values = values * chi
        return values, grads

    def moments(self, source, space):
        """∫ f φ for each test function, shape (K,), every source term integrated on its own support.

        Each term integrates itself (:meth:`~siloheap.problem.sources.Box.moments`):
        balls, points, boxes and uniform rain to round-off, a function term by the
        degree-6 rule on the mesh's cells. Terms must lie inside Ω_h.
        """
        cells = _cell_quadrature(space)
        total = np.zeros(len(self.pairs))
        for term in source:
            total += term.moments(lambda x: self(x)[0], cells)
        return total

    def integrals(self, space):
        """∫_{Ω_h} φ (K,), ∫_K ∇φ (K, m, 2) and the Gram matrix ∫ ∇φ_k·∇φ_l (K, K)."""
        xq, wq = _cell_quadrature(space)
        values, grads = self(xq)
        weighted = (grads * np.sqrt(wq)[None, :, :, None]).reshape(len(self.pairs), -1)
        return (
            values.reshape(len(self.pairs), -1) @ wq.ravel(),
            np.einsum("kmqd,mq->kmd", grads, wq),
            weighted @ weighted.T,
        )


#: Degree of the cell quadrature of the smooth test functions.
TEST_QUADRATURE_DEGREE = 6


def _cell_quadrature(space):
    """Quadrature points (m, q, 2) and weights (m, q) of degree TEST_QUADRATURE_DEGREE on every cell."""
    from skfem.quadrature import get_quadrature
    from skfem.refdom import RefTri

    X, W = get_quadrature(RefTri, TEST_QUADRATURE_DEGREE)
    lam = np.vstack([1.0 - X.sum(axis=0), X])
    xq = np.einsum("vq,mvd->mqd", lam, space.points[space.cells])
    return xq, 2.0 * space.measure[:, None] * W[None, :]


def smooth_residual(space, U, source, material, tests):
    r"""The residual of the similarity equation for U, tested against smooth functions.

    .. math::

        R(\varphi) = \int_{\Omega_h} \frac{\nabla U\cdot\nabla\varphi}{\alpha - |\nabla U|}
        - \frac{\gamma}{\beta c}\int_{\Omega_h} (f - c)\varphi ,
        \qquad c = \frac{1}{|\Omega_h|}\int_{\Omega_h} f,

    with every integral evaluated exactly (to quadrature accuracy far below the
    discretisation error), so that it measures how well U solves the continuous
    equation on Ω_h, not the discrete one: it is zero for the exact solution and
    independent of the mesh U lives on. Reported in the dual norm of the test space,
    :math:`\|R\|_* = (R^T G^{-1} R)^{1/2}` with G the Gram matrix of the gradients,
    relative to the same norm for U = 0 (the flat surface).

    Parameters
    ----------
    space : siloheap.discretisations.mesh.Mesh
    U : ndarray, shape (n,)
    source : siloheap.problem.sources.Source
    material : siloheap.problem.material.Material
    tests : SmoothTests

    Returns
    -------
    float
        ‖R(U)‖_* / ‖R(0)‖_*; inf where |∇U| ≥ α on a cell that a test function sees.

    References
    ----------
    docs/true-similarity.md §5.
    """
    mean, cell_grads, gram = tests.integrals(space)
    moments = tests.moments(source, space)
    area, cells = float(space.measure.sum()), _cell_quadrature(space)
    c = sum(term.total_mass(area, cells) for term in source) / space.measure.sum()
    p, t = cell_slopes(space, U)
    seen = np.abs(cell_grads).sum(axis=(0, 2)) > 0
    if np.any((t >= material.alpha) & seen):
        return np.inf
    flux = np.where(
        (t < material.alpha)[:, None], p / np.maximum(material.alpha - t, np.finfo(float).tiny)[:, None], 0.0
    )
    flat = -material.gamma / (material.beta * c) * (moments - c * mean)
    R = np.einsum("md,kmd->k", flux, cell_grads) + flat
    return float(np.sqrt(R @ np.linalg.solve(gram, R) / (flat @ np.linalg.solve(gram, flat))))
