r"""The rightmost eigenvalues of a large sparse real matrix: shift-invert windows with ARPACK.

Pure linear algebra (no case, no grid). The matrices this serves are stiff: besides a
few slow modes near the imaginary axis they have eigenvalues far to the left (a
Gershgorin radius of 1e5 for the linearised scheme on the square at h = 0.01) and
branches of weakly damped waves at large frequencies, and the rightmost eigenvalues
need not lie near the real axis. ARPACK's "LR" (largest real part) converges slowly
and to wrong eigenvalues on such a matrix, and a single real shift misses rightmost
eigenvalues far from the axis. :func:`rightmost_eigenvalues` therefore runs ARPACK
(:func:`scipy.sparse.linalg.eigs`) on :math:`P(J - sI)^{-1}P`, one sparse LU per
shift, in windows at :math:`s = s_0 + i\omega` climbing the imaginary axis until the
windows hold nothing right of the K-th rightmost eigenvalue found, and keeps the
rightmost of all.

:math:`P = I - r\,l^T / l^T r` is the oblique projector that removes a known simple
eigenvalue 0 with right and left null vectors r and l (the translation mode of the
linearised scheme, whose left null vector is the mass balance): it commutes with J, so
the mode is removed exactly rather than filtered out afterwards.

The whole solve runs on one BLAS thread (:func:`siloheap.threads.serial_blas`).

References
----------
docs/stability.md §2 (the method, measured against a dense eigen-solver).
"""

import math
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .threads import with_serial_blas

__all__ = [
    "SHIFT_REAL",
    "WINDOW_EIGENVALUES",
    "PATIENCE",
    "OMEGA_FACTOR",
    "MAX_SHIFTS",
    "NCV_FACTOR",
    "NCV_MIN",
    "ARPACK_TOL",
    "ARPACK_MAXITER",
    "SAME_RTOL",
    "DENSE_SIZE",
    "SIGMA_RESOLUTION",
    "rightmost_eigenvalues",
    "sign_resolution",
    "growth_verdict",
]

#: Shift-invert: the shifts s_k = SHIFT_REAL + iω_k lie on a vertical line near the
#: right of the eigenvalues sought (measured σ ≤ 0.7 at c ≤ 0.5 on the 1D box and the
#: square; the staircase wall modes of a masked disk reach σ ≈ 1.1 at h = 0.02 and 2.9
#: at h = 0.01, which the windows still find: a window covers a disk about its shift).
SHIFT_REAL = 1.0
#: Eigenvalues asked of ARPACK at each shift (at least ``modes``).
WINDOW_EIGENVALUES = 16
#: The scan up the imaginary axis stops after this many successive windows that
#: hold no eigenvalue right of the ``modes``-th rightmost found so far.
PATIENCE = 2
#: ... and the scan has passed OMEGA_FACTOR times the highest frequency among them
#: (measured: the staircase wall modes of a masked disk, h = 0.02, sit at ω ≈ 35,
#: beyond a gap from the next unstable ones at ω ≤ 21).
OMEGA_FACTOR = 2.0
#: At most this many shifts.
MAX_SHIFTS = 40
#: ARPACK's Krylov dimension: max(NCV_MIN, NCV_FACTOR · eigenvalues asked).
NCV_FACTOR = 3
NCV_MIN = 40
ARPACK_TOL = 1e-10
#: ARPACK's restarts per window at most (measured: 3–9 restarts, 70–284 solves, per window
#: on the masked disk at h = 0.025 and the square at h = 0.02; a disk of radius 254 at
#: h = 11.6, β = 254, took 14 392 solves and 48 s in one window without converging, and its
#: default cap, 10 N restarts, let one run for minutes). The pairs that converged are kept.
ARPACK_MAXITER = 300
#: Eigenvalues closer than this (relative to 1 + |λ|) are the same one.
SAME_RTOL = 1e-6
#: Systems this small are solved densely (all eigenvalues, LAPACK), as are those whose
#: window ARPACK cannot take (it needs k + 1 < ncv ≤ N: a 1D grid of 9 nodes, N = 18,
#: cannot give a window of 16). Up to 200 unknowns LAPACK takes 0.02 s (1.2 s on a busy
#: machine), and ARPACK's windows on so few could fail to converge in ARPACK_MAXITER
#: restarts (a polygon's grid of 51 nodes, N = 102: no pair in the first window).
DENSE_SIZE = 200


