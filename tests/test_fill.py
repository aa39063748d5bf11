r"""``siloheap fill``: the silo filled until the heap first touches the top (docs/units.md §3).

The formulas (siloheap.analyses.fill): u(x, t) = U(x) − mean U − ∫V/|Ω| + c t, so the heap's
free surface u + v touches a top T = H + tan θ · d where g = U + V − tan θ · d is largest (U
alone within h of a point inlet in 2D), after t = S/F with the stored volume
S = |Ω| H + tan θ ∫d − A and the air A = ∫(tan θ d − U − V + max g) ≥ 0.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, optimize

import siloheap as sh
from siloheap.analyses.fill import fill
from siloheap.solutions.exact import example2

ROOT = Path(__file__).resolve().parents[1]
#: A small intensity: the rolling layer V ∝ f is then thin beside the heap (U does not depend on f).
SMALL = 1e-3


@pytest.mark.parametrize("roof, tan_theta", [(None, 0.0), ("10 deg", math.tan(math.radians(10)))])
def test_the_cone_limit_of_a_central_point_inlet(roof, tan_theta):
    """Example 2 (a point at the centre of a disk) as ℓ = β/γ → 0: the cone of slope α.

    The standing heap becomes U = α(R − r): the air above it up to a flat top is the cylinder
    of the cone's height minus the cone, ∫(max U − U) = (2/3)πR³α (not πR²·R tan φ/3, the
    cone itself), and under a conical roof of slope tan θ < α, (2/3)πR³(α − tan θ). The
    rolling layer ∫V = F/(γα) + 2FR/(3αβ) (Example 2's V integrated by hand) is thin beside
    the heap when the feed falls with ℓ (F = ℓ²γR²: ∫V ∝ ℓ); the air A = ∫(T − u − v) then
    tends to the cone's, the error falling like ℓ/R (measured 2.7 ℓ/R flat, 4.2 ℓ/R roofed).
    """
    R, alpha = 1.0, 0.5
    errors, ells = [], [1e-2, 1e-3, 1e-4]
    for ell in ells:
        F = ell**2
        case = sh.Case(silo=sh.Disk(R), source=[sh.Point([0.0, 0.0], F)], h=0.1,
                       material=sh.Material(alpha=alpha, beta=ell, gamma=1.0))
        result = fill(case, 2.0, roof_angle=roof)
        assert result.method == "exact"
        assert result.rolling_volume == pytest.approx(F / alpha + 2 * F * R / (3 * alpha * ell), rel=1e-12)
        cone = 2 / 3 * math.pi * R**3 * (alpha - tan_theta)
        errors.append(abs(result.air_volume / cone - 1))
        assert errors[-1] < 5 * ell / R
        geometric = math.pi * R**2 * 2.0 + tan_theta * math.pi * R**3 / 3
        assert result.geometric_volume == pytest.approx(geometric, rel=1e-12)
        assert result.touch_point == [0.0, 0.0]
    order = np.polyfit(np.log(ells), np.log(errors), 1)[0]
    assert 0.95 < order < 1.05


@pytest.mark.parametrize("F", [SMALL, 0.05])
def test_the_radial_exact_solution_for_a_finite_rolling_length(F):
    """Example 2 at ℓ = 0.1: the air ∫(max s − s), s = U + V the free surface, and the time S/F
    from its closed-form U and V.

    The free surface's peak is U(0) (the standing layer within h of the point) or the largest
    U + V on [h, R], found by scipy's bounded scalar minimiser; U and V integrated over the disk
    by scipy's adaptive quadrature, independently of the Gauss panels of fill. With a thin rolling
    layer (F = 1e-3) the standing layer touches at the centre; with a thick one (F = 0.05) the
    rolling layer at r = h. The flat-top formulas: stored = πR²H − air, t = stored/F, the free
    surface at the wall H − (max s − s(R)).
    """
    R, H, h = 1.0, 3.0, 0.1
    material = sh.Material(alpha=0.5, beta=0.1, gamma=1.0)
    case = sh.Case(silo=sh.Disk(R), source=[sh.Point([0.0, 0.0], F)], h=h, material=material)
    result = fill(case, H)
    U = lambda r: example2(np.array([r, R]), R, material)[0][0]  # noqa: E731  (U(r) − U(R): min U at the wall)
    V = lambda r: F * example2(np.array([r]), R, material)[1][0]  # noqa: E731  (V of unit mass, × F)
    best = optimize.minimize_scalar(lambda r: -(U(r) + V(r)), bounds=(h, R), method="bounded", options={"xatol": 1e-12})
    peak = max(U(0.0), -best.fun, U(h) + V(h))
    air = 2 * math.pi * integrate.quad(lambda r: (peak - U(r) - V(r)) * r, 0, R, epsabs=1e-13, limit=200)[0]
    rolling = 2 * math.pi * integrate.quad(lambda r: V(r) * r, 0, R, epsabs=1e-13, limit=200)[0]
    assert result.rolling_volume == pytest.approx(rolling, rel=1e-9)
    assert result.air_volume == pytest.approx(air, rel=1e-9)
    assert result.touch_point == ([0.0, 0.0] if F == SMALL else [h, 0.0])
    assert result.stored_volume == pytest.approx(math.pi * R**2 * H - result.air_volume, rel=1e-12)
    assert result.time_to_full == pytest.approx(result.stored_volume / F, rel=1e-12)
    assert result.wall_height_min == pytest.approx(H - (peak - U(R) - V(R)), rel=1e-12)
    assert result.height_range == pytest.approx(U(0.0) - U(R), rel=1e-9)
    assert result.effective_capacity == pytest.approx(result.stored_volume / (math.pi * R**2 * H), rel=1e-12)


def test_finite_elements_agree_with_the_radial_exact_solution():
    """A central ball (r = 0.2, ℓ = 0.1) on a disk: fe against exact (docs/method.md §3).

    Measured at h = 0.1, 0.05, 0.025: the air differs by 2.2 %, 0.79 %, 0.42 % (about 0.2 h/R),
    the time to full by 0.38 %, 0.14 %, 0.07 % (0.03–0.04 h/R).
    """
    h = 0.05
    case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.0, 0.0], 0.2, SMALL)], h=h,
                   material=sh.Material(alpha=0.5, beta=0.1, gamma=1.0))
    exact, fe = fill(case, 2.0, method="exact"), fill(case, 2.0, method="fe")
    assert fe.method == "fe"
    assert abs(fe.air_volume / exact.air_volume - 1) < 0.25 * h
    assert abs(fe.time_to_full / exact.time_to_full - 1) < 0.05 * h
    assert abs(fe.wall_height_min - exact.wall_height_min) < 0.1 * h
    assert abs(fe.wall_height_max - exact.wall_height_max) < 0.1 * h


def test_an_eccentric_inlet_loses_more_capacity_than_a_central_one():
    """A ball of radius 0.2 at 0, 0.25 and 0.5 from the centre of a disk: the capacity falls (fe for all)."""
    capacity = []
    for x in (0.0, 0.25, 0.5):
        case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([x, 0.0], 0.2, SMALL)], h=0.05,
                       material=sh.Material(alpha=0.5, beta=0.1, gamma=1.0))
        result = fill(case, 2.0, method="fe")
        capacity.append(result.effective_capacity)
        assert result.wall_height_max - result.wall_height_min >= (0.0 if x else -1e-12)
    assert capacity[0] > capacity[1] > capacity[2]


def test_two_symmetric_inlets_in_a_long_rectangle_lose_less_than_one_central():
    """A 4 × 1 bay: balls at x = 1 and x = 3 (half the intensity each) against one at x = 2, the same feed."""
    material = sh.Material(alpha=0.5, beta=0.1, gamma=1.0)
    one = sh.Case(silo=sh.Rectangle((4.0, 1.0)), source=[sh.Ball([2.0, 0.5], 0.2, SMALL)], h=0.05, material=material)
    two = one.replace(source=[sh.Ball([1.0, 0.5], 0.2, SMALL / 2), sh.Ball([3.0, 0.5], 0.2, SMALL / 2)])
    a, b = fill(one, 2.0), fill(two, 2.0)
    assert a.method == b.method == "fe"
    assert b.effective_capacity > a.effective_capacity
    assert b.volume_rate == pytest.approx(a.volume_rate, rel=1e-12)


def test_a_central_point_on_an_interval_is_example_1():
    """Example 1 (a point at L/2) as ℓ → 0: the tent U = α(L/2 − |x − L/2|), air αL²/4.

    The feed F = ℓ² keeps the rolling layer (V = F/(2αβ) at the point, Example 1) thin beside
    the tent; measured relative errors 9.2e-4, 1.4e-5, 1.8e-7 at ℓ = 1e-2, 1e-3, 1e-4.
    """
    L, alpha, ell = 2.0, 0.5, 1e-4
    case = sh.Case(silo=sh.Interval(L), source=[sh.Point([1.0], ell**2)], h=0.1,
                   material=sh.Material(alpha=alpha, beta=ell, gamma=1.0))
    result = fill(case, 1.0)
    assert result.method == "exact"
    assert result.air_volume == pytest.approx(alpha * L**2 / 4, rel=ell / L)
    assert result.touch_point == [1.0]


def test_refusals_name_the_value():
    """A height in units for a dimensionless case, a height below the heap, an angle without a unit."""
    case = sh.Case(silo=sh.Disk(1.0), source=[sh.Point([0.0, 0.0], 1.0)], h=0.1)
    with pytest.raises(sh.CaseError, match=r"^height: the case has no units"):
        fill(case, "20 m")
    with pytest.raises(sh.CaseError, match=r"^height: the heap's similarity shape is"):
        fill(case, 0.1)
    with pytest.raises(sh.CaseError, match=r"^roof_angle: needs a unit of angle"):
        fill(case, 5.0, roof_angle=30)
    with pytest.raises(sh.CaseError, match=r"^method: no exact similarity solution"):
        fill(case.replace(source=[sh.Point([0.5, 0.0], 1.0)]), 5.0, method="exact")


@st.composite
def exact_cases(draw):
    """A case with an exact similarity solution: an interval (a box, a ball or a point anywhere) or a
    disk with a central ball or point; α, ℓ = β/γ, γ and the feed over decades, a thick rolling layer
    included (V ≥ c/(γα) can be taller than the heap)."""
    alpha = draw(st.floats(0.05, 3.0))
    beta, gamma = draw(st.floats(1e-3, 10.0)), draw(st.floats(1e-2, 10.0))
    rate, kind = draw(st.floats(1e-4, 10.0)), draw(st.sampled_from(["box", "ball", "point"]))
    material = sh.Material(alpha=alpha, beta=beta, gamma=gamma)
    if draw(st.booleans()):
        L = draw(st.floats(0.5, 5.0))
        x, w = draw(st.floats(0.1, 0.9)) * L, draw(st.floats(0.01, 0.09)) * L
        term = {"box": sh.Box([x - w], [x + w], rate), "ball": sh.Ball([x], w, rate), "point": sh.Point([x], rate)}
        return sh.Case(silo=sh.Interval(L), source=[term[kind]], h=L / 20, material=material)
    R = draw(st.floats(0.5, 5.0))
    term = sh.Point([0.0, 0.0], rate) if kind == "point" else sh.Ball([0.0, 0.0], draw(st.floats(0.05, 0.5)) * R, rate)
    return sh.Case(silo=sh.Disk(R), source=[term], h=R / 20, material=material)


@settings(max_examples=60, deadline=None)
@given(case=exact_cases(), headroom=st.floats(0.1, 10.0), roof=st.sampled_from([None, "15 deg"]))
def test_the_capacity_never_exceeds_one(case, headroom, roof):
    """Whatever the material and the feed, the stored volume is the volume below the free surface
    u + v, which lies below the top: 0 < effective capacity ≤ 1, the air ≥ 0, the rolling layer a part
    of what is stored, and the time to full S/F. (H is set above the heap's free surface, so that
    the silo can fill with a standing layer u ≥ 0: max(U + V) − min U plus a headroom in units of L.)"""
    from siloheap.analyses.fill import fill_with_heap
    from siloheap.solutions.exact import similarity_1d, similarity_radial

    length = float(np.max(np.subtract(*case.silo.bounds()[::-1])))
    term = next(iter(case.source))
    kinks = term.breakpoints() if case.dim == 1 else [getattr(term, "radius", 0.0)]
    extent = length if case.dim == 1 else case.silo.radius  # the interval, or the disk's radius
    x = np.union1d(np.linspace(0.0, extent, 4001), [case.h, *kinks])
    if case.dim == 1:
        U, V, _ = similarity_1d(case.source, length, case.material, x)
        surface = U + V
    else:  # the free surface, U alone within h of a point inlet (docs/units.md §3)
        U, V, _ = similarity_radial(case.source, extent, np.zeros(2), case.material, x)
        surface = np.where((x < case.h) & (term.kind == "point"), U, U + V)
    relief = float(surface.max() - U.min())
    result, heap = fill_with_heap(case, relief + headroom * length, roof_angle=roof)
    assert 0.0 < result.effective_capacity <= 1.0
    assert result.air_volume >= -1e-12 * result.geometric_volume
    assert 0.0 <= result.rolling_volume <= result.stored_volume
    assert result.time_to_full == pytest.approx(result.stored_volume / result.volume_rate, rel=1e-12)
    assert result.wall_height_min <= result.wall_height_max <= result.height + 1e-12 * result.height


def test_the_wheat_silo_from_the_command_line():
    """examples/cases/wheat_silo.toml: --height "20 m" and --height 20 agree; JSON in SI with its units map.

    The hand figures: F = (50 t/h)/(780 kg/m³) = 0.017806 m³/s; c = F/(π · 3²) m/s; the mass is
    780 kg/m³ × the stored volume.
    """
    run = lambda *args: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "siloheap.interfaces.cli", "fill", "examples/cases/wheat_silo.toml", *args, "--json"],
        capture_output=True, text=True, cwd=ROOT,
    )
    quantity, number = run("--height", "20 m"), run("--height", "20")
    assert quantity.returncode == 0, quantity.stderr
    a, b = json.loads(quantity.stdout), json.loads(number.stdout)
    assert a == b
    assert a["method"] == "exact"
    assert a["volume_rate"] == pytest.approx(50000 / 3600 / 780, rel=1e-14)
    assert a["rise_speed"] == pytest.approx(a["volume_rate"] / (math.pi * 9), rel=1e-14)
    assert a["stored_mass"] == pytest.approx(780 * a["stored_volume"], rel=1e-14)
    assert (a["units"]["time_to_full"], a["units"]["stored_volume"], a["units"]["stored_mass"]) == ("s", "m^3", "kg")
    assert set(a["units"]) == set(a) - {"method", "units"}
    bad = run("--height", "20 s")
    assert bad.returncode == 2 and bad.stderr.strip() == "siloheap: error: height: must be a length (got '20 s')"


def test_the_evolution_from_an_empty_silo_fills_as_the_similarity_shape_says():
    """A central ball on (0, 2), ℓ = 0.1: the evolution until u + v first reaches H against the exact fill.

    Mass balance: the stored volume is F t (all that was poured). The stored volumes differ by an
    almost fixed volume, the evolution's discretisation error, which falls at first order in h
    (measured at H = 2: −9.2e-3, −3.6e-3, −1.6e-3 at h = 0.04, 0.02, 0.01; at h = 0.02 −2.2e-3,
    −9.9e-4, −4.8e-4 relative for H = 1, 2, 4), and the free surface at the wall by under h/10.
    """
    differences, hs = [], (0.02, 0.01)
    for h in hs:
        case = sh.Case(silo=sh.Interval(2.0), source=[sh.Ball([1.0], 0.1, 0.01)], h=h,
                       material=sh.Material(alpha=0.5, beta=0.1, gamma=1.0))
        similarity, evolution = fill(case, 2.0), fill(case, 2.0, method="evolution")
        assert evolution.method == "evolution" and evolution.steps > 0
        assert evolution.stored_volume == pytest.approx(evolution.volume_rate * evolution.time_to_full, rel=1e-12)
        differences.append(abs(evolution.stored_volume - similarity.stored_volume))
        assert abs(evolution.wall_height_min - similarity.wall_height_min) < 0.1 * h
        assert abs(evolution.touch_point[0] - 1.0) <= 0.1 + h  # over the inlet
    assert math.log(differences[0] / differences[1]) / math.log(hs[0] / hs[1]) > 0.9


def test_fill_evolve_on_the_command_line(tmp_path):
    """``siloheap fill --evolve`` on a dimensionless interval: the evolution's numbers, no units map.

    Mass balance: stored_volume = volume_rate × time_to_full.
    """
    case = tmp_path / "bay.toml"
    case.write_text(
        '[silo]\nshape = "interval"\nlength = 2.0\n[material]\nalpha = 0.5\nbeta = 0.1\ngamma = 1.0\n'
        '[[source]]\nkind = "ball"\ncenter = [1.0]\nradius = 0.1\nintensity = 0.01\n[grid]\nh = 0.05\n'
        '[evolution]\nbackend = "numpy"\n'  # 41 nodes: no need to compile the kernel in a new process
    )
    command = [sys.executable, "-m", "siloheap.interfaces.cli", "fill", str(case), "--height", "1", "--evolve"]
    command.append("--json")
    run = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert result["method"] == "evolution" and "units" not in result and result["steps"] > 0
    assert result["stored_volume"] == pytest.approx(result["volume_rate"] * result["time_to_full"], rel=1e-12)


def test_the_heap_when_it_touches_the_top(tmp_path):
    """fill_with_heap: u(x, t_full) = U − max g + H on the nodes, the free surface u + v — it reaches H
    where it touches a flat top, equals the reported heights at the wall, and lies under a conical roof
    H + tan θ · d everywhere."""
    from siloheap.analyses.fill import fill_with_heap
    from siloheap.discretisations.mesh import boundary_facets
    from siloheap.problem.boundary import nearest_part

    case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.5, 0.0], 0.2, SMALL)], h=0.1,
                   material=sh.Material(alpha=0.5, beta=0.1, gamma=1.0))
    summary, heap = fill_with_heap(case, 2.0)
    wall = np.unique(boundary_facets(heap.cells))
    surface = heap.U + heap.V
    assert surface.max() == pytest.approx(2.0, abs=1e-12)
    assert surface[wall].min() == pytest.approx(summary.wall_height_min, abs=1e-12)
    assert surface[wall].max() == pytest.approx(summary.wall_height_max, abs=1e-12)
    summary, heap = fill_with_heap(case, 2.0, roof_angle="10 deg")
    top = 2.0 + math.tan(math.radians(10)) * nearest_part(case.silo.boundary_parts(), heap.points)[1]
    assert (heap.U + heap.V - top).max() == pytest.approx(0.0, abs=1e-12)
    figure = tmp_path / "heap.png"
    run = subprocess.run([sys.executable, "-m", "siloheap.interfaces.cli", "fill", "examples/cases/wheat_silo.toml",
                          "--height", "20 m", "--plot", str(figure)], capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    assert figure.stat().st_size > 0
