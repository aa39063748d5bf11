r"""The true similarity solution: the minimiser of a strictly convex functional.

Eliminating the rolling layer through the exchange relation
:math:`\gamma(\alpha - |\nabla U|)V = c` turns the similarity equations into one
equation for U, the Euler–Lagrange equation of

.. math::

    J(U) = \int_\Omega G(|\nabla U|)\,dx - \int_\Omega \frac{\gamma (f - c)}{\beta c}\,U\,dx,
    \qquad G(t) = -t - \alpha \log\left(1 - \frac{t}{\alpha}\right),
    \qquad G'(t) = \frac{t}{\alpha - t},

    -\nabla\cdot\left(\frac{\nabla U}{\alpha - |\nabla U|}\right) = \frac{\gamma (f - c)}{\beta c}
    \ \text{in } \Omega, \qquad \frac{\partial U}{\partial n} = 0 \ \text{on } \partial\Omega,

and then :math:`V = c/(\gamma(\alpha - |\nabla U|))`. J is strictly convex on the
mean-zero functions with :math:`|\nabla U| < \alpha` and has a barrier there. On P1 the
discrete J is minimised by a damped Newton method (Hessian per cell
:math:`I/(\alpha - t) + p p^T/(t(\alpha - t)^2)`, p = ∇U, t = |p|), started from the
paper's construction (:func:`siloheap.solutions.paper.solve_similarity`), which is already
the minimiser in 1D and close to it for radial data — or, on large meshes, from the
true solution of a coarser mesh. V is then P0, defined from U cell
by cell, so the exchange relation holds exactly on every cell and the weak form
:math:`\int \beta V \nabla U\cdot\nabla\varphi = \int (f - c)\varphi` holds to the
Newton tolerance.

References
----------
Finzi Vita, MASCOT 2015, §2–§3; docs/true-similarity.md §1–§4.
"""

import time

import numpy as np

from ..errors import CaseError
from ..outputs import Residuals
from ..results import SimilarityResult
from ..threads import with_serial_blas
from .paper import AMG_MAX_COARSE, AMG_MAXITER, DIRECT_MAX_NODES, SOLVERS, solve_neumann
from .residuals import cell_slopes, exchange_residual, weak_residual

__all__ = [
    "minimise",
    "solve_true_similarity",
    "energy",
    "rolling_layer",
    "TensorStiffness",
    "interpolate",
    "STARTS",
    "NESTED_MIN_NODES",
    "COARSEN",
    "NEWTON_TOL",
    "MAX_ITERATIONS",
    "ARMIJO",
    "BACKTRACK",
    "BARRIER_FRACTION",
    "START_MARGIN",
    "FORCING_MAX",
    "FORCING_POWER",
    "MAX_BACKTRACKS",
    "REBUILD_FACTOR",
]

#: Newton stops when the scale-free decrement δ = (λ²/(α|Ω_h|))^½ is at most this
#: (λ² = gᵀH⁻¹g, the Newton decrement squared; δ bounds the root-mean-square slope
#: of the Newton step in units of α, and J(U) − min J ≈ λ²/2). docs/true-similarity.md §3.
NEWTON_TOL = 1e-8
#: Newton iterations allowed; reaching the cap is an error, not a silent result.
MAX_ITERATIONS = 50
#: Armijo constant of the backtracking line search: a step s is accepted when
#: J(U + s d) − J(U) ≤ ARMIJO · s · gᵀd.
ARMIJO = 1e-4
#: Factor by which a rejected step is shortened.
BACKTRACK = 0.5
#: Backtracking steps allowed in one line search.
MAX_BACKTRACKS = 60
#: Fraction-to-barrier rule: no step takes a cell's slope more than this fraction of
#: its way to α, so |∇U_h| < α on every cell at every iterate whatever the minimiser's
#: largest slope (near a point source it tends to α as h → 0).
BARRIER_FRACTION = 0.99
#: A starting guess with a cell slope above α(1 − START_MARGIN) is scaled down to it.
START_MARGIN = 1e-3
#: Inexact Newton with AMG: the linear relative tolerance (the forcing term) is
#: min(FORCING_MAX, max(δ^½, tol/δ)) with δ the previous decrement: δ^½ keeps the
#: convergence superlinear (order 3/2) at a fraction of the CG iterations of a tight
#: solve, and tol/δ stops solving more accurately than the step that reaches the
#: tolerance needs (the direct solver is exact).
FORCING_MAX = 0.1
#: The exponent of δ in the forcing term.
FORCING_POWER = 0.5
#: The AMG hierarchy of the first Hessian serves the later ones (fine level replaced,
#: coarse levels re-multiplied); it is rebuilt when a solve converges REBUILD_FACTOR
#: times more slowly (in log-reduction per iteration) than the first one.
REBUILD_FACTOR = 3.0
#: Starting guesses of :func:`solve_true_similarity`.
STARTS = ("auto", "paper", "coarse")
#: Nested iteration ("coarse" start) is used by "auto" above this many nodes.
NESTED_MIN_NODES = 50_000
#: Barycentric coordinates down to −LOCATE_TOL count as inside a cell (points on edges).
LOCATE_TOL = 1e-10
#: Ratio of the coarse mesh size to the fine one in nested iteration.
COARSEN = 4
#: Below this |x|, x − log(1 + x) is summed as its series x²/2 − x³/3 + x⁴/4 − x⁵/5,
#: whose truncation error x⁶/6 is then below round-off relative to x²/2.
SERIES_BELOW = 1e-3