class _Window:
    """ARPACK in shift-invert mode at one shift s, on the range of the projector P.

    OP = P (J − sI)⁻¹ P: eigenvalues μ = 1/(λ − s) for the eigenvalues λ of J other
    than the removed null mode, which OP maps to 0.
    """

    def __init__(self, J, null, shift, subspace=None):
        self.shift = shift
        self.subspace = subspace
        N = J.shape[0]
        dtype = float if np.imag(shift) == 0 else complex
        start = time.perf_counter()
        M = (J.astype(dtype) - shift * sp.identity(N, dtype=dtype, format="csc")).tocsc()
        self.lu = spla.splu(M)
        self.t_factor = time.perf_counter() - start
        self.e, self.w = null if null is not None else (None, None)
        self.we = float(self.w @ self.e) if null is not None else None
        self.dtype = dtype
        self.solves = 0
        self.unconverged = False
        self.N = N

    def project(self, x):
        if self.e is not None:
            x = x - self.e * ((self.w @ x) / self.we)
        return x if self.subspace is None else self.subspace(x)

    def eigs(self, k, v0):
        def op(x):
            self.solves += 1
            return self.project(self.lu.solve(self.project(np.asarray(x, dtype=self.dtype))))

        A = spla.LinearOperator((self.N, self.N), matvec=op, dtype=self.dtype)
        k = min(k, self.N - 2)
        ncv = min(self.N - 1, max(NCV_MIN, NCV_FACTOR * k))
        start = time.perf_counter()
        try:
            mu, vec = spla.eigs(
                A, k=k, which="LM", v0=self.project(v0.astype(self.dtype)), ncv=ncv, tol=ARPACK_TOL,
                maxiter=ARPACK_MAXITER,
            )  # fmt: skip
        except spla.ArpackNoConvergence as exc:  # the pairs that did converge are kept
            mu, vec = exc.eigenvalues, exc.eigenvectors
            self.unconverged = True
        self.t_arnoldi = time.perf_counter() - start
        keep = np.abs(mu) > 0
        return self.shift + 1.0 / mu[keep], vec[:, keep]


def _upper_half(lam, vec, tol):
    """One eigenpair of each conjugate pair (Im λ ≥ 0): J is real."""
    out_l, out_v = [], []
    for k in range(len(lam)):
        z, x = lam[k], vec[:, k]
        if z.imag < -tol * (1 + abs(z)):
            partner = np.abs(lam - np.conj(z)) < tol * (1 + abs(z))
            if partner.any():
                continue
            z, x = np.conj(z), np.conj(x)
        out_l.append(complex(z.real, max(z.imag, 0.0) if abs(z.imag) <= tol * (1 + abs(z)) else z.imag))
        out_v.append(x)
    return out_l, out_v


