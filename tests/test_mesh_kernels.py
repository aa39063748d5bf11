"""The mesh evolution (docs/mesh-evolution.md): compiled step against its numpy twin, reduction to the
Cartesian step on a Courant triangulation, the slope's properties, mass balance and positivity on curved
and non-convex silos, moving inlets, and runs on the unit disk against the radial exact solution.

The relaxation loop here is the one of the evolution: Δt = SAFETY / rate, with the rate measured by the
previous step (the first from ``first_rate``), a step repeated with the smaller Δt when its own rate shows
Δt · rate > 1, and the stop when (max δu − min δu)/mean δu < tol.
"""

import numpy as np
import pytest

import siloheap as sh
from siloheap.discretisations.dual import DualMesh
from siloheap.discretisations.grid import Grid
from siloheap.discretisations.mesh import courant_triangulation, mesh_silo
from siloheap.evolution.grid import kernels, scheme
from siloheap.evolution.mesh import kernels as mesh_kernels
from siloheap.evolution.mesh.kernels import DualArrays, StepStats
from siloheap.evolution.mesh.stepper import MeshStepper
from siloheap.solutions.exact import similarity_radial
from siloheap.threads import PARALLEL_MIN_NODES, worth_threads

ROUNDOFF = 1e-12
#: The evolution's default fraction of the stability bound.
SAFETY = 0.4
TOL = 1e-3


def mesh_stepper(silo, h, source, material=None):
    """The mesh stepper of the case (silo, source, h, material: α = β = γ = 1 by default)."""
    return MeshStepper(sh.Case(silo=silo, source=source, h=h, material=material or sh.Material()))


def relax(stepper, tol=TOL, safety=SAFETY, t_max=200.0, max_steps=None, watch=None):
    """Run from the empty silo to the similarity criterion (or t_max); returns a dict of the final state.

    ``first_below`` is the first time the spread fell below TOL (also when ``tol`` is set lower to run
    on to t_max), None if it never did.
    """
    u, v = stepper.initial_state()
    u1, v1 = np.empty_like(u), np.empty_like(v)
    t, rate, steps, poured = 0.0, stepper.first_rate, 0, 0.0
    converged, first_below = False, None
    while t < t_max and not converged and (max_steps is None or steps < max_steps):
        while True:
            dt = safety / rate
            stats, _ = stepper.step(u, v, t, dt, u1, v1)
            now = stepper.stability_rate(stats)
            if dt * now <= 1.0:
                break
            rate = now
        poured += dt * stepper.mass_rate(t)
        u, u1, v, v1 = u1, u, v1, v
        t += dt
        steps += 1
        rate = now if now > 0 else rate
        spread = (stats.du_max - stats.du_min) / (stats.du_sum / stepper.n_active)
        converged = spread < tol
        if first_below is None and spread < TOL:
            first_below = t
        if watch is not None:
            watch(stepper, u, v, t, poured, stats)
    return {
        "u": u,
        "v": v,
        "t": t,
        "dt": dt,
        "steps": steps,
        "poured": poured,
        "converged": converged,
        "first_below": first_below,
        "stats": stats,
    }


# -- the compiled step against its twin ---------------------------------------------------------------


def _courant_dual(size=(1.0, 0.5), h=0.05):
    grid = Grid(sh.Rectangle(size), h)
    return grid, DualMesh(*courant_triangulation(grid))


MESHES = {
    "disk": lambda: DualMesh.from_mesh(mesh_silo(sh.Disk(1.0), 0.1)),
    "courant": lambda: _courant_dual()[1],
    "polygon": lambda: DualMesh.from_mesh(mesh_silo(sh.Polygon([[0, 0], [1, 0], [1, 1], [0.5, 0.4], [0, 1]]), 0.05)),
    "annulus_parallel": lambda: DualMesh.from_mesh(mesh_silo(sh.Annulus(1.0, 0.35), 0.01)),
}


def _random_state(dual, seed):
    """A heap with mesh-scale noise: random slopes and signs on every edge, v > 0, f on 30 % of nodes."""
    rng = np.random.default_rng(seed)
    n = dual.n_nodes
    r = np.linalg.norm(dual.points - dual.points.mean(axis=0), axis=1)
    u = 0.5 * (r.max() - r) + 0.05 * rng.random(n)
    v = 0.1 * rng.random(n)
    f = rng.random(n) * (rng.random(n) > 0.7)
    return u, v, f


