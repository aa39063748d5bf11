"""The compiled step equals its numpy twin on random states, for every variant, in 1D and 2D,
serial and parallel, with the open spans given or computed; the spans are what they claim."""

import numpy as np
import pytest

from siloheap.evolution.grid import kernels, scheme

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
    for step in (scheme.step_numpy, kernels.numba_step(shape)):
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


def _annulus_mask(shape):
    """An annulus: rows through the hole have two open runs (their span is empty)."""
    ny, nx = shape
    y, x = np.mgrid[0:ny, 0:nx]
    r = np.hypot((x - nx / 2) / nx, (y - ny / 2) / ny)
    return ((r < 0.48) & (r > 0.2)).astype(np.uint8)


def _open_spans_numpy(mask):
    """Reference: [start, stop) of the columns whose node and four neighbours are active,
    empty (Nx − 1, Nx − 1) on the first and last rows and where those columns are not contiguous."""
    ny, nx = mask.shape
    spans = np.full((ny, 2), nx - 1)
    m = mask.astype(bool)
    for j in range(1, ny - 1):
        i = np.arange(1, nx - 1)
        open_ = m[j, i] & m[j, i - 1] & m[j, i + 1] & m[j + 1, i] & m[j - 1, i]
        cols = i[open_]
        if len(cols) and cols[-1] - cols[0] + 1 == len(cols):
            spans[j] = cols[0], cols[-1] + 1
    return spans


@pytest.mark.parametrize("shape", [(5, 2), (6, 3), (40, 50), (64, 47)])
@pytest.mark.parametrize("kind", ["full", "disk", "annulus", "random"])
def test_open_spans(shape, kind):
    u, v, f, mask, iex, iey = _random_state(shape, seed=1, masked=kind == "disk")
    if kind == "annulus":
        mask = _annulus_mask(shape)
    elif kind == "random":
        mask = (np.random.default_rng(2).random(shape) > 0.1).astype(np.uint8)
    np.testing.assert_array_equal(kernels.open_spans(mask), _open_spans_numpy(mask))


@pytest.mark.parametrize("shape", [(1, 2), (1, 3), (3, 2), (4, 3), (130, 140)])
@pytest.mark.parametrize("kind", ["full", "disk", "annulus", "empty rows"])
@pytest.mark.parametrize("transport", range(len(kernels.TRANSPORTS)))
def test_serial_and_parallel_with_spans_equal_numpy(shape, kind, transport):
    """Both compiled kernels with the stepper's precomputed spans, on thin grids, holes and
    rows without an active node (their minima are +inf and maxima −inf, as numpy's)."""
    u, v, f, mask, iex, iey = _random_state(shape, seed=11, masked=kind == "disk")
    if kind == "annulus" and shape[0] > 1:
        mask = _annulus_mask(shape)
    elif kind == "empty rows":
        mask = mask.copy()
        mask[: shape[0] // 3] = 0
    u, v, f = (np.where(mask, a, 0.0) for a in (u, v, f))
    params = kernels.step_parameters(10.0, 10.0, 0.9, 1.3, 0.7, 1e-3, transport, 0)
    outs = []
    runs = (
        scheme.step_numpy,
        lambda *a: kernels.step(1, *a, kernels.open_spans(mask)),
        lambda *a: kernels.step(2, *a, kernels.open_spans(mask)),
    )
    for step in runs:
        u_out, v_out = np.full(shape, np.nan), np.full(shape, np.nan)
        stats = np.full((shape[0] + 1, kernels.N_STATS), np.nan)
        step(u, v, f, mask, iex, iey, params, u_out, v_out, stats)
        outs.append((u_out, v_out, stats))
    for out in outs[1:]:
        for a, b in zip(out, outs[0]):
            np.testing.assert_allclose(a, b, rtol=ROUNDOFF, atol=ROUNDOFF)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy on ∞/∞ and ∞ − ∞
def test_non_finite_values_are_reported():
    """A NaN or an infinity in u or v, or an infinite source, makes NOT_FINITE 1 in the row and the grid,
    as in numpy (inside the open span, beside the edges and at them)."""
    shape = (40, 50)
    u, v, f, mask, iex, iey = _random_state(shape, seed=4, masked=False)
    params = kernels.step_parameters(10.0, 10.0, 0.9, 1.3, 0.7, 1e-3)
    cases = ((20, 25, v, np.nan), (0, 0, f, np.inf), (39, 30, u, np.nan), (12, 17, u, np.inf), (27, 0, u, -np.inf),
             (5, 33, v, -np.inf), (30, 49, v, np.inf))  # fmt: skip
    for j, i, array, value in cases:
        bad = {"u": u.copy(), "v": v.copy(), "f": f.copy()}
        name = "u" if array is u else "v" if array is v else "f"
        bad[name][j, i] = value
        for step in (scheme.step_numpy, kernels.numba_step(shape)):
            stats = np.empty((shape[0] + 1, kernels.N_STATS))
            step(bad["u"], bad["v"], bad["f"], mask, iex, iey, params, np.empty(shape), np.empty(shape), stats)
            assert stats[-1, kernels.NOT_FINITE] == 1.0 and stats[j, kernels.NOT_FINITE] == 1.0
            assert stats[(j + 10) % shape[0], kernels.NOT_FINITE] == 0.0


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy on ∞/∞ and ∞ − ∞
def test_non_finite_values_beside_walls_are_reported():
    """The same beside walls (the masked columns) and in rows across a hole, serial and parallel."""
    shape = (40, 50)
    u, v, f, _, iex, iey = _random_state(shape, seed=5, masked=False)
    mask = _annulus_mask(shape)
    u, v, f = (np.where(mask, a, 0.0) for a in (u, v, f))
    spans = kernels.open_spans(mask)
    m = mask.astype(bool)
    beside_wall = m & ~(np.roll(m, 1, 0) & np.roll(m, -1, 0) & np.roll(m, 1, 1) & np.roll(m, -1, 1))
    nodes = np.argwhere(beside_wall)
    params = kernels.step_parameters(10.0, 10.0, 0.9, 1.3, 0.7, 1e-3)
    runs = (
        scheme.step_numpy,
        lambda *a: kernels.step(1, *a, spans),
        lambda *a: kernels.step(2, *a, spans),
    )
    bad_values = [("u", np.inf), ("u", -np.inf), ("u", np.nan), ("v", np.nan), ("v", -np.inf), ("v", np.inf)]
    for (j, i), (name, value) in zip(nodes[:: len(nodes) // 6], bad_values):
        bad = {"u": u.copy(), "v": v.copy()}
        bad[name][j, i] = value
        for step in runs:
            stats = np.empty((shape[0] + 1, kernels.N_STATS))
            step(bad["u"], bad["v"], f, mask, iex, iey, params, np.empty(shape), np.empty(shape), stats)
            assert stats[-1, kernels.NOT_FINITE] == 1.0 and stats[j, kernels.NOT_FINITE] == 1.0
            assert stats[(j + 10) % shape[0], kernels.NOT_FINITE] == 0.0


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
