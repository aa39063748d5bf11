"""Case files: valid ones load, every kind of bad input is refused with a one-line message naming the key."""

import pytest

import siloheap as sh
from siloheap.discretisations.grid import Grid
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
