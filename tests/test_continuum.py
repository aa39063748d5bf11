"""The continuum's modes: first-order convergence in the cells, agreement with the grid's
eigenvalues in 1D, the wall modes of the cylinder, and clear refusals (docs/stability.md §6)."""

import numpy as np
import pytest

import siloheap as sh
from siloheap.errors import CaseError
from siloheap.stability import analysis as st
from siloheap.stability.continuum import continuum_stability, operator


def box_case(intensity, h=0.01, material=None):
    """The 1D box of docs/stability.md: f on [0.4, 0.6], c = intensity / 5."""
    material = material or sh.Material()
    return sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], intensity)], h=h, material=material)


def cylinder(intensity=1.0, h=0.05):
    """The unit disk with f on B(0, 0.3): c = 0.09 · intensity."""
    return sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.0, 0.0], 0.3, intensity)], h=h)


def test_eigenvalues_converge_at_first_order_in_the_cells():
    row = continuum_stability(box_case(2.5), cells=(50, 100, 200, 400, 800)).rows[0]
    gaps = -np.diff(row.sigmas)
    orders = np.log2(gaps[:-1] / gaps[1:])
    assert np.all(np.abs(orders - 1.0) < 0.1), orders


@pytest.mark.parametrize("material", [sh.Material(), sh.Material(1.2, 2.0, 0.5)])
def test_1d_continuum_is_the_limit_of_the_grid_eigenvalues(material):
    """Two independent codes: the grid's analytic Jacobian at h = 0.01, 0.005, extrapolated
    at first order, and the continuum's cell-centred operator, extrapolated likewise."""
    grid = []
    for h in (0.01, 0.005):
        result = st.stability(box_case(2.5, h, material), modes=1)
        grid.append(complex(result.sigma, abs(result.eigenvalues[0].imag)))
    grid_limit = 2 * grid[1] - grid[0]
    row = continuum_stability(box_case(2.5, material=material)).rows[0]
    # Each extrapolation moves by < 2e-4 between successive pairs of discretisations.
    assert abs(row.sigma - grid_limit.real) < 1e-3
    assert abs(row.omega - grid_limit.imag) < 5e-3


def test_translation_is_not_a_mode_and_the_rest_is_conjugate_symmetric():
    A = operator(box_case(2.5), 0, 100).toarray()
    lam = np.linalg.eigvals(A)
    assert np.sum(np.abs(lam) < 1e-9) == 1  # u + const
    np.testing.assert_allclose(A @ np.r_[np.ones(100), np.zeros(100)], 0.0, atol=1e-12)
    row = continuum_stability(box_case(2.5)).rows[0]
    assert abs(complex(row.sigma, row.omega)) > 0.1 and row.omega > 0


def test_the_papers_1d_case_is_stable_and_half_intensity_is_not():
    assert continuum_stability(box_case(0.05)).rows[0].sigma < -0.1  # c = 0.01
    assert continuum_stability(box_case(2.5)).rows[0].sigma > 0.3  # c = 0.5


def test_cylinder_is_unstable_to_waves_along_its_wall():
    """The issue's cylinder (c = 0.09): low orders decay, orders from about 18 grow (cells)."""
    result = continuum_stability(cylinder(), orders=(0, 2, 6, 12, 22, 30), method="cells")
    sigma = {row.order: row for row in result.rows}
    assert sigma[0].sigma < -0.5  # the radial relaxation, ≈ −0.62
    for m in (2, 6, 12):
        assert sigma[m].sigma < -0.03
    for m in (22, 30):
        assert sigma[m].sigma > 0.02 and min(sigma[m].sigmas[1:]) > 0  # growing on 200 cells already
    # The wave along the wall: frequency √(βc)·m at r = 1.
    assert sigma[30].omega == pytest.approx(np.sqrt(0.09) * 30, rel=0.1)
    assert result.unstable_orders == [22, 30] and not result.stable
    assert result.leading.order == 30


def test_a_gentler_inlet_keeps_the_orders_that_grow_at_c_009_stable():
    result = continuum_stability(cylinder(0.2), orders=(20, 30, 60), method="cells")  # c = 0.018
    assert result.stable and all(row.sigma < -0.1 for row in result.rows)


def test_summary_is_json_ready():
    import json

    summary = continuum_stability(cylinder(), orders=(1, 30), method="cells").to_dict()
    assert json.loads(json.dumps(summary))["unstable_orders"] == [30]
    assert summary["orders_scanned"] == [1, 30] and summary["order"] == 30


