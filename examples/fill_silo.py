r"""How much a wheat silo holds when its heap first reaches the top, for three inlet layouts.

The case is examples/cases/wheat_silo.toml — a cylinder 6 m across and 20 m high, wheat
at 25°, a rolling length of 5 cm, 50 t/h at 780 kg/m³ — filled through one central inlet,
one 1.5 m off the axis, and three inlets of a third of the feed each on a circle of 1.5 m,
each a spout 30 cm across (a ball of radius 15 cm).
For each, :func:`siloheap.analyses.fill.fill` takes the heap's similarity shape
u = U(x) + c t + k (exact for the centre inlet, the true finite elements for the others)
and reports the time to full, the stored volume and mass, the effective capacity, the air
and the heap's height at the wall; beside them the engineers' cone formula, air
(2/3)πR³ tan φ. Writes the table as Markdown (fill_silo.md) and the results as JSON
(fill_silo.json); docs/units.md §4 shows it (``python examples/fill_silo.py``).
Expected run time: 5 s (2 s with quick=True).
"""

import copy
import json
import math
import tomllib
from pathlib import Path

import siloheap as sh
from siloheap.analyses.fill import fill

CASE = Path(__file__).parent / "cases" / "wheat_silo.toml"
HEIGHT = "20 m"
#: The spouts' radius.
SPOUT = "15 cm"
#: The inlets: (name, method, [(x, y) in m, ...]); the feed is shared equally.
LAYOUTS = [
    ("centre", "exact", [(0.0, 0.0)]),
    ("centre", "fe", [(0.0, 0.0)]),
    ("1.5 m eccentric", "fe", [(1.5, 0.0)]),
    ("three inlets", "fe", [(1.5 * math.cos(a), 1.5 * math.sin(a)) for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)]),
]
COLUMNS = (
    "| inlets | method | stored (m³) | stored (t) | effective capacity | air (m³) | time to full (h)"
    " | heap at wall, min (m) | max (m) | heap height max U − min U (m) |"
)


def _row(name, method, r):
    return (
        f"| {name} | {method} | {r['stored_volume']:.2f} | {r['stored_mass'] / 1000:.1f}"
        f" | {r['effective_capacity']:.4f} | {r['air_volume']:.2f} | {r['time_to_full'] / 3600:.2f}"
        f" | {r['wall_height_min']:.2f} | {r['wall_height_max']:.2f} | {r['height_range']:.3f} |"
    )


def main(out=".", quick=False):
    """Fill the silo for each layout; returns the files written."""
    base = tomllib.loads(CASE.read_text(encoding="utf-8"))
    if quick:
        base["grid"]["h"] = "30 cm"
    feed = 50.0  # t/h, the case's
    rows, results = [COLUMNS, "| --- " * 10 + "|"], {}
    for name, method, inlets in LAYOUTS:
        data = copy.deepcopy(base)
        data["source"] = [
            {"kind": "ball", "center": [f"{x!r} m", f"{y!r} m"], "radius": SPOUT, "feed": f"{feed / len(inlets)!r} t/h"}
            for x, y in inlets
        ]
        result = fill(sh.Case.from_dict(data), HEIGHT, method=method).to_dict()
        results[f"{name} ({method})"] = result
        rows.append(_row(name, method, result))
    R, phi, H = 3.0, math.radians(25.0), 20.0
    air = 2 / 3 * math.pi * R**3 * math.tan(phi)
    stored = math.pi * R**2 * H - air
    cone = {
        "stored_volume": stored,
        "stored_mass": 780.0 * stored,
        "effective_capacity": stored / (math.pi * R**2 * H),
        "air_volume": air,
        "time_to_full": stored / (feed * 1000 / 3600 / 780),
        "wall_height_min": H - R * math.tan(phi),
        "wall_height_max": H - R * math.tan(phi),
        "height_range": R * math.tan(phi),
    }
    results["cone formula"] = cone
    rows.append(_row("cone formula", "—", cone))
    table, data = Path(out) / "fill_silo.md", Path(out) / "fill_silo.json"
    table.write_text("\n".join(rows) + "\n", encoding="utf-8")
    data.write_text(json.dumps(results, indent=2), encoding="utf-8")
    print("\n".join(rows))
    return [table, data]


if __name__ == "__main__":
    main()
