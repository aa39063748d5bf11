r"""The finite-element characterisation of the similarity solution (SPEC §4).

On a mesh of Ω_h with P1 space V_h and P0 space W_h:

1. :math:`c_h = \int_{\Omega_h} f / |\Omega_h|`, with the load vector's own
   quadrature, so that :math:`g_h = (f - c_h)/\beta` has a load vector summing to zero;
2. :math:`\psi_h \in V_h`: :math:`\int \nabla\psi_h\cdot\nabla\varphi = \int g_h\varphi`
   for all φ, on the mean-zero subspace (the constants are the null space);
3. :math:`w_h = \nabla\psi_h`, :math:`v_h = c_h/(\gamma\alpha) + |w_h|/\alpha` (P0);
4. :math:`u_h \in V_h`: :math:`\int v_h \nabla u_h\cdot\nabla\varphi = \int g_h\varphi`
   (in 1D this is exactly u_h(x_i) = Σ_{k ≤ i} h z_k with z = w_h/v_h).

The P1 matrices are assembled here in vectorised numpy from the element gradients
(the same matrices as scikit-fem's ``laplace`` form — a test checks it — at a fraction
of the cost on 10⁶ nodes, and with the sparsity pattern built once for both solves).
The singular systems are solved either directly (a bordered system with the
mean-zero constraint) or by conjugate gradients preconditioned with algebraic
multigrid (pyamg), whose cost grows about linearly with the number of nodes.

References
----------
Finzi Vita, MASCOT 2015, §3; SPEC §4.
"""

import time

import numpy as np

from ..errors import CaseError
from ..results import SimilarityResult

__all__ = ["P1Space", "solve_neumann", "solve_similarity", "SOLVERS", "AMG_RTOL", "DIRECT_MAX_NODES"]

SOLVERS = ("auto", "direct", "amg")
#: The "auto" solver factorises systems up to this many unknowns (and every 1D one)
#: and uses AMG beyond: measured on disks, a similarity solve took 1.24 s direct and
#: 1.42 s with AMG at 5·10⁴ nodes, 9.9 s and 3.6 s at 2·10⁵.
DIRECT_MAX_NODES = 50_000
#: Relative residual at which the AMG–CG iteration stops. Measured on a 7.9·10⁵-node
#: disk: ‖U − U_exact‖∞ = 3.819e-6 at 1e-6 and 3.817e-6 from 1e-7 on.
AMG_RTOL = 1e-8
#: Σ b may differ from zero by this much relative to its scale (round-off).
COMPATIBILITY_RTOL = 1e-10
#: Unknowns of the coarsest AMG level (solved by a pseudo-inverse).
AMG_MAX_COARSE = 1000
#: Iteration cap of AMG–CG; reaching it is an error, not a silent result.
AMG_MAXITER = 500