@pytest.mark.parametrize(
    "case, kwargs, field",
    [
        (sh.Case(silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=0.05), {}, "silo"),
        (sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.2, 0.0], 0.1, 1.0)], h=0.05), {}, "source"),
        (sh.Case(silo=sh.Disk(1.0), source=[sh.Point([0.0, 0.0], 1.0)], h=0.05), {}, "source"),
        (box_case(1.0), {"orders": (1,)}, "orders"),
        (cylinder(), {"orders": (-1,)}, "orders"),
        (cylinder(), {"orders": (1.5,)}, "orders"),
        (cylinder(), {"orders": ("2",)}, "orders"),
        (cylinder(), {"orders": ()}, "orders"),
        (cylinder(), {"orders": (401,), "method": "cells"}, "orders"),
        (cylinder(), {"cells": (100,), "method": "cells"}, "cells"),
        (cylinder(), {"cells": (200, 100), "method": "cells"}, "cells"),
        (cylinder(), {"cells": (1000, 2000), "method": "cells"}, "cells"),
        (cylinder(), {"orders": (1601,)}, "orders"),
        (cylinder(), {"method": "chebyshev"}, "method"),
        (box_case(1.0), {"method": "spectral"}, "method"),
    ],
)
def test_refusals_name_the_field(case, kwargs, field):
    with pytest.raises(CaseError) as info:
        continuum_stability(case, **kwargs)
    assert info.value.key == field


CYLINDER = """
[silo]
shape = "disk"
radius = 1.0
[[source]]
kind = "ball"
center = [0.0, 0.0]
radius = 0.3
intensity = 1.0
[grid]
h = 0.05
"""


def test_cli_reports_the_continuum_modes(write_case, capsys):
    import json

    from siloheap.interfaces.cli import main

    path = write_case(CYLINDER)
    assert main(["stability", str(path), "--continuum", "--orders", "2,30", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    direct = continuum_stability(cylinder(), orders=(2, 30))
    assert summary["unstable_orders"] == [30] and summary["sigma"] == direct.leading.sigma
    assert main(["stability", str(path), "--continuum", "--orders", "0:3"]) == 0
    text = capsys.readouterr().out
    assert "orders 0–3: stable" in text and len(text.splitlines()) == 7
    assert main(["stability", str(path), "--continuum", "--orders", "2,30"]) == 0
    assert "unstable at 1 of them (the lowest: order 30)" in capsys.readouterr().out
    for args in (["--orders", "1:3"], ["--continuum", "--scan"], ["--continuum", "--orders", "3:1"]):
        assert main(["stability", str(path), *args]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "--" in err


# The spectral elements (siloheap.stability.spectral): the rightmost eigenvalue, resolved.


def test_spectral_elements_reproduce_the_independent_wall_branch():
    """An independent code (Chebyshev spectral elements in r, checked by shooting; issue 22)
    gives at c = 0.09 σ(18) = 0.00041, σ(20) = 0.01347, σ(30) = 0.07468, σ(40) = 0.13029,
    σ(200) = 0.733 (order 200 alone takes about 40 s: the slow test below); the wall wave's
    frequency is √(βc)·m/R."""
    result = continuum_stability(cylinder(), orders=(18, 20, 30, 40))
    assert result.method == "spectral"
    sigma = {row.order: row for row in result.rows}
    for m, expected in ((18, 0.00041), (20, 0.01347), (30, 0.07468), (40, 0.13029)):
        assert sigma[m].sigma == pytest.approx(expected, abs=1e-5), m
        assert np.ptp(sigma[m].sigmas) < 1e-6  # the three resolutions agree
    assert sigma[40].omega == pytest.approx(np.sqrt(0.09) * 40, rel=0.1)
    assert result.unstable_orders == [18, 20, 30, 40]


@pytest.mark.slow
def test_spectral_elements_reproduce_the_independent_code_at_order_200():
    """The independent code's σ(200) = 0.733 at c = 0.09 (the wall waves keep growing with the order)."""
    result = continuum_stability(cylinder(), orders=(200,))
    assert result.rows[0].sigma == pytest.approx(0.733, abs=1e-3)
    assert result.unstable_orders == [200]


def test_spectral_elements_find_the_cluster_the_cells_damp():
    """At c = 0.018 the independent code's rightmost eigenvalues are a cluster of radially
    oscillating modes at σ = −0.0931 (m = 20), −0.0903 (m = 60), where the first-order cells
    report lower branches (−0.108 at m = 20 on 400/800 cells): the cells' resolution in 1/N hid the cluster."""
    spectral = continuum_stability(cylinder(0.2), orders=(20, 60))
    cells = continuum_stability(cylinder(0.2), orders=(20, 60), method="cells")
    for row, expected, fv in zip(spectral.rows, (-0.0931, -0.0903), cells.rows):
        assert row.sigma == pytest.approx(expected, abs=1e-4)
        assert fv.sigma < expected - 0.01  # the cells miss it (−0.108 at m = 20, 400/800 cells)
    mode = spectral.rows[0]
    assert abs(mode.omega - 4.66) < 0.01  # not the wall wave's √(βc)·20 = 2.68


def test_spectral_and_cells_agree_where_both_resolve():
    """The radial relaxation m = 0 (σ = −0.619, ω = 1.252) and the slow orders 2 and 5 of the
    cylinder at c = 0.09: the cells' Richardson estimate and the spectral elements to 2e-3."""
    spectral = continuum_stability(cylinder(), orders=(0, 2, 5))
    cells = continuum_stability(cylinder(), orders=(0, 2, 5), method="cells")
    for a, b in zip(spectral.rows, cells.rows):
        assert abs(a.sigma - b.sigma) < 2e-3 and abs(a.omega - b.omega) < 2e-3, (a, b)
    assert spectral.rows[0].sigma == pytest.approx(-0.6192, abs=1e-4)
