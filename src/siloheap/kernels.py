r"""One explicit Euler step of the two-layer model on a masked grid: the hot path.

.. math::

    v^{n+1}_i = v^n_i + \Delta t\,\big(G_i - \gamma(\alpha - |Du_i|)\,v^n_i + f_i\big),
    \qquad u^{n+1}_i = u^n_i + \Delta t\,\gamma(\alpha - |Du_i|)\,v^n_i .

Transport, per direction (SPEC §5):

* ``conservative`` (default): with the face slope :math:`s = (u_{i+1} - u_i)/h`
  and the upwind value :math:`v_{up} = v_{i+1}` if :math:`s > 0`, else :math:`v_i`,
  the face flux is :math:`q_{i+1/2} = -\beta v_{up} s` and
  :math:`G_i = -(q_{i+1/2} - q_{i-1/2}) / |cell_i|`; no flux crosses a wall;
* ``node``: the paper's node-based formula, :math:`G_i = \beta(v_{i+1}Du_{i+1} -
  v_iDu_i)/|cell_i|` if :math:`Du_i > 0`, else :math:`\beta(v_iDu_i -
  v_{i-1}Du_{i-1})/|cell_i|`, with :math:`Du` the one-sided difference of larger
  absolute value. It is not conservative; it is kept for comparison.

Slope in the exchange term, per direction, combined as :math:`\sqrt{g_x^2 + g_y^2}`:
``godunov`` :math:`g = \max(D^-u, -D^+u, 0)` (default) or ``maxabs``
:math:`g = \max(|D^-u|, |D^+u|)` (the paper's). A difference across a wall is 0,
which is the homogeneous Neumann condition.

The step also measures, on the state it starts from, the positivity rate
:math:`\beta\sum_{out}|s|/|cell| + \gamma\max(\alpha - |Du|, 0)` (v stays ≥ 0 when
Δt times it is ≤ 1), and on the growth δu = u^{n+1} − u^n its min, max and sum, the
min of v^{n+1} and the number of non-finite new values — everything the time loop
needs, in the same pass over memory.

:func:`step_numpy` is the readable reference; :func:`numba_step` returns its compiled
twin (parallel over rows on large grids; compiled on first use and cached on disk).
Both take arrays and scalars only, and write into ``u_out``, ``v_out`` and ``stats``.
This module imports numba: the rest of the package imports it only when an
evolution is built, so that ``import siloheap`` stays light.

References
----------
Finzi Vita, MASCOT 2015, §4; SPEC §5.
"""

import numba
import numpy as np

__all__ = ["TRANSPORTS", "SLOPES", "N_STATS", "step_numpy", "numba_step", "reduce_stats"]

#: Transport formulas and slope choices: the integer flag a kernel takes is the
#: position of the name here.
TRANSPORTS = ("conservative", "node")
SLOPES = ("godunov", "maxabs")
#: Per-row statistics: rate max, δu min, δu max, δu sum, v^{n+1} min, non-finite
#: count, Σ |cell| δu.
N_STATS = 7


def reduce_stats(stats):
    """Combine per-row statistics (Ny, N_STATS) into one row (N_STATS,)."""
    return np.array(
        [
            stats[:, 0].max(),
            stats[:, 1].min(),
            stats[:, 2].max(),
            stats[:, 3].sum(),
            stats[:, 4].min(),
            stats[:, 5].sum(),
            stats[:, 6].sum(),
        ]
    )


def _differences(u, mask, inv_h, axis):
    """One-sided differences D⁺u, D⁻u along an axis, 0 across walls; each (Ny, Nx)."""
    ny, nx = u.shape
    plus = np.zeros_like(u)
    open_face = mask & np.roll(mask, -1, axis=axis)
    if axis == 1:
        open_face[:, -1] = False
    else:
        open_face[-1, :] = False
    diff = (np.roll(u, -1, axis=axis) - u) * inv_h
    plus[open_face] = diff[open_face]
    minus = np.roll(plus, 1, axis=axis)
    if axis == 1:
        minus[:, 0] = 0.0
    else:
        minus[0, :] = 0.0
    return plus, minus, open_face


def _shift(a, offset, axis):
    """a shifted so that out[i] = a[i + offset] along axis, zero past the ends."""
    out = np.zeros_like(a)
    n = a.shape[axis]
    src = [slice(None)] * 2
    dst = [slice(None)] * 2
    if offset > 0:
        src[axis], dst[axis] = slice(offset, n), slice(0, n - offset)
    else:
        src[axis], dst[axis] = slice(0, n + offset), slice(-offset, n)
    out[tuple(dst)] = a[tuple(src)]
    return out


