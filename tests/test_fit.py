"""Fitting the angle of repose and the rolling length ℓ = β/γ to a scanned heap (siloheap.analyses.fit).

The scans are computed: the exact similarity heap (docs/method.md §3: in 1D
U' = αG/(βF(L)/(γL) + |G|), G(x) = (x/L)F(L) − F(x); on a disk with a centred ball the radial
formula U_r = ψ_r/V, V = c/(γα) + |ψ_r|/α) at known (α, ℓ), lifted by an offset, with
Gaussian noise added; the fit must give the parameters back within its 95 % intervals.
"""

import json
import math

import numpy as np
import pytest

import siloheap as sh
from siloheap.analyses.fit import fit_heap, heap_surface, read_scan
from siloheap.errors import CaseError
from siloheap.interfaces.cli import main
from siloheap.solutions.exact import exact_at

#: The material of the computed scans: α = tan 35°, ℓ = β/γ.
ALPHA, ELL, OFFSET = math.tan(math.radians(35.0)), 0.4, 2.0


def _interval_case(alpha=1.0, beta=1.0, gamma=1.0):
    """Ω = (0, 1), f = 0.1 on [0.45, 0.55]."""
    material = sh.Material(alpha=alpha, beta=beta, gamma=gamma)
    return sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 0.1)], h=0.05, material=material)


def _disk_case():
    """The unit disk, f = 1 on B(0, 0.3): radially symmetric, exact."""
    return sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.0, 0.0], 0.3, 1.0)], h=0.1)


def test_the_shape_depends_on_alpha_and_the_rolling_length_only():
    """(β, γ) → (kβ, kγ) leaves U unchanged (its equation holds ℓ = β/γ only), while V scales by 1/k."""
    x = np.linspace(0.0, 1.0, 41)[:, None]
    U1, V1, _ = exact_at(_interval_case(0.7, 0.4, 1.0), x)
    U2, V2, _ = exact_at(_interval_case(0.7, 1.2, 3.0), x)
    assert np.max(np.abs(U1 - U2)) < 1e-15
    assert np.allclose(V2, V1 / 3.0, rtol=1e-13)


def test_a_noise_free_scan_is_fitted_exactly():
    """Without noise the least-squares minimum is the true (α, ℓ, offset), to the solver's tolerances."""
    case = _interval_case()
    x = np.linspace(0.0, 1.0, 61)[:, None]
    z = heap_surface(case, ALPHA, ELL, x) + OFFSET
    result = fit_heap(case, x, z)
    assert result.success and result.method == "exact"
    assert result.alpha == pytest.approx(ALPHA, rel=1e-8)
    assert result.rolling_length == pytest.approx(ELL, rel=1e-8)
    assert result.offset == pytest.approx(OFFSET, rel=1e-10)
    assert result.angle == pytest.approx(35.0, rel=1e-8)
    assert result.residual_rms < 1e-10


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_noisy_1d_scan_is_fitted_within_its_intervals(seed):
    """81 points of the 1D heap, noise 0.5 % of max U: the truth lies inside every 95 % interval.

    The intervals are also tight (half-widths under 10 % of the value for α and ℓ; measured
    1 % and 7–8 %: the two are strongly correlated), and the residual's rms is the
    noise's standard deviation (within 20 %, 78 degrees of freedom).
    """
    case = _interval_case()
    x = np.linspace(0.0, 1.0, 81)[:, None]
    U = heap_surface(case, ALPHA, ELL, x)
    sigma = 5e-3 * U.max()
    z = U + OFFSET + np.random.default_rng(seed).normal(0.0, sigma, len(x))
    result = fit_heap(case, x, z)
    assert result.success
    for truth, (low, high), value in (
        (ALPHA, result.alpha_interval, result.alpha),
        (ELL, result.rolling_length_interval, result.rolling_length),
        (OFFSET, result.offset_interval, result.offset),
        (35.0, result.angle_interval, result.angle),
    ):
        assert low < truth < high
        assert low < value < high
    assert (result.alpha_interval[1] - result.alpha_interval[0]) / 2 < 0.1 * ALPHA
    assert (result.rolling_length_interval[1] - result.rolling_length_interval[0]) / 2 < 0.1 * ELL
    assert result.residual_rms == pytest.approx(sigma, rel=0.2)


