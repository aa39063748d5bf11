"""Inputs at the extremes (issue 23): refused up front with the key, or computed right.

Each class of the issue has a test here: geometry the mesher cannot take (refused in
relative terms before Triangle is called), Triangle's own output kept off standard
output, scales solved by exact power-of-two scaling, long output names, bounded path
sampling. Where a case is computed, the test checks it against mathematics: the mesh of
a scaled polygon is the scaled mesh (exactly), and covers the polygon's own area.
"""

import ctypes
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import siloheap as sh
from siloheap.discretisations import mesh as meshing
from siloheap.problem import validate
from siloheap.results import write_atomic
from siloheap.streams import captured_stdout

from .conftest import TABLE_CASE


def _cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "siloheap.interfaces.cli", *map(str, args)],
        capture_output=True, text=True, timeout=120, cwd=cwd,
    )  # fmt: skip


def _main(capsys, *args):
    """The command line in this process: its exit status and standard error."""
    from siloheap.interfaces.cli import main

    status = main([str(a) for a in args])
    return status, capsys.readouterr().err


def _refused(make, key):
    with pytest.raises(sh.CaseError) as info:
        make()
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{key}:"), message
    return message


# --- scale and placement ---------------------------------------------------------------


@pytest.mark.parametrize(
    "make, key",
    [
        (lambda: sh.Disk(1.0, (1e16, 1e16)), "silo.center"),  # was a segmentation fault in Triangle
        (lambda: sh.Disk(1e200), "silo.radius"),  # its area overflows
        (lambda: sh.Interval(1e200), "silo.length"),  # the inside tolerance of its sources was inf
        (lambda: sh.Rectangle((1.0, 1e-120)), "silo.size[1]"),
        (lambda: sh.Polygon([[1e12, 0], [1e12 + 1e-3, 0], [1e12, 1e-3]]), "silo.vertices"),
        (lambda: sh.Annulus(1.0, 1e-150), "silo.inner_radius"),
    ],
)
def test_scale_and_placement_beyond_floating_point_are_refused(make, key):
    """Lengths outside [1e-100, 1e100] or a silo 1e8 of its sizes from the origin: one line naming the key."""
    _refused(make, key)


def test_a_far_but_resolvable_silo_is_taken():
    """A disk 1e6 of its radii from the origin is accepted (its coordinates resolve 1e-10 of it)."""
    silo = sh.Disk(1.0, (1e6, 0.0))
    assert silo.area == pytest.approx(np.pi, rel=1e-15)


def test_a_polygon_of_too_many_vertices_is_refused_before_its_simplicity_test():
    """2001 vertices on a circle: refused by count at once (the O(k²) simplicity test is not run)."""
    k = validate.MAX_VERTICES + 1
    theta = 2 * np.pi * np.arange(k) / k
    _refused(lambda: sh.Polygon(np.column_stack([np.cos(theta), np.sin(theta)]).tolist()), "silo.vertices")


# --- features against h, before the mesher --------------------------------------------------


@pytest.mark.parametrize(
    "silo, key",
    [
        (sh.Annulus(1.0, 1e-6), "silo.inner_radius"),  # a tiny hole
        (sh.Annulus(1.0, 1.0 - 1e-7), "silo.inner_radius"),  # a hole almost touching the wall
        (sh.Ellipse((1.0, 1e-5)), "silo.semi_axes"),  # a needle: 2·10⁵ nodes at h = 0.1
        (sh.Polygon([[0, 0], [1, 0], [1, 1e-7]]), "silo.vertices"),  # a sliver: minutes of meshing
        (sh.Polygon([[0, 0], [1, 0], [1, 1], [0.5, 1], [0.5, 1e-6], [0.4, 1e-6], [0.4, 1], [0, 1]]), "silo.vertices"),
    ],
)
def test_features_below_h_over_100_are_refused_before_triangle(silo, key):
    """A feature narrower than h/100 needs triangles that small all along it: refused naming the key."""
    message = _refused(lambda: meshing.mesh_silo(silo, 0.1), key)
    assert "h/100" in message


def test_polygon_features_are_its_shortest_edge_and_narrowest_neck():
    """The comb's neck is the width of its slot, 1e-6; its shortest edge the slot's bottom, 0.1."""
    comb = np.array([[0, 0], [1, 0], [1, 1], [0.5, 1], [0.5, 1e-6], [0.4, 1e-6], [0.4, 1], [0, 1]], dtype=float)
    edge, neck = validate.polygon_features(comb)
    assert edge == pytest.approx(0.1, rel=1e-12)
    assert neck == pytest.approx(1e-6, rel=1e-9)


@pytest.mark.parametrize("exponent", [-40, -12, 12, 40])
def test_a_polygon_at_any_scale_meshes_as_the_scaled_unit_polygon(exponent):
    """Triangle meshes the polygon scaled by 2^k exactly: the mesh of s·P at s·h is s times the mesh of P.

    Exact solution: the mesh's area is |s·P| = s²·|P| (the polygon's own area, to round-off).
    """
    unit = [[0.0, 0.0], [1.0, 0.0], [1.0, 0.6], [0.4, 1.0], [0.0, 0.7]]
    scale = 2.0**exponent
    reference = meshing.mesh_silo(sh.Polygon(unit), 0.2)
    scaled_silo = sh.Polygon((np.array(unit) * scale).tolist())
    scaled = meshing.mesh_silo(scaled_silo, 0.2 * scale)
    assert np.array_equal(scaled.cells, reference.cells)
    assert np.array_equal(scaled.points, reference.points * scale)
    assert scaled.area == pytest.approx(scaled_silo.area, rel=1e-13)


