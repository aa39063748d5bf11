r"""The finite-element characterisation of the similarity solution (docs/method.md §4).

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
multigrid (pyamg), whose cost grows about linearly with the number of nodes; the
iteration stops at a relative residual set from the mesh size (:func:`amg_rtol`), where
the algebraic error is a small fraction of the discretisation error.

Repeated solves on one silo reuse what does not depend on the source
(:func:`solve_similarity`): the mesh of (silo, h), and on each mesh object its
Laplacian, the integrals of its basis and the AMG hierarchy of the Laplacian — the
stiffness pattern itself is cached on the mesh. At most :data:`CACHE_MESHES` meshes are
kept; :func:`clear_cache` drops them (docs/performance.md).

References
----------
Finzi Vita, MASCOT 2015, §3; docs/method.md §4.
"""

import time
import weakref

import numpy as np

from ..discretisations.mesh import Mesh
from ..errors import CaseError
from ..results import SimilarityResult
from ..threads import with_serial_blas

#: The P1/P0 spaces are the nodal and cellwise functions of the mesh itself.
P1Space = Mesh

__all__ = [
    "P1Space",
    "solve_neumann",
    "solve_similarity",
    "amg_rtol",
    "clear_cache",
    "SOLVERS",
    "AMG_RTOL",
    "AMG_RTOL_PER_H2",
    "DIRECT_MAX_NODES",
    "CACHE_MESHES",
]

SOLVERS = ("auto", "direct", "amg")
#: The "auto" solver factorises systems up to this many unknowns (and every 1D one)
#: and uses AMG beyond: measured on disks, a similarity solve took 1.24 s direct and
#: 1.42 s with AMG at 5·10⁴ nodes, 9.9 s and 3.6 s at 2·10⁵.
DIRECT_MAX_NODES = 50_000
#: The largest relative residual at which the AMG–CG iteration stops (coarse meshes);
#: finer meshes stop at AMG_RTOL_PER_H2 · h² (:func:`amg_rtol`).
AMG_RTOL = 1e-6
#: The AMG–CG tolerance per unit h² (h² measured as |Ω_h| / nodes): the discretisation
#: error of U falls like h², and so does the tolerance, keeping the algebraic error a
#: small share of it. Measured on the unit disk with the central ball (radius 0.3),
#: ‖U − U_exact‖∞ against the tolerance (iterations of the two solves):
#:
#: ============  ===============  ===============  ===============  ===============
#: nodes (h²)    1e-8             1e-6             1e-5             1e-4
#: ============  ===============  ===============  ===============  ===============
#: 9.96e4 (3e-5) 2.8140e-5 (18)   2.8139e-5 (14)   2.8159e-5 (12)   2.8238e-5 (11)
#: 9.89e5 (3e-6) 2.8763e-6 (26)   2.8770e-6 (22)   2.8795e-6 (19)   3.0015e-6 (17)
#: ============  ===============  ===============  ===============  ===============
#:
#: 0.25 h² gives 7.9e-6 and 7.9e-7 there: the algebraic error stays below 0.1 % of
#: the discretisation error, with 15–30 % fewer iterations than 1e-8.
AMG_RTOL_PER_H2 = 0.25
#: Meshes (with their Laplacian and its AMG hierarchy) kept for repeated solves.
CACHE_MESHES = 2
#: Σ b may differ from zero by this much relative to its scale (round-off).
COMPATIBILITY_RTOL = 1e-10
#: Unknowns of the coarsest AMG level (solved by a pseudo-inverse).
AMG_MAX_COARSE = 1000
#: Iteration cap of AMG–CG; reaching it is an error, not a silent result.
AMG_MAXITER = 500


#: (silo, h) → mesh, most recent last; mesh → what its solves share (weakly keyed).
_MESHES = {}
_SHARED = weakref.WeakKeyDictionary()


def clear_cache():
    """Forget the cached meshes and what was built on them."""
    _MESHES.clear()
    _SHARED.clear()


def amg_rtol(weights):
    """The relative residual at which AMG–CG stops on a mesh with these basis integrals.

    :data:`AMG_RTOL_PER_H2` · h², h² = Σ weights / n (the mean area per node), and at
    most :data:`AMG_RTOL`.
    """
    h2 = float(np.sum(weights)) / max(len(weights), 1)
    return min(AMG_RTOL, AMG_RTOL_PER_H2 * h2)


def _mesh_of(case):
    """The mesh of the case's silo and h, cached for repeated solves."""
    from ..discretisations.mesh import mesh_silo

    key = (repr(case.silo), float(case.h))
    mesh = _MESHES.pop(key, None)
    if mesh is None:
        mesh = mesh_silo(case.silo, case.h)
    _MESHES[key] = mesh
    while len(_MESHES) > CACHE_MESHES:
        _MESHES.pop(next(iter(_MESHES)))
    return mesh


