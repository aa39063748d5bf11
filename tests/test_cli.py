"""The command line: round trips through files, JSON that says what the library computed, exit codes."""

import json

import numpy as np
import pytest

import siloheap as sh
from siloheap.interfaces.cli import main

from .conftest import TABLE_CASE


def _run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_similarity_round_trip(write_case, tmp_path, capsys):
    case_path = write_case(TABLE_CASE)
    out = tmp_path / "fe.npz"
    code, text, _ = _run(
        capsys, "similarity", case_path, "--method", "fe", "--out", out, "--json", "--plot", tmp_path / "fe.png"
    )
    assert code == 0
    summary = json.loads(text)
    saved = sh.load_result(out)
    direct = sh.similarity(sh.load_case(case_path), "fe")
    np.testing.assert_array_equal(saved.U, direct.U)
    np.testing.assert_array_equal(saved.V_cells, direct.V_cells)
    assert saved.points.shape == (41, 1) and saved.cells.shape == (40, 2)
    assert summary["c"] == saved.c == pytest.approx(0.01)
    assert (tmp_path / "fe.png").stat().st_size > 0


def test_exact_and_vtk(write_case, tmp_path, capsys):
    case_path = write_case(TABLE_CASE)
    code, text, _ = _run(capsys, "similarity", case_path, "--method", "exact", "--json")
    assert code == 0 and json.loads(text)["V_min"] == pytest.approx(0.01)
    vtu = tmp_path / "fe.vtu"
    assert _run(capsys, "similarity", case_path, "--out", vtu)[0] == 0
    import meshio

    mesh = meshio.read(vtu)
    np.testing.assert_allclose(mesh.point_data["U"], sh.similarity(sh.load_case(case_path), "fe").U)


def test_evolve_round_trip_and_resume(write_case, tmp_path, capsys):
    case_path = write_case(TABLE_CASE)
    out = tmp_path / "run.npz"
    code, text, _ = _run(capsys, "evolve", case_path, "--out", out, "--json", "--checkpoint", tmp_path / "state.npz")
    assert code == 0
    summary = json.loads(text)
    saved = sh.load_result(out)
    assert summary["converged"] and saved.converged and saved.steps == summary["steps"]
    assert abs(summary["mass_error"]) < 1e-12
    for key in ("points", "u", "v", "t", "steps", "mass", "poured"):
        assert getattr(saved, key) is not None
    # Resuming from the final checkpoint reproduces the result without a step more.
    again = tmp_path / "again.npz"
    assert _run(capsys, "evolve", case_path, "--resume", tmp_path / "state.npz", "--out", again)[0] == 0
    resumed = sh.load_result(again)
    assert resumed.steps == saved.steps
    np.testing.assert_array_equal(resumed.u, saved.u)


def test_compare_and_table1_json(write_case, capsys):
    code, text, _ = _run(capsys, "compare", write_case(TABLE_CASE), "--json")
    assert code == 0
    result = json.loads(text)
    for key in ("U_fd_vs_fe", "V_fd_vs_fe", "t_stop", "steps", "U_fe", "U_fd", "V_fe", "V_fd"):
        assert key in result
    assert result["V_fe"] < 1e-14  # P0 at the midpoints is exact in 1D
    code, text, _ = _run(capsys, "table1", "--json", "--h", "0.025,0.0125")
    assert code == 0
    table = json.loads(text)
    assert [row["h"] for row in table["rows"]] == [0.025, 0.0125]
    assert set(table["rows"][0]) >= {"h", "U_fe", "U_fd", "V_fe", "V_fd", "t_stop", "steps"}
    assert table["orders"]["U_fe"]["fitted"] > 1.8
    assert table["orders"]["V_fe"] is None  # exact to round-off at the midpoints
    assert "midpoints" in table["comparison"]


BAD_COMMANDS = [
    (["similarity", "{case}", "--out", "x.txt"], "--out: must end in .npz or .vtu"),
    (["similarity", "{case}", "--method", "exact", "--out", "{tmp}/x.vtu"], "--out: a .vtu file needs"),
    (["evolve", "{case}", "--plot", "{tmp}/nodir/x.png"], "--plot: the directory"),
    (["evolve", "{missing}"], "cannot read the case file"),
    (["table1", "--h", "0.03"], "--h: every spacing must divide 1"),
]


