"""Figures made from results (never inside a solver). Needs matplotlib (``siloheap[plot]``).

* 1D: the standing layer U (or u) and the rolling layer V (or v) against x;
* 2D: a surface of U (or u) and level lines of V (or v), on the finite-element
  mesh or on the grid nodes inside the silo.
"""

from pathlib import Path

import numpy as np

__all__ = [
    "plot_result",
    "plot_statistics",
    "plot_rows",
    "profile_axes",
    "surface",
    "level_lines",
    "grid_triangulation",
    "figure",
    "save",
    "animate_evolution",
    "label_profile",
    "colour_bar",
    "walls",
    "inlets",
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


def surface(ax, points, triangles, values, title=None, zlabel="z", limits=None):
    """A shaded surface z = values over a triangulation (ax must be a 3D axis); returns it.

    ``limits`` (low, high) fixes the colour scale, so that several panels share one.
    """
    low, high = limits if limits is not None else (None, None)
    drawn = ax.plot_trisurf(
        points[:, 0], points[:, 1], values, triangles=triangles, cmap="viridis", linewidth=0, antialiased=True,
        vmin=low, vmax=high,
    )  # fmt: skip
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel(zlabel)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):  # a 3D axis's default ticks crowd and overlap
        axis.set_major_locator(_round_ticks(4))
    if title:
        ax.set_title(title)
    return drawn


def _round_ticks(n=5):
    """Ticks at round numbers (1, 2, 2.5, 5 times a power of ten)."""
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(nbins=n, steps=[1, 2, 2.5, 5, 10])


def colour_bar(fig, mappable, ax, **options):
    """A colour bar whose ticks are round numbers."""
    bar = fig.colorbar(mappable, ax=ax, **options)
    bar.locator = _round_ticks()
    bar.update_ticks()
    return bar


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
    from matplotlib.cm import ScalarMappable

    # The bar of the values themselves (linear, round ticks), not of the quantile levels,
    # whose uneven spacing crowds a contour set's own bar.
    colour_bar(ax.figure, ScalarMappable(norm=cs.norm, cmap=cs.cmap), ax, shrink=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    if title:
        ax.set_title(title, pad=10)


def _case(result):
    return result.meta.get("case") or {}


def _unit(result, quantity):
    """" (m)"-style suffix of an axis label for a result of a case in units ("" for a dimensionless one)."""
    units = _case(result).get("units")
    return f" ({units[quantity]})" if units and quantity in units else ""


def _label_axes(ax, result, z=None):
    """x and y (and z) labels with the case's length unit."""
    length = _unit(result, "length")
    ax.set_xlabel(f"x{length}")
    ax.set_ylabel(f"y{length}")
    if z is not None:
        ax.set_zlabel(f"{z}{length}")


def walls(result):
    """The silo's walls on a 2D result's triangulation: x, y with NaN between edges, for one line."""
    cells = np.asarray(_triangles(result))
    edges = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    edges = unique[counts == 1]
    xy = np.full((len(edges), 3, 2), np.nan)
    xy[:, 0], xy[:, 1] = result.points[edges[:, 0]], result.points[edges[:, 1]]
    return xy[:, :, 0].ravel(), xy[:, :, 1].ravel()


def inlets(result):
    """Positions (k, d) of the source terms of a result's case that have one (points, balls)."""
    spots = [term.get("at", term.get("center")) for term in _case(result).get("source", [])]
    spots = [spot for spot in spots if spot is not None]
    return np.array(spots, dtype=float).reshape(len(spots), -1) if spots else np.zeros((0, 2))  # a uniform rain has none


def _mark_silo(ax, result):
    """The walls and the inlets on a plan view."""
    x, y = walls(result)
    ax.plot(x, y, color="0.25", lw=1.0, label="wall")
    spots = inlets(result)
    if len(spots):
        ax.plot(spots[:, 0], spots[:, 1], "x", color="tab:red", ms=8, mew=2, label="inlet")


def _snapshots(result):
    """(times, standing layers) of an evolution's snapshots and its final state, or None."""
    if result.kind != "evolution" or result.snapshot_t is None or not len(result.snapshot_t):
        return None
    times, layers = list(result.snapshot_t), list(result.snapshot_u)
    if result.t > times[-1]:
        times.append(result.t)
        layers.append(result.u)
    return times, layers


#: Points along the section of ``plot_result``.
SECTION_POINTS = 201


def _section(result, u):
    """u along the line y = middle of the silo's bounding box: (x, values), NaN outside the silo."""
    from matplotlib.tri import LinearTriInterpolator, Triangulation

    points = result.points
    x = np.linspace(points[:, 0].min(), points[:, 0].max(), SECTION_POINTS)
    y = np.full_like(x, 0.5 * (points[:, 1].min() + points[:, 1].max()))
    mesh = Triangulation(points[:, 0], points[:, 1], _triangles(result))
    return x, np.ma.filled(LinearTriInterpolator(mesh, u)(x, y), np.nan)


def plot_result(result, path, title=None):
    """Save the standard figure of a similarity or evolution result.

    1D: the standing and rolling layers against x (an evolution's snapshots as curves of
    u). 2D: a surface of the standing layer and level lines of the rolling layer with the
    silo's walls and inlets; for an evolution with snapshots, u along the middle line of
    the silo at each snapshot. The title is the case's unless one is given; the axes of a
    case in units are labelled with them (``meta["case"]["units"]``).
    """
    upper, lower, name_u, name_v = _layers(result)
    length, time = _unit(result, "length"), (_case(result).get("units") or {}).get("time", "")
    title = title if title is not None else _case(result).get("title") or None
    snapshots = _snapshots(result)
    if result.points.shape[1] == 1:
        fig = figure(figsize=(9, 3.6))
        ax_u, ax_v = fig.subplots(1, 2)
        if snapshots:
            x = result.points[:, 0]
            order = np.argsort(x)
            for t, u in zip(*snapshots):
                ax_u.plot(x[order], u[order], lw=1.2, label=f"t = {t:g} {time}".rstrip())
            name_u = "u"
            profile_axes(ax_v, ax_v, x, lower, lower)
            ax_u.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        else:
            profile_axes(ax_u, ax_v, result.points[:, 0], upper, lower)
        for ax, name in ((ax_u, name_u), (ax_v, name_v)):
            label_profile(ax, f"x{length}", f"{name}{length}")
        fig.subplots_adjust(wspace=0.45 if snapshots else 0.3)
    else:
        sections = [(t, _section(result, u)) for t, u in zip(*snapshots)] if snapshots else []
        columns = 3 if sections else 2
        fig = figure(figsize=(5.2 * columns, 4.6))
        ax_u = fig.add_subplot(1, columns, 1, projection="3d")
        ax_v = fig.add_subplot(1, columns, 2)
        tri = _triangles(result)
        surface(ax_u, result.points, tri, upper, title=name_u, zlabel=name_u)
        level_lines(ax_v, result.points, tri, lower, title=f"level lines of {name_v}{length}")
        _label_axes(ax_u, result, z=name_u)
        _label_axes(ax_v, result)
        _mark_silo(ax_v, result)
        ax_v.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.15), ncol=2, frameon=False)
        if sections:
            ax_s = fig.add_subplot(1, columns, 3)
            for t, (x, values) in sections:
                ax_s.plot(x, values, lw=1.2, label=f"t = {t:g} {time}".rstrip())
            ax_s.set_title("u along the middle line y = const, at the snapshots", fontsize=9)
            label_profile(ax_s, f"x{length}", f"u{length}")
            ax_s.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        fig.subplots_adjust(wspace=0.5)
    if title:
        fig.suptitle(title)
    save(fig, path)