def test_the_intervals_of_cylinder_scans_cover_the_truth():
    """20 scans of the disk's radial heap, 200 scattered (x, y, z) points each, noise 0.2 % of max U.

    A 95 % interval holds the truth in 19 of 20 scans on average; at least 16 of 20 is
    asked (a calibrated interval misses that by chance with probability 0.3 %). Measured:
    18 of 20 for α and for ℓ.
    """
    case = _disk_case()
    covered = {"alpha": 0, "rolling_length": 0}
    for seed in range(20):
        rng = np.random.default_rng(seed)
        theta, r = rng.uniform(0.0, 2 * np.pi, 200), np.sqrt(rng.uniform(0.0, 0.95, 200))
        points = np.column_stack([r * np.cos(theta), r * np.sin(theta)])
        U = heap_surface(case, 0.8, 0.3, points)
        z = U + 1.0 + rng.normal(0.0, 2e-3 * U.max(), len(points))
        result = fit_heap(case, points, z, start=(1.0, 1.0))
        assert result.success and result.method == "exact"
        covered["alpha"] += result.alpha_interval[0] < 0.8 < result.alpha_interval[1]
        covered["rolling_length"] += result.rolling_length_interval[0] < 0.3 < result.rolling_length_interval[1]
    assert min(covered.values()) >= 16, covered


def test_the_finite_elements_fit_a_square_scan_back():
    """Where no closed form exists (a square) U is the true FE solution; a scan made by it is fitted back.

    Noise-free, so α and ℓ come back to the difference Jacobian's accuracy (1e-5 relative).
    """
    case = sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.15, 1.0)], h=0.1)
    xs = np.linspace(0.05, 0.95, 7)
    points = np.array([[x, y] for x in xs for y in xs])
    z = heap_surface(case, 0.9, 0.5, points, method="fe") + 0.3
    result = fit_heap(case, points, z, start=(1.2, 0.8))
    assert result.method == "fe" and result.success
    assert result.alpha == pytest.approx(0.9, rel=1e-5)
    assert result.rolling_length == pytest.approx(0.5, rel=1e-5)


def test_the_fit_command_reads_a_csv_scan(tmp_path, capsys):
    """``siloheap fit CASE SCAN.csv --json`` on a computed 1D scan with a header: α, ℓ and intervals."""
    case_file = tmp_path / "case.toml"
    case_file.write_text(
        '[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "box"\nlower = [0.45]\nupper = [0.55]\n'
        'intensity = 0.1\n[grid]\nh = 0.05\n'
    )
    x = np.linspace(0.0, 1.0, 41)
    z = heap_surface(_interval_case(), ALPHA, ELL, x[:, None]) + OFFSET
    scan = tmp_path / "scan.csv"
    scan.write_text("x,z\n" + "".join(f"{a:.17g},{b:.17g}\n" for a, b in zip(x, z)))
    assert main(["fit", str(case_file), str(scan), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["alpha"] == pytest.approx(ALPHA, rel=1e-8)
    assert out["rolling_length"] == pytest.approx(ELL, rel=1e-8)
    assert out["confidence"] == 0.95 and out["points"] == 41
    assert len(out["alpha_interval"]) == 2


def test_a_bad_scan_is_refused(tmp_path):
    """Rows of the wrong width, and points outside the silo, are bad input."""
    scan = tmp_path / "scan.csv"
    scan.write_text("0.1,0.2,0.3\n0.2,0.3,0.4\n")
    with pytest.raises(CaseError, match="2 numbers"):
        read_scan(scan, 1)
    with pytest.raises(CaseError, match="outside the silo"):
        fit_heap(_interval_case(), np.array([[0.1], [0.5], [0.9], [1.5]]), np.zeros(4))


@pytest.mark.slow
def test_the_jacobian_on_a_local_cluster_gives_the_serial_fit():
    """The difference Jacobian's solves evaluated on a LocalCluster: the same fit, bit for bit.

    Slow: the cluster's start takes 15–35 s on a shared 2-core machine.
    """
    pytest.importorskip("distributed")
    case = _interval_case()
    x = np.linspace(0.0, 1.0, 41)[:, None]
    U = heap_surface(case, ALPHA, ELL, x)
    z = U + OFFSET + np.random.default_rng(4).normal(0.0, 5e-3 * U.max(), len(x))
    serial = fit_heap(case, x, z)
    local = fit_heap(case, x, z, scheduler="local", workers=2)
    assert (local.alpha, local.rolling_length, local.offset) == (serial.alpha, serial.rolling_length, serial.offset)
    assert local.alpha_interval == serial.alpha_interval and local.evaluations == serial.evaluations
