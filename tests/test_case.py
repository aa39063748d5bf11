"""Case files: valid ones load, every kind of bad input is refused with a one-line message naming the key;
each discretisation of the case's h covers the silo's own area."""

import numpy as np
import pytest

import siloheap as sh
from siloheap.discretisations.grid import Grid
from siloheap.discretisations.mesh import mesh_silo
from siloheap.problem.case import load_case

from .conftest import TABLE_CASE


def test_table_case_loads(write_case):
    case = load_case(write_case(TABLE_CASE))
    assert isinstance(case.silo, sh.Interval) and case.silo.length == 1.0
    assert case.material == sh.Material(1.0, 1.0, 1.0)
    grid = Grid(case.silo, case.h)
    assert grid.shape == (1, 41)
    # Control volumes: half cells on the walls, so the discrete silo is exactly (0, 1).
    assert grid.area == pytest.approx(1.0, rel=1e-14)
    assert case.to_dict()["source"][0]["kind"] == "box"


def test_round_trip_through_dict(write_case):
    case = load_case(write_case(TABLE_CASE))
    again = sh.Case.from_dict(case.to_dict())
    assert again.to_dict() == case.to_dict()


BAD = [
    # (replace this, with this, key in the message, reason in the message)
    ("length = 1.0", "lenght = 1.0", "silo.lenght", "unknown key"),
    ("length = 1.0", "length = -1.0", "silo.length", "positive"),
    ("length = 1.0", 'length = "one"', "silo.length", "positive number"),
    ('shape = "interval"', 'shape = "cone"', "silo.shape", "unknown shape"),
    ("intensity = 0.1", "intensity = -0.1", "source[0].intensity", "positive"),
    ("intensity = 0.1", "intensity = 0.0", "source[0].intensity", "positive"),
    ("upper = [0.55]", "upper = [1.5]", "source[0]", "not inside the silo"),
    ("lower = [0.45]", "lower = [0.65]", "source[0].upper", "must exceed lower"),
    ('kind = "box"', 'kind = "cone"', "source[0].kind", "unknown kind"),
    ("intensity = 0.1", "intensity = 0.1\ncolour = 1", "source[0].colour", "unknown key"),
    ("h = 0.025", "h = -0.02", "grid.h", "positive"),
    ("h = 0.025", "h = true", "grid.h", "positive number"),
    ("[grid]\nh = 0.025", "[grid]\nh = 0.025\n[material]\nalpha = -1", "material.alpha", "positive"),
    ("[grid]\nh = 0.025", "[grid]\nh = 0.025\n[material]\ndelta = 1", "material.delta", "unknown key"),
    ("[grid]\nh = 0.025", "[grid]\nh = 0.025\n[evolution]\nsafety = 2.0", "evolution.safety", "(0, 1]"),
    ("[grid]\nh = 0.025", "[grid]\nh = 0.025\n[evolution]\nscheme = 'fast'", "evolution.scheme", "must be one of"),
    (
        "[grid]\nh = 0.025",
        "[grid]\nh = 0.025\n[evolution]\nsnapshots = [2.0, 1.0]",
        "evolution.snapshots",
        "increasing",
    ),
    ("[grid]\nh = 0.025", "[grid]\nh = 0.025\n[extra]\na = 1", "extra", "unknown key"),
]


