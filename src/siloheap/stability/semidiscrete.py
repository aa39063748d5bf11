r"""Linear stability of the scheme's discrete similarity solution.

The upwind scheme is a time integrator of the semi-discrete system

.. math::

    \frac{d}{dt}\begin{pmatrix} u \\ v \end{pmatrix} = R(u, v) =
    \begin{pmatrix} e(u)\,v \\ G(u, v) + f - e(u)\,v \end{pmatrix}, \qquad
    e(u) = \gamma(\alpha - |Du|),

on the active nodes of the masked grid, with the conservative upwind transport
:math:`G_i = -(q_{i+1/2} - q_{i-1/2})/|cell_i|`, :math:`q_{i+1/2} = -\beta v_{up} s`,
:math:`s = (u_{i+1} - u_i)/h` (per direction, no flux through a wall) and the
Godunov slope :math:`|Du| = \sqrt{\sum_k \max(D_k^-u, -D_k^+u, 0)^2}`
(:func:`rate` is a plain numpy transcription of it).

A **discrete similarity state** is a pair (U, V) and a speed c with
:math:`R(U, V) = (c\mathbf 1, 0)`: u = U + ct, v = V is a solution, a steady state in
the frame rising with the heap. It is **scale-free**: G is linear in v for fixed u
and e depends on u only, so R(U, λV; λf) = λR(U, V; f), and the source λf has the
similarity state (U, λV, λc). :func:`similarity_state` therefore runs the evolution
once, at a small (stable) reference intensity, polishes its end state by Newton's
method on the steady equations, and rescales V to the case's intensity.

**Linearisation.** At (U, λV) the Jacobian is

.. math::

    J(\lambda) = \begin{pmatrix} \lambda\, \mathrm{diag}(V) D & \mathrm{diag}(e) \\
    \lambda\,(T_u - \mathrm{diag}(V) D) & T_v - \mathrm{diag}(e) \end{pmatrix},

D = ∂e/∂u, T_u = ∂G/∂u (∝ V), T_v = ∂G/∂v (depends on U only): the Jacobians of all
intensities come from two sparse matrices assembled once (:meth:`SemiDiscrete.parts`).
Perturbations of the rising state grow like :math:`e^{(\sigma \pm i\omega)t}`
with σ ± iω the eigenvalues of J.

**The translation mode.** R does not change when a constant is added to u, so
:math:`J(\mathbf 1, 0) = 0`; mass conservation gives the left null vector
w = (|cell|, |cell|). The subspace wᵀx = 0 (perturbations that carry no mass) is
invariant under J and holds every other eigenvector; the solver works in it through
the oblique projector :math:`P = I - (\mathbf 1, 0)\,w^T / w^T(\mathbf 1, 0)`, which
commutes with J, so the translation mode is removed exactly, not filtered afterwards.

**Non-smooth points.** The Godunov slope is a maximum of one-sided differences, and
the upwind value switches with the sign of s. Where two branches tie (within
:data:`TIE_RTOL` · α) the Jacobian takes the mean of the tied one-sided derivatives —
an element of Clarke's generalised Jacobian. On a grid symmetric about the summit
(nodes on the symmetry line, where :math:`D^-u = -D^+u`) the one-sided derivatives
agree on symmetric perturbations; on antisymmetric ones they differ by a symmetric
value on the line. J is then block-triangular in the (symmetric, antisymmetric)
split and the eigenvalues are the same for the mean and for either one-sided
choice (``tie="minus"`` or ``"plus"``); only the mean keeps the eigenvectors of
definite parity. A zero gradient (|Du| = 0) contributes
nothing to ∂e/∂u.

**Eigen-solver.** The spectrum is stiff (Gershgorin radius 1e5 on the square at
h = 0.01): besides a few slow modes near the imaginary axis there are O(1/h²)
transport modes far to the left and a branch of weakly damped waves (v_t ≈ β∇·(V∇u),
u_t ≈ e v, at the speed √(βc) since eV = c) with frequencies up to
:func:`wave_frequency_bound`. The rightmost eigenvalues need not lie near the real
axis (on a masked disk they are wall modes at ω ≈ 7–70). :func:`rightmost_eigenvalues`
runs ARPACK (:func:`scipy.sparse.linalg.eigs`) on P(J − sI)⁻¹P, one sparse LU per
shift, in windows at s = :data:`SHIFT_REAL` + iω climbing the imaginary axis until
the windows hold nothing right of the K-th rightmost eigenvalue found, and keeps
the rightmost of all. Measured against a dense eigen-solver (docs/stability.md):
ARPACK's "LR" on J converges to wrong eigenvalues, exp(τJ) costs ∝ ‖J‖, a single
real shift misses the disk's rightmost; the windows found all of them to 1e-12.

References
----------
Finzi Vita, MASCOT 2015, §4 (the scheme); docs/stability.md (this module).
"""

import dataclasses
import math
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..discretisations.grid import Grid
from ..threads import with_serial_blas

__all__ = [
    "TIE_RTOL",
    "TIES",
    "C_REFERENCE",
    "SYMMETRY_CLASSES",
    "SemiDiscrete",
    "SimilarityState",
    "StabilityResult",
    "rate",
    "source_rates",
    "mean_intensity",
    "scaled_case",
    "newton_similarity",
    "interpolate_state",
    "similarity_state",
    "rightmost_eigenvalues",
    "wave_frequency_bound",
    "stability",
    "scan",
    "symmetry_projector",
]