def _barrier(x):
    """x − log(1 + x) for x > −1, accurate for small |x| (no cancellation)."""
    small = np.abs(x) < SERIES_BELOW
    xs = np.where(small, x, 0.0)
    series = xs * xs * (0.5 - xs * (1.0 / 3.0 - xs * (0.25 - xs / 5.0)))
    with np.errstate(invalid="ignore", divide="ignore"):
        direct = x - np.log1p(x)
    return np.where(small, series, direct)


def _G(t, alpha):
    """G(t) = −t − α log(1 − t/α) = α (x − log(1 + x)) with x = −t/α, free of cancellation."""
    x = -t / alpha
    return alpha * _barrier(x)


def energy(space, U, rhs, material):
    r"""The discrete functional :math:`J(U) = \sum_K |K| G(|\nabla U_K|) - r\cdot U`.

    Parameters
    ----------
    space : siloheap.discretisations.mesh.Mesh
    U : ndarray, shape (n,)
    rhs : ndarray, shape (n,)
        :math:`\int \gamma(f - c)/(\beta c)\,\varphi_i` (see :func:`minimise`).
    material : siloheap.problem.material.Material

    Returns
    -------
    float
        +inf when some cell slope reaches α.
    """
    _, t = cell_slopes(space, U)
    if np.any(t >= material.alpha):
        return np.inf
    return float(space.measure @ _G(t, material.alpha) - rhs @ U)


def _energy_change(space, p, t, q, s, step_rhs, alpha):
    """J(U + s d) − J(U), free of the cancellation of subtracting two energies.

    p, t: slopes of U; q: cell gradients of d; step_rhs = rhs·d. Uses
    G(t₁) − G(t₀) = α(x − log(1 + x)) − t₀ x with x = (t₀ − t₁)/(α − t₀) and
    t₁ − t₀ = (2 s p·q + s²|q|²)/(t₀ + t₁).
    """
    p1 = p + s * q
    t1 = np.sqrt(np.einsum("md,md->m", p1, p1))
    if np.any(t1 >= alpha):
        return np.inf
    num = s * (2.0 * np.einsum("md,md->m", p, q) + s * np.einsum("md,md->m", q, q))
    den = t + t1
    dt = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
    x = -dt / (alpha - t)
    return float(space.measure @ (alpha * _barrier(x) - t * x) - s * step_rhs)


def _max_step(p, t, q, alpha):
    """The largest s ≤ ∞ with |p + s q| ≤ t + BARRIER_FRACTION (α − t) on every cell."""
    r = t + BARRIER_FRACTION * (alpha - t)
    a = np.einsum("md,md->m", q, q)
    b = np.einsum("md,md->m", p, q)
    c = t * t - r * r  # < 0
    disc = np.sqrt(b * b - a * c)
    # Positive root of a s² + 2 b s + c = 0, in the form without cancellation.
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.where(b > 0, -c / (b + disc), (disc - b) / a)
    root = np.where(a > 0, root, np.inf)
    return float(root.min()) if len(root) else np.inf


