r"""How tall a silo must be for ``siloheap fill`` (the similarity shape) and ``fill --evolve`` to agree.

``fill`` assumes that the heap has its similarity shape u = U + c t + k, v = V when its free
surface u + v first touches the top; ``fill --evolve`` follows the evolution from the empty
silo until it does (docs/units.md §5). For each silo height H this prints the stored
volume, the air and the free surface at the wall by both, and the evolution's steps:

* the unit disk with a central ball of radius 0.2 R, α = 0.5, ℓ = 0.1 R, f = 0.01, at
  h = 0.05 R (H/R = 0.5, 1, 2, 4) and h = 0.025 R (H/R = 0.5, 1, 2);
* the wheat silo (examples/cases/wheat_silo.toml: R = 3 m, a spout of radius 15 cm,
  ℓ = R/60) at h = 15 cm = R/20, H = 1.5, 3 and 6 m.

Writes the tables as Markdown (fill_tall_silo.md); docs/units.md §5 shows them
(``python examples/fill_tall_silo.py``). Expected run time: 25 min of one core (the
h = 0.025 R rows and the wheat silo's 6 m take most of it; 3 s with quick=True: the unit
disk at h = 0.1 R, H = R only).
"""

from pathlib import Path

import siloheap as sh
from siloheap.analyses.fill import fill

WHEAT = Path(__file__).parent / "cases" / "wheat_silo.toml"
COLUMNS = (
    "| H | stored, similarity | stored, evolution | difference | air, similarity | air, evolution"
    " | free surface at wall, similarity | evolution, min / max | steps |"
)


def _disk(h):
    return sh.Case(
        silo=sh.Disk(1.0), source=[sh.Ball([0.0, 0.0], 0.2, 0.01)], h=h,
        material=sh.Material(alpha=0.5, beta=0.1, gamma=1.0),
    )  # fmt: skip


def _table(case, heights, label, digits):
    rows = [COLUMNS, "| --- " * 9 + "|"]
    for H in heights:
        similarity, evolution = fill(case, H), fill(case, H, method="evolution")
        difference = evolution.stored_volume / similarity.stored_volume - 1
        rows.append(
            f"| {label(H)} | {similarity.stored_volume:.{digits}f} | {evolution.stored_volume:.{digits}f}"
            f" | {100 * difference:+.2f} % | {similarity.air_volume:.{digits}f} | {evolution.air_volume:.{digits}f}"
            f" | {similarity.wall_height_min:.{digits}f} | {evolution.wall_height_min:.{digits}f} /"
            f" {evolution.wall_height_max:.{digits}f} | {evolution.steps} |"
        )
        print(rows[-1], flush=True)
    return rows


def main(out=".", quick=False):
    """The tables of docs/units.md §5; returns the file written."""
    sections = []
    if quick:
        sections.append(("Unit disk, h = 0.1 R", _table(_disk(0.1), [1.0], lambda H: f"{H:g} R", 4)))
    else:
        for h, heights in ((0.05, [0.5, 1.0, 2.0, 4.0]), (0.025, [0.5, 1.0, 2.0])):
            sections.append((f"Unit disk, h = {h:g} R", _table(_disk(h), heights, lambda H: f"{H:g} R", 4)))
        wheat = sh.load_case(WHEAT).replace(h=0.15)
        sections.append(
            ("The wheat silo, h = 15 cm (m, m³)", _table(wheat, [1.5, 3.0, 6.0], lambda H: f"{H:g} m", 3))
        )
    text = "\n\n".join(f"**{title}**\n\n" + "\n".join(rows) for title, rows in sections) + "\n"
    path = Path(out) / "fill_tall_silo.md"
    path.write_text(text, encoding="utf-8")
    print(text)
    return [path]


if __name__ == "__main__":
    main()