def test_tiny_polygon_similarity_is_exit_0_with_valid_json(tmp_path):
    """A 1e-12 square with a point mass in the middle: the mesher takes it; `similarity --json` is valid JSON.

    Exact relation: c = mass / |Ω| = 1 / 1e-24.
    """
    import json

    case = tmp_path / "tiny.toml"
    case.write_text(
        '[silo]\nshape = "polygon"\nvertices = [[0, 0], [1e-12, 0], [1e-12, 1e-12], [0, 1e-12]]\n'
        '[[source]]\nkind = "point"\nat = [5e-13, 5e-13]\nmass = 1.0\n[grid]\nh = 1e-13\n'
    )
    out = _cli("similarity", case, "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["c"] == pytest.approx(1e24, rel=1e-12)


def test_triangle_output_is_kept_off_standard_output(capfd):
    """C-level printf inside the mesher's guard reaches neither fd 1 nor the caller; the text is returned."""
    libc = ctypes.CDLL(None)
    with captured_stdout() as said:
        libc.printf(b"Triangulation failed (a test message)\n")
    out, _ = capfd.readouterr()
    assert out == ""
    assert "Triangulation failed" in said[0]


def test_a_triangle_failure_is_one_case_error_naming_the_silo(monkeypatch):
    """Triangle raising (and printing) becomes one CaseError line naming ``silo``, with its text."""
    import triangle

    def failing(geometry, switches):
        ctypes.CDLL(None).printf(b"Triangle: internal error\n")
        raise RuntimeError("Triangulation failed")

    monkeypatch.setattr(triangle, "triangulate", failing)
    message = _refused(lambda: meshing.mesh_silo(sh.Disk(1.0), 0.2), "silo")
    assert "Triangulation failed" in message and "internal error" in message


# --- command-line refusals: exit 2, one line, nothing on stdout ---------------------------------


@pytest.mark.parametrize(
    "silo",
    [
        'shape = "disk"\nradius = 1.0\ncenter = [1e16, 1e16]',
        'shape = "annulus"\nradius = 1.0\ninner_radius = 0.9999999',
        'shape = "ellipse"\nsemi_axes = [1.0, 1e-5]',
    ],
)
def test_unmeshable_silos_are_exit_2_for_similarity(tmp_path, silo):
    """`similarity --json`: exit 2, one line on stderr naming a silo key, empty stdout."""
    case = tmp_path / "c.toml"
    case.write_text(f'[silo]\n{silo}\n[[source]]\nkind = "uniform"\nintensity = 1.0\n[grid]\nh = 0.1\n')
    out = _cli("similarity", case, "--json")
    assert out.returncode == 2, out.stderr
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("siloheap: error: silo."), out.stderr


# --- output names -----------------------------------------------------------------------------


def test_a_250_character_name_is_written_through_a_short_temporary(tmp_path):
    """The temporary of a 250-character target fits in 255 bytes; the file arrives whole, nothing is left."""
    target = tmp_path / ("a" * 246 + ".npz")
    seen = []

    def save(tmp):
        seen.append(os.path.basename(tmp))
        np.savez(tmp, x=np.arange(3.0))

    write_atomic(target, save)
    assert len(seen[0].encode()) <= 255 and seen[0].endswith(".npz")
    assert np.array_equal(np.load(target)["x"], np.arange(3.0))
    assert sorted(p.name for p in tmp_path.iterdir()) == [target.name]


def test_a_300_character_output_name_is_refused_up_front(tmp_path, write_case):
    """`evolve --out` with a 300-byte name: exit 2 naming --out, before any computation, no file left."""
    case = write_case('[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "uniform"\nintensity = 1.0\n'
                      '[grid]\nh = 0.1\n')  # fmt: skip
    out = _cli("evolve", case, "--out", "a" * 296 + ".npz", cwd=tmp_path)
    assert out.returncode == 2
    assert out.stderr.startswith("siloheap: error: --out:") and len(out.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["case.toml"]


# --- size guards --------------------------------------------------------------------------------


def test_a_tiny_moving_ball_is_checked_in_bounded_time(monkeypatch):
    """Radius 1e-6 along a 0.57-long path: at most MAX_PATH_SAMPLES centres, each ball widened.

    Exact: the path (0.3, 0.3) → (0.7, 0.7) keeps 0.3 from every wall, so the ball is inside.
    """
    calls = []
    original = sh.Rectangle.contains_ball

    def counting(self, center, radius):
        calls.append(radius)
        return original(self, center, radius)

    monkeypatch.setattr(sh.Rectangle, "contains_ball", counting)
    ball = sh.Ball(None, radius=1e-6, intensity=1.0, path=[[0, 0.3, 0.3], [5, 0.7, 0.7]])
    ball.validate(sh.Rectangle((1.0, 1.0)), "source[0]")
    assert len(calls) <= validate.MAX_PATH_SAMPLES + 1
    assert min(calls) > 1e-6  # widened by half the spacing of the centres checked


def test_a_moving_ball_leaving_the_silo_is_still_caught_with_capped_samples():
    """Radius 1e-6 along a path that ends 1e-7 outside the wall x = 1: refused naming the path."""
    silo = sh.Rectangle((1.0, 1.0))
    ball = sh.Ball(None, radius=1e-6, intensity=1.0, path=[[0, 0.3, 0.5], [5, 1.0 - 9e-7, 0.5]])
    _refused(lambda: ball.validate(silo, "source[0]"), "source[0].path")


# --- checkpoints validated field by field ---------------------------------------------------


def _checkpoint(tmp_path):
    """A checkpoint of a short run on the interval (40 steps), and the evolution to resume it."""
    from siloheap.evolution.loop import Evolution
    from siloheap.evolution.trackers import Checkpoint

    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], 1.0)], h=0.05)
    evolution = Evolution(case, case.evolution.replace(max_steps=40))
    path = tmp_path / "state.npz"
    evolution.run(trackers=[Checkpoint(path, 1e9)])
    return evolution, path