#: Branches of a maximum (or the sign of a face slope) closer than TIE_RTOL·α count as
#: tied; the Jacobian then takes the mean of their derivatives. Newton's method leaves
#: the mirror-image differences of a symmetric state equal to ~1e-14.
TIE_RTOL = 1e-9
#: Mean intensity of the reference evolution from which the similarity state is
#: taken (the paper's cases are of this size: stable, runs stop near t ≈ 30).
C_REFERENCE = 0.02
#: Stopping tolerance of the reference evolution (Newton does the rest).
EVOLUTION_TOL = 1e-4
#: Newton on the steady equations stops when max|R − (c, 0)| < NEWTON_RTOL · c.
NEWTON_RTOL = 1e-11
NEWTON_MAX_ITER = 30
#: Grids with more active nodes than this take their similarity state from the grid
#: of twice the spacing (interpolated, then Newton) instead of an evolution of their
#: own: measured on the unit square at h = 0.005, 65 s for the chain from h = 0.04
#: against 369 s for the reference evolution alone.
EVOLUTION_MAX_NODES = 3000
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
#: Eigenvalues closer than this (relative to 1 + |λ|) are the same one.
SAME_RTOL = 1e-6
TIES = ("mean", "minus", "plus")


# ---------------------------------------------------------------------------------------
# The semi-discrete rate and its Jacobian
# ---------------------------------------------------------------------------------------


