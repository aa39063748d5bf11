"""The compiled step equals its numpy twin on random states, for every variant, in 1D and 2D."""

import numpy as np
import pytest

from siloheap.solvers import kernels

ROUNDOFF = 1e-12


def _random_state(shape, seed, masked):
    rng = np.random.default_rng(seed)
    ny, nx = shape
    mask = np.ones(shape, dtype=bool)
    if masked:
        # A disk-like silo with a hole: faces towards inactive nodes are walls.
        y, x = np.mgrid[0:ny, 0:nx]
        r = np.hypot((x - nx / 2) / nx, (y - ny / 2) / max(ny, 1))
        mask = (r < 0.48) & (r > 0.1) if ny > 1 else rng.random(shape) > 0.2
    u = np.where(mask, rng.random(shape), 0.0)
    v = np.where(mask, rng.random(shape) * 0.1, 0.0)
    f = np.where(mask, rng.random(shape) * (rng.random(shape) > 0.7), 0.0)
    ext_x = np.full(nx, 0.1)
    ext_x[[0, -1]] = 0.05
    ext_y = np.full(ny, 0.1)
    if ny > 1:
        ext_y[[0, -1]] = 0.05
    else:
        ext_y[:] = 1.0
    return u, v, f, mask.astype(np.uint8), 1 / ext_x, 1 / ext_y


@pytest.mark.parametrize("shape", [(1, 57), (23, 31), (130, 140)])
@pytest.mark.parametrize("masked", [False, True])
@pytest.mark.parametrize("transport", range(len(kernels.TRANSPORTS)))
@pytest.mark.parametrize("slope", range(len(kernels.SLOPES)))
def test_numba_equals_numpy(shape, masked, transport, slope):
    u, v, f, mask, iex, iey = _random_state(shape, seed=sum(shape) + 7 * transport + slope, masked=masked)
    outs = []
    for step in (kernels.step_numpy, kernels.numba_step(shape)):
        u_out, v_out = np.full(shape, np.nan), np.full(shape, np.nan)
        stats = np.full((shape[0] + 1, kernels.N_STATS), np.nan)
        params = kernels.step_parameters(10.0, 10.0, 0.9, 1.3, 0.7, 1e-3, transport, slope)
        step(u, v, f, mask, iex, iey, params, u_out, v_out, stats)
        outs.append((u_out, v_out, stats))
    (u0, v0, s0), (u1, v1, s1) = outs
    np.testing.assert_allclose(u1, u0, rtol=ROUNDOFF, atol=ROUNDOFF)
    np.testing.assert_allclose(v1, v0, rtol=ROUNDOFF, atol=ROUNDOFF)
    np.testing.assert_allclose(s1, s0, rtol=ROUNDOFF, atol=ROUNDOFF)
    # Inactive nodes are left untouched.
    inactive = mask == 0
    assert np.all(u1[inactive] == u[inactive]) and np.all(v1[inactive] == v[inactive])


def test_parallel_kernel_is_used_on_large_grids():
    assert kernels.numba_step((1, 10**6)) is kernels._step_serial
    assert kernels.numba_step((1001, 1001)) is kernels._step_parallel


def test_conservative_step_conserves_mass_and_bound_keeps_v_positive():
    """Σ |cell| (u + v) grows by Δt Σ |cell| f exactly; with Δt · rate ≤ 1, v stays ≥ 0."""
    shape = (40, 50)
    u, v, f, mask, iex, iey = _random_state(shape, seed=3, masked=True)
    vol = np.outer(1 / iey, 1 / iex) * mask
    stats = np.empty((shape[0] + 1, kernels.N_STATS))
    u1, v1 = np.empty(shape), np.empty(shape)
    step = kernels.numba_step(shape)
    step(u, v, f, mask, iex, iey, kernels.step_parameters(10.0, 10.0, 1.0, 1.0, 1.0, 0.0), u1, v1, stats)
    total = kernels.StepStats(*stats[-1])
    rate = kernels.stability_rate(total.outflow_max, total.v_max, 10.0, 10.0, 2, 1.0, 1.0, 1.0)
    dt = 1.0 / rate
    step(u, v, f, mask, iex, iey, kernels.step_parameters(10.0, 10.0, 1.0, 1.0, 1.0, dt), u1, v1, stats)
    before, after = (vol * (u + v)).sum(), (vol * (u1 + v1)).sum()
    assert after - before == pytest.approx(dt * (vol * f).sum(), rel=1e-13)
    assert v1[mask == 1].min() >= -1e-15