def plot_statistics(result, path, title=None):
    """The rippling state of a run that measured it (``--unsettled statistics``, docs/stability.md §7).

    Three panels: the time-mean heap ū (a profile in 1D, a surface in 2D); the envelope —
    the rms and the range of u − ct − ū (against x in 1D, at the nodes against the
    distance from the silo's centre in 2D); the amplitude per angular order at the outer
    wall on round silos (else the rms of v).
    """
    statistics = result.meta.get("statistics") or {}
    title = title if title is not None else _case(result).get("title") or None
    fig = figure(figsize=(15, 4.4))
    points = result.points
    if points.shape[1] == 1:
        ax_m = fig.add_subplot(1, 3, 1)
        x = points[:, 0]
        order = np.argsort(x)
        ax_m.plot(x[order], result.u_mean[order], label="ū")
        ax_m.plot(x[order], result.v_mean[order], label="v̄")
        label_profile(ax_m, "x", "time mean", legend=True, fontsize=8)
        where, name = x, "x"
    else:
        ax_m = fig.add_subplot(1, 3, 1, projection="3d")
        surface(ax_m, points, _triangles(result), result.u_mean, title="time-mean heap ū", zlabel="ū")
        centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
        where, name = np.linalg.norm(points - centre, axis=1), "distance from the centre"
    ax_e = fig.add_subplot(1, 3, 2)
    order = np.argsort(where)
    ax_e.plot(where[order], result.u_rms[order], ".", ms=2, label="rms of u − ct − ū")
    ax_e.plot(where[order], result.u_high[order], ".", ms=2, label="max")
    ax_e.plot(where[order], result.u_low[order], ".", ms=2, label="min")
    label_profile(ax_e, name, "envelope", legend=True, fontsize=8)
    ax_s = fig.add_subplot(1, 3, 3)
    amplitudes = statistics.get("amplitude_by_order")
    if amplitudes:
        ax_s.semilogy(np.arange(len(amplitudes)), np.maximum(amplitudes, 1e-300), "o-", ms=3)
        ax_s.set_title("amplitude per angular order at the wall", fontsize=9)
        label_profile(ax_s, "order m", "rms amplitude")
    else:
        ax_s.plot(where[order], result.v_rms[order], ".", ms=2)
        label_profile(ax_s, name, "rms of v − v̄")
    fig.subplots_adjust(wspace=0.35)
    if title:
        fig.suptitle(title)
    save(fig, path)