class TensorStiffness:
    r"""P1 stiffness matrices with a cellwise (P0) tensor weight of the form s I + q n nᵀ.

    .. math::

        A_{ij} = \sum_K |K| \left( s_K \nabla\varphi_i\cdot\nabla\varphi_j
        + q_K (n_K\cdot\nabla\varphi_i)(n_K\cdot\nabla\varphi_j) \right)

    The CSR pattern (edges and diagonal) is built once; each assembly only fills the
    values (edge by edge, the diagonal being minus the row sum of its edges, as the
    rows of a P1 stiffness matrix sum to zero).

    Parameters
    ----------
    space : siloheap.discretisations.mesh.Mesh
    """

    def __init__(self, space):
        import scipy.sparse as sp

        self.space = space
        n, cells = space.n, space.cells
        nv = cells.shape[1]
        self.pairs = [(a, b) for a in range(nv) for b in range(a + 1, nv)]
        ends = np.sort(np.concatenate([cells[:, [a, b]] for a, b in self.pairs]), axis=1)
        unique, self.inverse = np.unique(ends[:, 0] * n + ends[:, 1], return_inverse=True)
        self.first, self.second = unique // n, unique % n
        self.dots = [np.einsum("md,md->m", space.grads[:, a], space.grads[:, b]) for a, b in self.pairs]
        nodes = np.arange(n)
        rows = np.concatenate([self.first, self.second, nodes])
        cols = np.concatenate([self.second, self.first, nodes])
        order = np.arange(1, len(rows) + 1, dtype=float)
        pattern = sp.csr_matrix((order, (rows, cols)), shape=(n, n))
        pattern.sort_indices()
        self.permutation = pattern.data.astype(np.int64) - 1
        self.indices, self.indptr = pattern.indices, pattern.indptr

    def __call__(self, s, q=None, direction=None):
        """The matrix for weights s (m,) and, optionally, q (m,) along unit vectors direction (m, d)."""
        import scipy.sparse as sp

        space = self.space
        local = [space.measure * s * dot for dot in self.dots]
        if q is not None:
            along = np.einsum("mkd,md->mk", space.grads, direction)
            local = [lo + space.measure * q * along[:, a] * along[:, b] for lo, (a, b) in zip(local, self.pairs)]
        edge = np.bincount(self.inverse, np.concatenate(local), minlength=len(self.first))
        diagonal = -(
            np.bincount(self.first, edge, minlength=space.n) + np.bincount(self.second, edge, minlength=space.n)
        )
        data = np.concatenate([edge, edge, diagonal])[self.permutation]
        return sp.csr_matrix((data, self.indices.copy(), self.indptr.copy()), shape=(space.n, space.n))


class _CoarseSolver:
    """Solve the singular coarsest system by a Cholesky factorisation of A + σ b bᵀ.

    The coarsest matrix of the smoothed-aggregation hierarchy is singular, with the
    coarse representation b of the constants as its null vector (the hierarchy's
    ``B``: the prolongators map it to the constants, which the Hessians annihilate).
    The right-hand sides it gets are orthogonal to b (they restrict mean-zero
    residuals), and on those (A + σ b bᵀ)⁻¹ is the pseudo-inverse. The factorisation
    is cached for the matrix it was made from, which changes with every Newton step;
    it costs a fraction of the SVD that ``pinv`` needs.
    """

    def __init__(self, null):
        self.null = null / np.linalg.norm(null)
        self.matrix = None

    def __call__(self, A, b):
        import scipy.linalg as la

        if self.matrix is not A:
            dense = A.toarray()
            sigma = np.trace(dense) / len(dense)
            self.factor = la.cho_factor(dense + sigma * np.outer(self.null, self.null))
            self.matrix = A
        x = la.cho_solve(self.factor, b - (self.null @ b) * self.null)
        return x - (self.null @ x) * self.null


