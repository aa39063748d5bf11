"""A saved result as one self-contained HTML page: the heap's surface and its rolling layer.

``siloheap view RESULT.npz --out page.html`` writes a plotly figure whose JavaScript is
inlined in the file, so the page opens with no network. A 2D result shows the standing
layer as a 3D surface beside the rolling layer as a 3D surface; a 1D result shows both
as profiles. An evolution saved with snapshots gets a time slider (and a play button)
over them, every frame on the same axes so that the rise of the heap is seen. Needs
plotly (``siloheap[web]``), imported only here. docs/interface.md says why plotly.
"""

from pathlib import Path

import numpy as np

__all__ = ["view_figure", "write_view", "triangles_of", "layers_of"]


def triangles_of(result):
    """The triangles (m, 3) over the points of a 2D result: its mesh, or the grid cut in two per cell.

    Parameters
    ----------
    result : SimilarityResult or EvolutionResult

    Returns
    -------
    ndarray of int, shape (m, 3)
    """
    from ..discretisations.mesh import courant_cells

    if getattr(result, "cells", None) is not None:
        return np.asarray(result.cells)
    return courant_cells(tuple(result.grid_shape), result.grid_index)


def layers_of(result):
    """The layers to draw, as frames: (times or None, standing (k, n), rolling (k, n), names).

    A similarity result has one frame (U, V); an evolution one frame per snapshot and a
    last one at its final time (unless the last snapshot is at that time), or just the
    final state when it has no snapshots.
    Non-finite values of the rolling layer (V is infinite at a point source) are
    clipped to the largest finite one.
    """
    if result.kind == "similarity":
        times, upper, lower, names = None, result.U[None, :], result.V[None, :], ("U", "V")
    else:
        upper, lower, times = result.u[None, :], result.v[None, :], np.array([result.t])
        if result.snapshot_t is not None and len(result.snapshot_t):
            times, upper, lower = result.snapshot_t, result.snapshot_u, result.snapshot_v
            if result.t > times[-1]:
                times = np.append(times, result.t)
                upper = np.vstack([upper, result.u[None, :]])
                lower = np.vstack([lower, result.v[None, :]])
        names = ("u", "v")
    lower = np.array(lower, dtype=float)
    finite = np.isfinite(lower)
    if not finite.all():
        lower[~finite] = lower[finite].max() if finite.any() else 0.0
    return times, np.asarray(upper, dtype=float), lower, names


def _title(result):
    case = result.meta.get("case") or {}
    title = case.get("title") or ""
    if result.kind == "similarity":
        what = f"similarity solution ({result.meta.get('method', '')}), c = {result.c:.4g}"
    else:
        what = f"evolution to t = {result.t:.4g} ({result.steps} steps)"
    return f"{title}: {what}" if title else what


def _traces_2d(result, tri, u, v, names, ranges):
    import plotly.graph_objects as go

    x, y = result.points[:, 0], result.points[:, 1]
    i, j, k = tri.T
    out = []
    for scene, values, name, (low, high), bar_x in (
        ("scene", u, names[0], ranges[0], 0.44),
        ("scene2", v, names[1], ranges[1], 1.0),
    ):
        out.append(
            go.Mesh3d(
                x=x, y=y, z=values, i=i, j=j, k=k, intensity=values, colorscale="Viridis", cmin=low, cmax=high,
                name=name, scene=scene, colorbar=dict(title=name, x=bar_x, len=0.8), flatshading=False,
            )
        )  # fmt: skip
    return out


def _traces_1d(result, u, v, names):
    import plotly.graph_objects as go

    order = np.argsort(result.points[:, 0])
    x = result.points[order, 0]
    return [
        go.Scatter(x=x, y=u[order], mode="lines", name=names[0], xaxis="x", yaxis="y"),
        go.Scatter(x=x, y=v[order], mode="lines", name=names[1], xaxis="x2", yaxis="y2"),
    ]


def view_figure(result):
    """The plotly figure of a result: surface (or profile) of each layer, a slider over snapshots.

    Parameters
    ----------
    result : SimilarityResult or EvolutionResult

    Returns
    -------
    plotly.graph_objects.Figure
    """
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    times, upper, lower, names = layers_of(result)
    units = (result.meta.get("case") or {}).get("units") or {}
    length = f" ({units['length']})" if "length" in units else ""  # a case in units labels its axes
    two_d = result.points.shape[1] == 2
    ranges = [(float(a.min()), float(a.max())) for a in (upper, lower)]
    if two_d:
        tri = triangles_of(result)
        fig = make_subplots(
            rows=1, cols=2, specs=[[{"type": "scene"}, {"type": "scene"}]],
            subplot_titles=(f"standing layer {names[0]}", f"rolling layer {names[1]}"),
        )  # fmt: skip
        make = lambda k: _traces_2d(result, tri, upper[k], lower[k], names, ranges)
    else:
        fig = make_subplots(rows=1, cols=2, subplot_titles=(f"standing layer {names[0]}", f"rolling layer {names[1]}"))
        make = lambda k: _traces_1d(result, upper[k], lower[k], names)
    last = len(upper) - 1
    for col, trace in enumerate(make(last), start=1):
        fig.add_trace(trace, row=1, col=col)
    if two_d:
        for scene, (low, high), name in (("scene", ranges[0], names[0]), ("scene2", ranges[1], names[1])):
            fig.layout[scene].update(
                xaxis_title=f"x{length}", yaxis_title=f"y{length}",
                zaxis=dict(title=f"{name}{length}", range=[low, high or 1.0]), aspectmode="cube",
            )  # fmt: skip
    else:
        for axis, (low, high) in (("yaxis", ranges[0]), ("yaxis2", ranges[1])):
            pad = 0.05 * (high - low or 1.0)
            fig.layout[axis].update(range=[low - pad, high + pad])
        fig.update_xaxes(title_text=f"x{length}")
        fig.layout.yaxis.title = f"{names[0]}{length}"
        fig.layout.yaxis2.title = f"{names[1]}{length}"
    if times is not None and len(times) > 1:
        fig.frames = [go.Frame(data=make(k), name=f"{t:.6g}") for k, t in enumerate(times)]
        steps = [
            dict(
                method="animate", label=f"{t:.3g}", args=[[f"{t:.6g}"], dict(mode="immediate", frame=dict(duration=0))]
            )
            for t in times
        ]
        fig.update_layout(
            sliders=[dict(active=last, currentvalue=dict(prefix="t = "), steps=steps, pad=dict(t=30))],
            updatemenus=[
                dict(
                    type="buttons", showactive=False, x=0.0, y=0.0, xanchor="right", yanchor="top",
                    buttons=[dict(label="play", method="animate", args=[None, dict(frame=dict(duration=300))])],
                )
            ],
        )  # fmt: skip
    fig.update_layout(title=_title(result), height=620, margin=dict(l=20, r=20, t=80, b=20))
    return fig


def write_view(result, path):
    """Write the page of a result to ``path`` (.html), plotly's JavaScript inlined; return the path.

    Parameters
    ----------
    result : SimilarityResult or EvolutionResult
    path : str or Path
    """
    from ..results import write_atomic

    path = Path(path)
    html = view_figure(result).to_html(include_plotlyjs=True, full_html=True, div_id="siloheap-view", auto_play=False)
    write_atomic(path, lambda tmp: Path(tmp).write_text(html, encoding="utf-8"))
    return path