@with_serial_blas
def rightmost_eigenvalues(
    J, modes, null=None, shift=SHIFT_REAL, frequencies=None, window=WINDOW_EIGENVALUES, omega_max=None, seed=0,
    subspace=None,
):  # fmt: skip
    """The rightmost eigenvalues of a real sparse matrix J, a known null mode removed.

    Shift-invert windows at s_k = shift + iω_k, starting on the real axis. Given
    ``frequencies``, those ω_k; otherwise each next ω is the previous one plus the
    half-width, on the line Re λ = θ (θ: the Re of the ``modes``-th rightmost
    eigenvalue found so far), of the disk the previous window covered, until
    :data:`PATIENCE` successive windows hold nothing right of θ and ω has passed
    :data:`OMEGA_FACTOR` times the highest frequency among them (or ω passes
    ``omega_max``; at most :data:`MAX_SHIFTS` shifts).

    Parameters
    ----------
    J : sparse matrix, shape (N, N)
        Real.
    modes : int
        Number K of eigenvalues (one per conjugate pair) to return.
    null : (ndarray, ndarray), optional
        Right and left null vectors (r, l) of J, each shape (N,), of a simple
        eigenvalue 0 to remove: the solver works on the range of
        :math:`P = I - r\\,l^T / l^T r`, which J leaves invariant.
    shift : float
        Real part of the shifts.
    frequencies : sequence of float, optional
        The imaginary parts of the shifts; default: scanned upwards automatically.
    window : int
        Eigenvalues asked of ARPACK at each shift (at least ``modes``).
    omega_max : float, optional
        Stop the automatic scan beyond this frequency.
    seed : int
        Of the random starting vector.
    subspace : callable, optional
        A projector x ↦ Πx onto a J-invariant subspace (a symmetry class), to which
        the search is restricted.

    Returns
    -------
    lam : ndarray of complex, shape (modes,)
        One of each conjugate pair (Im ≥ 0), by decreasing real part.
    vec : ndarray of complex, shape (N, modes)
    info : dict
        Shifts, window radii, solves, seconds spent factorising and in ARPACK,
        the windows ARPACK did not converge in ARPACK_MAXITER restarts (their converged
        pairs kept), and the largest relative residual ‖Jx − λx‖/(‖J‖₁‖x‖).
    """
    from .errors import CaseError

    if modes > J.shape[0] - (1 if null is not None else 0):
        raise CaseError(
            "modes", f"{modes} eigenvalues asked of a system of {J.shape[0]} unknowns: at most {J.shape[0] - 1}"
        )
    window = max(window, modes)
    if J.shape[0] <= max(DENSE_SIZE, window + 2):
        return _dense_rightmost(J, modes, null, subspace)
    rng = np.random.default_rng(seed)
    v0 = rng.standard_normal(J.shape[0])
    found_l, found_v = [], []
    info = {"shifts": [], "radii": [], "solves": 0, "factorise_s": 0.0, "arnoldi_s": 0.0, "unconverged_windows": 0}
    plan = list(frequencies) if frequencies is not None else None
    omega, empty, omega_before = 0.0, 0, 0.0
    while len(info["shifts"]) < MAX_SHIFTS:
        if plan is not None:
            if not plan:
                break
            omega = float(plan.pop(0))
        s = shift + 1j * omega if omega != 0 else complex(shift)
        win = _Window(J, null, s if omega != 0 else float(shift), subspace=subspace)
        lam, vec = win.eigs(window, v0)
        info["shifts"].append(s)
        info["solves"] += win.solves
        info["factorise_s"] += win.t_factor
        info["arnoldi_s"] += win.t_arnoldi
        info["unconverged_windows"] += int(win.unconverged)
        radius = float(np.abs(lam - s).max()) if len(lam) else 0.0
        info["radii"].append(radius)
        theta = sorted((z.real for z in found_l), reverse=True)[modes - 1] if len(found_l) >= modes else -np.inf
        lam_u, vec_u = _upper_half(lam, vec, SAME_RTOL)
        new_right = False
        taken = set()
        for z_new, x in zip(lam_u, vec_u):
            match = [
                j for j, z in enumerate(found_l) if abs(z - z_new) < SAME_RTOL * (1 + abs(z_new)) and j not in taken
            ]
            if match:
                taken.add(match[0])
                continue
            found_l.append(z_new)
            found_v.append(x)
            taken.add(len(found_l) - 1)
            if z_new.real > theta:
                new_right = True
        if plan is not None:
            continue
        theta = sorted((z.real for z in found_l), reverse=True)[modes - 1] if len(found_l) >= modes else -np.inf
        if not np.isfinite(theta):
            theta = min(z.real for z in found_l) if found_l else shift - radius
        half = math.sqrt(max(radius**2 - (shift - theta) ** 2, 0.0))
        # A window still finds eigenvalues at its height when one right of θ lies in it above the
        # previous shift. Those below were the earlier windows' to find: counting them kept a
        # window that covers the whole of a small spectrum "full" however high it went (the
        # Neumann Laplacian of 20–1600 points: the windows doubled in ω up to MAX_SHIFTS or
        # ARPACK's failure, and far windows' near-duplicates of its eigenvalues were kept).
        in_window = any(z.real > theta and abs(z - s) <= radius and z.imag > omega_before for z in found_l)
        empty = 0 if (new_right or in_window) and omega > 0 else empty + (1 if omega > 0 else 0)
        omega_hi = max((z.imag for z in found_l if z.real >= theta), default=0.0)
        omega_before = omega
        if half <= 0:
            break
        if omega_max is None and empty >= PATIENCE and omega >= OMEGA_FACTOR * omega_hi:
            break
        omega += half
        if omega_max is not None and omega - half > omega_max:
            break
    if len(found_l) < modes:  # a numerical failure of the case (exit 1), not an empty answer
        raise RuntimeError(
            f"ARPACK converged on {len(found_l)} of the {modes} eigenvalues asked "
            f"({info['unconverged_windows']} of {len(info['shifts'])} windows unconverged)"
        )
    order = np.argsort([-z.real for z in found_l])[:modes]
    lam = np.array([found_l[k] for k in order])
    vec = np.column_stack([found_v[k] for k in order]) if len(order) else np.zeros((J.shape[0], 0), complex)
    norm = abs(J).sum(axis=0).max() or 1.0  # J = 0: residuals absolute
    res = [
        np.linalg.norm(J @ vec[:, k] - lam[k] * vec[:, k]) / (norm * np.linalg.norm(vec[:, k])) for k in range(len(lam))
    ]
    info["residual"], info["norm"] = (float(max(res)) if res else 0.0), float(norm)
    return lam, vec, info