class _AMGNewtonSolver:
    """AMG-preconditioned CG for the Newton systems, one hierarchy for all of them.

    Smoothed aggregation with the constants as near-null space: on these anisotropic
    Hessians (whose off-diagonal entries need not be negative) it needed 6 CG
    iterations for a relative residual of 1e-2 where the classical (Ruge–Stüben)
    hierarchy of :func:`siloheap.solutions.paper.solve_neumann` needed 25 (10⁵ nodes,
    slopes up to 0.9 α). Later Hessians replace the finest matrix and re-multiply the
    coarse ones through the same prolongators (aggregation and smoothing, the
    expensive part of the setup, are kept; Gauss–Seidel smoothing needs no setup).
    The hierarchy is rebuilt when a solve converges REBUILD_FACTOR times more slowly
    than the first one.
    """

    def __init__(self):
        self.ml = None
        self.reference = None
        self.builds = 0

    def _build(self, A):
        import pyamg

        smoother = ("gauss_seidel", {"sweep": "symmetric"})
        self.ml = pyamg.smoothed_aggregation_solver(
            A,
            B=np.ones((A.shape[0], 1)),
            max_coarse=AMG_MAX_COARSE,
            presmoother=smoother,
            postsmoother=smoother,
        )
        self.ml.coarse_solver = _CoarseSolver(self.ml.levels[-1].B[:, 0])
        self.builds += 1
        self.reference = None

    def _update(self, A):
        levels = self.ml.levels
        levels[0].A = A
        for fine, coarse in zip(levels[:-1], levels[1:]):
            coarse.A = (fine.R @ fine.A @ fine.P).tocsr()

    def __call__(self, A, b, rtol):
        if self.ml is None:
            self._build(A)
        else:
            self._update(A)
        x, iterations = self._cg(b, rtol)
        # Compare convergence rates (log-reduction per iteration), not counts: the
        # tolerance changes from step to step.
        rate = np.log(rtol) / max(iterations, 1)
        if self.reference is not None and rate * REBUILD_FACTOR > self.reference:
            self._build(A)
            x, iterations = self._cg(b, rtol)
            rate = np.log(rtol) / max(iterations, 1)
        if self.reference is None:
            self.reference = rate
        return x, iterations

    def _cg(self, b, rtol):
        import scipy.sparse.linalg as spla

        A = self.ml.levels[0].A
        cycle = self.ml.aspreconditioner(cycle="V")

        def precondition(r):
            # Both sides of the V-cycle projected on the mean-zero vectors: a coarse
            # pseudo-inverse of a matrix whose null vector is only nearly constant
            # after round-off would otherwise feed CG a huge constant component.
            z = cycle @ (r - r.mean())
            return z - z.mean()

        M = spla.LinearOperator(A.shape, matvec=precondition, dtype=float)
        count = [0]

        def tick(_):
            count[0] += 1

        x, _ = spla.cg(A, b, rtol=rtol, atol=0.0, maxiter=AMG_MAXITER, M=M, callback=tick)
        rel = np.linalg.norm(A @ x - b) / max(np.linalg.norm(b), np.finfo(float).tiny)
        if rel > 10 * rtol:
            raise RuntimeError(f"AMG-CG did not converge: relative residual {rel:.2e} after {count[0]} iterations")
        return x, count[0]


def _check_solver(solver):
    if solver not in SOLVERS:
        raise CaseError("solver", f"must be one of {', '.join(SOLVERS)} (got {solver!r})")