def _tampered(path, out, **changes):
    import json

    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    for key, value in changes.items():
        if key in meta:
            meta[key] = value
        else:
            arrays[key] = value
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(out, **arrays)
    return out


def test_a_checkpoint_resumes_with_its_mass_balance(tmp_path):
    """The untouched checkpoint passes: Σ|cell|(u + v) = poured to round-off (the scheme conserves mass)."""
    evolution, path = _checkpoint(tmp_path)
    state = evolution.resume(path)
    mass = evolution.stepper.mass(state.u, state.v)
    assert mass == pytest.approx(state.poured, rel=1e-12)


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda u, v: {"u": u.astype(np.int64)}, "int64"),
        (lambda u, v: {"u": u > 0}, "bool"),
        (lambda u, v: {"t": -100.0}, "t = -100"),
        (lambda u, v: {"steps": -3}, "negative"),
        (lambda u, v: {"v": -v - 1e-3}, "negative"),
        (lambda u, v: {"u": np.where(np.arange(u.size) == 3, np.nan, u)}, "not finite"),
        (lambda u, v: {"u": 3 * u}, "mass"),  # the mass off by 200 %
        (lambda u, v: {"poured": 1e-3}, "mass"),
        (lambda u, v: {"v": v[:-1]}, "shapes"),
        (lambda u, v: {"snapshot_t": np.array([5.0, 1.0]), "snapshot_u": np.zeros((2, u.size)),
                       "snapshot_v": np.zeros((2, u.size))}, "snapshot times"),  # fmt: skip
    ],
)
def test_an_edited_checkpoint_is_refused_field_by_field(tmp_path, change, words):
    """Wrong dtype, sign, finiteness, shape, or a mass that is not what was poured: one line naming resume."""
    evolution, path = _checkpoint(tmp_path)
    with np.load(path) as data:
        u, v = data["u"], data["v"]
    bad = _tampered(path, tmp_path / "bad.npz", **change(u, v))
    message = _refused(lambda: evolution.resume(bad), "resume")
    assert words in message


def test_an_edited_checkpoint_is_exit_2_for_evolve(tmp_path):
    """`evolve --resume` of a checkpoint whose u was tripled: exit 2, one line, not a 'converged' run."""
    evolution, path = _checkpoint(tmp_path)
    with np.load(path) as data:
        u = data["u"]
    bad = _tampered(path, tmp_path / "bad.npz", u=3 * u)
    case = tmp_path / "case.toml"
    case.write_text('[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "box"\nlower = [0.4]\n'
                    'upper = [0.6]\nintensity = 1.0\n[grid]\nh = 0.05\n')  # fmt: skip
    out = _cli("evolve", case, "--resume", bad, "--json")
    assert out.returncode == 2, out.stderr
    assert out.stdout == "" and out.stderr.startswith("siloheap: error: resume:")


# --- the evolution's time scale -------------------------------------------------------------


def test_t_max_1e9_runs_as_the_default_t_max():
    """t_max = 1e9 at h = 0.002: the collapse threshold follows the run's first Δt, not t_max.

    The run is the default run to 60 steps: bit for bit the same u, v and t (DT_MIN_RTOL · t_max
    = 1e-3 was above its Δt = 8e-4, and its first step "collapsed").
    """
    from siloheap.evolution.loop import Evolution

    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], 1.0)], h=0.002)
    runs = [Evolution(case, case.evolution.replace(max_steps=60, t_max=t_max)).run() for t_max in (1000.0, 1e9)]
    assert runs[1].steps == 60
    assert np.array_equal(runs[0].u, runs[1].u) and np.array_equal(runs[0].v, runs[1].v)
    assert runs[0].t == runs[1].t


def test_a_tiny_t_max_ends_at_t_max():
    """t_max = 1e-13: the run takes its steps to t_max and stops there; mass = poured = ∫f · t (to round-off).

    Exact: the box pours intensity · width = 0.2 per unit time.
    """
    from siloheap.evolution.loop import Evolution

    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], 1.0)], h=0.05)
    result = Evolution(case, case.evolution.replace(t_max=1e-13)).run()
    assert result.meta["stop"] == "t_max" and result.t == pytest.approx(1e-13, rel=1e-12)
    assert result.poured == pytest.approx(0.2e-13, rel=1e-12)
    assert result.mass == pytest.approx(result.poured, rel=1e-12)


