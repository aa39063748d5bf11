"""Physical units in case files, each conversion against a hand calculation (docs/units.md §1–§2).

The hand calculations: 1 t = 1000 kg, 1 h = 3600 s, 1 deg = π/180 rad, 1 cm = 0.01 m;
α = tan φ, β = ℓ·γ, f = feed/(ρ_b |inlet|) with |inlet| = π r² for a ball, (upper − lower)
for a box, |Ω| for a uniform feed, and a point's mass = feed/ρ_b.
"""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import siloheap as sh
from siloheap.problem import units

ROOT = Path(__file__).resolve().parents[1]


def _case(silo=None, material=None, source=None, h="0.25 m"):
    return sh.Case.from_dict(
        {
            "silo": silo or {"shape": "disk", "radius": "3 m"},
            "material": material
            or {
                "angle_of_repose": "25 deg",
                "rolling_length": "5 cm",
                "exchange_rate": "10 /s",
                "bulk_density": "780 kg/m^3",
            },
            "source": source or [{"kind": "point", "at": ["0 m", "0 m"], "feed": "50 t/h"}],
            "grid": {"h": h},
        }
    )


def test_import_does_not_load_pint():
    """``import siloheap`` (and a dimensionless case) never imports pint."""
    code = "import sys, siloheap as sh\nsh.load_case('examples/cases/cylinder.toml')\nprint('pint' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "False"


def test_material_from_physical_constants():
    """α = tan 25°, β = ℓγ = 0.05 m × 10 /s = 0.5 m/s, γ = 10 /s, ρ_b = 780 kg/m³."""
    case = _case()
    assert case.material.alpha == pytest.approx(math.tan(25 * math.pi / 180), rel=1e-15)
    assert case.material.beta == pytest.approx(0.5, rel=1e-15)
    assert case.material.gamma == 10.0
    assert case.material.bulk_density == 780.0
    assert case.units == units.Units()
    # the same material from Python, and beta, gamma given with units directly
    material = sh.Material(angle_of_repose="25 deg", rolling_length="0.05 m", exchange_rate="10 /s", bulk_density=780.0)
    assert material == case.material
    assert sh.Material(alpha=0.5, beta="2 cm/s", gamma="36 /h") == sh.Material(0.5, 0.02, 0.01)


def test_lengths_in_any_unit_become_metres():
    """3 m, 300 cm and 0.003 km are one radius; the grid's h = 25 cm = 0.25 m."""
    for radius in ("3 m", "300 cm", "0.003 km"):
        case = _case(silo={"shape": "disk", "radius": radius, "center": ["1 m", "-50 cm"]}, source=[
            {"kind": "point", "at": ["1 m", "-0.5 m"], "feed": "50 t/h"}
        ])
        assert case.silo.radius == pytest.approx(3.0, rel=1e-15)
        assert case.silo.center == (1.0, -0.5)
    assert _case().h == 0.25
    rect = _case(silo={"shape": "rectangle", "size": ["6 m", "400 cm"]}, source=[{"kind": "uniform", "feed": "1 t/h"}])
    assert rect.silo.size == (6.0, 4.0)
    poly = _case(silo={"shape": "polygon", "vertices": [["0 m", "0 m"], ["6 m", "0 m"], ["0 m", "6 m"]]},
                 source=[{"kind": "point", "at": ["1 m", "1 m"], "feed": "1 t/h"}])
    assert poly.silo.area == pytest.approx(18.0)