def minimise(space, load, c, material, U0, solver="auto", tol=NEWTON_TOL, max_iterations=MAX_ITERATIONS):
    r"""Minimise the discrete functional J on P1 by damped Newton.

    .. math::

        J_h(U) = \sum_K |K|\, G(|\nabla U_K|) - \sum_i r_i U_i, \qquad
        r_i = \frac{\gamma}{\beta c}\left(\int f\varphi_i - c \int\varphi_i\right).

    Each step solves H d = −g on the mean-zero subspace (the constants are the null
    space of H), with the gradient and the Hessian

    .. math::

        g_i = \sum_K |K| \frac{p_K\cdot\nabla\varphi_i}{\alpha - t_K} - r_i, \qquad
        H_K = \frac{I}{\alpha - t_K} + \frac{t_K}{(\alpha - t_K)^2}\, n_K n_K^T,

    p_K = ∇U_K, t_K = |p_K|, n_K = p_K/t_K (the second term vanishes as t → 0,
    where H_K → I/α). The step is the largest s ≤ 1 that takes no cell's slope more
    than BARRIER_FRACTION of its way to α, halved until Armijo's condition on J
    holds. Newton stops when δ = (λ²/(α|Ω_h|))^½ ≤ tol, λ² = −gᵀd the Newton
    decrement squared, after taking that last step too if it is a full step that
    lowers J.

    Parameters
    ----------
    space : siloheap.discretisations.mesh.Mesh
    load : ndarray, shape (n,)
        P1 load vector ∫ f φ_i (point sources included).
    c : float
        The mean intensity, ``load.sum() / space.basis_integrals().sum()``.
    material : siloheap.problem.material.Material
    U0 : ndarray, shape (n,)
        Starting guess; scaled towards 0 first if a cell slope exceeds α(1 − START_MARGIN).
    solver : {"auto", "direct", "amg"}
        Linear solver of the Newton systems: a bordered direct factorisation, or
        AMG-preconditioned CG (inexact Newton); "auto" picks direct up to
        :data:`siloheap.solutions.paper.DIRECT_MAX_NODES` unknowns and in 1D.
    tol : float
        Tolerance on δ (default :data:`NEWTON_TOL`).
    max_iterations : int

    Returns
    -------
    U : ndarray, shape (n,)
        The minimiser, with zero mean (Σ ∫φ_i U_i = 0).
    info : dict
        ``iterations`` (steps taken, the final one included), ``decrement`` (δ of the
        last Newton system solved, ≤ tol), ``decrements`` (one per system),
        ``energies`` and ``max_slopes`` (J and max |∇U_K| at every iterate, the start
        included; J after the start is accumulated from the decreases),
        ``decreases`` (J(U_{k+1}) − J(U_k), computed without cancellation), ``steps``
        (the step lengths), ``start_scale`` (the factor applied to U0), ``solver``,
        ``linear_iterations`` (CG iterations per system; 1 per direct solve),
        ``amg_builds``, ``tol`` and ``seconds``.

    References
    ----------
    docs/true-similarity.md §3.
    """
    _check_solver(solver)
    clock = time.perf_counter()
    alpha = material.alpha
    ones = space.basis_integrals()
    area = float(ones.sum())
    rhs = material.gamma / (material.beta * c) * (load - c * ones)
    scale = material.gamma / (material.beta * c) * float(np.abs(load).sum())
    if solver == "auto":
        solver = "direct" if space.points.shape[1] == 1 or space.n <= DIRECT_MAX_NODES else "amg"
    assemble = TensorStiffness(space)
    amg = _AMGNewtonSolver() if solver == "amg" else None

    U = np.array(U0, dtype=float)
    U -= ones @ U / area
    p, t = cell_slopes(space, U)
    start_scale = 1.0
    top = float(t.max()) if len(t) else 0.0
    if top > alpha * (1.0 - START_MARGIN):
        start_scale = alpha * (1.0 - START_MARGIN) / top
        U *= start_scale
        p, t = p * start_scale, t * start_scale
    energies = [float(space.measure @ _G(t, alpha) - rhs @ U)]
    max_slopes = [top * start_scale]
    decrements, decreases, steps, linear = [], [], [], []
    delta = np.inf
    for iteration in range(max_iterations + 1):
        gap = alpha - t
        flux = p / gap[:, None]
        g = (
            np.bincount(
                space.cells.ravel(),
                (space.measure[:, None] * np.einsum("mkd,md->mk", space.grads, flux)).ravel(),
                minlength=space.n,
            )
            - rhs
        )
        direction = np.divide(p, t[:, None], out=np.zeros_like(p), where=t[:, None] > 0)
        H = assemble(1.0 / gap, t / gap**2, direction)
        if amg is None:
            d, _ = solve_neumann(H, -g, ones, "direct", scale + float(np.abs(g).sum()))
            linear.append(1)
        else:
            b = g.mean() - g  # −g projected on the range of H (orthogonal to the constants)
            d, its = amg(H, b, min(FORCING_MAX, max(delta**FORCING_POWER, tol / delta)))
            d -= ones @ d / area
            linear.append(its)
        lam2 = max(float(-g @ d), 0.0)
        delta = np.sqrt(lam2 / (alpha * area))
        decrements.append(delta)
        converged = delta <= tol
        if not converged and iteration == max_iterations:
            raise RuntimeError(f"Newton did not converge in {max_iterations} iterations (decrement {delta:.2e})")
        q = space.gradient(d)
        s = min(1.0, _max_step(p, t, q, alpha))
        step_rhs = float(rhs @ d)
        slope = float(g @ d)
        if converged:
            # The step already computed is taken when it is a full one that passes
            # Armijo's test (it leaves an error of order δ² instead of δ); where δ is
            # round-off the test may fail, and U is left as it is.
            change = _energy_change(space, p, t, q, 1.0, step_rhs, alpha) if s == 1.0 and slope < 0 else np.inf
            if not change <= ARMIJO * slope:
                break
        else:
            for _ in range(MAX_BACKTRACKS):
                change = _energy_change(space, p, t, q, s, step_rhs, alpha)
                if change <= ARMIJO * s * slope:
                    break
                s *= BACKTRACK
            else:
                raise RuntimeError(f"line search failed at Newton iteration {iteration} (decrement {delta:.2e})")
        U = U + s * d
        p, t = cell_slopes(space, U)
        steps.append(s)
        decreases.append(change)
        energies.append(energies[-1] + change)
        max_slopes.append(float(t.max()))
        if converged:
            break
    info = {
        "iterations": len(steps),
        "decrement": float(delta),
        "decrements": [float(x) for x in decrements],
        "energies": energies,
        "max_slopes": max_slopes,
        "decreases": decreases,
        "steps": steps,
        "start_scale": start_scale,
        "solver": solver,
        "linear_iterations": linear,
        "amg_builds": amg.builds if amg is not None else 0,
        "tol": tol,
        "seconds": time.perf_counter() - clock,
    }
    return U, info