def _shared(mesh):
    """What every solve on this mesh object reuses: a dict filled on demand."""
    try:
        return _SHARED.setdefault(mesh, {})
    except TypeError:  # not weakly referenceable: nothing is kept
        return {}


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
        Solver used, iterations, final relative residual and the tolerance (AMG).
    """
    return _solve_neumann(A, b, weights, solver, scale)


def _solve_neumann(A, b, weights, solver, scale, shared=None):
    """:func:`solve_neumann`, reusing the factorisation or hierarchy kept in ``shared``."""
    import scipy.sparse as sp

    _check_solver(solver)
    n = A.shape[0]
    scale = np.abs(b).sum() if scale is None else scale
    if abs(b.sum()) > COMPATIBILITY_RTOL * max(scale, np.finfo(float).tiny):
        raise CaseError("source", "the discrete right-hand side is not compatible (it does not sum to zero)")
    shared = {} if shared is None else shared
    if solver == "direct" or (solver == "auto" and n <= DIRECT_MAX_NODES):
        import scipy.sparse.linalg as spla

        lu = shared.get("lu")
        if lu is None:
            w = sp.csr_matrix(weights.reshape(1, -1))
            lu = shared["lu"] = spla.splu(sp.bmat([[A, w.T], [w, None]], format="csc"))
        x = lu.solve(np.append(b, 0.0))[:n]
        info = {"solver": "direct"}
    else:
        import pyamg

        # Classical AMG on the singular system itself: its coarse operators keep the
        # constants as null space, and the coarsest level is solved by a
        # pseudo-inverse. (Pinning a node instead took 27 iterations of smoothed-aggregation
        # CG where the singular system took 22, at 7.9·10⁵ nodes.)
        ml = shared.get("amg")
        if ml is None:
            ml = shared["amg"] = pyamg.ruge_stuben_solver(A.tocsr(), max_coarse=AMG_MAX_COARSE, coarse_solver="pinv")
        rtol = amg_rtol(weights)
        residuals = []
        x = ml.solve(b, tol=rtol, accel="cg", maxiter=AMG_MAXITER, residuals=residuals)
        rel = np.linalg.norm(A @ x - b) / max(np.linalg.norm(b), np.finfo(float).tiny)
        if rel > 10 * rtol:
            raise RuntimeError(
                f"AMG-CG did not converge: relative residual {rel:.2e} after {len(residuals) - 1} iterations"
            )
        info = {"solver": "amg", "iterations": len(residuals) - 1, "residual": float(rel), "rtol": rtol}
    x -= weights @ x / weights.sum()
    return x, info


@with_serial_blas
def solve_similarity(case, solver="auto", mesh=None):
    """The P1/P0 finite-element similarity solution of a case.

    Parameters
    ----------
    case : siloheap.case.Case
    solver : {"auto", "direct", "amg"}
    mesh : siloheap.discretisations.mesh.Mesh, optional
        Defaults to :func:`~siloheap.discretisations.mesh.mesh_silo` of the case, kept
        for the next solve on the same silo and h (:data:`CACHE_MESHES`). What does
        not depend on the source (the Laplacian, its factorisation or AMG hierarchy,
        the basis integrals) is kept with the mesh object: a mesh is not to be changed
        after it was first solved on.

    Returns
    -------
    siloheap.results.SimilarityResult
        ``U`` (P1, min 0), ``V`` (nodal means of ``V_cells``), ``V_cells`` (P0),
        ``c`` = c_h; ``meta["timings"]`` has the seconds of each stage.
    """
    _check_solver(solver)
    if solver == "auto" and case.dim == 1:
        solver = "direct"  # tridiagonal: factorising is exact and linear in n
    timings = {}
    clock = time.perf_counter()
    mat = case.material
    cached = mesh is None
    if cached:
        mesh = _mesh_of(case)
    shared = _shared(mesh)
    timings["mesh"] = time.perf_counter() - clock

    clock = time.perf_counter()
    space = mesh
    load = case.source.load(mesh, case.silo)
    if "ones" not in shared:
        shared["ones"] = space.basis_integrals()
    ones = shared["ones"]
    c_h = load.sum() / ones.sum()
    g = (load - c_h * ones) / mat.beta
    timings["load"] = time.perf_counter() - clock

    clock = time.perf_counter()
    scale = abs(load).sum() / mat.beta
    laplacian = shared.setdefault(solver, {})
    if "A" not in laplacian:
        laplacian["A"] = space.stiffness()
    psi, info_psi = _solve_neumann(laplacian["A"], g, ones, solver, scale, laplacian)
    timings["psi"] = time.perf_counter() - clock

    clock = time.perf_counter()
    w = space.gradient(psi)
    v_cells = c_h / (mat.gamma * mat.alpha) + np.linalg.norm(w, axis=1) / mat.alpha
    u, info_u = _solve_neumann(space.stiffness(v_cells), g, ones, solver, scale)
    timings["u"] = time.perf_counter() - clock

    return SimilarityResult(
        points=space.points.copy() if cached else space.points,
        U=u - u.min(),
        V=space.to_nodes(v_cells),
        c=float(c_h),
        cells=space.cells.copy() if cached else space.cells,
        V_cells=v_cells,
        meta={
            "method": "paper",
            "case": case.to_dict(),
            "nodes": space.n,
            "cells": len(space.cells),
            "area": float(space.measure.sum()),
            "solver": {"psi": info_psi, "u": info_u},
            "timings": timings,
        },
    )