def test_a_snapshot_below_the_time_resolution_is_refused():
    """A snapshot at 1e-10 in a run to t_max = 1000 (time tolerance 1e-9) would be passed unseen: refused."""
    from siloheap.evolution.loop import Evolution

    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], 1.0)], h=0.05)
    evolution = Evolution(case, case.evolution.replace(snapshots=[1e-10, 1.0]))
    _refused(lambda: evolution.run(), "evolution.snapshots")


@pytest.mark.parametrize("tol", [1.0, 100.0])
def test_a_tolerance_of_1_or_more_is_refused(tol):
    """tol is a relative spread of δu: at 1 or more every state 'is similar'; refused naming evolution.tol."""
    from siloheap.problem.options import EvolutionOptions

    _refused(lambda: EvolutionOptions(tol=tol), "evolution.tol")


# --- small systems: the dense eigen-solver ---------------------------------------------------


def _neumann_laplacian(n):
    import scipy.sparse as sp

    main = np.full(n, -2.0)
    main[[0, -1]] = -1.0
    return sp.diags([np.ones(n - 1), main, np.ones(n - 1)], [-1, 0, 1], format="csr")


@pytest.mark.parametrize("n", [6, 12, 30])
def test_small_systems_are_solved_densely_with_the_null_mode_removed(monkeypatch, n):
    """The Neumann Laplacian of n points, its constant null mode removed.

    Exact: its eigenvalues are −4 sin²(kπ/2n), k = 0..n−1; without k = 0 the rightmost
    are k = 1, 2, 3. n = 30 is forced dense (DENSE_SIZE raised).
    """
    from siloheap import eigen

    J = _neumann_laplacian(n)
    ones = np.ones(n)
    exact = -4 * np.sin(np.arange(1, 4) * np.pi / (2 * n)) ** 2
    monkeypatch.setattr(eigen, "DENSE_SIZE", max(eigen.DENSE_SIZE, n))
    lam, vec, info = eigen.rightmost_eigenvalues(J, 3, null=(ones, ones))
    assert info["dense"]
    np.testing.assert_allclose(lam.real, exact, rtol=1e-10, atol=1e-13)
    assert np.all(lam.imag == 0) and info["residual"] < 1e-12


def test_a_degenerate_spectrum_is_solved_densely_on_the_projectors_range():
    """J = 0 on 10 unknowns, the constant null mode removed: two eigenvalues 0, eigenvectors mass-free.

    Exact: every eigenvalue of J is 0 and the range of P = I − 1wᵀ/wᵀ1 (w = 1) is J-invariant.
    LAPACK's eigenvectors of PJP mixed that eigenspace with the removed mode, and the filter
    that dropped vectors outside the range dropped all of them (a uniform rain of 1e-27 on
    5 nodes: ``stability`` found no eigenvalue, exit 70).
    """
    import scipy.sparse as sp

    from siloheap import eigen

    ones = np.ones(10)
    lam, vec, info = eigen.rightmost_eigenvalues(sp.csr_matrix((10, 10)), 2, null=(ones, ones))
    assert info["dense"] and len(lam) == 2 and np.all(lam == 0)
    np.testing.assert_allclose(ones @ vec, 0, atol=1e-13)


@pytest.mark.parametrize(
    "growth, verdict", [(1e-3, "unstable"), (-1e-3, "stable"), (1e-16, "marginal"), (-1e-16, "marginal")]
)
def test_a_growth_rate_below_the_solvers_resolution_has_no_sign(growth, verdict):
    """J = diag(g, −1, −2, …) on 300 unknowns (ARPACK's windows), ‖J‖₁ = 299: its rightmost eigenvalue
    is g exactly. A g of 1e-16 is below SIGMA_RESOLUTION · ‖J‖₁ ≈ 3e-8, where the computed sign is
    round-off: the verdict is "marginal", not "unstable"; ±1e-3 is far above it and keeps its sign."""
    import scipy.sparse as sp

    from siloheap import eigen

    J = sp.diags(np.concatenate([[growth], -np.arange(1.0, 300.0)])).tocsr()
    lam, _, info = eigen.rightmost_eigenvalues(J, 1)
    assert lam[0].real == pytest.approx(growth, abs=1e-12) and info["norm"] == 299.0
    assert eigen.sign_resolution(info) == pytest.approx(eigen.SIGMA_RESOLUTION * 299.0)
    assert eigen.growth_verdict(lam[0].real, info) == verdict