def rolling_layer(space, U, c, material):
    """V = c/(γ(α − |∇U|)) on each cell, shape (m,): the exchange relation solved for V."""
    _, t = cell_slopes(space, U)
    return c / (material.gamma * (material.alpha - t))


def interpolate(space, U, points):
    """The P1 function U of `space` at arbitrary points, shape (k,).

    Each point is tried first in the cell with the nearest centroid (which holds
    most of them), then in the cells that :meth:`~siloheap.discretisations.mesh.Mesh.locate`
    tries; a point in none of them (a finer mesh's wall node beyond a coarse
    inscribed polygon) takes the linear extension of the nearest cell.
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=float)
    centroids = space.points[space.cells].mean(axis=1)
    _, near = cKDTree(centroids).query(points)
    origin = space.points[space.cells[near, 0]]
    lam = np.einsum("kjd,kd->kj", space.grads[near][:, 1:], points - origin)
    bary = np.column_stack([1.0 - lam.sum(axis=1), lam])
    missed = np.flatnonzero(bary.min(axis=1) < -LOCATE_TOL)
    if len(missed):
        cell, found = space.locate(points[missed], tol=LOCATE_TOL, outside="mark")
        inside = cell >= 0
        near[missed[inside]] = cell[inside]
        bary[missed[inside]] = found[inside]
    return np.einsum("kj,kj->k", U[space.cells[near]], bary)


def _coarse_case(case):
    """The case with a mesh size COARSEN times the case's h, or None where none fits."""
    if case.dim == 1:
        return None
    h = COARSEN * case.h
    if case.silo.grid_aligned:
        # The coarse spacing must still divide the silo's extents.
        lower, upper = case.silo.bounds()
        cells = np.rint((upper - lower) / case.h).astype(int)
        factor = next((k for k in range(COARSEN, 1, -1) if np.all(cells % k == 0)), None)
        if factor is None:
            return None
        h = factor * case.h
    return case.replace(h=h)


