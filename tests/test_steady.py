"""Exact steady states (siloheap.solutions.steady), the steady stop rule and `siloheap steady` (docs/open-edges.md).

Exact states of a uniform rain f₀ (docs/open-edges.md §4): interval open both ends
u = α min(x, L − x), v = f₀|x − L/2|/(βα); open at 0, wall at L: u = αx, v = f₀(L − x)/(βα);
disk, rim open: u = α(R − r), v = f₀r/(2βα); bay (0, a) × (0, b) open at y = 0: u = αy,
v = f₀(b − y)/(βα); square every edge open: the pyramid u = α min(x, y, 1 − x, 1 − y).
"""

import json

import numpy as np
import pytest

from siloheap.analyses.steady import steady
from siloheap.evolution.loop import Evolution, evolve
from siloheap.evolution.steady import SteadyStop, steady_relaxation_time
from siloheap.interfaces.cli import main
from siloheap.problem.case import Case
from siloheap.solutions.steady import closed_form, exact_steady, geodesic_distance, ray_transport

RAIN = [{"kind": "uniform", "intensity": 1.0}]
MATERIAL = {"alpha": 0.7, "beta": 1.3, "gamma": 2.0}


def case(silo, opened, h=0.1, source=RAIN, **evolution):
    return Case.from_dict({"silo": silo, "source": source, "grid": {"h": h}, "boundary": {"open": opened},
                           "material": MATERIAL, "evolution": {"backend": "numpy", **evolution}})  # fmt: skip


A, B = MATERIAL["alpha"], MATERIAL["beta"]


@pytest.mark.parametrize(
    "silo, opened, u, v",
    [
        ({"shape": "interval", "length": 2.0}, ["left", "right"],
         lambda p: A * np.minimum(p[:, 0], 2 - p[:, 0]), lambda p: np.abs(p[:, 0] - 1) / (B * A)),
        ({"shape": "interval", "length": 2.0}, ["left"], lambda p: A * p[:, 0], lambda p: (2 - p[:, 0]) / (B * A)),
        ({"shape": "disk", "radius": 1.5}, ["rim"],
         lambda p: A * (1.5 - np.hypot(*p.T)), lambda p: np.hypot(*p.T) / (2 * B * A)),
        ({"shape": "rectangle", "size": [2.0, 0.5]}, ["bottom"], lambda p: A * p[:, 1], lambda p: (0.5 - p[:, 1]) / (B * A)),
        ({"shape": "rectangle", "size": [1.0, 1.0]}, ["all"],
         lambda p: A * np.min([p[:, 0], p[:, 1], 1 - p[:, 0], 1 - p[:, 1]], axis=0), None),
    ],
)  # fmt: skip
def test_the_closed_forms_are_the_issues_formulas(silo, opened, u, v):
    """The closed forms at random points equal the formulas of docs/open-edges.md §4."""
    c = case(silo, opened)
    state = exact_steady(c)
    assert state.formula == "closed form"
    rng = np.random.default_rng(3)
    lower, upper = c.silo.bounds()
    p = rng.uniform(lower, upper, size=(400, c.dim))
    p = p[c.silo.contains(p)]
    np.testing.assert_allclose(state.u(p), u(p), rtol=0, atol=1e-14)
    if v is not None:
        np.testing.assert_allclose(state.v(p), v(p), rtol=0, atol=1e-14)


def test_the_pyramids_rolling_layer_carries_the_rain_of_its_ray():
    """On the open unit square v = f₀(ρ − d)/(βα): zero on the diagonals' ridges, f₀/(2βα) at an edge's middle,
    and the outflow through the whole edge, ∫ βα v dx = f₀/4, a quarter of the rain."""
    state = exact_steady(case({"shape": "rectangle", "size": [1.0, 1.0]}, ["all"]))
    ridge = np.array([[0.3, 0.3], [0.7, 0.3], [0.5, 0.5], [0.2, 0.8]])
    assert np.abs(state.v(ridge)).max() < 1e-14
    assert state.v(np.array([[0.5, 0.0]]))[0] == pytest.approx(0.5 / (B * A), rel=1e-14)
    x = (np.arange(20000) + 0.5) / 20000
    edge = np.column_stack([x, np.zeros_like(x)])
    assert B * A * state.v(edge).mean() == pytest.approx(0.25, rel=1e-8)