def test_a_rain_too_weak_for_the_solver_to_sign_its_growth_is_not_called_unstable(write_case, capsys):
    """A uniform rain of 1e-27 on a closed interval: U = 0, and the slow modes decay at σ ≈ −βVk²
    ≈ −1e-27 (V ∝ the intensity), some 10¹⁶ below ‖J‖₁ — the computed σ is round-off of either sign.
    ``stability`` says "marginal" with the resolution, not "unstable"; the table's box (ordinary
    intensities) keeps its verdict "stable" with |σ| far above its resolution."""
    weak = write_case(
        '[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "uniform"\nintensity = 1e-27\n'
        "[grid]\nh = 0.1\n[evolution]\nmax_steps = 20000\n"
    )
    from siloheap.interfaces.cli import main

    assert main(["stability", str(weak), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["verdict"] == "marginal" and abs(data["sigma"]) <= data["resolution"]
    box = write_case(TABLE_CASE, "box.toml")
    assert main(["stability", str(box), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["verdict"] == "stable" and data["sigma"] < -1e3 * data["resolution"]


def test_more_modes_than_unknowns_are_refused():
    """Asking 42 eigenvalues of a 42-unknown system with its null mode removed: refused naming modes."""
    from siloheap import eigen

    ones = np.ones(42)
    _refused(lambda: eigen.rightmost_eigenvalues(_neumann_laplacian(42), 42, null=(ones, ones)), "modes")


@pytest.mark.parametrize("n", [20, 30, 100, 400])
def test_the_windows_find_a_small_symmetric_spectrum_and_stop(monkeypatch, n):
    """The Neumann Laplacian of n points by ARPACK's windows (n > DENSE_SIZE): exact, real, 3 windows.

    Exact: −4 sin²(kπ/2n), k = 1..6. The windows used to count the eigenvalues found before
    as "still finding": a window holding the whole of a small spectrum never emptied, ω doubled
    up to MAX_SHIFTS, and the far windows' near-duplicates were kept (n = 20: six values within
    2e-6 of −0.0246, errors 0.8) or ARPACK failed to converge there (n = 100, 400: exit 70).
    """
    from siloheap import eigen

    monkeypatch.setattr(eigen, "DENSE_SIZE", 16)  # the windows, not LAPACK
    ones = np.ones(n)
    lam, _, info = eigen.rightmost_eigenvalues(_neumann_laplacian(n), 6, null=(ones, ones))
    exact = -4 * np.sin(np.arange(1, 7) * np.pi / (2 * n)) ** 2
    assert "dense" not in info and len(info["shifts"]) == eigen.PATIENCE + 1
    np.testing.assert_allclose(lam.real, exact, rtol=1e-10)
    assert np.all(lam.imag == 0)


def _dense_sigma(evolution, run):
    """σ of the rightmost eigenvalue of the run's polished Jacobian, from all of them (LAPACK)."""
    from siloheap.eigen import _dense_rightmost

    linear = evolution.stepper.linearisation(run.t)
    U, V, *_ = linear.polish(run.u - run.u.min(), run.v)
    lam, _, _ = _dense_rightmost(linear.jacobian(np.concatenate([U, V])), 1, linear.null_vectors(), None)
    return float(lam[0].real)


def test_the_run_check_gives_the_similarity_state_one_sigma_by_any_path():
    """1D box, h = 0.01 (202 unknowns, ARPACK's windows): the check's σ is the state's, by three paths.

    Paths: the run from the empty silo, a run from a random heap (it reaches the same state
    later), and ``stability`` (its own reference evolution at c = 0.02, scaled). Exact: σ of
    the rightmost of all eigenvalues of the polished Jacobian (LAPACK); Newton's polish leaves
    the state to 1e-12, so the σ agree to 1e-9.
    """
    from siloheap.evolution.loop import Evolution
    from siloheap.stability.analysis import stability

    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], 0.5)], h=0.01)
    empty = Evolution(case)
    first = empty.run()
    other = Evolution(case)
    state = other.initial_state()
    state.u[:] = 0.05 * np.random.default_rng(1).random(state.u.shape)
    second = other.run(state=state)
    assert first.meta["stop"] == second.meta["stop"] == "similarity" and second.t > first.t
    exact = _dense_sigma(empty, first)
    assert exact < 0
    for run in (first, second):
        assert run.meta["stability"]["sigma"] == pytest.approx(exact, abs=1e-9)
    assert stability(case, modes=1).sigma == pytest.approx(exact, abs=1e-9)


@pytest.mark.slow
def test_the_run_check_finds_the_rightmost_mode_off_the_real_axis():
    """The masked disk (grid), h = 0.025, c = 0.12: the check's σ is ``stability``'s, −0.00746 at ω = 5.08.

    One window on the real axis (the check before) gave σ = −0.0400 at ω = 3.76: the rightmost
    pair lies outside the 16 eigenvalues nearest its shift. The check scans the windows as
    ``stability`` does; the two reach the state by different evolutions (the case's, and the
    reference at c = 0.02 scaled) and agree to 1e-8. 15 s + 15 s on a busy machine.
    """
    from siloheap.evolution.loop import Evolution
    from siloheap.stability.analysis import stability

    case = sh.Case(silo=sh.Disk(0.5), source=[sh.Ball([0.0, 0.0], 0.1, 3.0)], h=0.025,
                   evolution=sh.EvolutionOptions(discretisation="grid"))  # fmt: skip
    check = Evolution(case).run().meta["stability"]
    reference = stability(case, modes=1)
    assert check["sigma"] == pytest.approx(reference.sigma, abs=1e-8)
    assert check["omega"] == pytest.approx(reference.omega, abs=1e-6)
    assert -0.02 < check["sigma"] < 0 and check["omega"] > 4