@pytest.mark.parametrize("argv, message", BAD_COMMANDS)
def test_bad_input_exits_2_with_one_line(write_case, tmp_path, capsys, argv, message):
    case_path = write_case(TABLE_CASE)
    argv = [a.format(case=case_path, tmp=tmp_path, missing=tmp_path / "none.toml") for a in argv]
    code, out, err = _run(capsys, *argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and message in err


def test_bad_case_file_exits_2(write_case, capsys):
    code, _, err = _run(capsys, "evolve", write_case(TABLE_CASE.replace("intensity = 0.1", "intensity = -1")))
    assert code == 2 and err.strip() == "siloheap: error: source[0].intensity: must be positive (got -1)"


def test_resume_refuses_another_case(write_case, tmp_path, capsys):
    state = tmp_path / "state.npz"
    assert _run(capsys, "evolve", write_case(TABLE_CASE), "--checkpoint", state, "--max-steps", "10")[0] == 0
    other = write_case(TABLE_CASE.replace("intensity = 0.1", "intensity = 0.2"), "other.toml")
    code, _, err = _run(capsys, "evolve", other, "--resume", state)
    assert code == 2 and "was written for a different case" in err


def test_usage_errors_exit_2(capsys):
    assert main(["evolve"]) == 2
    assert main(["evolve", "case.toml", "--tol", "-1"]) == 2
    assert "--tol" in capsys.readouterr().err


DISK_CASE = """
[silo]
shape = "disk"
radius = 1.0

[[source]]
kind = "ball"
path = [[0.0, -0.4, 0.0], [2.0, 0.4, 0.0]]
radius = 0.15
intensity = 1.0

[grid]
h = 0.1

[evolution]
t_max = 3.0
snapshots = [1.0, 2.0]
discretisation = "grid"
"""


def test_evolve_2d_with_a_moving_inlet(write_case, tmp_path, capsys):
    """A case file with a moving ball on the grid: the run pours π r² f t (the cells' exact areas),
    keeps it all, and saves the active nodes."""
    out = tmp_path / "disk.npz"
    code, text, _ = _run(capsys, "evolve", write_case(DISK_CASE), "--out", out, "--json")
    assert code == 0
    summary = json.loads(text)
    result = sh.load_result(out)
    assert summary["stop"] == "t_max" and not summary["converged"]
    assert result.poured == pytest.approx(np.pi * 0.15**2 * 3.0, rel=1e-12)
    assert abs(summary["mass_error"]) < 1e-12
    assert np.all(np.hypot(*result.points.T) <= 1.0 + 1e-12)
    np.testing.assert_array_equal(result.snapshot_t, [1.0, 2.0])
    assert result.on_grid(result.u).shape == tuple(result.grid_shape)


def test_evolve_on_the_mesh_with_a_moving_inlet(write_case, tmp_path, capsys):
    """The same moving ball on the disk's triangulation (the default there): the poured mass is the
    P1 load's, π r² f t to its clipped quadrature (relative error below 1e-3 at h = 0.1), all kept."""
    out = tmp_path / "disk.npz"
    text_case = DISK_CASE.replace('discretisation = "grid"', 'discretisation = "auto"')
    code, text, _ = _run(capsys, "evolve", write_case(text_case), "--out", out, "--json")
    assert code == 0
    summary = json.loads(text)
    result = sh.load_result(out)
    assert result.cells is not None and result.grid_shape is None
    assert result.poured == pytest.approx(np.pi * 0.15**2 * 3.0, rel=1e-3)
    assert abs(summary["mass_error"]) < 1e-12
    np.testing.assert_array_equal(result.snapshot_t, [1.0, 2.0])


def test_compare_2d_json(write_case, capsys):
    square = """
    [silo]
    shape = "rectangle"
    size = [1.0, 1.0]
    [[source]]
    kind = "ball"
    center = [0.5, 0.5]
    radius = 0.1
    intensity = 1.0
    [grid]
    h = 0.05
    """
    code, text, _ = _run(capsys, "compare", write_case(square), "--json")
    assert code == 0
    result = json.loads(text)
    assert {"U_fd_vs_fe", "V_fd_vs_fe", "t_stop", "steps"} <= set(result)
    assert result["compared_nodes"] == 21 * 21  # the FE and FD share all nodes
    assert result["U_fd_vs_fe"] < 1e-2 and result["V_fd_vs_fe"] < 5e-2  # measured 8.4e-3 and 3.5e-2 at N = 21
    assert "U_fe" not in result  # no exact solution on a square


def test_numerical_failure_exits_1_and_keeps_the_state(write_case, tmp_path, capsys, monkeypatch):
    """A time step that collapses: a one-line message, exit code 1, the state on disk.

    The collapse threshold is raised to the first step itself. (An intensity of 1e300 used to
    end so, its first step judged a collapse against a unit pour's; it is now refused up front
    without max_steps, and runs with it: tests/test_extremes.py.)
    """
    from siloheap.evolution import control

    monkeypatch.setattr(control, "DT_MIN_RTOL", 10.0)
    case = write_case(TABLE_CASE)
    state = tmp_path / "state.npz"
    code, out, err = _run(capsys, "evolve", case, "--checkpoint", state)
    assert code == 1 and out == ""
    assert err.count("\n") == 1 and "evolution failed" in err and str(state) in err
    _, _, saved = __import__("siloheap.evolution.trackers", fromlist=["load_checkpoint"]).load_checkpoint(state)
    assert np.all(np.isfinite(saved.v))