@pytest.mark.parametrize(
    "silo, opened",
    [
        ({"shape": "rectangle", "size": [1.0, 0.5]}, ["bottom"]),
        ({"shape": "rectangle", "size": [1.0, 1.0]}, ["all"]),
        ({"shape": "disk", "radius": 1.0}, ["rim"]),
    ],
)
def test_fast_marching_converges_to_the_closed_forms(silo, opened):
    """The fast-marching route (geodesic distance + ray transport) against the closed form on
    lattices h, h/2: u's max error and v's mean error 0.1 or more inside the boundary fall (u
    exact on the bay's lattice; at a curved edge the lattice's cells stick out, and v there
    is only first-order in L¹, docs/open-edges.md §4)."""
    c = case(silo, opened)
    u_exact, v_exact = closed_form(c.silo, c.material, 1.0)
    errors = []
    for h in (0.02, 0.01):
        axes, d, inside = geodesic_distance(c.silo, h)
        v = ray_transport(d, inside, h, 1.0, A, B)
        X, Y = np.meshgrid(*axes)
        p = np.column_stack([X.ravel(), Y.ravel()])[inside.ravel()]
        deep = d[inside] >= 0.1
        errors.append((np.abs(A * d[inside] - u_exact(p)).max(), np.abs(v[inside] - v_exact(p))[deep].mean()))
    (u1, v1), (u2, v2) = errors
    assert u2 <= max(0.6 * u1, 1e-12) and u2 < 0.01
    assert v2 < 0.75 * v1 and v2 < 0.02  # order > 0.4: on the disk the lattice's four directions spread the radial rays


def test_steady_refuses_a_closed_silo_and_exact_without_a_uniform_rain():
    """A closed silo's heap rises forever (no steady state); the exact state needs a uniform rain."""
    closed = Case.from_dict({"silo": {"shape": "interval", "length": 1.0}, "source": RAIN, "grid": {"h": 0.1}})
    with pytest.raises(Exception, match=r"^boundary: a closed silo has no steady state"):
        steady(closed)
    c = case({"shape": "rectangle", "size": [1.0, 1.0]}, ["bottom"],
             source=[{"kind": "ball", "center": [0.5, 0.5], "radius": 0.2, "intensity": 1.0}])  # fmt: skip
    with pytest.raises(Exception, match=r"^source: the exact steady state is for a uniform rain"):
        steady(c, "exact")


def test_the_exact_outflow_per_part_is_the_rain_on_its_basin():
    """The rain on an interval (0, 2) open at both ends leaves half through each end (the ridge
    x = 1 is shared, not given to one side); on a 2 × 1 table open all round through the pyramid's
    basins: triangles of area 1/4 on the short sides, trapezoids of 3/4 on the long ones, to the
    basin lattice's first order (spacing h/4 = 0.025: |error| ≤ 0.025 · 0.5 of the diagonals' length)."""
    summary, _ = steady(case({"shape": "interval", "length": 2.0}, ["all"]), "exact")
    assert summary.outflow_parts["left"] == pytest.approx(1.0, rel=1e-12)
    assert summary.outflow_parts["right"] == pytest.approx(1.0, rel=1e-12)
    summary, _ = steady(case({"shape": "rectangle", "size": [2.0, 1.0]}, ["all"]), "exact")
    basins = {"left": 0.25, "right": 0.25, "bottom": 0.75, "top": 0.75}
    for label, area in basins.items():
        assert abs(summary.outflow_parts[label] - area) <= 0.025 * 0.5 * 2**0.5
    assert sum(summary.outflow_parts.values()) == pytest.approx(2.0, rel=1e-12)


# -- the stop rule ----------------------------------------------------------------------


def test_the_stop_rule_does_not_fire_while_the_heap_fills():
    """Interval open at 0 (u = αx in the end): stopped at t_max before the relaxation the run is
    'unsettled', and at every accepted step while the heap fills the outflow falls short of the pouring."""
    c = case({"shape": "interval", "length": 1.0}, ["left"], h=0.05, t_max=1.0)
    summary, result = steady(c, "evolve")
    assert not summary.converged and summary.verdict == "unsettled" and result.meta["stop"] == "t_max"
    assert summary.imbalance > 1e-3
    assert abs(summary.mass_error) < 1e-12