class P1Space:
    """P1 (nodal) and P0 (cellwise) spaces on a simplicial mesh, with assembly.

    Parameters
    ----------
    points : ndarray, shape (n, d)
    cells : ndarray of int, shape (m, d + 1)

    Attributes
    ----------
    measure : ndarray, shape (m,)
        Length or area of each cell.
    grads : ndarray, shape (m, d + 1, d)
        Gradients of the barycentric coordinates (the P1 basis) on each cell.
    """

    def __init__(self, points, cells):
        self.points = np.asarray(points, dtype=float)
        self.cells = np.asarray(cells, dtype=np.int64)
        self.n = len(self.points)
        d = self.points.shape[1]
        x = self.points[self.cells]
        edges = np.swapaxes(x[:, 1:] - x[:, :1], 1, 2)  # (m, d, d), columns are edges
        if d == 1:
            det = edges[:, 0, 0]
            inv = (1.0 / det)[:, None, None]
        else:
            det = edges[:, 0, 0] * edges[:, 1, 1] - edges[:, 0, 1] * edges[:, 1, 0]
            inv = np.empty_like(edges)
            inv[:, 0, 0], inv[:, 1, 1] = edges[:, 1, 1] / det, edges[:, 0, 0] / det
            inv[:, 0, 1], inv[:, 1, 0] = -edges[:, 0, 1] / det, -edges[:, 1, 0] / det
        if np.any(det == 0):
            raise CaseError("mesh", "degenerate element (zero area)")
        self.measure = np.abs(det) / (1.0 if d == 1 else 2.0)
        self.grads = np.empty((len(self.cells), d + 1, d))
        self.grads[:, 1:] = inv
        self.grads[:, 0] = -inv.sum(axis=1)
        self._pattern = None

    def locate(self, x, candidates=8, tol=1e-10):
        """The cell containing each point and its barycentric coordinates there.

        Candidate cells are the ones with the nearest centroids (a k-d tree); a point
        in none of its candidates is tried against three times as many, and is then
        reported outside (cell −1, coordinates NaN).

        Parameters
        ----------
        x : ndarray, shape (k, d)
        candidates : int
            Nearest cells tried first.
        tol : float
            Barycentric coordinates down to −tol count as inside (points on edges).

        Returns
        -------
        cell : ndarray of int, shape (k,)
        bary : ndarray, shape (k, d + 1)
        """
        from scipy.spatial import cKDTree

        x = np.asarray(x, dtype=float)
        centroids = self.points[self.cells].mean(axis=1)
        tree = cKDTree(centroids)
        cell = np.full(len(x), -1)
        bary = np.full((len(x), self.cells.shape[1]), np.nan)
        todo = np.arange(len(x))
        for k in (candidates, 3 * candidates):
            if len(todo) == 0:
                break
            k = min(k, len(self.cells))
            _, near = tree.query(x[todo], k=k)
            near = near.reshape(len(todo), k)
            origin = self.points[self.cells[near, 0]]  # (n, k, d)
            lam = np.einsum("nkjd,nkd->nkj", self.grads[near][:, :, 1:], x[todo, None, :] - origin)
            lam = np.concatenate([1.0 - lam.sum(axis=2, keepdims=True), lam], axis=2)
            inside = lam.min(axis=2) >= -tol
            found = inside.any(axis=1)
            first = inside.argmax(axis=1)
            rows = np.flatnonzero(found)
            cell[todo[rows]] = near[rows, first[rows]]
            bary[todo[rows]] = lam[rows, first[rows]]
            todo = todo[~found]
        return cell, bary

    def basis_integrals(self):
        """∫ φ_i over Ω_h, shape (n,)."""
        nv = self.cells.shape[1]
        return np.bincount(self.cells.ravel(), np.repeat(self.measure / nv, nv), minlength=self.n)

    def gradient(self, values):
        """Cellwise gradient of a P1 function, shape (m, d)."""
        return np.einsum("mkd,mk->md", self.grads, values[self.cells])

    def to_nodes(self, cell_values):
        """Measure-weighted mean of P0 values around each node, shape (n,)."""
        nv = self.cells.shape[1]
        weights = np.repeat(self.measure, nv)
        num = np.bincount(self.cells.ravel(), weights * np.repeat(cell_values, nv), minlength=self.n)
        den = np.bincount(self.cells.ravel(), weights, minlength=self.n)
        return num / den

    def stiffness(self, weight=None):
        """∫ weight ∇φ_j·∇φ_i with a P0 weight (1 by default), as a CSR matrix (n, n).

        Assembled edge by edge: the rows of a P1 stiffness matrix sum to zero, so its
        diagonal is minus the sum of the edge entries.
        """
        import scipy.sparse as sp

        if self._pattern is None:
            nv = self.cells.shape[1]
            pairs = [(a, b) for a in range(nv) for b in range(a + 1, nv)]
            ends = np.sort(np.concatenate([self.cells[:, [a, b]] for a, b in pairs]), axis=1)
            unique, inverse = np.unique(ends[:, 0] * self.n + ends[:, 1], return_inverse=True)
            self._pattern = (pairs, inverse, unique // self.n, unique % self.n)
        pairs, inverse, first, second = self._pattern
        coef = self.measure if weight is None else self.measure * weight
        local = np.concatenate([coef * np.einsum("md,md->m", self.grads[:, a], self.grads[:, b]) for a, b in pairs])
        edge = np.bincount(inverse, local, minlength=len(first))
        diagonal = -(np.bincount(first, edge, minlength=self.n) + np.bincount(second, edge, minlength=self.n))
        nodes = np.arange(self.n)
        rows = np.concatenate([first, second, nodes])
        cols = np.concatenate([second, first, nodes])
        return sp.csr_matrix((np.concatenate([edge, edge, diagonal]), (rows, cols)), shape=(self.n, self.n))


def _check_solver(solver):
    if solver not in SOLVERS:
        raise CaseError("solver", f"must be one of {', '.join(SOLVERS)} (got {solver!r})")


def solve_neumann(A, b, weights, solver="auto", scale=None):
    """Solve the singular Neumann system A x = b on the subspace Σ weights·x = 0.

    Parameters
    ----------
    A : scipy.sparse matrix, shape (n, n)
        Symmetric positive semidefinite, null space the constants.
    b : ndarray, shape (n,)
        Must sum to zero (compatibility) up to round-off.
    weights : ndarray, shape (n,)
        ∫ φ_i: the constraint makes the P1 function's mean zero.
    solver : {"auto", "direct", "amg"}
    scale : float, optional
        Magnitude against which Σ b must vanish (default Σ |b|); pass the size of
        the data b was made from when b itself may be round-off (a uniform source).

    Returns
    -------
    x : ndarray, shape (n,)
    info : dict
        Solver used, iterations and final relative residual.
    """
    import scipy.sparse as sp

    _check_solver(solver)
    n = A.shape[0]
    scale = np.abs(b).sum() if scale is None else scale
    if abs(b.sum()) > COMPATIBILITY_RTOL * max(scale, np.finfo(float).tiny):
        raise CaseError("source", "the discrete right-hand side is not compatible (it does not sum to zero)")
    if solver == "direct" or (solver == "auto" and n <= DIRECT_MAX_NODES):
        import scipy.sparse.linalg as spla

        w = sp.csr_matrix(weights.reshape(1, -1))
        bordered = sp.bmat([[A, w.T], [w, None]], format="csc")
        x = spla.splu(bordered).solve(np.append(b, 0.0))[:n]
        info = {"solver": "direct"}
    else:
        import pyamg

        # Classical AMG on the singular system itself: its coarse operators keep the
        # constants as null space, and the coarsest level is solved by a
        # pseudo-inverse. (Pinning a node instead took 27 iterations of smoothed-aggregation
        # CG where the singular system took 22, at 7.9·10⁵ nodes.)
        ml = pyamg.ruge_stuben_solver(A.tocsr(), max_coarse=AMG_MAX_COARSE, coarse_solver="pinv")
        residuals = []
        x = ml.solve(b, tol=AMG_RTOL, accel="cg", maxiter=AMG_MAXITER, residuals=residuals)
        rel = np.linalg.norm(A @ x - b) / max(np.linalg.norm(b), np.finfo(float).tiny)
        if rel > 10 * AMG_RTOL:
            raise RuntimeError(
                f"AMG-CG did not converge: relative residual {rel:.2e} after {len(residuals) - 1} iterations"
            )
        info = {"solver": "amg", "iterations": len(residuals) - 1, "residual": float(rel)}
    x -= weights @ x / weights.sum()
    return x, info


def solve_similarity(case, solver="auto", mesh=None):
    """The P1/P0 finite-element similarity solution of a case.

    Parameters
    ----------
    case : siloheap.case.Case
    solver : {"auto", "direct", "amg"}
    mesh : skfem mesh, optional
        Defaults to :func:`siloheap.meshing.mesh_silo` of the case.

    Returns
    -------
    siloheap.results.SimilarityResult
        ``U`` (P1, min 0), ``V`` (nodal means of ``V_cells``), ``V_cells`` (P0),
        ``c`` = c_h; ``meta["timings"]`` has the seconds of each stage.
    """
    from ..discretisations.mesh import mesh_silo

    _check_solver(solver)
    if solver == "auto" and case.dim == 1:
        solver = "direct"  # tridiagonal: factorising is exact and linear in n
    timings = {}
    clock = time.perf_counter()
    mat = case.material
    if mesh is None:
        mesh = mesh_silo(case.silo, case.h, case.grid)
    timings["mesh"] = time.perf_counter() - clock

    clock = time.perf_counter()
    space = P1Space(mesh.p.T, mesh.t.T)
    load = case.source.load(mesh, case.silo)
    ones = space.basis_integrals()
    c_h = load.sum() / ones.sum()
    g = (load - c_h * ones) / mat.beta
    timings["load"] = time.perf_counter() - clock

    clock = time.perf_counter()
    scale = abs(load).sum() / mat.beta
    psi, info_psi = solve_neumann(space.stiffness(), g, ones, solver, scale)
    timings["psi"] = time.perf_counter() - clock

    clock = time.perf_counter()
    w = space.gradient(psi)
    v_cells = c_h / (mat.gamma * mat.alpha) + np.linalg.norm(w, axis=1) / mat.alpha
    u, info_u = solve_neumann(space.stiffness(v_cells), g, ones, solver, scale)
    timings["u"] = time.perf_counter() - clock

    return SimilarityResult(
        points=space.points,
        U=u - u.min(),
        V=space.to_nodes(v_cells),
        c=float(c_h),
        cells=space.cells,
        V_cells=v_cells,
        meta={
            "method": "fe",
            "case": case.to_dict(),
            "nodes": space.n,
            "cells": len(space.cells),
            "area": float(space.measure.sum()),
            "solver": {"psi": info_psi, "u": info_u},
            "timings": timings,
        },
    )
