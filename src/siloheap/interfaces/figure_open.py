"""Open edges beyond the paper: a stockpile, a storage bay and a bunker with a gate at their steady states.

Each figure shows the standing layer u as a surface and the rolling layer v as level
lines, at the steady state (docs/open-edges.md §6), α = β = γ = 1:

* **stockpile** — open ground, the square (0, 2)², every edge open, a uniform rain
  f₀ = 0.5: the exact pyramid u = α min(x, y, 2 − x, 2 − y) (``steady --method exact``);
* **bay** — a storage bay (0, 2) × (0, 1) with retaining walls on three sides and its front
  y = 0 open, filled by a conveyor, f = 2 on B((1, 0.7), 0.15): the evolution's steady
  state (a localised source: the state depends on the filling, the evolution answers);
* **bunker** — a round bunker of radius 1 with a gate in its wall between the polar angles
  −15° and 15°, a central inlet f = 2 on B(0, 0.2): the evolution's steady state.

The cases are those of ``examples/cases/{stockpile,bay,bunker}.toml`` (a test compares).

References
----------
docs/open-edges.md §6.
"""

from pathlib import Path

from ..problem.case import Case

__all__ = ["stockpile_case", "bay_case", "bunker_case", "figure_stockpile", "figure_bay", "figure_bunker",
           "plot_steady", "OPEN_FIGURES"]  # fmt: skip


def stockpile_case(h=0.05):
    """A stockpile on open ground: (0, 2)², every edge open, uniform rain f₀ = 0.5."""
    return Case.from_dict({
        "title": "stockpile on open ground", "silo": {"shape": "rectangle", "size": [2.0, 2.0]},
        "boundary": {"open": ["all"]}, "source": [{"kind": "uniform", "intensity": 0.5}], "grid": {"h": h},
    })  # fmt: skip


def bay_case(h=0.05):
    """A storage bay: (0, 2) × (0, 1), walls on three sides, the front y = 0 open, a conveyor at (1, 0.7)."""
    return Case.from_dict({
        "title": "storage bay, open front", "silo": {"shape": "rectangle", "size": [2.0, 1.0]},
        "boundary": {"open": ["bottom"]},
        "source": [{"kind": "ball", "center": [1.0, 0.7], "radius": 0.15, "intensity": 2.0}], "grid": {"h": h},
        "evolution": {"t_max": 400.0},
    })  # fmt: skip


def bunker_case(h=0.1):
    """A round bunker with a gate between −15° and 15° and a central inlet."""
    return Case.from_dict({
        "title": "bunker with a gate", "silo": {"shape": "disk", "radius": 1.0},
        "boundary": {"open": [{"angles": [-15.0, 15.0]}]},
        "source": [{"kind": "ball", "center": [0.0, 0.0], "radius": 0.2, "intensity": 2.0}], "grid": {"h": h},
        "evolution": {"t_max": 1000.0},
    })  # fmt: skip


def plot_steady(result, path, case=None, summary=None):
    """Save the figure of a steady state: the surface of u and the level lines of v, with a title
    naming the open parts and the outflow through each."""
    from . import plotting

    meta = result.meta
    title = (case.title if case is not None else meta.get("case", {}).get("title")) or "steady state"
    outflow = (meta.get("steady") or {}).get("outflow", {})
    label = "rate" if meta.get("method") == "exact" else "mass out"
    parts = ", ".join(f"{name}: {value:.3g}" for name, value in outflow.items())
    plotting.plot_result(result, path, title=f"{title} — {meta.get('method')}, u max {result.u.max():.3g}; {label} {parts}")
    return [Path(path)]


def _figure(case, name, out, method=None):
    from ..analyses.steady import steady

    _, result = steady(case, method)
    return plot_steady(result, Path(out) / name, case)


def figure_stockpile(out, quick=False):
    """A stockpile on open ground at its steady state: the exact pyramid."""
    return _figure(stockpile_case(0.2 if quick else 0.05), "fig_stockpile.png", out)


def figure_bay(out, quick=False):
    """A storage bay with an open front, filled by a conveyor: the evolution's steady state."""
    case = bay_case(0.2 if quick else 0.05)
    if quick:
        case = case.replace(evolution=case.evolution.replace(t_max=5.0))
    return _figure(case, "fig_bay.png", out, "evolve")


def figure_bunker(out, quick=False):
    """A round bunker with a gate and a central inlet: the evolution's steady state."""
    case = bunker_case(0.2 if quick else 0.1)
    if quick:
        case = case.replace(evolution=case.evolution.replace(t_max=5.0))
    return _figure(case, "fig_bunker.png", out, "evolve")


#: The figures of open edges, for ``siloheap paper --all``.
OPEN_FIGURES = (figure_stockpile, figure_bay, figure_bunker)