@pytest.mark.parametrize("name", MESHES)
def test_numba_equals_numpy(name):
    """The compiled step (serial below PARALLEL_MIN_NODES, parallel above: the annulus has 3.2·10⁴
    nodes) gives the numpy twin's u, v and statistics to round-off: it sums each node's ring in another
    order, with reassociation and contraction (measured: ≤ 6e-17 in u and v, values ~0.5, ≤ 5e-16
    relative in the statistics)."""
    dual = MESHES[name]()
    arrays = DualArrays.from_dual(dual)
    n = dual.n_nodes
    step = mesh_kernels.numba_step(n)
    assert (step is mesh_kernels._step_parallel) == (n >= PARALLEL_MIN_NODES)
    u, v, f = _random_state(dual, seed=n)
    outs = []
    for kernel in (mesh_kernels.step_numpy, step):
        u_out, v_out, stats = np.full(n, np.nan), np.full(n, np.nan), np.full(mesh_kernels.N_STATS, np.nan)
        kernel(u, v, f, arrays, 0.9, 1.3, 0.7, 1e-3, u_out, v_out, stats)
        outs.append((u_out, v_out, stats))
    (u0, v0, s0), (u1, v1, s1) = outs
    np.testing.assert_allclose(u1, u0, rtol=ROUNDOFF, atol=ROUNDOFF)
    np.testing.assert_allclose(v1, v0, rtol=ROUNDOFF, atol=ROUNDOFF)
    np.testing.assert_allclose(s1, s0, rtol=ROUNDOFF, atol=ROUNDOFF)
    assert s0[mesh_kernels.STATS.index("not_finite")] == 0


@pytest.mark.parametrize("name", ["disk", "courant", "polygon"])
def test_rings_hold_the_dual_meshs_slots_and_sectors(name):
    """The compiled step's layout (evolution/mesh/layout.py) is the DualMesh in another order: a
    permutation of the nodes; at each node the same slots (neighbour, T, 1/length); and each sector
    (i; j → k) of the DualMesh — merged ones included (the Courant mesh's quadrants) — is a pair of
    consecutive slots of i's ring (the last and the first for the closing one), the later slot carrying
    the sector's cosine and 1/(1 − c²); no other pair carries one."""
    from siloheap.evolution.mesh.layout import COSINE, INV_LENGTH, INV_SINE2, TRANS, rings

    dual = MESHES[name]()
    ring = rings(dual)
    n = dual.n_nodes
    order = ring.order
    assert np.array_equal(np.sort(order), np.arange(n))
    owner = np.repeat(np.arange(n), np.diff(dual.slot_ptr))
    slots = {(i, j): (t, w) for i, j, t, w in zip(owner, dual.slot_node, dual.slot_trans, dual.slot_inv_length)}
    sectors = {}
    for s in np.flatnonzero(dual.slot_partner >= 0):
        sectors[(owner[s], dual.slot_node[s], dual.slot_node[dual.slot_partner[s]])] = dual.slot_cosine[s]
    ring_slots, ring_sectors = {}, {}
    for m in range(n):
        i = order[m]
        lo, hi = ring.ptr[m], ring.ptr[m + 1]
        neighbours = order[ring.node[lo:hi]]
        for k in range(hi - lo):
            s = lo + k
            ring_slots[(i, neighbours[k])] = (ring.coef[s, TRANS], ring.coef[s, INV_LENGTH])
            if ring.coef[s, INV_SINE2] > 0:
                c = ring.coef[s, COSINE]
                assert ring.coef[s, INV_SINE2] == 1.0 / (1.0 - c * c)
                ring_sectors[(i, neighbours[k - 1], neighbours[k])] = c
            else:
                assert ring.coef[s, COSINE] == 0.0
    assert ring_slots == slots
    assert ring_sectors == sectors
    np.testing.assert_array_equal(ring.volume, dual.volume[order])