def test_feed_becomes_the_intensity_of_each_inlet():
    """50 t/h of ρ_b = 780 kg/m³ is Q = 50000/3600/780 m³/s; f = Q/|inlet|, a point's mass Q."""
    q = 50000 / 3600 / 780
    point = _case().source.terms[0]
    assert point.mass == pytest.approx(q, rel=1e-14)
    ball = _case(source=[{"kind": "ball", "center": ["1.5 m", "0 m"], "radius": "25 cm", "feed": "50 t/h"}])
    assert ball.source.terms[0].intensity == pytest.approx(q / (math.pi * 0.25**2), rel=1e-14)
    box = _case(source=[{"kind": "box", "lower": ["-0.5 m", "0 m"], "upper": ["0.5 m", "0.2 m"], "feed": "50 t/h"}])
    assert box.source.terms[0].intensity == pytest.approx(q / 0.2, rel=1e-14)
    rain = _case(source=[{"kind": "uniform", "feed": "50 t/h"}])
    assert rain.source.terms[0].intensity == pytest.approx(q / (math.pi * 9), rel=1e-14)
    moving = _case(source=[{"kind": "ball", "path": [["0 s", "0 m", "0 m"], ["1 h", "1 m", "0 m"]],
                            "radius": "0.2 m", "feed": "50 t/h"}])
    term = moving.source.terms[0]
    assert term.path[1].tolist() == [3600.0, 1.0, 0.0]
    assert term.intensity == pytest.approx(q / (math.pi * 0.04), rel=1e-14)
    # every inlet pours the same volume per time
    assert ball.source.terms[0].total_mass(None, None) == pytest.approx(q, rel=1e-14)


def test_feed_in_1d_is_per_unit_width():
    """In 1D a feed is a mass per time and width: 5 t/h/m on a ball of radius 0.25 m gives f = Q/(2 × 0.25 m)."""
    q = 5000 / 3600 / 780
    case = _case(silo={"shape": "interval", "length": "6 m"},
                 source=[{"kind": "ball", "center": ["3 m"], "radius": "0.25 m", "feed": "5 t/h/m"}], h="0.1 m")
    assert case.source.terms[0].intensity == pytest.approx(q / 0.5, rel=1e-14)
    point = _case(silo={"shape": "interval", "length": "6 m"},
                  source=[{"kind": "point", "at": ["3 m"], "feed": "5 t/h/m"}])
    assert point.source.terms[0].mass == pytest.approx(q, rel=1e-14)
    assert units.Units().of("volume", 1) == "m^2" and units.Units().of("mass", 1) == "kg/m"


def test_a_case_in_units_is_the_same_problem_as_in_si_numbers():
    """The case in units and the case written in SI numbers have equal problems and equal FE solutions."""
    q = 50000 / 3600 / 780
    si = sh.Case.from_dict({
        "silo": {"shape": "disk", "radius": 3.0},
        "material": {"alpha": math.tan(25 * math.pi / 180), "beta": 0.5, "gamma": 10.0, "bulk_density": 780.0},
        "source": [{"kind": "point", "at": [0.0, 0.0], "mass": q}],
        "grid": {"h": 0.5},
    })
    physical = _case(h="50 cm")
    assert physical.problem_dict() == si.problem_dict()
    a, b = sh.similarity(physical, "fe"), sh.similarity(si, "fe")
    assert np.array_equal(a.U, b.U) and np.array_equal(a.V, b.V)
    assert physical.units == units.Units() and si.units == units.Units()  # bulk_density: a case in units


def test_a_dimensionless_case_is_unchanged():
    """examples/cases/cylinder.toml has no units: none recorded, its tables as before (α, β, γ only)."""
    case = sh.load_case(ROOT / "examples" / "cases" / "cylinder.toml")
    assert case.units is None
    assert set(case.to_dict()["material"]) == {"alpha", "beta", "gamma"}
    assert sh.Case.from_dict(case.to_dict()).problem_dict() == case.problem_dict()


