"""Figures made from results (never inside a solver). Needs matplotlib (``siloheap[plot]``).

* 1D: the standing layer U (or u) and the rolling layer V (or v) against x;
* 2D: a surface of U (or u) and level lines of V (or v), on the finite-element
  mesh or on the grid nodes inside the silo.
"""

from pathlib import Path

import numpy as np

__all__ = [
    "plot_result",
    "plot_rows",
    "profile_axes",
    "surface",
    "level_lines",
    "grid_triangulation",
    "figure",
    "save",
    "animate_evolution",
    "label_profile",
]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure(*args, **kwargs):
    """A new matplotlib figure (non-interactive backend)."""
    return _pyplot().figure(*args, **kwargs)


def save(fig, path):
    """Save a figure atomically (a failed write leaves no partial file) and close it."""
    from ..results import write_atomic

    path = Path(path)
    try:
        write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=130, bbox_inches="tight", format=path.suffix[1:]))
    finally:
        _pyplot().close(fig)


def label_profile(ax, xlabel, ylabel, legend=False, **legend_options):
    """Axis labels and a light grid for a profile plot (and a legend if asked)."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if legend:
        ax.legend(**legend_options)


def _layers(result):
    if result.kind == "similarity":
        return result.U, result.V, "U", "V"
    return result.profile, result.v, "u − min u", "v"


def profile_axes(ax_u, ax_v, x, upper, lower, label=None, **style):
    """Plot a 1D standing layer on ax_u and rolling layer on ax_v, sorted by x."""
    order = np.argsort(x)
    ax_u.plot(x[order], upper[order], label=label, **style)
    finite = np.isfinite(lower[order])
    ax_v.plot(x[order][finite], lower[order][finite], label=label, **style)


def grid_triangulation(result):
    """Triangles over the active grid nodes of a 2D evolution result, shape (m, 3)."""
    from ..discretisations.mesh import courant_cells

    if getattr(result, "cells", None) is not None:
        return result.cells
    return courant_cells(tuple(result.grid_shape), result.grid_index)


def _triangles(result):
    if getattr(result, "cells", None) is not None:
        return result.cells
    return grid_triangulation(result)


def surface(ax, points, triangles, values, title=None):
    """A shaded surface z = values over a triangulation (ax must be a 3D axis)."""
    ax.plot_trisurf(
        points[:, 0], points[:, 1], values, triangles=triangles, cmap="viridis", linewidth=0, antialiased=True
    )
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    if title:
        ax.set_title(title)


#: Level lines drawn per plot, spread over the quantiles of the values so that a
#: singular peak (a point source) does not crowd them all into one corner.
LEVELS = 14


def level_lines(ax, points, triangles, values, title=None, levels=LEVELS):
    """Level lines of values over a triangulation, at quantiles of the finite values."""
    finite = np.isfinite(values)
    keep = finite[triangles].all(axis=1)
    marks = np.unique(np.quantile(values[finite], np.linspace(0.02, 0.98, levels)))
    cs = ax.tricontour(
        points[:, 0], points[:, 1], triangles[keep], np.where(finite, values, 0.0),
        levels=marks if len(marks) > 1 else levels, cmap="viridis",
    )  # fmt: skip
    ax.figure.colorbar(cs, ax=ax, shrink=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    if title:
        ax.set_title(title)


def plot_result(result, path, title=None):
    """Save the standard figure of a similarity or evolution result."""
    upper, lower, name_u, name_v = _layers(result)
    if result.points.shape[1] == 1:
        fig = figure(figsize=(9, 3.6))
        ax_u, ax_v = fig.subplots(1, 2)
        profile_axes(ax_u, ax_v, result.points[:, 0], upper, lower)
        for ax, name in ((ax_u, name_u), (ax_v, name_v)):
            label_profile(ax, "x", name)
    else:
        fig = figure(figsize=(11, 4.5))
        ax_u = fig.add_subplot(1, 2, 1, projection="3d")
        ax_v = fig.add_subplot(1, 2, 2)
        tri = _triangles(result)
        surface(ax_u, result.points, tri, upper, title=name_u)
        level_lines(ax_v, result.points, tri, lower, title=f"level lines of {name_v}")
    if title:
        fig.suptitle(title)
    save(fig, path)


def plot_rows(results, path, row_titles, title=None):
    """One row per 2D result: a surface of its standing layer and level lines of its rolling layer."""
    fig = figure(figsize=(11, 4.3 * len(results)))
    for k, (result, name) in enumerate(zip(results, row_titles)):
        upper, lower, name_u, name_v = _layers(result)
        ax_u = fig.add_subplot(len(results), 2, 2 * k + 1, projection="3d")
        ax_v = fig.add_subplot(len(results), 2, 2 * k + 2)
        tri = _triangles(result)
        surface(ax_u, result.points, tri, upper, title=f"{name}: {name_u}")
        level_lines(ax_v, result.points, tri, lower, title=f"{name}: level lines of {name_v}")
    if title:
        fig.suptitle(title)
    save(fig, path)


def animate_evolution(result, path, title="", fps=8):
    """A GIF of the standing layer's surface at the snapshots of a 2D evolution result."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    tri = grid_triangulation(result)
    fig = figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    top = float(result.snapshot_u.max())

    def draw(k):
        ax.clear()
        ax.plot_trisurf(
            result.points[:, 0], result.points[:, 1], result.snapshot_u[k], triangles=tri, cmap="viridis",
            vmin=0.0, vmax=top, linewidth=0,
        )  # fmt: skip
        ax.set_zlim(0.0, top)
        ax.set_title(f"{title}  t = {result.snapshot_t[k]:.2f}")
        ax.set_xlabel("x")
        ax.set_ylabel("y")

    from ..results import write_atomic

    animation = FuncAnimation(fig, draw, frames=len(result.snapshot_t))
    try:
        write_atomic(Path(path), lambda tmp: animation.save(tmp, writer=PillowWriter(fps=fps)))
    finally:
        _pyplot().close(fig)
