r"""The angle of repose and the rolling length of a material, fitted to a measured heap.

The shape of the similarity heap depends on the material through two numbers only: the
critical slope α = tan θ (θ the angle of repose) and the rolling length ℓ = β/γ.
Eliminating V from the similarity equations (docs/method.md §4a),

.. math::

    -\nabla\cdot\Bigl(\frac{\nabla U}{\alpha - |\nabla U|}\Bigr) = \frac{f - c}{\ell\, c},
    \qquad \partial_n U = 0,

so U is unchanged when β and γ are scaled together, and f enters through its shape f/c
alone. A scanned surface z_i at points x_i of the silo (a laser scan; its vertical level
unknown) is fitted by least squares in (α, ℓ, z₀),

.. math::

    \min_{\alpha, \ell, z_0} \sum_i \bigl(z_i - U(x_i; \alpha, \ell) - z_0\bigr)^2,

with :func:`scipy.optimize.least_squares` (trust-region reflective, α, ℓ > 0). U at the
scan points is the exact solution where the case has one (1D, radial disks) and the true
finite-element solution interpolated (P1) elsewhere.

**The Jacobian** is by forward differences, its two columns ∂U/∂α, ∂U/∂ℓ two more
similarity solves at perturbed parameters, evaluated side by side through the sweep's
machinery (a Dask client, or in this process); ∂/∂z₀ = −1 is exact. The adjoint of the
Newton solve would give ∂U/∂p from one solve with the Hessian already factorised, but
with two parameters it saves one solve of three, and it needs ∂(∇J)/∂α and ∂(∇J)/∂ℓ of
the discrete functional, which the minimiser does not expose; differences also serve the
exact 1D and radial formulas unchanged.

**Confidence intervals** come from the residuals: s² = ‖r‖²/(n − 3), the covariance
s²(JᵀJ)⁻¹ at the optimum, and the two-sided Student-t quantile on n − 3 degrees of
freedom; the angle's interval by the delta method, dθ = dα/(1 + α²).

References
----------
docs/method.md §2 and §4a; docs/sweeps.md (fitting).
"""

import math
from dataclasses import dataclass

import numpy as np

from ..errors import CaseError

__all__ = ["FitResult", "fit_heap", "heap_surface", "read_scan", "CONFIDENCE", "DIFFERENCE_STEP"]

#: Level of the confidence intervals.
CONFIDENCE = 0.95
#: Relative step of the forward differences: √ε would be 1.5e-8, but the finite-element U
#: is a Newton solve converged to about 1e-10, so the step is taken where that error is
#: 1e-5 of the difference.
DIFFERENCE_STEP = 1e-5
#: Tolerances of the least-squares solve (in the parameters and in the cost).
XTOL = FTOL = 1e-10
#: The smallest α and ℓ the search may try.
SMALLEST = 1e-6


@dataclass
class FitResult:
    """The material fitted to a scan.

    Attributes
    ----------
    alpha, rolling_length, offset : float
        α, ℓ = β/γ, and the scan's vertical offset z₀ (the level of min U = 0).
    angle : float
        The angle of repose atan α, in degrees.
    alpha_interval, rolling_length_interval, angle_interval, offset_interval : tuple of float
        The confidence intervals (:data:`CONFIDENCE`).
    covariance : ndarray, shape (3, 3)
        Of (α, ℓ, z₀).
    residual_rms : float
        √(‖r‖²/n).
    points : int
    method : str
        ``exact`` or ``fe``.
    evaluations : int
        Similarity solves, the Jacobian's included.
    success : bool
    message : str
    """

    alpha: float
    rolling_length: float
    offset: float
    angle: float
    alpha_interval: tuple
    rolling_length_interval: tuple
    angle_interval: tuple
    offset_interval: tuple
    covariance: np.ndarray
    residual_rms: float
    points: int
    method: str
    evaluations: int
    success: bool
    message: str

    def summary(self):
        """The result as :class:`siloheap.outputs.FitSummary` (``siloheap fit --json``)."""
        from ..outputs import FitSummary

        return FitSummary(
            alpha=self.alpha,
            alpha_interval=list(self.alpha_interval),
            angle=self.angle,
            angle_interval=list(self.angle_interval),
            rolling_length=self.rolling_length,
            rolling_length_interval=list(self.rolling_length_interval),
            offset=self.offset,
            offset_interval=list(self.offset_interval),
            confidence=CONFIDENCE,
            residual_rms=self.residual_rms,
            points=self.points,
            method=self.method,
            evaluations=self.evaluations,
            success=self.success,
        )