@pytest.mark.parametrize(
    "change, message",
    [
        ({"silo": {"shape": "disk", "radius": "3 s"}}, "silo.radius: must be a length (got '3 s')"),
        ({"material": {"alpha": 0.5}}, "source[0].feed: needs [material] bulk_density"),
        ({"material": {"angle_of_repose": 25}},
         "material.angle_of_repose: needs a unit of angle, e.g. '25 deg' (got 25)"),
        ({"material": {"angle_of_repose": "25 m"}}, "material.angle_of_repose: must be an angle (got '25 m')"),
        ({"material": {"angle_of_repose": "95 deg"}},
         "material.angle_of_repose: must be less than 90 deg (got '95 deg')"),
        ({"material": {"alpha": 0.5, "angle_of_repose": "25 deg"}},
         "material.angle_of_repose: give alpha or angle_of_repose, not both"),
        ({"material": {"rolling_length": "5 cm"}}, "material.rolling_length: needs material.exchange_rate (β = ℓ·γ)"),
        ({"material": {"exchange_rate": "1 /s"}}, "material.exchange_rate: needs material.rolling_length (β = ℓ·γ)"),
        ({"material": {"rolling_length": "5 cm", "exchange_rate": "1 /s", "beta": 1.0}},
         "material.rolling_length: give beta and gamma or rolling_length and exchange_rate, not both"),
        ({"material": {"bulk_density": "780 kg/m^2"}},
         "material.bulk_density: must be a density (mass per volume) (got '780 kg/m^2')"),
        ({"source": [{"kind": "point", "at": ["0 m", "0 m"], "feed": "50 m/h"}]},
         "source[0].feed: must be a mass per time (got '50 m/h')"),
        ({"source": [{"kind": "point", "at": ["0 m", "0 m"], "feed": "50 t/h", "mass": 1.0}]},
         "source[0].feed: give mass or feed, not both"),
        ({"source": [{"kind": "ball", "center": ["0 m", "0 m"], "radius": "1 m"}]},
         "source[0].intensity: missing (or give feed, with [material] bulk_density)"),
        ({"source": [{"kind": "point", "at": ["0 m", "0 m"], "feed": "fifty tonnes"}]},
         "source[0].feed: must be a positive number (got 'fifty tonnes')"),
        ({"grid": {"h": "0.1 kg"}}, "grid.h: must be a length (got '0.1 kg')"),
        ({"grid": {"h": "0.1"}}, "grid.h: must be a positive number (got '0.1')"),
    ],
)
def test_inconsistent_or_missing_units_are_refused_naming_the_key(change, message):
    """Each bad value gives one line naming its key."""
    tables = {
        "silo": {"shape": "disk", "radius": "3 m"},
        "material": {"angle_of_repose": "25 deg", "bulk_density": "780 kg/m^3"},
        "source": [{"kind": "point", "at": ["0 m", "0 m"], "feed": "50 t/h"}],
        "grid": {"h": "0.25 m"},
    }
    tables.update(change)
    with pytest.raises(sh.CaseError) as info:
        sh.Case.from_dict(tables)
    assert str(info.value) == message


#: A slice of a bay in units, and the same numbers bare: converted exactly (2 m, 0.5 m/s, 0.25 m, ...).
BAY_IN_UNITS = """
[silo]
shape = "interval"
length = "2 m"
[material]
alpha = 0.5
beta = "0.5 m/s"
gamma = "4 /s"
[[source]]
kind = "ball"
center = ["1 m"]
radius = "0.25 m"
intensity = "0.125 m/s"
[grid]
h = "0.125 m"
[evolution]
backend = "numpy"
"""
BAY_BARE = (
    BAY_IN_UNITS.replace('"2 m"', "2.0").replace('"0.5 m/s"', "0.5").replace('"4 /s"', "4.0")
    .replace('["1 m"]', "[1.0]").replace('"0.25 m"', "0.25").replace('"0.125 m/s"', "0.125")
    .replace('"0.125 m"', "0.125")
)  # fmt: skip


def _cli_json(path, *args):
    out = subprocess.run([sys.executable, "-m", "siloheap.interfaces.cli", *args, str(path), "--json"],
                         capture_output=True, text=True, cwd=ROOT)  # fmt: skip
    assert out.returncode == 0, out.stderr
    import json

    return json.loads(out.stdout)


