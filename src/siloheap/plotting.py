"""Figures made from results (never inside a solver). Needs matplotlib (``siloheap[plot]``).

* 1D: the standing layer U (or u) and the rolling layer V (or v) against x;
* 2D: a surface of U (or u) and level lines of V (or v), on the finite-element
  mesh or on the grid nodes inside the silo.
"""

import numpy as np

__all__ = ["plot_result", "profile_axes", "surface", "level_lines", "grid_triangulation", "figure"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure(*args, **kwargs):
    """A new matplotlib figure (non-interactive backend)."""
    return _pyplot().figure(*args, **kwargs)


def save(fig, path):
    """Save and close a figure."""
    fig.savefig(path, dpi=130, bbox_inches="tight")
    _pyplot().close(fig)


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
    ny, nx = result.grid_shape
    number = np.full(ny * nx, -1, dtype=np.int64)
    number[result.grid_index] = np.arange(len(result.grid_index))
    number = number.reshape(ny, nx)
    sw, se, nw, ne = number[:-1, :-1], number[:-1, 1:], number[1:, :-1], number[1:, 1:]
    full = (sw >= 0) & (se >= 0) & (nw >= 0) & (ne >= 0)
    return np.concatenate(
        [np.column_stack([sw[full], se[full], ne[full]]), np.column_stack([sw[full], ne[full], nw[full]])]
    )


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


def level_lines(ax, points, triangles, values, title=None, levels=14):
    """Level lines of values over a triangulation, with the silo's nodes' extent."""
    finite = np.isfinite(values)
    keep = finite[triangles].all(axis=1)
    cs = ax.tricontour(
        points[:, 0], points[:, 1], triangles[keep], np.where(finite, values, 0.0), levels=levels, cmap="viridis"
    )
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
            ax.set_xlabel("x")
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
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