class SemiDiscrete:
    """The scheme's rate R(u, v) on a grid and its Jacobian.

    Parameters
    ----------
    grid : siloheap.discretisations.grid.Grid
    material : siloheap.problem.material.Material
    f : ndarray, shape (Ny, Nx)
        Source rate (mass per unit volume and time) of each control volume.
    tie : {"mean", "minus", "plus"}
        Derivative of the Godunov maximum where two branches tie: the mean of the
        tied one-sided derivatives (default), or the D⁻ (D⁺) branch when it is one
        of them.

    Attributes
    ----------
    n : int
        Number of active nodes; states are vectors x = (u, v) of length 2n on them.
    weights : ndarray, shape (2n,)
        w = (|cell|, |cell|): wᵀR(x) = Σ|cell| f for every x (mass balance).
    """

    def __init__(self, grid, material, f, tie="mean"):
        if tie not in TIES:
            raise ValueError(f"tie must be one of {TIES} (got {tie!r})")
        self.grid = grid
        self.alpha, self.beta, self.gamma = float(material.alpha), float(material.beta), float(material.gamma)
        self.f = np.where(grid.mask, np.asarray(f, dtype=float), 0.0)
        self.tie = tie
        self.n = grid.n_active
        self.index = grid.index
        self.h = grid.h
        self.tol = TIE_RTOL * self.alpha
        vol = grid.to_nodes(grid.volume)
        self.weights = np.concatenate([vol, vol])
        number = np.full(grid.shape[0] * grid.shape[1], -1, dtype=np.int64)
        number[grid.index] = np.arange(self.n)
        number = number.reshape(grid.shape)
        # Open faces per direction: (left/lower node a, right/upper node b) as active
        # numbers, and 1/extent of their control volumes along that direction.
        self.faces = []
        ny, nx = grid.shape
        inv_x = 1.0 / grid.extents[0]
        inv_y = 1.0 / grid.extents[1]
        inv_node = [np.broadcast_to(inv_x[None, :], grid.shape), np.broadcast_to(inv_y[:, None], grid.shape)]
        for k, axis in enumerate((1, 0)):
            if grid.shape[axis] == 1:
                continue
            lo = [slice(None), slice(None)]
            hi = [slice(None), slice(None)]
            lo[axis], hi[axis] = slice(0, -1), slice(1, None)
            lo, hi = tuple(lo), tuple(hi)
            a, b = number[lo], number[hi]
            open_ = (a >= 0) & (b >= 0)
            inv = inv_node[k]
            self.faces.append((a[open_], b[open_], inv[lo][open_], inv[hi][open_]))
        self.f_nodes = grid.to_nodes(self.f)

    @classmethod
    def from_case(cls, case, h=None, scale=1.0, tie="mean"):
        """The rate of a case's scheme on its grid (spacing ``h``, default the case's).

        The source is ``scale`` times the case's.
        """
        grid = Grid(case.silo, case.h if h is None else h)
        return cls(grid, case.material, scale * source_rates(case, grid), tie=tie)

    # -- plumbing -----------------------------------------------------------------------

    def split(self, x):
        """(u, v) at the active nodes from a state vector x of length 2n."""
        return x[: self.n], x[self.n :]

    def to_grid(self, values):
        """A grid array (Ny, Nx) from values at the active nodes (zero elsewhere)."""
        return self.grid.from_nodes(values, fill=0.0)

    def _differences(self, u):
        """Face slopes per direction and the nodes' D⁺u, D⁻u (0 across walls)."""
        out = []
        for a, b, _, _ in self.faces:
            s = (u[b] - u[a]) / self.h
            plus = np.zeros(self.n)
            minus = np.zeros(self.n)
            plus[a] = s
            minus[b] = s
            out.append((s, plus, minus))
        return out

    # -- the rate -----------------------------------------------------------------------

    def exchange(self, u):
        """e(u) = γ(α − |Du|) at the active nodes, shape (n,)."""
        g2 = np.zeros(self.n)
        for _, plus, minus in self._differences(u):
            g = np.maximum(np.maximum(minus, -plus), 0.0)
            g2 += g * g
        return self.gamma * (self.alpha - np.sqrt(g2))

    def transport(self, u, v):
        """G(u, v) = −(flux differences)/|cell| at the active nodes, shape (n,)."""
        out = np.zeros(self.n)
        for (a, b, inv_a, inv_b), (s, _, _) in zip(self.faces, self._differences(u)):
            v_up = np.where(s > 0, v[b], v[a])
            q = -self.beta * v_up * s
            out -= np.bincount(a, q * inv_a, minlength=self.n)
            out += np.bincount(b, q * inv_b, minlength=self.n)
        return out

    def rate_vector(self, x, f_scale=1.0):
        """R(x) for the state vector x = (u, v), shape (2n,); source f_scale·f."""
        u, v = self.split(x)
        ev = self.exchange(u) * v
        return np.concatenate([ev, self.transport(u, v) + f_scale * self.f_nodes - ev])

    def rate(self, u, v):
        """R(u, v) on grid arrays (Ny, Nx): (R_u, R_v), zero at inactive nodes."""
        r = self.rate_vector(np.concatenate([self.grid.to_nodes(u), self.grid.to_nodes(v)]))
        ru, rv = self.split(r)
        return self.to_grid(ru), self.to_grid(rv)

    # -- the Jacobian -------------------------------------------------------------------

    def _tied(self, value, top):
        return np.abs(value - top) <= self.tol

    def _exchange_derivative(self, u):
        """e(u) and D = ∂e/∂u (sparse n × n)."""
        n, h = self.n, self.h
        diffs = self._differences(u)
        gs, rows, cols, vals = [], [], [], []
        for (a, b, _, _), (_, plus, minus) in zip(self.faces, diffs):
            has_minus = np.zeros(n, bool)
            has_plus = np.zeros(n, bool)
            has_minus[b] = True
            has_plus[a] = True
            left = np.full(n, -1)
            right = np.full(n, -1)
            left[b] = a
            right[a] = b
            cand_m = np.where(has_minus, minus, -np.inf)
            cand_p = np.where(has_plus, -plus, -np.inf)
            g = np.maximum(np.maximum(cand_m, cand_p), 0.0)
            tm = has_minus & self._tied(cand_m, g)
            tp = has_plus & self._tied(cand_p, g)
            tz = self._tied(0.0, g)
            count = tm.astype(float) + tp + tz
            wm, wp = tm / count, tp / count
            if self.tie != "mean":
                # One-sided: where the two differences tie (and not with 0), the named one.
                both = tm & tp & ~tz
                wm = np.where(both, float(self.tie == "minus"), wm)
                wp = np.where(both, float(self.tie == "plus"), wp)
            gs.append((g, wm, wp, left, right))
        g2 = sum(g * g for g, *_ in gs) if gs else np.zeros(n)
        norm = np.sqrt(g2)
        e = self.gamma * (self.alpha - norm)
        safe = np.where(norm > 0, norm, 1.0)
        nodes = np.arange(n)
        for g, wm, wp, left, right in gs:
            coef = np.where(norm > 0, -self.gamma * g / safe, 0.0) / h
            rows += [nodes]
            cols += [nodes]
            vals += [coef * (wm + wp)]
            m = wm > 0
            rows += [nodes[m]]
            cols += [left[m]]
            vals += [-coef[m] * wm[m]]
            p = wp > 0
            rows += [nodes[p]]
            cols += [right[p]]
            vals += [-coef[p] * wp[p]]
        D = (
            sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
            if rows
            else sp.csr_matrix((n, n))
        )
        return e, D

    def _transport_derivative(self, u, v):
        """T_u = ∂G/∂u and T_v = ∂G/∂v (sparse n × n each)."""
        n, h, beta = self.n, self.h, self.beta
        tu, tv = ([], [], []), ([], [], [])
        for (a, b, inv_a, inv_b), (s, _, _) in zip(self.faces, self._differences(u)):
            theta = np.where(s > self.tol, 1.0, np.where(s < -self.tol, 0.0, 0.5))
            v_up = theta * v[b] + (1 - theta) * v[a]
            # dq = −β [v_up (du_b − du_a)/h + s (θ dv_b + (1 − θ) dv_a)];
            # dG_a = −dq/|cell_a|, dG_b = +dq/|cell_b| (per unit extent along the axis).
            for row, sign, inv in ((a, 1.0, inv_a), (b, -1.0, inv_b)):
                c = sign * beta * inv
                tu[0].extend([row, row])
                tu[1].extend([b, a])
                tu[2].extend([c * v_up / h, -c * v_up / h])
                tv[0].extend([row, row])
                tv[1].extend([b, a])
                tv[2].extend([c * s * theta, c * s * (1 - theta)])

        def assemble(t):
            if not t[0]:
                return sp.csr_matrix((n, n))
            return sp.csr_matrix((np.concatenate(t[2]), (np.concatenate(t[0]), np.concatenate(t[1]))), shape=(n, n))

        return assemble(tu), assemble(tv)

    def parts(self, u, v):
        """The two halves of the Jacobian at (u, v), each sparse (2n × n).

        J(u, λv) = [λ A | B] for every λ > 0: A = ∂R/∂u at (u, v) is linear in v,
        B = ∂R/∂v depends on u only.
        """
        e, D = self._exchange_derivative(u)
        Tu, Tv = self._transport_derivative(u, v)
        VD = sp.diags(v) @ D
        E = sp.diags(e)
        A = sp.vstack([VD, Tu - VD]).tocsr()
        B = sp.vstack([E, Tv - E]).tocsr()
        return A, B

    def jacobian(self, x):
        """∂R/∂x at the state vector x = (u, v), sparse (2n × 2n)."""
        A, B = self.parts(*self.split(x))
        return sp.hstack([A, B]).tocsc()


