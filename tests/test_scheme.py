"""The grid scheme defined once (siloheap.evolution.grid.scheme): its Jacobian is the derivative of its
rate, and a step of the evolution is its rate followed by its semi-implicit update.

The semi-discrete system is d(u, v)/dt = R(u, v) = (e v, G + f − e v), e = γ(α − |Du|)
(docs/stability.md §1); the update is v' = (v + Δt(G + f))/(1 + Δt e), u' = u + Δt e v'
(docs/method.md §5), which is, written with R,

    v' − v = Δt R_v / (1 + Δt e),        u' − u = Δt (R_u + e (v' − v)),

an algebraic identity that each step (the numpy twin, the compiled kernel, the stepper's)
must satisfy to round-off.
"""

import numpy as np
import pytest

import siloheap as sh
from siloheap.discretisations.grid import Grid
from siloheap.evolution.grid import kernels, scheme
from siloheap.evolution.grid.scheme import LINEARISED, SemiDiscrete
from siloheap.evolution.grid.stepper import GridStepper
from siloheap.evolution.mesh.stepper import MeshStepper
from siloheap.problem.options import SLOPES, TRANSPORTS

from .helpers import assert_jacobian_is_the_rate_derivative, smooth_state

MATERIAL = sh.Material(0.9, 1.3, 0.7)
SILOS = {
    "interval": (sh.Interval(1.0), 0.02),
    "square": (sh.Rectangle((1.0, 1.0)), 0.05),
    "disk": (sh.Disk(0.5), 0.05),
}


@pytest.mark.parametrize("silo", sorted(SILOS))
def test_jacobian_is_the_derivative_of_the_rate_on_asmooth_state(silo):
    """The Jacobian assembled from the pieces' partials equals central differences of the rate.

    Taylor: (R(x + εe_j) − R(x − εe_j))/2ε = ∂R/∂x_j + O(ε²) where R is smooth about x; on a smooth
    random state no branch of the Godunov maximum or of the upwind switch ties within ε (no node is
    near a kink). Required: relative 1e-6 of the largest entry (measured 2.7e-11 in 1D, 2.4e-10 on the
    square, 2.5e-10 on the disk, with ε = 1e-6). The exact identities hold to round-off (measured
    ≤ 3e-16 relative): wᵀJ = 0 (mass balance) and J(1, 0) = 0 (translation).
    """
    grid = Grid(*SILOS[silo])
    u, v, f = smooth_state(grid, seed=11)
    semi = SemiDiscrete(grid, MATERIAL, f)
    assert_jacobian_is_the_rate_derivative(semi, np.concatenate([u, v]))


def _random_state(grid, seed):
    rng = np.random.default_rng(seed)
    u = grid.from_nodes(rng.random(grid.n_active), fill=0.0)
    v = grid.from_nodes(0.3 * rng.random(grid.n_active), fill=0.0)
    f = grid.from_nodes(rng.random(grid.n_active) * (rng.random(grid.n_active) > 0.6), fill=0.0)
    return u, v, f


def _identity_error(semi, u, v, u_out, v_out, dt):
    """max |(u' − u, v' − v) − (Δt (R_u + e δv), Δt R_v/(1 + Δt e))| relative to the largest change."""
    g = semi.grid
    un, vn = g.to_nodes(u), g.to_nodes(v)
    ru, rv = semi.split(semi.rate_vector(np.concatenate([un, vn])))
    e = semi.exchange(un)
    dv = dt * rv / (1 + dt * e)
    du = dt * (ru + e * dv)
    got_du, got_dv = g.to_nodes(u_out) - un, g.to_nodes(v_out) - vn
    scale = max(np.abs(du).max(), np.abs(dv).max())
    return max(np.abs(got_du - du).max(), np.abs(got_dv - dv).max()) / scale


@pytest.mark.parametrize("silo", sorted(SILOS))
@pytest.mark.parametrize("transport", TRANSPORTS)
@pytest.mark.parametrize("slope", SLOPES)
def test_a_step_is_the_rate_and_the_semi_implicit_update(silo, transport, slope):
    """The numpy twin and the compiled step both equal the rate R followed by the update (the
    identity of the module docstring), for every variant, on random states of masked grids.

    Required: 1e-12 relative to the largest change (measured ≤ 3.2e-16 for the twin and ≤ 3.3e-16
    for the compiled kernel, whose floating-point reassociation differs). Inactive nodes are
    left unchanged.
    """
    grid = Grid(*SILOS[silo])
    u, v, f = _random_state(grid, seed=5)
    semi = SemiDiscrete(grid, MATERIAL, f, transport=transport, slope=slope)
    dt = 1e-3
    params = kernels.step_parameters(
        1 / grid.h, 1 / grid.h, MATERIAL.alpha, MATERIAL.beta, MATERIAL.gamma, dt,
        TRANSPORTS.index(transport), SLOPES.index(slope),
    )  # fmt: skip
    mask = grid.mask.astype(np.uint8)
    inactive = ~grid.mask
    for step in (scheme.step_numpy, kernels.numba_step(grid.shape)):
        u_out, v_out = np.full(grid.shape, np.nan), np.full(grid.shape, np.nan)
        stats = np.empty((grid.shape[0] + 1, kernels.N_STATS))
        step(u, v, f, mask, 1 / grid.extents[0], 1 / grid.extents[1], params, u_out, v_out, stats)
        assert _identity_error(semi, u, v, u_out, v_out, dt) < 1e-12
        assert np.array_equal(u_out[inactive], u[inactive]) and np.array_equal(v_out[inactive], v[inactive])


def test_the_stepper_linearises_its_own_step():
    """A grid stepper's linearisation is the rate of its own step (the identity above, to 1e-12;
    measured 3.3e-16 on the square) with the Jacobian of that rate; a scheme without a Jacobian
    (:data:`LINEARISED`) and the mesh stepper give none."""
    case = sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.2, 1.0)], h=0.05, material=MATERIAL)
    stepper = sh.Evolution(case).stepper
    assert isinstance(stepper, GridStepper)
    linear = stepper.linearisation()
    assert (linear.transport_kind, linear.slope_kind) in LINEARISED
    u, v, _ = _random_state(stepper.grid, seed=8)
    u_out, v_out = np.empty_like(u), np.empty_like(v)
    dt = 1e-3
    stepper.step(u, v, 0.0, dt, u_out, v_out)
    assert _identity_error(linear, u, v, u_out, v_out, dt) < 1e-12
    for scheme_, slope in (("node", "maxabs"), ("conservative", "maxabs"), ("node", "godunov")):
        options = case.evolution.replace(scheme=scheme_, slope=slope)
        assert sh.Evolution(case, options).stepper.linearisation() is None
    disk = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.0, 0.0], 0.3, 1.0)], h=0.2)
    mesh = sh.Evolution(disk, disk.evolution.replace(discretisation="mesh")).stepper
    assert isinstance(mesh, MeshStepper) and mesh.linearisation() is None