#: A growth rate whose modulus is below this fraction of ‖J‖₁ (or of the eigenpairs' relative
#: residual, where that is larger) has no sign the eigen-solver can tell: an eigenvalue is computed
#: to about ε‖J‖ times its condition, and 1e-10 leaves a condition of 10⁶ (the Jacobians of
#: ordinary cases have ‖J‖₁ ≈ 4βV/h², so ordinary |σ| ≥ 1e-3 are resolved with room to spare;
#: a uniform rain of 1e-27 on a closed silo, whose slow modes have σ ≈ −βVk² ≈ −1e-27, is not).
SIGMA_RESOLUTION = 1e-10


def sign_resolution(info):
    """The |σ| below which the sign of a computed growth rate is round-off.

    Parameters
    ----------
    info : dict
        As returned by :func:`rightmost_eigenvalues` (its ``norm`` ‖J‖₁ and ``residual``).
    """
    return max(SIGMA_RESOLUTION, info.get("residual", 0.0)) * info.get("norm", 1.0)


def growth_verdict(sigma, info):
    """``"unstable"`` where σ is above the sign's resolution, ``"stable"`` below minus it, else ``"marginal"``."""
    resolution = sign_resolution(info)
    return "unstable" if sigma > resolution else "stable" if sigma < -resolution else "marginal"


def _dense_rightmost(J, modes, null, subspace):
    """The rightmost eigenvalues of a small system from all of them (LAPACK), on the range of P (and Π).

    J restricted to that range, which it leaves invariant: with Q an orthonormal basis of
    it (the left singular vectors of ΠP), JQ = Q(QᵀJQ), and the eigenpairs of QᵀJQ are
    those of J there. (Taking the eigenvectors of ΠPJΠP and dropping those outside the
    range dropped every one of a degenerate eigenspace that LAPACK mixed with the removed
    mode: a uniform rain of 1e-27 on 5 nodes, no eigenvalue at all.)
    """
    import scipy.linalg

    N = J.shape[0]
    eye = np.eye(N)
    if null is not None:
        e, w = null
        eye = eye - np.outer(e, w) / float(w @ e)
    if subspace is not None:
        eye = np.column_stack([subspace(eye[:, k]) for k in range(N)])
    left, singular, _ = np.linalg.svd(eye)
    Q = left[:, singular > 1e-8 * singular[0]] if singular[0] > 0 else left[:, :0]
    lam, small = scipy.linalg.eig(Q.T @ (J @ Q))
    vec = Q @ small
    lam_u, vec_u = _upper_half(lam, vec, SAME_RTOL)
    order = np.argsort([-z.real for z in lam_u])[:modes]
    lam = np.array([lam_u[k] for k in order], dtype=complex)
    vec = np.column_stack([vec_u[k] for k in order]) if len(order) else np.zeros((N, 0), complex)
    norm = abs(J).sum(axis=0).max() or 1.0  # J = 0: residuals absolute
    res = [
        np.linalg.norm(J @ vec[:, k] - lam[k] * vec[:, k]) / (norm * np.linalg.norm(vec[:, k])) for k in range(len(lam))
    ]
    info = {"shifts": [], "radii": [], "solves": 0, "factorise_s": 0.0, "arnoldi_s": 0.0, "dense": True}
    info["residual"], info["norm"] = (float(max(res)) if res else 0.0), float(norm)
    return lam, vec, info