@with_serial_blas
def solve_true_similarity(case, solver="auto", mesh=None, start="auto", tol=NEWTON_TOL):
    """The true similarity solution of a case: the P1 minimiser of J, V from the exchange relation.

    Parameters
    ----------
    case : siloheap.problem.case.Case
    solver : {"auto", "direct", "amg"}
        Linear solver of the warm start and of the Newton systems.
    mesh : siloheap.discretisations.mesh.Mesh, optional
        Defaults to :func:`siloheap.discretisations.mesh.mesh_silo` of the case.
    start : {"auto", "paper", "coarse"}
        Newton's starting guess. ``paper``: the paper's construction on the same mesh
        (:func:`siloheap.solutions.paper.solve_similarity`). ``coarse``: the true solution
        on a mesh of size COARSEN·h (h the case's; itself started with ``auto``), interpolated —
        nested iteration, which leaves 2–3 Newton steps on the fine mesh instead of 5–6
        and skips the paper's two fine solves. ``auto``: ``coarse`` above
        NESTED_MIN_NODES nodes (where a coarser mesh of the silo exists), else
        ``paper``. docs/true-similarity.md §3.
    tol : float
        Newton tolerance on the scale-free decrement (default :data:`NEWTON_TOL`).

    Returns
    -------
    siloheap.results.SimilarityResult
        ``U`` (P1, min 0), ``V`` (nodal means of ``V_cells``), ``V_cells`` (P0,
        c/(γ(α − |∇U|))), ``c`` = c_h. ``meta`` holds ``newton`` (see
        :func:`minimise`), ``start`` (which guess, and its solver information),
        ``residuals`` (``exchange`` and ``weak`` of the returned pair, and for a
        paper start ``paper_exchange`` of the paper's own pair; ``exchange_residual_max``
        and ``exchange_residual_l1`` repeat the first), ``newton_iterations`` and
        ``newton_decrement``, ``timings`` (seconds of ``mesh``, ``load``, ``start``,
        ``newton``) and ``seconds`` (end to end).

    References
    ----------
    docs/true-similarity.md §3–§4.
    """
    from ..discretisations.mesh import mesh_silo
    from .paper import solve_similarity

    _check_solver(solver)
    if start not in STARTS:
        raise CaseError("start", f"must be one of {', '.join(STARTS)} (got {start!r})")
    if case.source.time_dependent:
        raise CaseError("source", "a similarity solution needs a source that does not change with time")
    start_clock = clock = time.perf_counter()
    timings = {}
    mat = case.material
    if mesh is None:
        mesh = mesh_silo(case.silo, case.h)
    timings["mesh"] = time.perf_counter() - clock

    clock = time.perf_counter()
    space = mesh
    load = case.source.load(mesh, case.silo)
    ones = space.basis_integrals()
    c_h = float(load.sum() / ones.sum())
    timings["load"] = time.perf_counter() - clock

    clock = time.perf_counter()
    nested = start == "coarse" or (start == "auto" and mesh.n > NESTED_MIN_NODES)
    coarse_case = _coarse_case(case) if nested else None
    if start == "coarse" and coarse_case is None:
        raise CaseError("start", "no coarser mesh of this silo (1D, or a spacing that does not divide)")
    paper_exchange = None
    if coarse_case is not None:
        coarse_mesh = mesh_silo(coarse_case.silo, coarse_case.h)
        coarse = solve_true_similarity(coarse_case, solver, mesh=coarse_mesh, start="auto", tol=tol)
        U0 = interpolate(coarse_mesh, coarse.U, space.points)
        start_info = {"kind": "coarse", "h": coarse_case.h, "nodes": coarse.meta["nodes"],
                      "newton": coarse.meta["newton"]["iterations"], "start": coarse.meta["start"]}  # fmt: skip
    else:
        paper = solve_similarity(case, solver=solver, mesh=mesh)
        U0 = paper.U
        start_info = {"kind": "paper", "solver": paper.meta["solver"]}
        paper_exchange = exchange_residual(space, paper.U, paper.V_cells, c_h, mat)
    timings["start"] = time.perf_counter() - clock

    U, info = minimise(space, load, c_h, mat, U0, solver=solver, tol=tol)
    timings["newton"] = info["seconds"]
    v_cells = rolling_layer(space, U, c_h, mat)
    residuals = Residuals(
        exchange=exchange_residual(space, U, v_cells, c_h, mat),
        weak=weak_residual(space, U, v_cells, load, c_h, mat),
        paper_exchange=paper_exchange,
    )
    total = time.perf_counter() - start_clock
    return SimilarityResult(
        points=space.points,
        U=U - U.min(),
        V=space.to_nodes(v_cells),
        c=c_h,
        cells=space.cells,
        V_cells=v_cells,
        meta={
            "method": "fe",
            "construction": "true",
            "case": case.to_dict(),
            "nodes": space.n,
            "cells": len(space.cells),
            "area": float(space.measure.sum()),
            "solver": info["solver"],
            "start": start_info,
            "newton": info,
            "newton_iterations": info["iterations"],
            "newton_decrement": info["decrement"],
            "residuals": residuals.to_dict(),
            "exchange_residual_max": residuals.exchange["max"],
            "exchange_residual_l1": residuals.exchange["l1"],
            "timings": timings,
            "seconds": total,
        },
    )
