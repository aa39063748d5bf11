r"""``siloheap fill`` with open edges: the first spill and the steady state (docs/units.md §6).

The exact reasoning used:

* an interval (0, L) open at 0, a wall at L: until material reaches the open end the open
  run *is* the closed run (the open node holds u = 0 and drains o·v, both nothing while v = 0
  there), so nothing leaves and stored = poured; the spill is the first step at whose end
  out > ε poured, ε = SPILL_FRACTION = 1e-9 (siloheap.analyses.fill_open);
* a uniform rain f₀ falls on the open node itself: it spills at the first step;
* the steady state (docs/open-edges.md §4): u = αx wherever v > 0 — in 1D everywhere
  between the source and the open end — and βα v(x) = ∫_x^L f, so the stored volume is
  αL²/2 + (1/(βα))∫_0^L∫_x^L f: f₀L²/(2βα) for the rain, f₀w(L − w/2)/(βα) for a box
  (L − w, L) at the wall;
* mass: poured = stored + out to 1e-12 relative at both moments.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from siloheap import Case
from siloheap.analyses.fill import fill, fill_with_heap
from siloheap.analyses.fill_open import SPILL_FRACTION
from siloheap.evolution.loop import Evolution
from siloheap.evolution.trackers import Tracker

ROOT = Path(__file__).resolve().parents[1]
L, ALPHA, GAMMA = 1.0, 0.5, 1.0
#: A box inlet (L − W, L) against the wall.
W = 0.1


def interval(h, source, beta, opened=("left",), **evolution):
    table = {"silo": {"shape": "interval", "length": L}, "source": source, "grid": {"h": h},
             "material": {"alpha": ALPHA, "beta": beta, "gamma": GAMMA},
             "evolution": {"backend": "numpy", **evolution}}  # fmt: skip
    if opened:
        table["boundary"] = {"open": list(opened)}
    return Case.from_dict(table)


def rain(f0):
    return [{"kind": "uniform", "intensity": f0}]


def box(f0):
    return [{"kind": "box", "lower": [L - W], "upper": [L], "intensity": f0}]


def balanced(summary):
    """poured − stored − out over poured, at the spill and at the end of the run."""
    assert abs(summary.mass_error_at_spill) <= 1e-12
    assert abs(summary.mass_error_steady) <= 1e-12


def test_a_uniform_rain_spills_at_the_first_step():
    """Rain on an interval open at 0 falls on the open node, which drains it at once: the spill
    is the first step (t = its Δt, the run's first step), stored + out = poured = F Δt."""
    case = interval(0.05, rain(1.0), beta=1.0, t_max=50.0)
    summary = fill(case)
    first = Evolution(case.replace(evolution=case.evolution.replace(max_steps=1))).run()
    assert summary.spill_time == first.t
    assert summary.spill_part == "left"
    assert summary.stored_volume_at_spill + summary.outflow_at_spill == pytest.approx(
        summary.volume_rate * first.t, rel=1e-12
    )
    assert summary.first_event == "spill" and summary.time_to_full is None and summary.height is None
    balanced(summary)


class Record(Tracker):
    """Every state of a run: u, v and the mass out."""

    def __init__(self):
        self.rows = []

    def handle(self, evolution, state):
        self.rows.append((state.u.copy(), state.v.copy(), float(state.out.sum())))

    def horizon(self, evolution, state):
        return None


def test_before_the_spill_the_open_run_is_the_closed_run():
    """A box at the wall of an interval open at 0: bit for bit the closed interval's run while
    nothing has left; at the first step with outflow the closed run's v at x = 0 is positive
    (its rolling layer has reached the open end), and until the spill less than ε of the
    poured mass has left."""
    h, beta = 0.05, 0.02
    case = interval(h, box(0.01), beta=beta, t_max=400.0)
    summary = fill(case)
    opened, closed = Record(), Record()
    t = summary.spill_time  # both runs up to the spill
    Evolution(case.replace(evolution=case.evolution.replace(t_max=t))).run(trackers=[opened])
    Evolution(interval(h, box(0.01), beta=beta, opened=(), t_max=t)).run(trackers=[closed])
    assert len(opened.rows) == len(closed.rows)
    first = next(k for k, row in enumerate(opened.rows) if row[2] > 0)
    for k in range(first):
        assert np.array_equal(opened.rows[k][0], closed.rows[k][0])
        assert np.array_equal(opened.rows[k][1], closed.rows[k][1])
    assert closed.rows[first][1].ravel()[0] > 0 and opened.rows[first - 1][1].ravel()[0] == 0  # v at x = 0
    # the spill is the run's last step here (t_max = spill_time): out > ε poured first there
    assert opened.rows[-1][2] > SPILL_FRACTION * summary.volume_rate * t
    assert opened.rows[-2][2] <= SPILL_FRACTION * summary.volume_rate * t
    balanced(summary)


def test_the_spill_time_converges_at_first_order_in_h():
    """A box at the wall, ℓ = β/γ = 0.01: the spill times at h, h/2, h/4 converge at first order
    (the successive differences' ratio), from below, towards the critical-slope limit
    t* = αL²/(2F) (the heap a triangle of slope α, every grain poured kept) that ℓ → 0 gives.

    Measured (numpy): 1981.0, 2175.5, 2276.5 at h = 0.05, 0.025, 0.0125; differences 194.5, 101.0
    (order 0.95); Richardson's limit 2377.5, 4.9 % below t* = 2500 at this ℓ and ε.
    """
    f0 = 1e-3
    F = f0 * W
    t_star = ALPHA * L**2 / (2 * F)
    times = []
    for h in (0.05, 0.025, 0.0125):
        summary = fill(interval(h, box(f0), beta=0.01, t_max=1.1 * t_star))
        assert summary.spill_part == "left"
        times.append(summary.spill_time)
        assert abs(summary.mass_error_at_spill) <= 1e-12
    d1, d2 = times[1] - times[0], times[2] - times[1]
    assert 0 < d2 < d1 and times[2] < t_star
    order = math.log2(d1 / d2)
    assert 0.8 < order < 1.2
    assert times[2] + d2 / (2**order - 1) < t_star  # the extrapolated limit, still below t*


@pytest.mark.parametrize("kind", ["rain", "box"])
def test_the_steady_stored_volume_against_the_exact_steady_state(kind):
    """Stored at the steady stop against S = αL²/2 + (1/(βα))∫∫f (the module's docstring).

    u is exact on the grid (the discrete u = αx has the Godunov slope α at every node), and
    the upwind v is the flux's value half a cell upstream (docs/open-edges.md §5): the
    stored volume exceeds S by (h/2)(v(0) − v(L)) = h F/(2βα) (F = ∫f, v(0) = F/(βα), v(L) = 0)
    plus a remainder of second order. Measured: S_h − S − hF/(2βα) = −0.5 h² (rain) and
    −0.05 h² (box) to round-off at h = 0.05, 0.025, 0.0125.
    """
    beta, f0 = (1.0, 1.0) if kind == "rain" else (0.01, 1e-3)
    source = rain(f0) if kind == "rain" else box(f0)
    F = f0 * L if kind == "rain" else f0 * W
    rolling = f0 * L**2 / 2 if kind == "rain" else f0 * W * (L - W / 2)
    exact = ALPHA * L**2 / 2 + rolling / (beta * ALPHA)
    hs, remainders = (0.05, 0.025, 0.0125), []
    for h in hs:
        summary = fill(interval(h, source, beta=beta, tol=1e-5, t_max=1e4))
        assert summary.steady_converged
        balanced(summary)
        assert summary.stored_volume_at_spill <= summary.stored_volume_steady
        remainders.append(summary.stored_volume_steady - exact - h * F / (2 * beta * ALPHA))
    order = float(np.polyfit(np.log(hs), np.log(np.abs(remainders)), 1)[0])
    assert 1.9 < order < 2.1


def test_a_height_is_touched_before_or_after_the_spill():
    """With --height: the touch u + v ≥ H at a node, and which of touch and spill came first.

    A low top (H below the spill's heap) is touched first; a top above the steady heap never;
    the touch's stored volume is what was poured by then, less the little out."""
    case = interval(0.05, box(0.01), beta=0.02, t_max=2000.0)
    low, heap = fill_with_heap(case, 0.2)
    assert low.first_event == "top" and low.time_to_full < low.spill_time
    assert low.stored_volume == pytest.approx(low.volume_rate * low.time_to_full, rel=1e-9)
    assert low.effective_capacity == pytest.approx(low.stored_volume / (0.2 * L), rel=1e-12)
    assert low.wall_height_min == low.wall_height_max <= 0.2  # one wall node, at x = L
    assert heap.u.max() < 2 * ALPHA * L
    high = fill(case, 10.0)
    assert high.first_event == "spill" and high.time_to_full is None and high.stored_volume is None


def test_fill_on_the_bay_from_the_command_line(tmp_path):
    """examples/cases/bay.toml (open at y = 0): the spill over the front, the steady state, the
    balance; stopped before it settles, exit 4 with steady_converged false; a closed silo without
    --height, a roof and a similarity method on it refused in one line."""
    run = subprocess.run([sys.executable, "-m", "siloheap.interfaces.cli", "fill", "examples/cases/bay.toml", "--json"],
                         capture_output=True, text=True, cwd=ROOT)  # fmt: skip
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert result["spill_part"] == "bottom" and result["steady_converged"] is True
    assert 0 < result["stored_volume_at_spill"] < result["stored_volume_steady"]
    assert abs(result["mass_error_at_spill"]) <= 1e-12 and abs(result["mass_error_steady"]) <= 1e-12
    assert result["time_to_full"] is None and "units" not in result
    short = tmp_path / "short.toml"  # the same bay stopped at t = 5: spilled, not settled (exit 4, as steady)
    short.write_text((ROOT / "examples/cases/bay.toml").read_text().replace("t_max = 400.0", "t_max = 5.0"))
    run = subprocess.run([sys.executable, "-m", "siloheap.interfaces.cli", "fill", str(short), "--json"],
                         capture_output=True, text=True, cwd=ROOT)  # fmt: skip
    assert run.returncode == 4, run.stderr
    unsettled = json.loads(run.stdout)
    assert unsettled["steady_converged"] is False and unsettled["steady_time"] == pytest.approx(5.0, rel=1e-12)
    assert unsettled["spill_time"] == result["spill_time"] and abs(unsettled["mass_error_steady"]) <= 1e-12
    for args, key in [(["examples/cases/table1.toml"], "height"),
                      (["examples/cases/bay.toml", "--roof-angle", "10 deg"], "roof_angle"),
                      (["examples/cases/bay.toml", "--method", "fe"], "method")]:  # fmt: skip
        run = subprocess.run([sys.executable, "-m", "siloheap.interfaces.cli", "fill", *args],
                             capture_output=True, text=True, cwd=ROOT)  # fmt: skip
        assert run.returncode == 2 and run.stderr.count("\n") == 1 and f"error: {key}:" in run.stderr


def test_an_open_fill_in_units_carries_them():
    """examples/cases/bay.toml given in metres and seconds with a bulk density: the same numbers as the
    dimensionless bay (its values are SI), masses = 780 kg/m³ × volumes, and a units map naming
    every quantity written (with_units, as the other outputs)."""
    import tomllib

    data = tomllib.loads((ROOT / "examples/cases/bay.toml").read_text())
    data["grid"]["h"] = 0.1
    bare = fill(Case.from_dict(data))
    data["silo"]["size"] = ["2 m", "1 m"]
    data["material"] = {"alpha": 1.0, "beta": "1 m/s", "gamma": "1 /s", "bulk_density": "780 kg/m^3"}
    data["source"][0].update(center=["1 m", "0.7 m"], radius="15 cm", intensity="2 m/s")
    metric = fill(Case.from_dict(data))
    assert metric.spill_time == pytest.approx(bare.spill_time, rel=1e-12)
    assert metric.stored_volume_steady == pytest.approx(bare.stored_volume_steady, rel=1e-12)
    assert metric.stored_mass_at_spill == pytest.approx(780.0 * metric.stored_volume_at_spill, rel=1e-15)
    assert metric.stored_mass_steady == pytest.approx(780.0 * metric.stored_volume_steady, rel=1e-15)
    written = {k for k, v in metric.to_dict().items() if v is not None and k in type(metric).QUANTITIES}
    assert set(metric.units) == written
    assert (metric.units["spill_time"], metric.units["stored_volume_steady"], metric.units["stored_mass_at_spill"]) == (
        "s", "m^3", "kg")  # fmt: skip
    assert bare.units is None


def test_the_page_refuses_an_open_case_in_one_line():
    """siloheap serve's numbers are fill's from the similarity shape, recomputed in under a second: a
    bay with an open front (no similarity shape; fill runs the evolution) is refused naming boundary."""
    from siloheap.errors import CaseError
    from siloheap.interfaces.serve import page_heap
    from siloheap.problem.case import load_case

    with pytest.raises(CaseError, match=r"^boundary: the page fills closed silos"):
        page_heap(load_case(ROOT / "examples/cases/bay.toml"), 2.0)