def test_compiled_disk_run_is_the_numpy_run():
    """The unit disk with the central ball (h = 0.05) run to similarity with the compiled step and with
    the numpy twin — the mesh step's reference arithmetic, node by node in the mesh's order, which the
    compiled step before the ring layout matched bit for bit: the same number of steps, the same stopping
    time to 1e-12 relative, U and V to 1e-12 of their maxima (measured: 1543 steps both, t = 16.87 to
    1e-15 relative, u to 1e-15 and v to 5e-14 of their maxima). The compiled step sums in another order,
    so bit identity is not expected."""
    case = sh.Case(silo=DISK, source=CENTRAL_BALL, h=0.05, material=sh.Material())
    runs = [relax(MeshStepper(case, case.evolution.replace(backend=backend))) for backend in ("numba", "numpy")]
    compiled, reference = runs
    assert compiled["converged"] and reference["converged"]
    assert compiled["steps"] == reference["steps"]
    assert compiled["t"] == pytest.approx(reference["t"], rel=1e-12)
    for layer in ("u", "v"):
        scale = np.abs(reference[layer]).max()
        assert np.abs(compiled[layer] - reference[layer]).max() <= 1e-12 * scale


def test_statistics_are_the_cartesian_kernels():
    """The step reports the same named statistics as the Cartesian kernel, in the same order."""
    assert StepStats._fields == kernels.STATS == mesh_kernels.STATS


def test_a_non_finite_value_is_reported():
    """A NaN in u makes not_finite = 1 in both kernels."""
    dual = MESHES["disk"]()
    arrays = DualArrays.from_dual(dual)
    u, v, f = _random_state(dual, seed=1)
    u[17] = np.nan
    for kernel in (mesh_kernels.step_numpy, mesh_kernels.numba_step(dual.n_nodes)):
        stats = np.empty(mesh_kernels.N_STATS)
        kernel(u, v, f, arrays, 1.0, 1.0, 1.0, 1e-3, np.empty_like(u), np.empty_like(v), stats)
        assert stats[mesh_kernels.STATS.index("not_finite")] == 1


# -- the Courant triangulation gives the Cartesian step -------------------------------------------------


def _cartesian_and_mesh_steps(grid, dual, u, v, f, dt, volume):
    """One Cartesian step (scheme.step_numpy, conservative Godunov) and one mesh step, as node arrays."""
    shape = grid.shape
    params = kernels.step_parameters(1 / grid.h, 1 / grid.h, 0.9, 1.3, 0.7, dt)
    cu, cv = np.empty(shape), np.empty(shape)
    cstats = np.empty((shape[0] + 1, kernels.N_STATS))
    inv_ext = [1.0 / e for e in grid.extents]
    mask = grid.mask.astype(np.uint8)
    scheme.step_numpy(
        u.reshape(shape), v.reshape(shape), f.reshape(shape), mask, inv_ext[0], inv_ext[1], params, cu, cv, cstats
    )
    arrays = DualArrays.from_dual(dual, volume=volume)
    mu, mv, mstats = np.empty_like(u), np.empty_like(v), np.empty(mesh_kernels.N_STATS)
    mesh_kernels.step_numpy(u, v, f, arrays, 0.9, 1.3, 0.7, dt, mu, mv, mstats)
    return (cu.ravel(), cv.ravel(), cstats[-1]), (mu, mv, mstats)