def test_a_9_node_grid_converges_and_keeps_its_result(tmp_path, write_case):
    """1D, 9 nodes: the evolution converges and its stability check runs densely (was ARPACK's exit 70).

    Exact: mass = poured = 0.2 t (box of width 0.2, intensity 1), to round-off.
    """
    import json

    case = write_case('[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "box"\nlower = [0.375]\n'
                      'upper = [0.625]\nintensity = 1.0\n[grid]\nh = 0.125\n')  # fmt: skip
    out = _cli("evolve", case, "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["converged"] and summary["nodes"] == 9
    assert summary["poured"] == pytest.approx(0.25 * summary["t"], rel=1e-12)
    assert abs(summary["mass_error"]) < 1e-12


# --- finite elements on sources far from unit size: the scale invariance f → λf -------------


@pytest.mark.parametrize("exponent", [-200, -40, 40, 300])
def test_a_source_far_from_unit_size_solves_as_the_scaled_unit_source(exponent):
    """Intensity 10^k on the interval: the true FE pair is (U, λV, λc) of the unit source, λ = 10^k.

    Exact scale invariance (docs/stability.md §1): R(U, λV; λf) = λ R(U, V; f). The solver
    divides f by a power of two, so U is the unit source's bit for bit where 10^k/2^j is 1
    to round-off, and V/λ agrees to round-off.
    """
    unit = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], 1.0)], h=0.05)
    far = unit.replace(source=[sh.Box([0.4], [0.6], 10.0**exponent)])
    a, b = sh.similarity(unit, "fe"), sh.similarity(far, "fe")
    assert b.meta["source_scale"] != 1.0
    np.testing.assert_allclose(b.U, a.U, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b.V / 10.0**exponent, a.V, rtol=1e-12)
    assert b.c / 10.0**exponent == pytest.approx(a.c, rel=1e-13)


@pytest.mark.parametrize("exponent", [12, 100, 300])
def test_a_huge_intensity_runs_its_steps_with_its_mass(exponent):
    """Intensity 10^k on a fifth of the interval, max_steps = 150: the steps run (Δt at the pour's own scale).

    The step collapse was judged against the first stable step of a unit pour (1e-12 of it), so
    the first step at 1e100 "fell to 1e-100" and failed; the run's own scale includes the
    intensity. Exact: poured = 0.2 · 10^k · t, and the scheme conserves it (Σ|cell|(u + v)).
    """
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], 10.0**exponent)], h=0.05,
                   evolution=sh.EvolutionOptions(max_steps=150))  # fmt: skip
    run = sh.evolve(case)
    assert run.meta["stop"] == "max_steps" and run.steps == 150 and run.t > 0
    assert run.poured == pytest.approx(0.2 * 10.0**exponent * run.t, rel=1e-12)
    assert run.mass == pytest.approx(run.poured, rel=1e-12)


def test_an_unbounded_run_at_a_huge_intensity_is_refused_up_front(capsys, write_case):
    """βc/(γ²αL) = 2e7 (intensity 1e8, c = 2e7) without max_steps: check and evolve refuse it naming source.

    Its steps follow the transport, its end waits for the exchange: at 2e5 (intensity 1e6) the
    run took 152 075 steps to its verdict. With max_steps it runs; at 2e5 check takes it.
    """
    text = ('[silo]\nshape = "interval"\nlength = 1.0\n[grid]\nh = 0.05\n[[source]]\nkind = "box"\n'
            'lower = [0.4]\nupper = [0.6]\nintensity = {}\n')  # fmt: skip
    case = write_case(text.format("1e8"))
    for command in ("check", "evolve"):
        status, err = _main(capsys, command, case)
        assert status == 2 and err.startswith("siloheap: error: source:") and "2e+07" in err, err
        assert len(err.splitlines()) == 1
    assert _main(capsys, "check", write_case(text.format("1e6")))[0] == 0
    assert _main(capsys, "check", write_case(text.format("1e8") + "[evolution]\nmax_steps = 10\n"))[0] == 0


def test_compare_refuses_a_huge_intensity_before_its_finite_element_solves(capsys, write_case, monkeypatch):
    """compare builds its evolution first, so the pour-rate bound (intensity 1e8: βc/(γ²αL) = 2e7)
    refuses the case before the similarity solves run (they would take their time and be thrown away)."""
    from siloheap.solutions import solve

    def never(*args, **kwargs):
        raise AssertionError("the finite elements were solved before the case was refused")

    monkeypatch.setattr(solve, "similarity", never)
    text = ('[silo]\nshape = "interval"\nlength = 1.0\n[grid]\nh = 0.05\n[[source]]\nkind = "box"\n'
            'lower = [0.4]\nupper = [0.6]\nintensity = 1e8\n')  # fmt: skip
    status, err = _main(capsys, "compare", write_case(text))
    assert status == 2 and err.startswith("siloheap: error: source:") and "2e+07" in err, err


def test_a_rolling_layer_below_the_slopes_round_off_is_refused_naming_beta(capsys, write_case):
    """β = 1e-9 on an interval of 1e9 (β/(γL) = 1e-18): similarity, stability, compare and check exit 2.

    The exchange α − |∇U| ≈ αβ/(γL) of the similarity state is below the slopes' rounding,
    ε·L/h of α: Newton failed (exit 1, "Factor is exactly singular"). The group is the
    model's own: L = 1e9 with β = 1e9 is the unit problem, and solves.
    """
    text = ('[silo]\nshape = "interval"\nlength = 1e9\n[material]\nbeta = {}\n[grid]\nh = 1e7\n[[source]]\n'
            'kind = "box"\nlower = [4e8]\nupper = [6e8]\nintensity = 1.0\n')  # fmt: skip
    case = write_case(text.format("1e-9"))
    for command in ("check", "similarity", "stability", "compare"):
        status, err = _main(capsys, command, case)
        assert status == 2 and err.startswith("siloheap: error: material.beta:"), (command, err)
        assert len(err.splitlines()) == 1 and "β/(γL) = 1e-18" in err
    assert _main(capsys, "similarity", write_case(text.format("1e9")))[0] == 0