def source_rates(case, grid):
    """The case's source as mass per unit volume and time in each control volume, (Ny, Nx)."""
    masses = case.source.cell_masses(grid.bounds, 0.0) * grid.mask
    vol = grid.volume
    return np.divide(masses, vol, out=np.zeros_like(masses), where=vol > 0)


def rate(grid, material, f, u, v):
    """The scheme's semi-discrete rate R(u, v) on grid arrays.

    Parameters
    ----------
    grid : Grid
    material : Material
    f : ndarray, shape (Ny, Nx)
        Source rate per control volume.
    u, v : ndarray, shape (Ny, Nx)

    Returns
    -------
    R_u, R_v : ndarray, shape (Ny, Nx)
        e(u)v and G(u, v) + f − e(u)v at the active nodes, zero elsewhere.
    """
    return SemiDiscrete(grid, material, f).rate(u, v)


# ---------------------------------------------------------------------------------------
# The discrete similarity state
# ---------------------------------------------------------------------------------------


def _scaled_term(term, factor):
    """A copy of a source term with its intensity (mass, function) times factor."""
    if hasattr(term, "intensity"):
        return dataclasses.replace(term, intensity=factor * term.intensity)
    if hasattr(term, "mass"):
        return dataclasses.replace(term, mass=factor * term.mass)
    if hasattr(term, "func"):
        func = term.func
        if term.time_dependent:
            return dataclasses.replace(term, func=lambda x, t: factor * np.asarray(func(x, t)))
        return dataclasses.replace(term, func=lambda x: factor * np.asarray(func(x)))
    raise TypeError(f"cannot scale a source term of kind {getattr(term, 'kind', type(term).__name__)!r}")


def scaled_case(case, factor, h=None):
    """The case with its source multiplied by ``factor`` (and grid spacing ``h``)."""
    from ..problem.sources import Source

    changes = {"source": Source([_scaled_term(t, factor) for t in case.source])}
    if h is not None:
        changes["h"] = h
    return dataclasses.replace(case, **changes)


@dataclasses.dataclass
class SimilarityState:
    """The discrete similarity state of a case: u = U + ct, v = V solves the scheme's ODE.

    Attributes
    ----------
    semi : SemiDiscrete
        The rate at the case's own intensity (``semi.f``).
    U, V : ndarray, shape (n,)
        At the active nodes (``grid.to_nodes`` order); min U = 0.
    c : float
        The rising speed: Σ|cell| f / |Ω_h|.
    residual : float
        max |R(U, V) − (c, 0)| / c.
    reference_c : float
        The intensity of the evolution the state was computed from (its V was
        V · reference_c / c).
    newton_iterations : int
    evolution_t : float
        Time at which the reference evolution stopped (nan when not run).
    timings : dict
        Seconds spent in the reference evolution and in Newton's method.
    """

    semi: SemiDiscrete
    U: np.ndarray
    V: np.ndarray
    c: float
    residual: float
    reference_c: float
    newton_iterations: int
    evolution_t: float
    timings: dict

    @property
    def grid(self):
        return self.semi.grid

    def scaled(self, factor):
        """The similarity state of the source factor·f: (U, factor·V, factor·c)."""
        semi = SemiDiscrete(self.grid, _MaterialView(self.semi), factor * self.semi.f, tie=self.semi.tie)
        return dataclasses.replace(self, semi=semi, V=factor * self.V, c=factor * self.c)

    def at(self, c):
        """The similarity state for the mean intensity c (the same source shape)."""
        return self.scaled(c / self.c)

    def grid_arrays(self):
        """U and V as grid arrays (Ny, Nx), NaN at inactive nodes."""
        return self.grid.from_nodes(self.U), self.grid.from_nodes(self.V)


@dataclasses.dataclass(frozen=True)
class _MaterialView:
    """The material constants of a SemiDiscrete, as a Material-like object."""

    alpha: float
    beta: float
    gamma: float

    def __init__(self, semi):
        object.__setattr__(self, "alpha", semi.alpha)
        object.__setattr__(self, "beta", semi.beta)
        object.__setattr__(self, "gamma", semi.gamma)


def mean_intensity(semi):
    """c = Σ|cell| f / |Ω_h| on the grid of a SemiDiscrete."""
    return float((semi.grid.volume * semi.f).sum() / semi.grid.area)


def newton_similarity(semi, U, V, rtol=NEWTON_RTOL, max_iter=NEWTON_MAX_ITER):
    """Newton's method for the steady equations R(U, V) = (c, 0) in the rising frame.

    The unknowns are (U, V, c); the translation mode is fixed by keeping Σ|cell| U
    at its starting value (the bordered system below is regular when 0 is a simple
    eigenvalue of J):

    .. math::

        \\begin{pmatrix} J & -(\\mathbf 1, 0)^T \\\\ (|cell|, 0) & 0 \\end{pmatrix}
        \\begin{pmatrix} \\delta x \\\\ \\delta c \\end{pmatrix} =
        -\\begin{pmatrix} R(x) - (c\\mathbf 1, 0) \\\\ 0 \\end{pmatrix}.

    Steps are halved until the residual decreases (and e > 0 stays).

    Returns
    -------
    U, V : ndarray, shape (n,)
    c : float
    residual : float
        max |R − (c, 0)| / c.
    iterations : int
    """
    n = semi.n
    c = mean_intensity(semi)
    vol = semi.weights[:n]
    b = np.concatenate([-np.ones(n), np.zeros(n)])[:, None]
    r = np.concatenate([vol, np.zeros(n)])[None, :]
    x = np.concatenate([U, V])

    def residual(x, c):
        out = semi.rate_vector(x)
        out[:n] -= c
        return out

    F = residual(x, c)
    norm = np.abs(F).max()
    it = 0
    while norm > rtol * c and it < max_iter:
        it += 1
        M = sp.bmat([[semi.jacobian(x), sp.csr_matrix(b)], [sp.csr_matrix(r), None]], format="csc")
        step = spla.spsolve(M, -np.concatenate([F, [0.0]]))
        for _ in range(30):
            x_new, c_new = x + step[:-1], c + step[-1]
            F_new = residual(x_new, c_new)
            new = np.abs(F_new).max()
            if np.isfinite(new) and new < norm and semi.exchange(x_new[:n]).min() > 0:
                break
            step = 0.5 * step
        else:
            break
        x, c, F, norm = x_new, c_new, F_new, new
    U, V = x[:n], x[n:]
    return U - U.min(), V, c, norm / c, it


