"""Exports (siloheap.interfaces.export): VTK, a VTK time series, CSV and STL, read back and checked.

Each file is read back and compared with the result written and with the mathematics
it carries: Example 1's closed form (docs/method.md §6) in the CSV; in the STL the
facets cover the silo (their areas projected on the plane add up to |Ω|) and are no
steeper than the angle of repose, |∇U| ≤ α, so that every upward normal has
n_z ≥ 1/√(1 + α²) (docs/method.md §1); a grid evolution's VTK triangles cover the grid's
box, and the time series holds every snapshot at its time.
"""

import csv
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import siloheap as sh
from siloheap.interfaces.cli import main
from siloheap.interfaces.export import export, surface_facets
from siloheap.problem.options import EvolutionOptions
from siloheap.solutions.exact import example1

meshio = pytest.importorskip("meshio")


def _square(**evolution):
    return sh.Case(
        silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=0.1,
        evolution=EvolutionOptions(**evolution),
    )  # fmt: skip


def _triangle_areas(points, cells):
    """Areas of plane triangles, points (n, 2)."""
    a, b, c = (points[cells[:, k]] for k in range(3))
    (x1, y1), (x2, y2) = (b - a).T, (c - a).T
    return 0.5 * np.abs(x1 * y2 - x2 * y1)


def test_csv_of_example1_is_the_closed_form(tmp_path):
    """Example 1 (f = δ at 1/2 on (0, 1)) saved as CSV: columns x, U, V sorted by x, equal to the closed form."""
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Point([0.5], 1.0)], h=0.05)
    export(sh.similarity(case, "exact"), tmp_path / "ex1.csv")
    with open(tmp_path / "ex1.csv", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["x", "U", "V"]
    table = np.array(rows[1:], dtype=float)
    x = table[:, 0]
    assert np.all(np.diff(x) > 0)
    U, V = example1(x, 1.0, sh.Material())
    assert np.allclose(table[:, 1], U, atol=1e-15)
    finite = np.isfinite(V)
    assert np.allclose(table[finite, 2], V[finite], atol=1e-15)


def test_stl_surface_covers_the_silo_and_is_no_steeper_than_repose(tmp_path):
    """The finite-element heap of the square as STL: projected facet areas add up to |Ω| = 1,
    every normal points up with n_z ≥ 1/√(1 + α²) (|∇U| ≤ α), and the vertices are (x, y, U)."""
    fe = sh.similarity(_square(), "fe")
    assert main(["similarity", "--out", tmp_path / "heap.stl", _write(tmp_path)]) == 0
    text = (tmp_path / "heap.stl").read_text(encoding="ascii").split()
    normals = np.array([text[k + 2 : k + 5] for k, w in enumerate(text) if w == "facet"], dtype=float)
    vertices = np.array([text[k + 1 : k + 4] for k, w in enumerate(text) if w == "vertex"], dtype=float)
    assert len(normals) == len(fe.cells) and len(vertices) == 3 * len(fe.cells)
    alpha = fe.meta["case"]["material"]["alpha"]
    assert normals[:, 2].min() >= 1 / np.sqrt(1 + alpha**2) - 1e-9
    projected = _triangle_areas(vertices[:, :2], np.arange(len(vertices)).reshape(-1, 3))
    assert projected.sum() == pytest.approx(1.0, abs=1e-12)
    on_nodes = {tuple(np.round(p[:2], 9)): p[2] for p in vertices}
    for point, value in zip(fe.points, fe.U):
        assert on_nodes[tuple(np.round(point, 9))] == pytest.approx(value, abs=1e-9)
    verts, unit = surface_facets(fe)
    assert np.allclose(np.linalg.norm(unit, axis=1), 1.0)


def _write(tmp_path):
    path = tmp_path / "square.toml"
    path.write_text(
        '[silo]\nshape = "rectangle"\nsize = [1.0, 1.0]\n[[source]]\nkind = "ball"\ncenter = [0.5, 0.5]\n'
        "radius = 0.1\nintensity = 1.0\n[grid]\nh = 0.1\n",
        encoding="utf-8",
    )
    return path


def test_vtu_of_a_grid_evolution_covers_the_grid(tmp_path):
    """A grid evolution as .vtu: the grid's nodes cut into triangles that cover the unit square
    (areas add up to 1), with u and v as point data equal to the result's."""
    run = sh.evolve(_square(t_max=1.0))
    assert run.grid_shape is not None
    export(run, tmp_path / "run.vtu")
    mesh = meshio.read(tmp_path / "run.vtu")
    cells = mesh.cells_dict["triangle"]
    assert _triangle_areas(mesh.points[:, :2], cells).sum() == pytest.approx(1.0, abs=1e-12)
    assert np.array_equal(mesh.point_data["u"], run.u) and np.array_equal(mesh.point_data["v"], run.v)


def test_pvd_time_series_holds_each_snapshot_at_its_time(tmp_path):
    """evolve --snapshots 0.5 --t-max 1 --out run.pvd: a collection of two .vtu files at t = 0.5 and
    t = 1, each holding that time's u and v."""
    times = (0.5,)
    run = sh.evolve(_square(snapshots=times, t_max=1.0))
    paths = export(run, tmp_path / "run.pvd")
    sets = ET.parse(paths[0]).getroot().find("Collection").findall("DataSet")
    assert [float(s.get("timestep")) for s in sets] == [0.5, pytest.approx(run.t)]
    pieces = [meshio.read(tmp_path / s.get("file")) for s in sets]
    assert np.array_equal(pieces[0].point_data["u"], run.snapshot_u[0])
    assert np.array_equal(pieces[1].point_data["v"], run.v)


def test_exports_that_cannot_be_made_are_refused_before_computing(tmp_path, capsys):
    """An STL of a 1D heap and an STL of the exact method (no mesh): one line each, exit 2."""
    one = tmp_path / "one.toml"
    one.write_text(
        '[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "box"\nlower = [0.4]\nupper = [0.6]\n'
        "intensity = 0.1\n[grid]\nh = 0.05\n",
        encoding="utf-8",
    )
    assert main(["evolve", one, "--out", tmp_path / "one.stl"]) == 2
    assert main(["similarity", _write(tmp_path), "--method", "exact", "--out", tmp_path / "x.stl"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("siloheap: error: --out") for line in err)