def test_courant_mesh_step_is_the_cartesian_step():
    """On the Courant triangulation of a rectangle grid, given the grid's control volumes, the mesh step
    is the Cartesian conservative Godunov step at every node: the transmissibilities are the five-point
    face coefficients (test_dual) and the merged sectors the four quadrants, so G and |Du| are the same
    sums; they differ only in the order of the operations (measured: 4e-17 in u and v, values ~0.1)."""
    grid, dual = _courant_dual()
    u, v, f = _random_state(dual, seed=5)
    volume = grid.to_nodes(grid.volume)
    (cu, cv, cs), (mu, mv, ms) = _cartesian_and_mesh_steps(grid, dual, u, v, f, 1e-3, volume)
    np.testing.assert_allclose(mu, cu, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(mv, cv, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(ms, cs, rtol=1e-12, atol=1e-15)


def test_courant_mesh_step_with_its_own_volumes_differs_only_at_the_corners():
    """With the median-dual volumes (the mesh's own) the step is the Cartesian one except at the four
    corners, where |C| = h²/3 or h²/6 instead of h²/4: there the flux and source terms |C_i| (v⁺(1 + Δt e) − v)
    — the same mass per step — agree instead."""
    grid, dual = _courant_dual()
    u, v, f = _random_state(dual, seed=6)
    dt = 1e-3
    (cu, cv, _), (mu, mv, _) = _cartesian_and_mesh_steps(grid, dual, u, v, f, dt, dual.volume)
    corner = np.abs(dual.volume - grid.to_nodes(grid.volume)) > 1e-12
    assert corner.sum() == 4
    np.testing.assert_allclose(mu[~corner], cu[~corner], rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(mv[~corner], cv[~corner], rtol=1e-14, atol=1e-15)
    assert np.all(np.abs(mv[corner] - cv[corner]) > 1e-6)
    e = (mu - u) / (dt * mv)  # the exchange rate, the same in both (the slope does not see volumes)
    np.testing.assert_allclose(e[corner], ((cu - u) / (dt * cv))[corner], rtol=1e-12)
    mesh_gain = dual.volume * (mv * (1 + dt * e) - v - dt * f)
    grid_gain = grid.to_nodes(grid.volume) * (cv * (1 + dt * e) - v - dt * f)
    np.testing.assert_allclose(mesh_gain[corner], grid_gain[corner], rtol=1e-10)


# -- the slope ------------------------------------------------------------------------------------------


def _rouy_tourin(u, h):
    """max(D⁻u, −D⁺u, 0) per direction, combined as √(gx² + gy²), walls as zero differences (Ny, Nx)."""
    g2 = np.zeros_like(u)
    for axis in (0, 1):
        d = np.diff(u, axis=axis) / h
        pad = [(0, 0), (0, 0)]
        pad[axis] = (1, 0)
        minus = np.pad(d, pad)  # D⁻u, 0 at the first wall
        pad[axis] = (0, 1)
        plus = np.pad(d, pad)
        g = np.maximum(np.maximum(minus, -plus), 0.0)
        g2 += g * g
    return np.sqrt(g2)


def test_slope_on_a_courant_mesh_is_godunovs():
    """On a Courant triangulation the sector slope equals the Godunov/Rouy–Tourin slope of the grid."""
    grid, dual = _courant_dual()
    u, _, _ = _random_state(dual, seed=7)
    slope = mesh_kernels.slope_numpy(u, DualArrays.from_dual(dual))
    np.testing.assert_allclose(slope, _rouy_tourin(u.reshape(grid.shape), grid.h).ravel(), rtol=1e-13, atol=1e-14)


def test_slope_is_exact_for_linear_heaps():
    """For u = a·x on a Triangle mesh the descent direction −a lies in one sector of every interior node,
    whose P1 interpolant is exact: |Du| = |a| to round-off; at a wall node the sectors see only the
    directions into the silo, so |Du| ≤ |a|, and < |a| where −a points out of the silo."""
    dual = DualMesh.from_mesh(mesh_silo(sh.Ellipse((1.0, 0.5)), 0.05))
    a = np.array([0.3, -0.4])
    slope = mesh_kernels.slope_numpy(dual.points @ a, DualArrays.from_dual(dual))
    np.testing.assert_allclose(slope[~dual.wall_node], 0.5, rtol=1e-12)
    assert slope[dual.wall_node].max() <= 0.5 * (1 + 1e-12)
    outward = dual.points @ -a > 0.5 * np.abs(dual.points @ -a).max()
    assert np.all(slope[dual.wall_node & outward] < 0.5)


def test_slope_is_monotone_and_lipschitz():
    """|Du|_i does not decrease when u_i rises and does not increase when a neighbour rises (monotone
    upwind), and rises at most A δ when u_i rises by δ, A = max |∇φ_i| (the Hamilton–Jacobi rate)."""
    dual = DualMesh.from_mesh(mesh_silo(sh.Annulus(1.0, 0.35), 0.1))
    arrays = DualArrays.from_dual(dual)
    u, _, _ = _random_state(dual, seed=8)
    base = mesh_kernels.slope_numpy(u, arrays)
    delta = 1e-3
    for k in range(0, dual.n_nodes, 7):
        raised = u.copy()
        raised[k] += delta
        slope = mesh_kernels.slope_numpy(raised, arrays)
        neighbours = dual.slot_node[dual.slot_ptr[k] : dual.slot_ptr[k + 1]]
        assert base[k] - 1e-14 <= slope[k] <= base[k] + dual.inv_altitude[k] * delta * (1 + 1e-9)
        assert np.all(slope[neighbours] <= base[neighbours] + 1e-14)


# -- mass, positivity, sources --------------------------------------------------------------------------

SHAPES = {
    "disk": (sh.Disk(1.0, (0.2, 0.1)), [sh.Ball([0.5, 0.1], 0.15, 2.0)]),
    "annulus": (sh.Annulus(1.0, 0.35), [sh.Ball([0.0, 0.65], 0.15, 1.0)]),
    "ellipse": (sh.Ellipse((1.0, 0.5)), [sh.Box([-0.6, -0.1], [-0.3, 0.1], 1.0), sh.Uniform(0.05)]),
    "polygon": (sh.Polygon([[0, 0], [1, 0], [1, 1], [0.5, 0.4], [0, 1]]), [sh.Ball([0.2, 0.2], 0.1, 1.0)]),
}


class Balance:
    """Records |mass − poured| / poured and the smallest v / max v over the steps."""

    def __init__(self):
        self.balance = 0.0
        self.v_ratio = np.inf

    def __call__(self, stepper, u, v, t, poured, stats):
        self.balance = max(self.balance, abs(stepper.mass(u, v) - poured) / poured)
        self.v_ratio = min(self.v_ratio, stats.v_min / max(stats.v_max, 1e-300))


@pytest.mark.parametrize("name", SHAPES)
@pytest.mark.parametrize("material", [sh.Material(1, 1, 1), sh.Material(0.6, 1.7, 2.5)])
def test_mass_balance_and_positivity_at_the_bound(name, material):
    """400 steps from the empty silo at Δt = 1/rate (safety 1: the positivity bound itself):
    Σ|C_i|(u + v) = poured mass at every step to 1e-12 relative (measured ≤ 1.6e-15), v ≥ 0 (measured:
    min v exactly 0 where no grain has arrived yet; under the ellipse's uniform rain 0.05 max v), and
    the mass rate is ∫_{Ω_h} f, the load vector's sum."""
    silo, terms = SHAPES[name]
    stepper = mesh_stepper(silo, 0.05, terms, material)
    watch = Balance()
    run = relax(stepper, safety=1.0, max_steps=400, watch=watch)
    assert run["steps"] == 400
    assert watch.balance < 1e-12
    assert watch.v_ratio >= 0.0
    load = sum(term.load(stepper.mesh, silo) for term in stepper.source)
    assert stepper.mass_rate(0.0) == pytest.approx(load.sum(), rel=1e-14)
    np.testing.assert_allclose(stepper.volume * stepper.source_rate(0.0), load, rtol=1e-13, atol=1e-16)


def test_uniform_rain_gives_the_same_rate_everywhere():
    """A uniform rain f = 0.3 loads ∫ 0.3 φ_i = 0.3 |C_i|: the rate is 0.3 at every node, exactly the
    control-volume mean, so the silo fills flat: no transport, v_t = f − γα v, v = 0.3 (1 − e^{−t}) →
    V = c/(γα) = 0.3 at t = 30 (e^{−30} = 1e-13), and δu is uniform. (The spread criterion alone would
    stop this run after its first step, which is already uniform.)"""
    stepper = mesh_stepper(sh.Annulus(1.0, 0.35), 0.1, [sh.Uniform(0.3)])
    np.testing.assert_allclose(stepper.source_rate(0.0), 0.3, rtol=1e-13)
    run = relax(stepper, tol=-1.0, t_max=30.0)
    np.testing.assert_allclose(run["v"], 0.3, rtol=1e-9)
    np.testing.assert_allclose(run["u"], run["u"].mean(), rtol=1e-12)
    stats = run["stats"]
    assert stats.du_max - stats.du_min < 1e-12 * stats.du_max


def test_moving_inlet_is_reintegrated_every_step():
    """A ball moving across the disk: the load is re-integrated at each step on the triangles its path can
    reach; the centre of mass of the rate follows the path, its total stays I π r² (to the load
    quadrature, 2e-4 measured at h = 0.05), and mass = poured to round-off."""
    ball = sh.Ball(None, 0.15, 1.0, path=[[0.0, -0.4, 0.0], [1.0, 0.4, 0.0]])
    stepper = mesh_stepper(sh.Disk(1.0), 0.05, [ball])
    assert not stepper.static
    for t, x in ((0.0, -0.4), (0.5, 0.0), (1.0, 0.4), (3.0, 0.4)):
        rate = stepper.source_rate(t)
        mass = stepper.volume * rate
        centre = mass @ stepper.points / mass.sum()
        np.testing.assert_allclose(centre, [x, 0.0], atol=2e-3)
        assert stepper.mass_rate(t) == pytest.approx(np.pi * 0.15**2, rel=1e-3)
    watch = Balance()
    run = relax(stepper, t_max=1.0, watch=watch)
    assert run["t"] >= 1.0 and watch.balance < 1e-12 and watch.v_ratio >= 0


def test_time_dependent_function_source():
    """f(x, t) = (1 + t)(1 + x): its load at time t is integrated at that time; the mass rate is
    (1 + t) ∫_{Ω_h} (1 + x) = (1 + t)(|Ω_h| + ∫ x), exact for the linear integrand."""
    term = sh.Function(lambda x, t: (1.0 + t) * (1.0 + x[:, 0]), time_dependent=True)
    stepper = mesh_stepper(sh.Disk(0.5), 0.1, [term])
    first_moment = stepper.volume @ stepper.points[:, 0]  # ∫ x = Σ |C_i| x_i for P1 (lumped, exact)
    for t in (0.0, 0.5, 2.0):
        assert stepper.mass_rate(t) == pytest.approx((1 + t) * (stepper.area + first_moment), rel=1e-12)


def test_stepper_from_a_case_and_its_errors():
    """A case gives the silo, h, source and material, its options the backend; a 1D silo, the paper's
    variants, a missing source and a bad backend are refused with a message naming the key."""
    case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0, 0], 0.3, 1.0)], h=0.1, material=sh.Material(1, 2, 3))
    stepper = MeshStepper(case, case.evolution)
    assert stepper.name == "mesh" and MeshStepper.suits(case)
    assert stepper.material == case.material and stepper.h == 0.1
    assert stepper.shape == (stepper.n_active,) and stepper.points.shape == (stepper.n_active, 2)
    assert stepper.area == pytest.approx(stepper.volume.sum(), rel=1e-14)
    u, v = stepper.initial_state()
    assert stepper.mass(u, v) == 0 and u.shape == stepper.shape
    assert stepper.first_rate == pytest.approx(2.0 * stepper.inv_altitude)
    assert MeshStepper(case, case.evolution.replace(backend="numpy")).policy is None
    with pytest.raises(sh.CaseError, match="2D silo"):
        MeshStepper(sh.Case(silo=sh.Interval(1.0), source=[sh.Uniform(1.0)], h=0.1))
    with pytest.raises(sh.CaseError, match="discretisation"):
        MeshStepper(case, sh.EvolutionOptions(slope="maxabs"))
    with pytest.raises(sh.CaseError, match="source"):
        MeshStepper(case.replace(source=[]))
    with pytest.raises(sh.CaseError, match="backend"):
        MeshStepper(case, case.evolution.replace(backend="fortran"))