def test_a_singular_newton_system_keeps_the_standard_output_clean(capfd, write_case):
    """A reference run cut at max_steps = 150 (rectangle 1 × 4.25, β = 0.01): Newton meets a singular system.

    SuperLU's BLAS wrote "On entry to DGEMV parameter number 2 had an illegal value" three
    times on descriptor 1 while factorising it, before --json's output (found by the
    hypothesis layer). Now: exit 1, one line on standard error, nothing on standard output.
    """
    from siloheap.interfaces.cli import main

    case = write_case('[silo]\nshape = "rectangle"\nsize = [1.0, 4.25]\n[material]\nbeta = 0.01\n[grid]\nh = 0.25\n'
                      '[evolution]\nmax_steps = 150\n[[source]]\nkind = "box"\nlower = [0.375, 2.0]\n'
                      'upper = [0.625, 2.25]\nintensity = 1.0\n')  # fmt: skip
    status = main(["stability", str(case), "--json", "--modes", "2"])
    out, err = capfd.readouterr()
    assert status == 1 and out == "" and len(err.splitlines()) == 1 and "did not converge" in err


def test_an_open_silo_narrower_than_the_lattice_is_refused_naming_h(capsys, write_case):
    """A pentagon 2 × 0.019, every edge open: the exact steady state's lattice has no node inside it.

    scikit-fmm then found "no zero contour" (exit 70, found by the hypothesis layer); now one
    line naming grid.h, exit 2.
    """
    pytest.importorskip("skfmm")
    vertices = [[1.0, 0.0], [0.309017, 0.0095106], [-0.809017, 0.0058779], [-0.809017, -0.0058779],
                [0.309017, -0.0095106]]  # fmt: skip
    case = write_case(f'[silo]\nshape = "polygon"\nvertices = {vertices}\n[grid]\nh = 0.25\n[boundary]\n'
                      'open = ["all"]\n[[source]]\nkind = "uniform"\nintensity = 1.0\n')  # fmt: skip
    status, err = _main(capsys, "steady", case, "--json")
    assert status == 2 and err.startswith("siloheap: error: grid.h:") and len(err.splitlines()) == 1, err


@pytest.mark.parametrize("h", [0.1, 0.01])
def test_the_exchange_bound_is_where_newton_stops_converging(h):
    """1D box, L = 1: the bound on β/(γL), ε·(L/h)/EXCHANGE_RTOL, is where Newton's decrement meets its tolerance.

    At twice the bound the finite elements converge (decrement ≤ 1e-8; measured 4e-9 to 6e-9)
    and c is exact (the source's mean, 0.2); at half of it the case is refused naming
    material.beta (Newton stalled there: decrement 2e-8 at h = 0.01 and 4e-8 at h = 0.1 for
    β = 1e-8 and 1e-9).
    """
    from siloheap.solutions.true import NEWTON_TOL

    bound = np.finfo(float).eps / h / validate.EXCHANGE_RTOL
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], 1.0)], h=h)
    result = sh.similarity(case.replace(material=sh.Material(beta=2 * bound)), "fe")
    assert result.meta["newton_decrement"] <= NEWTON_TOL and result.c == pytest.approx(0.2, rel=1e-12)
    _refused(lambda: sh.similarity(case.replace(material=sh.Material(beta=bound / 2)), "fe"), "material.beta")


def test_a_point_mass_of_1e300_solves():
    """A point mass of 1e300 at the interval's middle: c = 1e300 (mass over length), finite U and V."""
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Point([0.5], 1e300)], h=0.1)
    result = sh.similarity(case, "fe")
    assert result.c == pytest.approx(1e300, rel=1e-13)
    assert np.all(np.isfinite(result.U)) and np.all(np.isfinite(result.V))


def test_an_unwritable_mean_intensity_is_refused():
    """Intensity 5e-324 on a fifth of the interval: c = 1e-324 is no float at all — refused naming source."""
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], 5e-324)], h=0.1)
    _refused(lambda: sh.similarity(case, "fe"), "source")


def test_an_inlet_below_h_over_100_is_refused_by_the_finite_elements():
    """A ball of radius 1e-8 at h = 0.1 loads nothing on the mesh (a singular system): refused, a point suggested."""
    case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.0, 0.0], 1e-8, 1.0)], h=0.1)
    message = _refused(lambda: sh.similarity(case, "fe"), "source[0].radius")
    assert "point" in message


# --- the command line: check is evolve's judge; JSON without NaN; guards -----------------------