class _Watch(SteadyStop):
    """The rule, recording its criteria at every step."""

    def handle(self, evolution, state):
        reason = super().handle(evolution, state)
        self.seen.append((state.t, self.u_rate, self.imbalance, state.converged))
        return reason


def test_the_stop_rule_fires_only_after_both_criteria_held_for_the_relaxation_time():
    """At the stop both criteria have been below tol without a break for steady_relaxation_time."""
    c = case({"shape": "interval", "length": 1.0}, ["left", "right"], h=0.05, t_max=100.0, tol=1e-4)
    evolution = Evolution(c)
    evolution.stop_rules = lambda: [rule]
    rule = _Watch(1e-4)
    rule.seen = []
    evolution.steady = rule
    result = evolution.run()
    assert result.meta["stop"] == "steady" and result.converged
    t, u_rate, imbalance, converged = (np.array(x) for x in zip(*rule.seen))
    hold = steady_relaxation_time(c.material, 1.0)
    good = (u_rate < 1e-4) & (imbalance < 1e-4)
    first_bad_after = np.flatnonzero(~good)[-1] + 1
    assert t[-1] - t[first_bad_after] >= hold
    assert not converged[:-1].any()


def test_siloheap_steady_writes_json_and_the_arrays_of_evolve(tmp_path, capsys):
    """`siloheap steady CASE --json --out F.npz`: converged, poured, stored, outflow; points, u, v, t in the file."""
    path = tmp_path / "bay.toml"
    path.write_text('[silo]\nshape = "rectangle"\nsize = [1.0, 0.5]\n[boundary]\nopen = ["bottom"]\n'
                    '[[source]]\nkind = "uniform"\nintensity = 1.0\n[grid]\nh = 0.05\n'
                    '[evolution]\nbackend = "numpy"\n', encoding="utf-8")  # fmt: skip
    for method in ("exact", "evolve"):
        out = tmp_path / f"{method}.npz"
        assert main(["steady", str(path), "--method", method, "--json", "--out", str(out)]) == 0
        data = json.loads(capsys.readouterr().out)
        assert data["converged"] is True and data["outflow_parts"].keys() == {"bottom"}
        with np.load(out) as arrays:
            assert {"points", "u", "v", "t"} <= set(arrays.files)
            assert arrays["u"].max() == pytest.approx(data["max_height"])
        if method == "evolve":
            assert abs(data["poured"] - data["stored"] - data["outflow"]) <= 1e-12 * data["poured"]
        else:
            assert data["outflow"] == pytest.approx(data["poured"], rel=1e-12)
            assert data["stored"] == pytest.approx(0.25, rel=1e-12)  # ∫(u + v) = ab²/2 (1 + 1) with α = β = f₀ = 1
    assert main(["steady", str(path), "--method", "nope"]) == 2


def test_compare_on_an_open_interval_fits_the_orders(tmp_path, capsys):
    """`siloheap compare CASE --json` on the interval open at both ends: v first order (max and L¹),
    u exact to the stop (v = f₀|x − 1/2|/(βα), u = α min(x, 1 − x))."""
    path = tmp_path / "table.toml"
    path.write_text('[silo]\nshape = "interval"\nlength = 1.0\n[boundary]\nopen = ["all"]\n[[source]]\nkind = "uniform"\n'
                    'intensity = 1.0\n[grid]\nh = 0.1\n[evolution]\nbackend = "numpy"\ntol = 1e-6\nt_max = 80.0\n',
                    encoding="utf-8")  # fmt: skip
    assert main(["compare", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["h"] == [0.1, 0.05, 0.025] and len(data["errors"]) == 3
    assert data["orders"]["v_max"] == pytest.approx(1.0, abs=0.05) and data["orders"]["v_l1"] > 0.9
    assert max(row["u_max"] for row in data["errors"]) < 1e-5


def test_the_example_cases_are_the_figures_cases():
    """examples/cases/{stockpile,bay,bunker}.toml are the cases the figures of siloheap paper --all draw."""
    from pathlib import Path

    from siloheap.interfaces import figure_open
    from siloheap.problem.case import load_case

    cases = Path(__file__).resolve().parents[1] / "examples" / "cases"
    for name, make in (("stockpile", figure_open.stockpile_case), ("bay", figure_open.bay_case),
                       ("bunker", figure_open.bunker_case)):  # fmt: skip
        assert load_case(cases / f"{name}.toml").to_dict() == make().to_dict(), name