# -- the disk: stopping times and errors against the radial exact solution -----------------------------

DISK = sh.Disk(1.0)
CENTRAL_BALL = [sh.Ball([0.0, 0.0], 0.3, 1.0)]
DISK_H = [0.05, 0.025, 0.0125]
_RUNS = {}


def disk_run(h, t_end=None, source=CENTRAL_BALL):
    """The run on the unit disk, by default with the central ball r = 0.3, intensity 1, α = β = γ = 1
    (c = 0.09), to the similarity criterion (or to t_end), and its errors against the radial exact
    solution at every node, wall nodes included (cached)."""
    key = (h, t_end, tuple(term.intensity for term in source))
    if key not in _RUNS:
        stepper = mesh_stepper(DISK, h, source)
        run = relax(stepper) if t_end is None else relax(stepper, tol=-1.0, t_max=t_end)
        r = np.linalg.norm(stepper.points, axis=1)
        U, V, c = similarity_radial(stepper.source, 1.0, np.zeros(2), stepper.material, r)
        u = run["u"] - run["u"].min()
        stats = run["stats"]
        run.update(
            stepper=stepper,
            c=c,
            u_err=np.abs(u - U).max(),
            v_err=np.abs(run["v"] - V).max(),
            v_wall_err=np.abs(run["v"] - V)[stepper.dual.wall_node].max(),
            growth=stats.du_volume / (run["dt"] * stepper.area),
            spread=(stats.du_max - stats.du_min) / (stats.du_sum / stepper.n_active),
        )
        _RUNS[key] = run
    return _RUNS[key]


