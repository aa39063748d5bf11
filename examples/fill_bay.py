r"""A storage bay filled until it spills over its open front, and what it holds then and at steady state.

The case is examples/cases/bay.toml — (0, 2) × (0, 1), walls on three sides, the front
y = 0 open, a conveyor pouring f = 2 on B((1, 0.7), 0.15) near the back wall. There is no
similarity shape with an open edge: :func:`siloheap.analyses.fill.fill` runs the evolution
from the empty bay (:mod:`siloheap.analyses.fill_open`) and reports the first spill (the
first step at which more than 1e-9 of the poured volume has left), the open part it spills
over, the stored volume then, the stored volume at the steady state, and, for a wall of
height H, when the heap's free surface first reaches H and whether that or the spill came
first. Each row is ``siloheap fill examples/cases/bay.toml [--height H]`` at one h. Writes
the table as Markdown (fill_bay.md) and the results as JSON (fill_bay.json); docs/units.md §6
shows it (``python examples/fill_bay.py``).
Expected run time: 20 s (3 s with quick=True).
"""

import json
import tomllib
from pathlib import Path

import siloheap as sh
from siloheap.analyses.fill import fill

CASE = Path(__file__).parent / "cases" / "bay.toml"
#: The walls' heights: none (the spill and the steady state only), one the heap's free surface
#: reaches over the conveyor before the bay spills, one it reaches after.
HEIGHTS = (None, 0.4, 0.8)
COLUMNS = (
    "| h | H | first | spill time | spill over | stored at spill | time to H | stored at H"
    " | steady stored | steady time | settled | steps | poured − stored − out (spill, steady) |"
)


def _number(x, spec=".4g"):
    return "—" if x is None else format(x, spec)


def _row(h, H, r):
    return (
        f"| {h:g} | {_number(H)} | {r['first_event']} | {_number(r.get('spill_time'))} | {r.get('spill_part')}"
        f" | {_number(r.get('stored_volume_at_spill'))} | {_number(r['time_to_full'])}"
        f" | {_number(r['stored_volume'])} | {_number(r['stored_volume_steady'])} | {_number(r['steady_time'])}"
        f" | {r['steady_converged']} | {r['steps']} | {r['mass_error_at_spill']:.1e}, {r['mass_error_steady']:.1e} |"
    )


def main(out=".", quick=False):
    """Fill the bay at each h and height; returns the files written."""
    base = tomllib.loads(CASE.read_text(encoding="utf-8"))
    hs = (0.1,) if quick else (0.1, 0.05, 0.025)
    rows, results = [COLUMNS, "| --- " * 13 + "|"], {}
    for h in hs:
        for H in HEIGHTS:
            case = sh.Case.from_dict({**base, "grid": {"h": h}})
            result = fill(case, H).to_dict()
            results[f"h = {h:g}, H = {H}"] = result
            rows.append(_row(h, H, result))
    table, data = Path(out) / "fill_bay.md", Path(out) / "fill_bay.json"
    table.write_text("\n".join(rows) + "\n", encoding="utf-8")
    data.write_text(json.dumps(results, indent=2), encoding="utf-8")
    print("\n".join(rows))
    return [table, data]


if __name__ == "__main__":
    main()