def step_numpy(
    u, v, f, mask, inv_ext_x, inv_ext_y, inv_hx, inv_hy, alpha, beta, gamma, dt, transport, slope, u_out, v_out, stats
):
    """Reference step in plain numpy (see the module docstring).

    Parameters
    ----------
    u, v : ndarray, shape (Ny, Nx)
        Standing and rolling layers at step n (zero at inactive nodes).
    f : ndarray, shape (Ny, Nx)
        Source rate: mass per unit volume and time in each control volume.
    mask : ndarray of bool or uint8, shape (Ny, Nx)
        Active nodes.
    inv_ext_x : ndarray, shape (Nx,)
        1 / (x-extent of the control volumes).
    inv_ext_y : ndarray, shape (Ny,)
        1 / (y-extent of the control volumes) (unused when Ny = 1).
    inv_hx, inv_hy : float
        1 / grid spacing along x and y.
    alpha, beta, gamma, dt : float
    transport, slope : int
        Flags from :data:`TRANSPORTS` and :data:`SLOPES`.
    u_out, v_out : ndarray, shape (Ny, Nx)
        Receive the state at step n + 1.
    stats : ndarray, shape (Ny, N_STATS)
        Receives the per-row statistics.
    """
    m = mask.astype(bool)
    grads = []
    transport_terms = []
    rate = np.zeros_like(u)
    for axis, inv_h, inv_ext in ((1, inv_hx, inv_ext_x[None, :]), (0, inv_hy, inv_ext_y[:, None])):
        if u.shape[axis] == 1:
            continue
        plus, minus, _ = _differences(u, m, inv_h, axis)
        if slope == SLOPES.index("godunov"):
            grads.append(np.maximum(np.maximum(minus, -plus), 0.0))
        else:
            grads.append(np.maximum(np.abs(minus), np.abs(plus)))
        if transport == TRANSPORTS.index("conservative"):
            v_next, v_prev = _shift(v, 1, axis), _shift(v, -1, axis)
            v_up_plus = np.where(plus > 0, v_next, v)
            v_up_minus = np.where(minus > 0, v, v_prev)
            transport_terms.append(beta * (v_up_plus * plus - v_up_minus * minus) * inv_ext)
            rate += beta * (np.where(plus < 0, -plus, 0.0) + np.where(minus > 0, minus, 0.0)) * inv_ext
        else:
            d = np.where(np.abs(plus) >= np.abs(minus), plus, minus)
            vd = v * d
            forward = _shift(vd, 1, axis) - vd
            backward = vd - _shift(vd, -1, axis)
            transport_terms.append(beta * np.where(d > 0, forward, backward) * inv_ext)
            rate += beta * np.abs(d) * inv_ext
    g2 = sum(g * g for g in grads) if grads else np.zeros_like(u)
    slope_norm = np.sqrt(g2)
    exchange = gamma * (alpha - slope_norm) * v
    G = sum(transport_terms) if transport_terms else np.zeros_like(u)
    du = np.where(m, dt * exchange, 0.0)
    v_new = np.where(m, v + dt * (G + f - exchange), v)
    u_out[...] = u + du
    v_out[...] = v_new
    rate += gamma * np.maximum(alpha - slope_norm, 0.0)
    big = np.inf
    stats[:, 0] = np.where(m, rate, -big).max(axis=1)
    stats[:, 1] = np.where(m, du, big).min(axis=1)
    stats[:, 2] = np.where(m, du, -big).max(axis=1)
    stats[:, 3] = np.where(m, du, 0.0).sum(axis=1)
    stats[:, 4] = np.where(m, v_new, big).min(axis=1)
    stats[:, 5] = (m & ~(np.isfinite(v_new) & np.isfinite(u + du))).sum(axis=1)
    stats[:, 6] = (du / (inv_ext_y[:, None] * inv_ext_x[None, :])).sum(axis=1)


#: Grids with fewer nodes than this run the serial kernel: starting threads would
#: cost more than the step.
PARALLEL_MIN_NODES = 16384


def numba_step(shape):
    """The compiled twin of :func:`step_numpy` for a grid of this shape (same signature).

    Parallel over rows for large grids, serial for small ones (1D grids included).
    """
    return _step_parallel if shape[0] * shape[1] >= PARALLEL_MIN_NODES and shape[0] > 1 else _step_serial


@numba.njit(inline="always")
def _signed_maxabs(plus, minus):
    return plus if abs(plus) >= abs(minus) else minus