def read_scan(path, dim):
    """A scan as points and heights: a CSV of x, (y,) z rows, an optional header line.

    Parameters
    ----------
    path : path
    dim : int
        The silo's dimension: each row has dim + 1 numbers.

    Returns
    -------
    points : ndarray, shape (n, dim)
    z : ndarray, shape (n,)
    """
    try:
        with open(path, encoding="utf-8") as fh:
            lines = [line.strip() for line in fh if line.strip() and not line.lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError("scan", f"cannot read {str(path)!r}: {getattr(exc, 'strerror', None) or exc}") from None
    rows = []
    for k, line in enumerate(lines):
        try:
            rows.append([float(v) for v in line.split(",")])
        except ValueError:
            if k == 0:
                continue  # a header
            raise CaseError("scan", f"line {k + 1} of {str(path)!r} is not comma-separated numbers") from None
    if not rows:
        raise CaseError("scan", f"{str(path)!r} has no points")
    if any(len(row) != dim + 1 for row in rows):
        names = "x, z" if dim == 1 else "x, y, z"
        raise CaseError("scan", f"every row must have {dim + 1} numbers ({names}) for a {dim}D silo")
    data = np.array(rows, dtype=float)
    if not np.all(np.isfinite(data)):
        raise CaseError("scan", "has a value that is not a finite number")
    return data[:, :dim], data[:, dim]


def _has_exact(case):
    """Whether the case has a closed-form similarity solution (1D; a disk with a radial source)."""
    from ..solutions.exact import exact_at

    lower, upper = case.silo.bounds()
    try:
        exact_at(case, ((np.asarray(lower) + np.asarray(upper)) / 2).reshape(1, case.dim))
    except CaseError:
        return False
    return True


def heap_surface(case, alpha, rolling_length, points, method="exact"):
    """The similarity heap U(x; α, ℓ) at given points (min over the points 0).

    Parameters
    ----------
    case : siloheap.problem.case.Case
        Its silo, source and h; its material's γ is kept, β = ℓγ.
    alpha, rolling_length : float
    points : ndarray, shape (n, d)
    method : {"exact", "fe"}

    Returns
    -------
    ndarray, shape (n,)
    """
    from ..problem.material import Material

    gamma = case.material.gamma
    material = Material(alpha=float(alpha), beta=float(rolling_length) * gamma, gamma=gamma)
    case = case.replace(material=material)
    if method == "exact":
        from ..solutions.exact import exact_at

        U, _, _ = exact_at(case, points)
    else:
        from ..solutions.solve import similarity
        from ..threads import serial_blas
        from .compare import fe_at_points

        with serial_blas():
            fe = similarity(case, "fe")
        U, _ = fe_at_points(fe, points)
        if not np.all(np.isfinite(U)):
            raise CaseError("scan", "has points outside the silo's triangulation")
    return U - U.min()


def _surface_task(case, method, points, params):
    return heap_surface(case, params[0], params[1], points, method)


def fit_heap(case, points, z, method=None, scheduler="serial", workers=None, start=None):
    """Fit α and ℓ = β/γ (and the offset) to a measured surface (the module's docstring says how).

    Parameters
    ----------
    case : siloheap.problem.case.Case
        The silo, the source (its shape) and h; its material is the starting guess.
    points : ndarray, shape (n, d)
    z : ndarray, shape (n,)
    method : {"exact", "fe"}, optional
        Default exact where the case has an exact solution, else fe.
    scheduler : str, optional
        Where the Jacobian's solves run: ``"serial"``, ``"local"`` (a LocalCluster) or a
        Dask scheduler's address.
    workers : int, optional
    start : tuple of float, optional
        (α, ℓ) to start from; default the case's (α, β/γ).

    Returns
    -------
    FitResult
    """
    from scipy.optimize import least_squares
    from scipy.stats import t as student_t

    points = np.asarray(points, dtype=float).reshape(len(z), case.dim)
    z = np.asarray(z, dtype=float)
    if len(z) < 4:
        raise CaseError("scan", f"needs at least 4 points to fit 3 parameters (got {len(z)})")
    inside = case.silo.contains(points)
    if not np.all(inside):
        raise CaseError("scan", f"{int(np.count_nonzero(~inside))} points lie outside the silo")
    if method is None:
        method = "exact" if _has_exact(case) else "fe"
    if start is None:
        start = (case.material.alpha, case.material.beta / case.material.gamma)
    with _Mapper(scheduler, workers) as mapper:
        evaluations = [0]

        def surfaces(param_list):
            evaluations[0] += len(param_list)
            return mapper.map(_surface_task, case, method, points, param_list)

        cache = {}

        def residual(p):
            key = (float(p[0]), float(p[1]))
            if key not in cache:
                cache.clear()
                cache[key] = surfaces([key])[0]
            return z - cache[key] - p[2]

        def jacobian(p):
            steps = [DIFFERENCE_STEP * max(abs(p[j]), 1.0) for j in range(2)]
            shifted = [(p[0] + steps[0], p[1]), (p[0], p[1] + steps[1])]
            key = (float(p[0]), float(p[1]))
            todo = ([] if key in cache else [key]) + shifted
            done = surfaces(todo)
            base = cache[key] if key in cache else done[0]
            ups = done[-2:]
            J = np.empty((len(z), 3))
            for j in range(2):
                J[:, j] = -(ups[j] - base) / steps[j]
            J[:, 2] = -1.0
            return J

        U0 = surfaces([tuple(start)])[0]
        x0 = np.array([start[0], start[1], float(np.mean(z - U0))])
        solution = least_squares(
            residual, x0, jac=jacobian, bounds=([SMALLEST, SMALLEST, -np.inf], [np.inf, np.inf, np.inf]),
            method="trf", x_scale="jac", xtol=XTOL, ftol=FTOL, gtol=XTOL,
        )  # fmt: skip
        J = jacobian(solution.x)
    r = residual(solution.x)
    n, p = len(z), 3
    dof = max(n - p, 1)
    s2 = float(r @ r) / dof
    covariance = s2 * np.linalg.pinv(J.T @ J)
    half = student_t.ppf(0.5 + CONFIDENCE / 2, dof) * np.sqrt(np.maximum(np.diag(covariance), 0.0))
    alpha, ell, offset = (float(v) for v in solution.x)
    angle = math.degrees(math.atan(alpha))
    half_angle = math.degrees(half[0] / (1.0 + alpha**2))
    return FitResult(
        alpha=alpha,
        rolling_length=ell,
        offset=offset,
        angle=angle,
        alpha_interval=(alpha - float(half[0]), alpha + float(half[0])),
        rolling_length_interval=(ell - float(half[1]), ell + float(half[1])),
        angle_interval=(angle - half_angle, angle + half_angle),
        offset_interval=(offset - float(half[2]), offset + float(half[2])),
        covariance=covariance,
        residual_rms=math.sqrt(float(r @ r) / n),
        points=n,
        method=method,
        evaluations=evaluations[0],
        success=bool(solution.success),
        message=str(solution.message),
    )


class _Mapper:
    """``map(f, *fixed, items)``: in this process, or on a Dask cluster (the sweep's)."""

    def __init__(self, scheduler="serial", workers=None):
        self.scheduler, self.workers = scheduler, workers
        self.client = self.cluster = None

    def __enter__(self):
        import importlib.util

        if self.scheduler in (None, "serial"):
            if self.workers is not None:
                raise CaseError("--workers", "sizes a LocalCluster: only with --scheduler local")
            return self
        if importlib.util.find_spec("distributed") is None:
            raise CaseError("--scheduler", "needs distributed, which is not installed: pip install 'siloheap[sweep]'")
        from distributed import Client

        from .sweep import local_cluster

        if self.scheduler == "local":
            self.cluster = local_cluster(self.workers)
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(self.scheduler, timeout=30)
            except (OSError, TimeoutError) as exc:
                raise CaseError("--scheduler", f"no Dask scheduler answers at {self.scheduler!r}: {exc}") from None
        return self

    def map(self, function, *args):
        """``[function(*fixed, item) for item in items]``, the items side by side on the cluster.

        Every task carries its own arguments (a case, a scan's points: kilobytes), none
        scattered: data scattered to the workers cannot be computed again, so a worker
        restarted by its nanny would lose it and fail every task that needs it, and its
        release is asynchronous (scattered under one key, a second map's data was released
        with the first map's futures).
        """
        *fixed, items = args
        if self.client is None:
            return [function(*fixed, item) for item in items]
        futures = [self.client.submit(function, *fixed, item, pure=False) for item in items]
        return self.client.gather(futures)

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False