def test_check_describes_the_discretisation_evolve_takes(tmp_path):
    """The cylinder at h = 0.025: check reports the mesh evolve runs on (its nodes and c), not only the grid.

    Exact: c = mass rate / |Ω_h| = 0.09 π / |Ω_h| (f = 1 on B(0, 0.3)).
    """
    import json

    case = "examples/cases/cylinder.toml"
    out = _cli("check", case, "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["discretisation"] == "mesh"
    assert summary["nodes"] == summary["fe_nodes"]
    assert summary["c"] == pytest.approx(0.09 * np.pi / summary["discrete_area"], rel=1e-3)
    assert summary["material"] == {"alpha": 1.0, "beta": 1.0, "gamma": 1.0}


@pytest.mark.parametrize(
    "silo, evolution, key",
    [
        ('shape = "interval"\nlength = 1.0', 'discretisation = "mesh"', "evolution.discretisation"),
        ('shape = "disk"\nradius = 1.0', 'scheme = "node"', "evolution.discretisation"),
    ],
)
def test_check_refuses_what_evolve_refuses(tmp_path, silo, evolution, key):
    """[evolution] tables evolve cannot run: check says so too, with the same line and exit 2."""
    case = tmp_path / "c.toml"
    case.write_text(f'[silo]\n{silo}\n[[source]]\nkind = "uniform"\nintensity = 1.0\n[grid]\nh = 0.1\n'
                    f"[evolution]\n{evolution}\n")  # fmt: skip
    check, evolve = _cli("check", case), _cli("evolve", case)
    assert check.returncode == evolve.returncode == 2
    assert check.stderr == evolve.stderr and check.stderr.startswith(f"siloheap: error: {key}:")


def test_json_output_never_holds_nan():
    """A summary with NaN and inf: null in the JSON text (which parses strictly), one line naming them."""
    import json

    from siloheap.interfaces import printing

    text = printing.to_json({"a": float("nan"), "b": [1.0, float("inf")], "c": 2.5})
    assert json.loads(text, parse_constant=lambda name: pytest.fail(name)) == {"a": None, "b": [1.0, None], "c": 2.5}


@pytest.mark.parametrize(
    "args, option",
    [
        (["stability", "CASE", "--continuum", "--orders", "0:1000000000000"], "--orders"),
        (["stability", "CASE", "--continuum", "--orders", "5,20000"], "--orders"),
    ],
)
def test_size_guards_on_the_command_line(tmp_path, write_case, args, option):
    """--orders 0:10^12 was a MemoryError traceback: exit 2, one line naming the option."""
    case = write_case('[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "uniform"\nintensity = 1.0\n'
                      '[grid]\nh = 0.1\n')  # fmt: skip
    out = _cli(*[str(case) if a == "CASE" else a for a in args])
    assert out.returncode == 2 and option in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_numba_num_threads_0_is_bad_input(tmp_path, write_case):
    """NUMBA_NUM_THREADS=0 was an internal error inside numba: exit 2, one line naming the variable."""
    case = write_case('[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "uniform"\nintensity = 1.0\n'
                      '[grid]\nh = 0.1\n')  # fmt: skip
    out = subprocess.run(
        [sys.executable, "-m", "siloheap.interfaces.cli", "evolve", str(case)],
        capture_output=True, text=True, timeout=120, env={**os.environ, "NUMBA_NUM_THREADS": "0"},
    )  # fmt: skip
    assert out.returncode == 2 and out.stderr.startswith("siloheap: error: NUMBA_NUM_THREADS:")


def test_a_numerical_failure_is_exit_1_and_a_warning_one_line(monkeypatch, capsys, tmp_path, write_case):
    """A solver's RuntimeError (Newton not converging) is exit 1 with one line; library warnings one line at most."""
    import warnings

    from siloheap.interfaces import cli

    case = write_case('[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "uniform"\nintensity = 1.0\n'
                      '[grid]\nh = 0.1\n')  # fmt: skip

    def failing(args):
        raise RuntimeError("Newton did not converge in 50 iterations")

    def warning(args):
        for _ in range(3):
            warnings.warn("overflow encountered in multiply", RuntimeWarning)
        print("{}")

    from siloheap.interfaces import commands

    monkeypatch.setitem(cli.COMMANDS, "check", failing)
    assert cli.main(["check", str(case)]) == commands.EXIT_FAILED
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Newton did not converge" in err[0]
    monkeypatch.setitem(cli.COMMANDS, "check", warning)
    assert cli.main(["check", str(case)]) == 0
    captured = capsys.readouterr()
    assert captured.out == "{}\n"
    line = "siloheap: warning: RuntimeWarning: overflow encountered in multiply (and 2 more)"
    assert captured.err.strip().splitlines() == [line]


def test_a_similarity_pair_that_overflows_is_refused():
    """Intensity 1e307 with γ = 0.01: V ≈ c/(γα) = 1e309 is no float — refused naming source, not exit 70."""
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Uniform(1e307)], h=0.25, material=sh.Material(gamma=0.01))
    _refused(lambda: sh.similarity(case, "fe"), "source")


def test_check_takes_a_small_moving_inlet_that_evolve_takes(tmp_path, write_case):
    """A moving ball of radius 1e-6 (below h/100) has no similarity solution to refuse: check accepts it, as evolve."""
    case = write_case('[silo]\nshape = "rectangle"\nsize = [1, 1]\n[[source]]\nkind = "ball"\nradius = 1e-6\n'
                      'intensity = 1.0\npath = [[0, 0.3, 0.3], [5, 0.7, 0.7]]\n[grid]\nh = 0.1\n')  # fmt: skip
    assert _cli("check", case).returncode == 0


def test_stability_names_max_steps_when_its_reference_run_stopped_there(capsys, write_case):
    """The Table 1 box with evolution.max_steps = 10: the reference evolution stops at t ≈ 0.38, far from
    the similarity state (t ≈ 39), Newton cannot start from it, and the one line (exit 1) says why."""
    status, err = _main(capsys, "stability", write_case(TABLE_CASE + "[evolution]\nmax_steps = 10\n"))
    assert status == 1 and len(err.strip().splitlines()) == 1
    assert "evolution.max_steps = 10" in err, err