def _coarse_spacing(grid):
    """The smallest multiple m·h (m ≥ 2) of the spacing that divides the silo's extents."""
    cells = [len(axis) - 1 for axis in grid.axes]
    for m in range(2, 9):
        if all(n % m == 0 and n // m >= 4 for n in cells):
            return grid.h * m
    return None


def interpolate_state(state, grid):
    """U and V of a similarity state carried to the active nodes of another grid.

    Piecewise linear on the state's grid, its inactive nodes filled with the value of
    the nearest active one. Returns U, V of shape (n,) (the target's active nodes).
    """
    from scipy import ndimage
    from scipy.interpolate import RegularGridInterpolator

    src = state.grid
    _, nearest = ndimage.distance_transform_edt(~src.mask, return_indices=True)
    out = []
    for values in (state.U, state.V):
        full = src.from_nodes(values)[tuple(nearest)]
        if src.dim == 1:
            out.append(np.interp(grid.points[:, 0], src.axes[0], full[0]))
        else:
            f = RegularGridInterpolator((src.axes[1], src.axes[0]), full, bounds_error=False, fill_value=None)
            out.append(f(grid.points[:, ::-1]))
    return out[0], out[1]


def iterations_converged(semi, U, V, c, rtol=1e3 * NEWTON_RTOL):
    """Whether (U, V, c) solves the steady equations to rtol · c."""
    res = semi.rate_vector(np.concatenate([U, V]))
    res[: semi.n] -= c
    return bool(np.abs(res).max() < rtol * c)


def similarity_state(
    case, h=None, c_reference=C_REFERENCE, tol=EVOLUTION_TOL, tie="mean", newton=True, start=None,
    max_nodes=EVOLUTION_MAX_NODES,
):  # fmt: skip
    """The scheme's discrete similarity state (U, V, c) for the case's intensity.

    One evolution of the case with its source scaled to the (stable) mean intensity
    ``c_reference`` runs until the similarity criterion ``tol`` holds; Newton's
    method on the steady equations (:func:`newton_similarity`) polishes its end
    state; V and c are then scaled to the case's intensity (the state is scale-free:
    f → λf gives U and λV exactly). On a grid with more than ``max_nodes`` active
    nodes the starting point is instead the state of a grid of twice the spacing
    (computed the same way), interpolated; the evolution is the fallback when Newton
    does not converge from it.

    Parameters
    ----------
    case : siloheap.Case
        Conservative transport and the Godunov slope (the defaults) are assumed.
    h : float, optional
        Grid spacing (default: the case's).
    c_reference : float
        Mean intensity of the reference evolution.
    tol : float
        Its stopping tolerance.
    tie : {"mean", "minus", "plus"}
        See :class:`SemiDiscrete`.
    newton : bool
        Polish by Newton's method (default); without it the state is the
        evolution's, with its O(tol) residual.
    start : SimilarityState, optional
        Start Newton from this state (of any grid of the same silo) instead.
    max_nodes : int
        See above.

    Returns
    -------
    SimilarityState
    """
    t_start = time.perf_counter()
    semi = SemiDiscrete.from_case(case, h=h, tie=tie)
    c = mean_intensity(semi)
    if not c > 0:
        raise ValueError("the source pours no mass on the grid")
    factor = c_reference / c
    ref = SemiDiscrete(semi.grid, _MaterialView(semi), factor * semi.f, tie=tie)
    c_ref = mean_intensity(ref)
    timings = {"evolution": 0.0, "coarse": 0.0, "newton": 0.0}
    evolution_t = np.nan
    result = None
    if newton and start is None and semi.n > max_nodes:
        coarse_h = _coarse_spacing(semi.grid)
        if coarse_h is not None:
            t0 = time.perf_counter()
            start = similarity_state(case, h=coarse_h, c_reference=c_reference, tol=tol, tie=tie, max_nodes=max_nodes)
            timings["coarse"] = time.perf_counter() - t0
    if newton and start is not None:
        U0, V0 = interpolate_state(start, semi.grid)
        t0 = time.perf_counter()
        U, V, c_ref, res, iterations = newton_similarity(ref, U0, V0 * (c_ref / start.c))
        timings["newton"] = time.perf_counter() - t0
        evolution_t = start.evolution_t
        if iterations_converged(ref, U, V, c_ref):
            result = U, V, c_ref, iterations
    if result is None:
        import siloheap

        t0 = time.perf_counter()
        ref_case = scaled_case(case, factor, h=semi.h)
        options = siloheap.EvolutionOptions(scheme="conservative", slope="godunov", tol=tol, discretisation="grid")
        run = siloheap.evolve(ref_case, options)
        timings["evolution"] = time.perf_counter() - t0
        evolution_t = float(run.t)
        U, V = np.asarray(run.u, float), np.asarray(run.v, float)
        iterations = 0
        t0 = time.perf_counter()
        if newton:
            U, V, c_ref, _, iterations = newton_similarity(ref, U, V)
        else:
            U = U - U.min()
        timings["newton"] += time.perf_counter() - t0
        result = U, V, c_ref, iterations
    U, V, c_ref, iterations = result
    if newton and not iterations_converged(ref, U, V, c_ref):
        raise RuntimeError(
            f"Newton's method for the similarity state did not converge on the grid h = {semi.h:g} "
            f"(reference evolution stopped at t = {evolution_t:.4g})"
        )
    V = V * (c / c_ref)
    x = np.concatenate([U, V])
    res = semi.rate_vector(x)
    res[: semi.n] -= c
    timings["total"] = time.perf_counter() - t_start
    return SimilarityState(
        semi=semi, U=U, V=V, c=c, residual=float(np.abs(res).max() / c), reference_c=c_ref,
        newton_iterations=iterations, evolution_t=evolution_t, timings=timings,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------
# The rightmost eigenvalues
# ---------------------------------------------------------------------------------------


class _Window:
    """ARPACK in shift-invert mode on the mass-free subspace, at one shift s.

    OP = P (J − sI)⁻¹ P: eigenvalues μ = 1/(λ − s) for the eigenvalues λ of J other
    than the translation mode, which OP maps to 0.
    """

    def __init__(self, J, weights, n, shift, subspace=None):
        self.shift = shift
        self.subspace = subspace
        N = J.shape[0]
        dtype = float if np.imag(shift) == 0 else complex
        start = time.perf_counter()
        M = (J.astype(dtype) - shift * sp.identity(N, dtype=dtype, format="csc")).tocsc()
        self.lu = spla.splu(M)
        self.t_factor = time.perf_counter() - start
        self.e = np.concatenate([np.ones(n), np.zeros(n)])
        self.w = weights
        self.we = float(weights @ self.e)
        self.dtype = dtype
        self.solves = 0
        self.N = N

    def project(self, x):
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
        mu, vec = spla.eigs(A, k=k, which="LM", v0=self.project(v0.astype(self.dtype)), ncv=ncv, tol=ARPACK_TOL)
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


def rightmost_eigenvalues(
    J, weights, n, modes, shift=SHIFT_REAL, frequencies=None, window=WINDOW_EIGENVALUES, omega_max=None, seed=0,
    subspace=None,
):  # fmt: skip
    """The rightmost eigenvalues of J on the mass-free subspace (translation mode removed).

    Shift-invert windows at s_k = shift + iω_k, starting on the real axis. Given
    ``frequencies``, those ω_k; otherwise each next ω is the previous one plus the
    half-width, on the line Re λ = θ, of the disk the previous window covered
    (θ: the Re of the ``modes``-th rightmost eigenvalue found so far), until
    :data:`PATIENCE` successive windows hold nothing right of θ (or ω passes
    ``omega_max``). ``subspace``, a projector x ↦ Πx onto a J-invariant subspace
    (a symmetry class: :func:`symmetry_projector`), restricts the search to it.

    Returns
    -------
    lam : ndarray of complex, shape (modes,)
        One of each conjugate pair (Im ≥ 0), by decreasing real part.
    vec : ndarray of complex, shape (2n, modes)
    info : dict
        Shifts, window radii, solves, seconds spent factorising and in ARPACK,
        and the largest relative residual ‖Jx − λx‖/(‖J‖₁‖x‖).
    """
    rng = np.random.default_rng(seed)
    v0 = rng.standard_normal(J.shape[0])
    window = max(window, modes)
    found_l, found_v = [], []
    info = {"shifts": [], "radii": [], "solves": 0, "factorise_s": 0.0, "arnoldi_s": 0.0}
    plan = list(frequencies) if frequencies is not None else None
    omega, empty = 0.0, 0
    while len(info["shifts"]) < MAX_SHIFTS:
        if plan is not None:
            if not plan:
                break
            omega = float(plan.pop(0))
        s = shift + 1j * omega if omega != 0 else complex(shift)
        win = _Window(J, weights, n, s if omega != 0 else float(shift), subspace=subspace)
        lam, vec = win.eigs(window, v0)
        info["shifts"].append(s)
        info["solves"] += win.solves
        info["factorise_s"] += win.t_factor
        info["arnoldi_s"] += win.t_arnoldi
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
        in_window = any(z.real > theta and abs(z - s) <= radius for z in found_l)
        empty = 0 if (new_right or in_window) and omega > 0 else empty + (1 if omega > 0 else 0)
        omega_hi = max((z.imag for z in found_l if z.real >= theta), default=0.0)
        if half <= 0:
            break
        if omega_max is None and empty >= PATIENCE and omega >= OMEGA_FACTOR * omega_hi:
            break
        omega += half
        if omega_max is not None and omega - half > omega_max:
            break
    order = np.argsort([-z.real for z in found_l])[:modes]
    lam = np.array([found_l[k] for k in order])
    vec = np.column_stack([found_v[k] for k in order]) if len(order) else np.zeros((J.shape[0], 0), complex)
    norm = abs(J).sum(axis=0).max()
    res = [
        np.linalg.norm(J @ vec[:, k] - lam[k] * vec[:, k]) / (norm * np.linalg.norm(vec[:, k])) for k in range(len(lam))
    ]
    info["residual"] = float(max(res)) if res else 0.0
    return lam, vec, info


# ---------------------------------------------------------------------------------------
# Stability of the similarity state, and its scan over intensities
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class StabilityResult:
    """The rightmost eigenvalues of the linearised scheme at a similarity state.

    Attributes
    ----------
    c : float
        Mean intensity (the rising speed of the state).
    sigma, omega : float
        Growth rate and frequency (ω ≥ 0) of the leading mode.
    eigenvalues : ndarray of complex, shape (K,)
        σ + iω by decreasing σ, one of each conjugate pair (ω ≥ 0), the translation
        mode excluded.
    modes : ndarray of complex, shape (K, 2, Ny, Nx)
        The eigenmodes (δu, δv) as grid arrays (0 at inactive nodes), scaled so that
        the largest |δu| is 1 and real.
    h : float
    n : int
        Active nodes.
    timings : dict
        Seconds: ``state`` (similarity state, when computed here), ``jacobian``,
        ``factorise``, ``arnoldi``, ``total``.
    info : dict
        The shifts, the radius of each shift's window, the number of solves and the
        largest relative residual ‖Jx − λx‖/(‖J‖₁‖x‖).
    """

    c: float
    sigma: float
    omega: float
    eigenvalues: np.ndarray
    modes: np.ndarray
    h: float
    n: int
    timings: dict
    info: dict

    def to_dict(self):
        """A JSON-ready summary (no modes)."""
        return {
            "c": float(self.c),
            "sigma": float(self.sigma),
            "omega": float(self.omega),
            "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues],
            "h": float(self.h),
            "n": int(self.n),
            "timings": {k: float(v) for k, v in self.timings.items()},
            "shifts": [[float(np.real(z)), float(np.imag(z))] for z in self.info.get("shifts", [])],
            "residual": float(self.info.get("residual", np.nan)),
        }


def wave_frequency_bound(state):
    """√(βcΛ), Λ = 4d/h²: the highest frequency of the grid's damped waves.

    At the similarity state e·V = c at every node, so the waves v_t ≈ β∇·(V∇u),
    u_t ≈ e v of flat regions all run at the speed √(βc).
    """
    semi = state.semi
    return math.sqrt(semi.beta * state.c * 4.0 * semi.grid.dim) / semi.h


def _normalised_modes(semi, vec):
    n = semi.n
    out = np.zeros((vec.shape[1], 2) + semi.grid.shape, dtype=complex)
    for k in range(vec.shape[1]):
        x = vec[:, k]
        i = np.argmax(np.abs(x[:n]))
        x = x * (np.conj(x[i]) / abs(x[i]) ** 2)
        out[k, 0].flat[semi.index] = x[:n]
        out[k, 1].flat[semi.index] = x[n:]
    return out


def _resolve_omega_max(omega_max, state):
    if omega_max == "wave":
        return wave_frequency_bound(state)
    return omega_max


@with_serial_blas
def stability(
    case, modes=8, c=None, state=None, h=None, shift=SHIFT_REAL, frequencies=None, omega_max=None, tie="mean",
    subspace=None,
):  # fmt: skip
    """Leading eigenvalues of the scheme linearised at its discrete similarity state.

    Perturbations (δu, δv) of u = U + ct, v = V obey d/dt(δu, δv) = J(δu, δv), J the
    Jacobian of R at (U, V) (R does not depend on t or on the level of u, so this
    is the rising frame); the translation mode δu = const (eigenvalue 0) is removed
    by working on the mass-free subspace. The rightmost eigenvalues come from
    shift-invert Arnoldi windows along Re λ = ``shift``
    (:func:`rightmost_eigenvalues`).

    Parameters
    ----------
    case : siloheap.Case
    modes : int
        Number K of eigenvalues (one per conjugate pair) to return.
    c : float, optional
        Mean intensity; default the case's own. The source keeps its shape.
    state : SimilarityState, optional
        Reuse this state (at any intensity: it is rescaled).
    h : float, optional
        Grid spacing (default the case's); ignored with ``state``.
    shift : float
        Real part of the shifts.
    frequencies : sequence of float, optional
        The imaginary parts of the shifts; default: scanned upwards automatically.
    omega_max : float or "wave", optional
        Stop the automatic scan beyond this frequency; "wave" scans up to
        :func:`wave_frequency_bound` (every frequency the grid carries).
    tie : {"mean", "minus", "plus"}
        See :class:`SemiDiscrete`.
    subspace : callable, optional
        Restrict the search to a J-invariant subspace (:func:`symmetry_projector`).

    Returns
    -------
    StabilityResult
    """
    start = time.perf_counter()
    t_state = 0.0
    if state is None:
        state = similarity_state(case, h=h, tie=tie)
        t_state = time.perf_counter() - start
    if c is not None:
        state = state.at(c)
    t0 = time.perf_counter()
    J = state.semi.jacobian(np.concatenate([state.U, state.V]))
    t_jac = time.perf_counter() - t0
    lam, vec, info = rightmost_eigenvalues(
        J, state.semi.weights, state.semi.n, modes, shift=shift, frequencies=frequencies,
        omega_max=_resolve_omega_max(omega_max, state), subspace=subspace,
    )  # fmt: skip
    return StabilityResult(
        c=state.c, sigma=float(lam[0].real), omega=float(abs(lam[0].imag)), eigenvalues=lam,
        modes=_normalised_modes(state.semi, vec), h=state.semi.h, n=state.semi.n,
        timings={
            "state": t_state, "jacobian": t_jac, "factorise": info["factorise_s"], "arnoldi": info["arnoldi_s"],
            "total": time.perf_counter() - start,
        },
        info=info,
    )  # fmt: skip


def scan(case, cs=None, scales=None, modes=1, state=None, h=None, refine=True, xtol=1e-5, **options):
    """The leading growth rate σ(c) over intensities, and the critical intensity c*.

    The similarity state is computed once (U is the same for every intensity, V
    scales with it); at each c only the Jacobian J(λ) = [λA | B] is re-formed and
    its rightmost eigenvalues found.

    Parameters
    ----------
    case : siloheap.Case
    cs : sequence of float, optional
        Mean intensities c.
    scales : sequence of float, optional
        Or multiples of the case's own intensity.
    modes : int
        Eigenvalues sought at each c (the leading one is reported).
    state : SimilarityState, optional
    h : float, optional
    refine : bool
        Refine c* by Brent's method on σ(c) within the first bracket where σ changes
        sign (to ``xtol`` in c); otherwise c* is the linear interpolant's root.
    **options
        Passed to :func:`stability` (shift, frequencies, omega_max).

    Returns
    -------
    dict
        ``{"c_star": float or None, "c_star_interpolated": float or None,
        "rows": [{"c", "sigma", "omega"}, ...], "h", "n", "timings"}``; c* is None
        when σ does not change sign over the c given.
    """
    start = time.perf_counter()
    if state is None:
        state = similarity_state(case, h=h)
    t_state = time.perf_counter() - start
    if cs is None:
        if scales is None:
            raise ValueError("give the intensities: cs or scales")
        cs = [s * state.c for s in scales]
    cs = sorted(float(c) for c in cs)
    A, B = state.semi.parts(state.U, state.V)
    per_c = []

    def leading(c):
        t0 = time.perf_counter()
        J = sp.hstack([(c / state.c) * A, B]).tocsc()
        scaled = state.at(c)
        lam, _, _ = rightmost_eigenvalues(
            J, state.semi.weights, state.semi.n, modes, shift=options.get("shift", SHIFT_REAL),
            frequencies=options.get("frequencies"), omega_max=_resolve_omega_max(options.get("omega_max"), scaled),
        )  # fmt: skip
        per_c.append(time.perf_counter() - t0)
        return complex(lam[0])

    rows = []
    for c in cs:
        z = leading(c)
        rows.append({"c": c, "sigma": z.real, "omega": abs(z.imag)})
    c_lin = None
    bracket = None
    for a, b in zip(rows[:-1], rows[1:]):
        if a["sigma"] < 0 <= b["sigma"] or a["sigma"] >= 0 > b["sigma"]:
            c_lin = a["c"] - a["sigma"] * (b["c"] - a["c"]) / (b["sigma"] - a["sigma"])
            bracket = (a["c"], b["c"])
            break
    c_star = c_lin
    if refine and bracket is not None:
        from scipy.optimize import brentq

        c_star = brentq(lambda c: leading(c).real, *bracket, xtol=xtol)
    return {
        "c_star": c_star,
        "c_star_interpolated": c_lin,
        "rows": rows,
        "h": float(state.semi.h),
        "n": int(state.semi.n),
        "timings": {"state": t_state, "per_c": float(np.mean(per_c)) if per_c else 0.0,
                    "total": time.perf_counter() - start},
    }  # fmt: skip


#: Parities (x ↦ −x, y ↦ −y, x ↔ y about the grid's centre) of the one-dimensional
#: symmetry classes of a square grid; "E" (the dipoles) is odd in one axis only.
SYMMETRY_CLASSES = {"A1": (1, 1, 1), "A2": (-1, -1, -1), "B1": (1, 1, -1), "B2": (-1, -1, 1), "Ex": (-1, 1, 0)}


def symmetry_projector(grid, kind):
    """The projector onto one symmetry class of a grid symmetric under the square's group.

    For a square, or a disk centred in its box, with a centred source, J commutes with
    the reflections of the grid, and its eigenmodes split into the classes of
    :data:`SYMMETRY_CLASSES` (A1: fully symmetric; B2: the diagonal quadrupole
    (x − ½)(y − ½); B1: the axis-aligned one; A2; Ex: dipoles odd in x). Restricting
    the eigen-solver to one class (``stability(..., subspace=...)``) finds that
    class's rightmost eigenvalues with an eighth as many competitors.

    Returns
    -------
    callable
        x ↦ Πx on state vectors (u, v) of the active nodes.
    """
    if grid.dim != 2 or grid.shape[0] != grid.shape[1]:
        raise ValueError("a symmetry class needs a square grid")
    mask = grid.mask
    if not (
        np.array_equal(mask, mask[:, ::-1]) and np.array_equal(mask, mask[::-1, :]) and np.array_equal(mask, mask.T)
    ):
        raise ValueError("the grid's mask is not symmetric")
    px, py, pt = SYMMETRY_CLASSES[kind]
    n = grid.n_active

    def project(x):
        out = []
        for part in (x[:n], x[n:]):
            a = np.zeros(grid.shape, dtype=x.dtype)
            a.flat[grid.index] = part
            a = 0.5 * (a + px * a[:, ::-1])
            a = 0.5 * (a + py * a[::-1, :])
            if pt:
                a = 0.5 * (a + pt * a.T)
            out.append(a.flat[grid.index])
        return np.concatenate(out)

    return project