@pytest.mark.parametrize("old, new, key, reason", BAD)
def test_bad_input_is_refused_with_its_key(write_case, old, new, key, reason):
    assert old in TABLE_CASE
    path = write_case(TABLE_CASE.replace(old, new, 1))
    with pytest.raises(sh.CaseError) as info:
        load_case(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{key}:"), message
    assert reason in message


def test_zero_source_is_refused(write_case):
    text = "source = []\n" + TABLE_CASE.split("[[source]]")[0] + "[grid]\nh = 0.025\n"
    with pytest.raises(sh.CaseError, match=r"^source: the source is zero"):
        load_case(write_case(text))


def test_missing_key_and_bad_toml(write_case, tmp_path):
    with pytest.raises(sh.CaseError, match=r"^grid\.h: missing"):
        load_case(write_case(TABLE_CASE.replace("h = 0.025", "")))
    with pytest.raises(sh.CaseError, match="not valid TOML"):
        load_case(write_case("[silo\nshape = 1"))
    with pytest.raises(sh.CaseError, match="cannot read the case file"):
        load_case(tmp_path / "absent.toml")


def test_two_dimensional_keys(write_case):
    disk = """
    [silo]
    shape = "disk"
    radius = 1.0
    [[source]]
    kind = "ball"
    center = [0.2, 0.0]
    radius = 0.1
    intensity = 1.0
    [[source]]
    kind = "point"
    at = [-0.5, 0.0]
    mass = 0.1
    [grid]
    h = 0.1
    """
    case = load_case(write_case(disk))
    assert isinstance(case.silo, sh.Disk) and len(case.source) == 2
    with pytest.raises(sh.CaseError, match=r"^source\[0\]: the ball .* is not inside the silo"):
        load_case(write_case(disk.replace("center = [0.2, 0.0]", "center = [0.95, 0.0]")))
    with pytest.raises(sh.CaseError, match=r"^source\[0\]: a ball needs exactly one of center"):
        load_case(write_case(disk.replace("center = [0.2, 0.0]", "")))
    with pytest.raises(sh.CaseError, match=r"^source\[1\]\.at: must be a list of 2"):
        load_case(write_case(disk.replace("at = [-0.5, 0.0]", "at = [0.5]")))
    with pytest.raises(sh.CaseError, match=r"^silo\.inner_radius: unknown key"):
        load_case(write_case(disk.replace("radius = 1.0", "radius = 1.0\ninner_radius = 0.2", 1)))


@pytest.mark.parametrize(
    "h, reason",
    [(0.03, "must divide"), (0.6, "must divide"), (1.0, "too coarse")],
)
def test_the_grid_checks_its_own_h(write_case, h, reason):
    """The case is the problem alone: h is checked by the discretisation that uses it.

    On an interval the grid's nodes must lie on the walls, so h must divide the length.
    """
    case = load_case(write_case(TABLE_CASE.replace("h = 0.025", f"h = {h}")))
    with pytest.raises(sh.CaseError, match=rf"^grid\.h: {reason}"):
        Grid(case.silo, case.h)


@pytest.mark.parametrize("h", [0.02, 0.04, 0.05, 0.1])
def test_every_discretisation_covers_the_lshape(h):
    """|Ω| = 3/4 for the unit L-shape (0, 1)² minus [1/2, 1]². The grid's control volumes — whole cells
    whose faces are the walls, the notch's included — and the mesh's triangles (the Courant triangulation
    where the notch lies on lines of spacing h, Triangle's mesh of the polygon where it does not) add up to
    it to round-off. An h that does not divide the notch's 1/2 (h = 0.04) is refused by the grid, naming
    grid.h (its full cells would end h/2 beyond or short of the notch's walls)."""
    silo = sh.LShape(1.0)
    assert mesh_silo(silo, h).area == pytest.approx(0.75, rel=1e-12)
    if round(0.5 / h) * h != pytest.approx(0.5, rel=1e-12):
        with pytest.raises(sh.CaseError, match=r"^grid\.h: must divide the distance 0\.5 .* every wall must be"):
            Grid(silo, h)
        return
    grid = Grid(silo, h)
    assert grid.layout == "cell" and grid.area == pytest.approx(0.75, rel=1e-12)
    assert np.all(grid.volume[grid.mask] == pytest.approx(h * h, rel=1e-12))


@pytest.mark.parametrize("h", [0.02, 0.05, 0.1])
def test_the_rectangle_grid_and_mesh_cover_it(h):
    """|Ω| = 1 × 0.5: half cells on the walls and quarter cells in the corners make it exactly, and so
    does the Courant triangulation on the same nodes."""
    silo = sh.Rectangle((1.0, 0.5))
    grid = Grid(silo, h)
    assert grid.layout == "vertex" and grid.area == pytest.approx(0.5, rel=1e-12)
    mesh = mesh_silo(silo, h, grid)
    assert mesh.area == pytest.approx(0.5, rel=1e-12)
    np.testing.assert_array_equal(mesh.points, grid.points)


@pytest.mark.parametrize("h", [0.1, 0.05])
@pytest.mark.parametrize("discretisation", ["grid", "mesh"])
def test_lshape_evolution_pours_into_the_silo_and_has_the_similarity_c(h, discretisation):
    """A box and a uniform rain on the unit L-shape: every integral is exact on both discretisations, so
    the evolution's c is the similarity's, c = ∫f/|Ω| = (0.2·0.2·1 + 0.75·0.05)/0.75, to round-off, and the
    mass Σ|C_i|(u + v) equals the poured mass to round-off."""
    source = [sh.Box([0.2, 0.1], [0.4, 0.3], 1.0), sh.Uniform(0.05)]
    options = sh.EvolutionOptions(discretisation=discretisation)
    case = sh.Case(silo=sh.LShape(1.0), source=source, h=h, evolution=options)
    c = (0.04 + 0.0375) / 0.75
    run = sh.evolve(case)
    assert run.converged
    assert run.c == pytest.approx(c, rel=1e-12)
    assert sh.similarity(case, "fe").c == pytest.approx(c, rel=1e-12)
    assert run.mass == pytest.approx(run.poured, rel=1e-12)
