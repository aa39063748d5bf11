r"""The linear stability of a discrete similarity state: its leading eigenvalues and modes.

Perturbations (δu, δv) of the rising heap u = U + ct, v = V obey
d/dt(δu, δv) = J(δu, δv), J the Jacobian of the grid scheme's rate at (U, V)
(:class:`siloheap.evolution.grid.scheme.SemiDiscrete`; R does not depend on t nor on
the level of u, so this is the rising frame). At (U, λV) it is

.. math::

    J(\lambda) = \begin{pmatrix} \lambda\, \mathrm{diag}(V) D & \mathrm{diag}(e) \\
    \lambda\,(T_u - \mathrm{diag}(V) D) & T_v - \mathrm{diag}(e) \end{pmatrix},

D = ∂e/∂u, T_u = ∂G/∂u (∝ V), T_v = ∂G/∂v (depends on U only). Perturbations grow like
:math:`e^{(\sigma \pm i\omega)t}` with σ ± iω the eigenvalues of J.

**The translation mode.** R does not change when a constant is added to u, so
:math:`J(\mathbf 1, 0) = 0`; mass conservation gives the left null vector
w = (|cell|, |cell|). The subspace wᵀx = 0 (perturbations that carry no mass) is
invariant under J and holds every other eigenvector; the eigen-solver
(:func:`siloheap.eigen.rightmost_eigenvalues`) works in it through the oblique
projector :math:`P = I - (\mathbf 1, 0)\,w^T / w^T(\mathbf 1, 0)`, which commutes with
J, so the translation mode is removed exactly, not filtered afterwards.

**The spectrum** is stiff (Gershgorin radius 1e5 on the square at h = 0.01): besides a
few slow modes near the imaginary axis there are O(1/h²) transport modes far to the
left and a branch of weakly damped waves (v_t ≈ β∇·(V∇u), u_t ≈ e v, at the speed
√(βc) since eV = c) with frequencies up to :func:`wave_frequency_bound`. The rightmost
eigenvalues need not lie near the real axis (on a masked disk they are wall modes at
ω ≈ 7–70), hence the eigen-solver's windows up the imaginary axis.

:func:`symmetry_projector` restricts the search to one symmetry class of a square grid.

References
----------
Finzi Vita, MASCOT 2015, §4 (the scheme); docs/stability.md (this module).
"""

import dataclasses
import math
import time

import numpy as np

from ..eigen import SHIFT_REAL, growth_verdict, rightmost_eigenvalues, sign_resolution
from ..threads import with_serial_blas
from .state import similarity_state

__all__ = [
    "SYMMETRY_CLASSES",
    "StabilityResult",
    "wave_frequency_bound",
    "resolve_omega_max",
    "stability",
    "symmetry_projector",
]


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
            "resolution": float(sign_resolution(self.info)),
            "verdict": growth_verdict(self.sigma, self.info),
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


def resolve_omega_max(omega_max, state):
    """The highest frequency to scan: a number, None, or "wave" (:func:`wave_frequency_bound`)."""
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
    (:func:`siloheap.eigen.rightmost_eigenvalues`).

    Parameters
    ----------
    case : siloheap.Case
    modes : int
        Number K of eigenvalues (one per conjugate pair) to return.
    c : float, optional
        Mean intensity; default the case's own. The source keeps its shape.
    state : siloheap.stability.state.SimilarityState, optional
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
        See :class:`~siloheap.evolution.grid.scheme.SemiDiscrete`.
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
        J, modes, null=state.semi.null_vectors(), shift=shift, frequencies=frequencies,
        omega_max=resolve_omega_max(omega_max, state), subspace=subspace,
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