def plot_rows(results, path, row_titles, title=None):
    """One row per 2D result: a surface of its standing layer and level lines of its rolling layer.

    The surfaces share one colour scale and z range, so that the rows compare.
    """
    fig = figure(figsize=(11, 4.6 * len(results) + 0.6))
    layers = [_layers(result) for result in results]
    limits = (min(float(np.min(u)) for u, *_ in layers), max(float(np.max(u)) for u, *_ in layers))
    for k, (result, name) in enumerate(zip(results, row_titles)):
        upper, lower, name_u, name_v = layers[k]
        ax_u = fig.add_subplot(len(results), 2, 2 * k + 1, projection="3d")
        ax_v = fig.add_subplot(len(results), 2, 2 * k + 2)
        tri = _triangles(result)
        surface(ax_u, result.points, tri, upper, title=f"{name}: {name_u}", zlabel=name_u, limits=limits)
        ax_u.set_zlim(*limits)
        level_lines(ax_v, result.points, tri, lower, title=f"{name}: level lines of {name_v}")
    fig.subplots_adjust(hspace=0.45, wspace=0.3, top=0.86)
    if title:
        fig.suptitle(title, fontsize=10)
    save(fig, path)


#: The most triangles an animation frame draws: a finer result is resampled onto a coarser
#: grid for the film (matplotlib's 3D surfaces sort every polygon on every frame).
ANIMATION_TRIANGLES = 2500


def _film_mesh(result):
    """Points, triangles and the resampling of the nodal values for the frames of a film."""
    from matplotlib.tri import LinearTriInterpolator, Triangulation

    tri = np.asarray(grid_triangulation(result))
    if len(tri) <= ANIMATION_TRIANGLES:
        return result.points, tri, lambda values: values
    fine = Triangulation(result.points[:, 0], result.points[:, 1], tri)
    n = int(np.sqrt(ANIMATION_TRIANGLES / 2)) + 1
    lower, upper = result.points.min(axis=0), result.points.max(axis=0)
    gx, gy = np.meshgrid(np.linspace(lower[0], upper[0], n), np.linspace(lower[1], upper[1], n))
    inside = ~np.ma.getmaskarray(LinearTriInterpolator(fine, np.zeros(len(result.points)))(gx.ravel(), gy.ravel()))
    coarse = Triangulation(gx.ravel(), gy.ravel())
    keep = inside[coarse.triangles].all(axis=1)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    return points, coarse.triangles[keep], lambda values: np.ma.filled(
        LinearTriInterpolator(fine, values)(points[:, 0], points[:, 1]), 0.0
    )


def animate_evolution(result, path, title="", fps=8):
    """A GIF of the standing layer's surface at the snapshots of a 2D evolution result.

    Each frame is drawn once into the figure's canvas and handed to Pillow, which writes
    the GIF in one call (matplotlib's animation writers redraw and re-encode through
    their own pipeline, several times slower); a result finer than
    :data:`ANIMATION_TRIANGLES` is resampled for the film.
    """
    from PIL import Image

    from ..results import write_atomic

    points, tri, resample = _film_mesh(result)
    fig = figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    top = float(result.snapshot_u.max())
    frames, drawn = [], None
    try:
        for t, u in zip(result.snapshot_t, result.snapshot_u):
            if drawn is not None:  # the axes stay; only the surface and the title change
                drawn.remove()
            drawn = surface(ax, points, tri, resample(u), zlabel="u", limits=(0.0, top))
            drawn.set_edgecolor("none")
            ax.set_zlim(0.0, top)
            ax.set_title(f"{title}  t = {t:.2f}")
            fig.canvas.draw()
            frames.append(Image.frombuffer("RGBA", fig.canvas.get_width_height(), fig.canvas.buffer_rgba()).convert("RGB"))
    finally:
        _pyplot().close(fig)
    palette = [frame.quantize(colors=255, method=Image.Quantize.MEDIANCUT) for frame in frames]
    write_atomic(
        Path(path),
        lambda tmp: palette[0].save(
            tmp, format="GIF", save_all=True, append_images=palette[1:], duration=round(1000 / fps), loop=0
        ),
    )