@pytest.mark.parametrize("h", [DISK_H[0], DISK_H[1], pytest.param(DISK_H[2], marks=pytest.mark.slow)])
def test_disk_runs_stop_within_one_and_a_half_times_the_coarsest(h):
    """Unit disk, central ball: the run stops (tol 1e-3) within 1.5× of the coarsest run's time, mass
    conserved to round-off, v ≥ 0, and the growth rate Σ|C_i| δu / (Δt |Ω_h|) at the stop is the mean
    intensity c_h = ∫ f / |Ω_h| of the meshed silo. Measured t_stop = 16.9, 18.1, 22.6 at h = 0.05, 0.025,
    0.0125 (on the masked grid 24.3, 27.6, 52.4): it still grows, because the last decade of the spread
    is carried by waves along the wall that the continuum does not damp — from angular order 18 on they
    grow (docs/stability.md §6) — and that the scheme damps less as h falls."""
    run = disk_run(h)
    coarse = disk_run(DISK_H[0])
    assert run["converged"]
    assert run["t"] <= 1.5 * coarse["t"]
    stepper = run["stepper"]
    assert abs(stepper.mass(run["u"], run["v"]) - run["poured"]) < 1e-12 * run["poured"]
    assert run["v"].min() >= 0
    assert run["growth"] == pytest.approx(stepper.mass_rate(0.0) / stepper.area, rel=TOL)