@pytest.mark.parametrize(
    "command, expected",
    [
        (["similarity", "--method", "exact"], {"c": "m/s", "U_max": "m", "V_min": "m", "V_max": "m"}),
        (["evolve"], {"t": "s", "spread": "1", "rise_rate": "m/s", "c": "m/s", "mass": "m^2", "poured": "m^2",
                      "mass_error": "1"}),
    ],
)  # fmt: skip
def test_similarity_and_evolve_json_carry_the_units_of_a_case_in_units(write_case, command, expected):
    """The case in units and the same SI numbers bare give the same values (SI); the case in units adds
    the `units` map of each key with a dimension — in 1D a volume is per unit width (m², docs/units.md
    §2: c = ∫f/L = 0.125 m/s × 0.5 m / 2 m = 0.03125 m/s by hand) — and the dimensionless one has none."""
    with_units = _cli_json(write_case(BAY_IN_UNITS, "units.toml"), *command)
    bare = _cli_json(write_case(BAY_BARE, "bare.toml"), *command)
    assert "units" not in bare
    units_map = with_units.pop("units")
    assert units_map == expected
    for key in ("seconds",):
        with_units.pop(key, None), bare.pop(key, None)
    assert with_units == bare
    assert with_units["c"] == pytest.approx(0.125 * 0.5 / 2.0, rel=1e-14)


def test_a_result_remembers_the_units_of_its_case(tmp_path):
    """meta["case"] of a saved result (.npz) carries the case's units table; the case read back from it
    is the same problem in SI with its units; the plot's and the view's axes are labelled in metres,
    the snapshots' times in seconds."""
    from siloheap.interfaces import plotting
    from siloheap.problem.options import EvolutionOptions

    case = sh.Case.from_dict(__import__("tomllib").loads(BAY_IN_UNITS))
    case = case.replace(evolution=EvolutionOptions(backend="numpy", snapshots=(0.5, 1.0), t_max=1.0))
    run = sh.evolve(case)
    run.save(tmp_path / "run.npz")
    meta = sh.load_result(tmp_path / "run.npz").meta
    assert meta["case"]["units"] == {"length": "m", "time": "s", "mass": "kg"}
    again = sh.Case.from_dict(meta["case"])
    assert again.units == case.units and again.problem_dict() == case.problem_dict()
    with pytest.raises(sh.CaseError, match=r"^units.length: must be 'm'"):
        sh.Case.from_dict({**meta["case"], "units": {"length": "ft"}})
    drawn = []
    original = plotting.save
    plotting.save = lambda fig, path: (drawn.append(fig), original(fig, path))
    try:
        plotting.plot_result(run, tmp_path / "run.png")
    finally:
        plotting.save = original
    axes = drawn[0].axes
    assert [ax.get_xlabel() for ax in axes] == ["x (m)", "x (m)"]
    assert [ax.get_ylabel() for ax in axes] == ["u (m)", "v (m)"]
    assert [t.get_text() for t in axes[0].get_legend().get_texts()] == ["t = 0.5 s", "t = 1 s"]
    pytest.importorskip("plotly", reason="siloheap view needs plotly")
    from siloheap.interfaces.view import view_figure

    layout = view_figure(run).layout
    assert (layout.xaxis.title.text, layout.yaxis.title.text, layout.yaxis2.title.text) == ("x (m)", "u (m)", "v (m)")


def test_steady_json_carries_rates_for_the_exact_steady_state(write_case):
    """An open slice of a bay under rain f = 0.125 m/s in units: the exact steady state pours
    f L = 0.125 × 2 = 0.25 m²/s (a rate, per metre of width) and stands α L/2 = 0.5 m high (by hand)."""
    text = BAY_IN_UNITS.replace('kind = "ball"\ncenter = ["1 m"]\nradius = "0.25 m"\n', 'kind = "uniform"\n')
    summary = _cli_json(write_case(text + '[boundary]\nopen = ["all"]\n'), "steady", "--method", "exact")
    assert summary["poured"] == pytest.approx(0.25, rel=1e-14) and summary["max_height"] == pytest.approx(0.5)
    assert summary["units"] == {"poured": "m^2/s", "stored": "m^2", "outflow": "m^2/s", "outflow_parts": "m^2/s",
                                "max_height": "m", "mass_error": "1"}  # fmt: skip