@numba.njit(cache=True)
def _row(
    j,
    u,
    v,
    f,
    mask,
    inv_ext_x,
    inv_ext_y,
    inv_hx,
    inv_hy,
    alpha,
    beta,
    gamma,
    dt,
    transport,
    slope,
    u_out,
    v_out,
    stats,
):
    """Update row j of the grid and write its statistics to stats[j]."""
    ny, nx = u.shape
    rate_max = -np.inf
    du_min = np.inf
    du_max = -np.inf
    du_sum = 0.0
    v_min = np.inf
    bad = 0.0
    du_vol = 0.0
    has_s = j > 0
    has_n = j < ny - 1
    iey = inv_ext_y[j]
    for i in range(nx):
        if not mask[j, i]:
            u_out[j, i] = u[j, i]
            v_out[j, i] = v[j, i]
            continue
        uc = u[j, i]
        vc = v[j, i]
        iex = inv_ext_x[i]
        # One-sided differences, zero across walls.
        open_e = i < nx - 1 and mask[j, i + 1]
        open_w = i > 0 and mask[j, i - 1]
        open_n = has_n and mask[j + 1, i]
        open_s = has_s and mask[j - 1, i]
        dxp = (u[j, i + 1] - uc) * inv_hx if open_e else 0.0
        dxm = (uc - u[j, i - 1]) * inv_hx if open_w else 0.0
        dyp = (u[j + 1, i] - uc) * inv_hy if open_n else 0.0
        dym = (uc - u[j - 1, i]) * inv_hy if open_s else 0.0
        if slope == 0:
            gx = max(max(dxm, -dxp), 0.0)
            gy = max(max(dym, -dyp), 0.0)
        else:
            gx = max(abs(dxm), abs(dxp))
            gy = max(abs(dym), abs(dyp))
        slope_norm = np.sqrt(gx * gx + gy * gy)
        exchange = gamma * (alpha - slope_norm) * vc
        if transport == 0:
            ve = v[j, i + 1] if dxp > 0 else vc
            vw = vc if dxm > 0 else (v[j, i - 1] if open_w else 0.0)
            vn = v[j + 1, i] if dyp > 0 else vc
            vs = vc if dym > 0 else (v[j - 1, i] if open_s else 0.0)
            gxt = beta * (ve * dxp - vw * dxm) * iex
            gyt = beta * (vn * dyp - vs * dym) * iey
            rate = beta * ((-dxp if dxp < 0 else 0.0) + (dxm if dxm > 0 else 0.0)) * iex
            rate += beta * ((-dyp if dyp < 0 else 0.0) + (dym if dym > 0 else 0.0)) * iey
        else:
            dx = _signed_maxabs(dxp, dxm)
            dy = _signed_maxabs(dyp, dym)
            vdx = vc * dx
            vdy = vc * dy
            if dx > 0:
                other = 0.0
                if open_e:
                    pe = (u[j, i + 2] - u[j, i + 1]) * inv_hx if i < nx - 2 and mask[j, i + 2] else 0.0
                    other = v[j, i + 1] * _signed_maxabs(pe, dxp)
                gxt = beta * (other - vdx) * iex
            else:
                other = 0.0
                if open_w:
                    mw = (u[j, i - 1] - u[j, i - 2]) * inv_hx if i > 1 and mask[j, i - 2] else 0.0
                    other = v[j, i - 1] * _signed_maxabs(dxm, mw)
                gxt = beta * (vdx - other) * iex
            if dy > 0:
                other = 0.0
                if open_n:
                    pn = (u[j + 2, i] - u[j + 1, i]) * inv_hy if j < ny - 2 and mask[j + 2, i] else 0.0
                    other = v[j + 1, i] * _signed_maxabs(pn, dyp)
                gyt = beta * (other - vdy) * iey
            else:
                other = 0.0
                if open_s:
                    ms = (u[j - 1, i] - u[j - 2, i]) * inv_hy if j > 1 and mask[j - 2, i] else 0.0
                    other = v[j - 1, i] * _signed_maxabs(dym, ms)
                gyt = beta * (vdy - other) * iey
            rate = beta * abs(dx) * iex + beta * abs(dy) * iey
        du = dt * exchange
        v_new = vc + dt * ((gxt + gyt) + f[j, i] - exchange)
        u_new = uc + du
        u_out[j, i] = u_new
        v_out[j, i] = v_new
        rate += gamma * max(alpha - slope_norm, 0.0)
        rate_max = max(rate_max, rate)
        du_min = min(du_min, du)
        du_max = max(du_max, du)
        du_sum += du
        du_vol += du / (iex * iey)
        v_min = min(v_min, v_new)
        if not (np.isfinite(v_new) and np.isfinite(u_new)):
            bad += 1.0
    stats[j, 0] = rate_max
    stats[j, 1] = du_min
    stats[j, 2] = du_max
    stats[j, 3] = du_sum
    stats[j, 4] = v_min
    stats[j, 5] = bad
    stats[j, 6] = du_vol


@numba.njit(parallel=True, cache=True)
def _step_parallel(
    u, v, f, mask, inv_ext_x, inv_ext_y, inv_hx, inv_hy, alpha, beta, gamma, dt, transport, slope, u_out, v_out, stats
):
    for j in numba.prange(u.shape[0]):
        _row(
            j,
            u,
            v,
            f,
            mask,
            inv_ext_x,
            inv_ext_y,
            inv_hx,
            inv_hy,
            alpha,
            beta,
            gamma,
            dt,
            transport,
            slope,
            u_out,
            v_out,
            stats,
        )


@numba.njit(cache=True)
def _step_serial(
    u, v, f, mask, inv_ext_x, inv_ext_y, inv_hx, inv_hy, alpha, beta, gamma, dt, transport, slope, u_out, v_out, stats
):
    for j in range(u.shape[0]):
        _row(
            j,
            u,
            v,
            f,
            mask,
            inv_ext_x,
            inv_ext_y,
            inv_hx,
            inv_hy,
            alpha,
            beta,
            gamma,
            dt,
            transport,
            slope,
            u_out,
            v_out,
            stats,
        )