def test_disk_errors_halve_with_h():
    """The default suite's share of the order test below: from h = 0.05 to 0.025 the errors against the
    radial exact solution, walls included, fall by 1.92 (U) and 1.86 (V) (measured; order 0.94, 0.89);
    at the walls V stays 60 times more accurate."""
    coarse, fine = disk_run(DISK_H[0]), disk_run(DISK_H[1])
    assert coarse["u_err"] / fine["u_err"] >= 1.8 and coarse["v_err"] / fine["v_err"] >= 1.8
    assert fine["v_wall_err"] < fine["v_err"] / 20


@pytest.mark.slow
def test_disk_errors_fall_at_first_order():
    """‖U − (u − min u)‖∞ and ‖V − v‖∞ over all nodes, walls included, against the radial exact solution
    (U, V from the flux ψ_r = −(M(r)/(2π) − c r²/2)/(βr), c = 0.09), h = 0.05, 0.025, 0.0125: U at order
    ≥ 0.9 (measured 0.96 fitted: 2.5e-3, 1.3e-3, 6.6e-4, largest at the summit); V at order ≥ 0.9 between
    the two finest meshes and fitted over all three (measured 0.88 then 0.92, fitted 0.902: 1.8e-2,
    9.7e-3, 5.1e-3, largest over the source; the same to three digits with tol = 1e-4, so the stopping
    tolerance is not the floor). At the walls V is 60 times more accurate (2.9e-4, 1.5e-4, 8.8e-5)."""
    runs = [disk_run(h) for h in DISK_H]
    logh = np.log(DISK_H)
    u_err = np.array([r["u_err"] for r in runs])
    v_err = np.array([r["v_err"] for r in runs])
    order_u = np.polyfit(logh, np.log(u_err), 1)[0]
    order_v = np.polyfit(logh, np.log(v_err), 1)[0]
    assert order_u >= 0.9 and order_v >= 0.9
    assert np.log(v_err[1] / v_err[2]) / np.log(2) >= 0.9
    assert u_err[-1] < 1e-3 and v_err[-1] < 6e-3
    assert all(r["v_wall_err"] < r["v_err"] / 20 for r in runs)


@pytest.mark.slow
def test_cylinder_at_h_00625_does_not_settle_as_the_continuum_predicts():
    """At c = 0.09 the continuum's similarity state is unstable from angular order 18 on
    (docs/stability.md §6); the mesh scheme damps those orders by about κhω², less as h falls. At
    h = 0.00625 (9.8·10⁴ nodes) its slowest modes decay at about 0.02 (measured: the Jacobian's
    m = 30, 40 pairs at −0.025, −0.022): the spread falls to 3e-3 by t = 20 and is still above tol at
    t = 40 (measured 2.1e-3 – 3.6e-3 from t = 20 to 58), where at h = 0.0125 it stops at 22.6."""
    from siloheap.stability.continuum import continuum_stability

    case = sh.Case(silo=DISK, source=CENTRAL_BALL, h=0.00625)
    assert continuum_stability(case, orders=(30, 40)).unstable_orders == [30, 40]
    run = disk_run(0.00625, t_end=40.0)
    assert run["first_below"] is None and run["spread"] > TOL


