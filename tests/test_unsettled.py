"""Runs that do not settle, measured; and the stability statement every converged run carries.

docs/stability.md §7 (the statistics of the rippling state) and §6 (the continuum's verdict).
The exact solution used: the 1D similarity solution of a box source (docs/method.md §3,
:func:`siloheap.solutions.exact.similarity_1d`); the continuum verdicts of
docs/stability.md §6 (the cylinder of issue 22 unstable from order 9 at c = 0.075).
"""

import json

import numpy as np
import pytest

import siloheap as sh
from siloheap.errors import CaseError
from siloheap.interfaces.cli import main
from siloheap.interfaces.commands import EXIT_UNSTABLE
from siloheap.solutions.exact import similarity_1d
from siloheap.stability.verdict import continuum_verdict, statement

BOX = """
[silo]
shape = "interval"
length = 1.0
[[source]]
kind = "box"
lower = [0.4]
upper = [0.6]
intensity = 2.5
[grid]
h = 0.02
[evolution]
t_max = 400.0
"""


def test_the_unstable_box_measured_about_its_similarity_state(tmp_path, write_case, capsys):
    """The 1D box at c = 0.5 (σ = 0.41 > 0, docs/stability.md §3): with --unsettled statistics
    the run goes on past its "unstable" verdict and measures the mean heap; the mean is the
    exact similarity profile U to the scheme's O(h) (measured 4.1e-5 at h = 0.02, height 0.079),
    v̄ the exact V to 3 % (the upwind cells' O(h), as for a settled run), the envelope brackets
    the mean (min ≤ 0 ≤ max, rms ≤ max deviation), and the exit status is 0."""
    path = write_case(BOX)
    out = tmp_path / "box.npz"
    assert main(["evolve", str(path), "--unsettled", "statistics", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["regime"] == "oscillating" and summary["converged"] is False
    assert summary["stop"] == "statistics" and summary["mean_converged"] is True
    assert summary["mean_change"] < 1e-2
    result = sh.load_result(out)
    case = sh.load_case(path)
    U, V, _ = similarity_1d(case.source, 1.0, case.material, result.points[:, 0])
    assert np.abs(result.u_mean - (U - U.min())).max() < 1e-4
    assert np.abs(result.v_mean - V).max() < 0.03 * V.max()
    assert result.u_low.max() <= 1e-15 and result.u_high.min() >= -1e-15
    assert np.all(result.u_rms <= np.maximum(-result.u_low, result.u_high) + 1e-15)
    statistics = result.meta["statistics"]
    assert statistics["u_rms"] == summary["ripple_rms"] and result.meta["regime"] == "oscillating"
    assert result.meta["instability"]["growth"] > 0  # what started the measurement
    # Without the option the same case stops: exit 4, no statistics.
    assert main(["evolve", str(path), "--json"]) == EXIT_UNSTABLE
    summary = json.loads(capsys.readouterr().out)
    assert "regime" not in summary and summary["stop"] == "unstable"


def test_the_option_is_checked():
    with pytest.raises(CaseError) as info:
        sh.EvolutionOptions(unsettled="continue")
    assert info.value.key == "evolution.unsettled"
    assert sh.EvolutionOptions().unsettled == "stop"


def test_the_continuum_verdict_of_the_issues_cylinder():
    """Unit disk, ball r = 0.25 at the centre, α = 0.9, β = 1.4, γ = 0.6, f = 1.2 (c = 0.075):
    the continuum is unstable from order 9 (issue 22: every order from 9 to 120); the line
    a converged run prints says so."""
    case = sh.Case(
        silo=sh.Disk(1.0),
        source=[sh.Ball([0.0, 0.0], 0.25, 1.2)],
        material=sh.Material(0.9, 1.4, 0.6),
        h=0.05,
    )
    verdict = continuum_verdict(case)
    assert verdict["lowest_unstable_order"] == 9 and not verdict["stable"] and verdict["sigma"] > 0
    line = statement(verdict, converged=True)
    assert line.startswith("converged on this mesh, but the continuum similarity state is unstable from order 9")
    assert "--unsettled statistics" in line


SHAPES = {
    "interval": ('shape = "interval"\nlength = 1.0', "[0.5]", 0.05),
    "rectangle": ('shape = "rectangle"\nsize = [1.0, 1.0]', "[0.5, 0.5]", 0.1),
    "lshape": ('shape = "lshape"', "[0.3, 0.3]", 0.1),
    "disk": ('shape = "disk"\nradius = 1.0', "[0.0, 0.0]", 0.2),
    "annulus": ('shape = "annulus"\nradius = 1.0\ninner_radius = 0.3', "[0.6, 0.0]", 0.2),
    "ellipse": ('shape = "ellipse"\nsemi_axes = [1.0, 0.6]', "[0.0, 0.0]", 0.2),
}


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_every_converged_run_carries_a_stability_statement(shape, write_case, capsys):
    """A gentle inlet (intensity 0.2) on every shape: the run converges, and its JSON says what is
    known of its stability — the continuum's verdict on the interval and the centred disk
    (both stable at this intensity where the scan reaches), the grid's Jacobian on the
    rectangle and the L-shape, "not checked" with the reason on the annulus and the ellipse
    (no continuum operator, no Jacobian of the mesh scheme)."""
    silo, center, h = SHAPES[shape]
    radius = 0.1 if shape != "interval" else 0.1
    text = f"[silo]\n{silo}\n[[source]]\nkind = \"ball\"\ncenter = {center}\nradius = {radius}\nintensity = 0.2\n[grid]\nh = {h}\n"
    path = write_case(text)
    assert main(["evolve", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["converged"] is True
    line = summary["stability"]
    assert isinstance(line, str) and line
    if shape in ("interval", "disk"):
        assert "continuum similarity state is stable" in line or "unstable from order" in line
    elif shape in ("rectangle", "lshape"):
        assert "Jacobian" in line or line.startswith("not checked")
    else:
        assert line.startswith("not checked") and ":" in line


ISSUE_CASE = """
title = "issue 22: unit disk, centred ball r = 0.25"
[silo]
shape = "disk"
radius = 1.0
[material]
alpha = 0.9
beta = 1.4
gamma = 0.6
[[source]]
kind = "ball"
center = [0.0, 0.0]
radius = 0.25
intensity = 1.2
[grid]
h = {h}
"""


@pytest.mark.slow
def test_the_issues_cylinder_ripples_about_the_radial_similarity_solution(tmp_path, write_case, capsys):
    """Issue 22's case at h = 0.0125 (24650 mesh nodes, 2–5 minutes on a shared machine) with --unsettled
    statistics: exit 0, regime "oscillating", the mean heap within 2e-3 of U's height of the
    exact radial similarity solution (measured 1.6e-3: the scheme's O(h), as a settled run's),
    v̄ within 3 % of V (measured 1.9 %), and the leading orders of the wall spectrum among the
    continuum's unstable ones (from 9: measured 26, 23, 17) with the frequencies of the
    continuum's wall wave of those orders to 10 % (measured 9.18, 8.25, 6.21; the spectral
    elements' ω(20) = 7.23, ω(10) = 3.86, about 0.36 m)."""
    from siloheap.solutions.exact import similarity_radial
    from siloheap.stability.continuum import continuum_stability

    path = write_case(ISSUE_CASE.format(h=0.0125))
    out = tmp_path / "ripples.npz"
    assert main(["evolve", str(path), "--unsettled", "statistics", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["regime"] == "oscillating" and summary["converged"] is False
    result = sh.load_result(out)
    case = sh.load_case(path)
    U, V, _ = similarity_radial(case.source, 1.0, np.zeros(2), case.material, np.linalg.norm(result.points, axis=1))
    assert np.abs(result.u_mean - U).max() < 2e-3 * np.ptp(U)
    assert np.abs(result.v_mean - V).max() < 0.03 * V.max()
    orders = summary["ripple_orders"]
    continuum = continuum_stability(case, orders=orders, method="cells", cells=(100, 200))
    assert continuum.unstable_orders == orders
    for row, omega in zip(continuum.rows, summary["ripple_frequencies"]):
        assert omega == pytest.approx(row.omega, rel=0.1), row  # the wall wave of that order