#: f = 0.2 on the central ball (c = 0.018): stable at every angular order up to 100 in the continuum
#: (docs/stability.md §6).
GENTLE_BALL = [sh.Ball([0.0, 0.0], 0.3, 0.2)]


@pytest.mark.parametrize(
    "h", [0.05, 0.025, pytest.param(0.0125, marks=pytest.mark.slow), pytest.param(0.00625, marks=pytest.mark.slow)]
)
def test_stable_cylinder_stops_at_the_same_time_on_every_mesh(h):
    """Where the continuum is stable the stopping time does not grow as h falls: measured t_stop = 29.2,
    30.2, 30.5, 30.7 at h = 0.05, 0.025, 0.0125, 0.00625 (the issue's bound: 1.5× the coarsest). The
    errors against the radial exact solution, walls included, fall at first order: U 2.5e-3, 1.3e-3,
    6.6e-4, 3.2e-4 (orders 0.99, 0.95, 1.04), V 3.6e-3, 1.9e-3, 1.0e-3, 5.2e-4 (0.89, 0.92, 0.97).
    Mass conserved, v ≥ 0."""
    run, coarse = disk_run(h, source=GENTLE_BALL), disk_run(0.05, source=GENTLE_BALL)
    assert run["converged"] and run["t"] <= 1.5 * coarse["t"]
    stepper = run["stepper"]
    assert abs(stepper.mass(run["u"], run["v"]) - run["poured"]) < 1e-12 * run["poured"]
    assert run["v"].min() >= 0
    if h < 0.05:
        finer = 0.05 / h
        assert coarse["u_err"] / run["u_err"] >= finer**0.9 and coarse["v_err"] / run["v_err"] >= finer**0.85


@pytest.mark.slow
def test_disk_profile_at_h_00625_keeps_converging():
    """At t = 40 the errors against the radial exact solution at h = 0.00625 are those of a first-order
    scheme next to h = 0.0125 at the same time (measured U 3.2e-4, V 2.6e-3 against 6.6e-4 and 5.1e-3:
    orders 1.04 and 0.96), although the spread has not reached tol; mass is conserved and v ≥ 0. (At
    the walls V's error, 1.5e-4, is twice that at h = 0.0125: the stalled oscillation sits there.)"""
    run = disk_run(0.00625, t_end=40.0)
    coarse = disk_run(0.0125, t_end=40.0)
    assert np.log2(coarse["u_err"] / run["u_err"]) >= 0.9
    assert np.log2(coarse["v_err"] / run["v_err"]) >= 0.9
    stepper = run["stepper"]
    assert abs(stepper.mass(run["u"], run["v"]) - run["poured"]) < 1e-12 * run["poured"]
    assert run["v"].min() >= 0


def test_serial_and_parallel_mesh_steps_are_the_same_bits():
    """The thread policy may switch at any step (docs/performance.md §1): on a mesh above
    PARALLEL_MIN_NODES the serial and the two-thread step give the same u, v and statistics to the
    last bit, and so do whole runs with threads = 1 and threads = 2."""
    case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.2, 0.1], 0.3, 1.0)], h=0.0125)
    stepper = MeshStepper(case)
    n = stepper.n_active
    assert worth_threads(n, n) and stepper.policy.parallel
    u, v, f = _random_state(stepper.dual, seed=3)
    outs = []
    for threads in (1, 2):
        u_out, v_out, stats = np.empty(n), np.empty(n), np.empty(mesh_kernels.N_STATS)
        mesh_kernels.step(threads, u, v, f, stepper.arrays, 1.0, 1.0, 1.0, 1e-3, u_out, v_out, stats)
        outs.append((u_out, v_out, stats))
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)
    runs = [
        sh.evolve(case.replace(evolution=sh.EvolutionOptions(threads=threads, max_steps=150))) for threads in (1, 2)
    ]
    np.testing.assert_array_equal(runs[0].u, runs[1].u)
    np.testing.assert_array_equal(runs[0].v, runs[1].v)
    assert runs[0].spread == runs[1].spread
