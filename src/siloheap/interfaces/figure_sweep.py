"""Figures of sweeps: any output over one axis (a line) or two (a heat map); the c* map of the square.

:func:`plot_sweep` draws from a sweep's store (``siloheap sweep … --plot F.png``); points
that failed or have not run are left blank. :func:`figure_c_star_map` runs a sweep of
the stability analysis over (α, intensity) on the unit square with a central inlet and
draws σ with its zero line, the critical intensity c*(α) (docs/stability.md §3).

References
----------
docs/sweeps.md; docs/stability.md.
"""

import json
from pathlib import Path

import numpy as np

from ..errors import CaseError

__all__ = ["plot_sweep", "figure_c_star_map", "c_star_of", "C_STAR_ALPHA", "C_STAR_INTENSITY"]

#: The critical slopes α and the inlet intensities of the c* map (f on B((0.5, 0.5), 0.1):
#: c = 0.01π f; at α = 1 c* ≈ 0.13, docs/stability.md).
C_STAR_ALPHA = {"start": 0.5, "stop": 2.0, "num": 7}
C_STAR_INTENSITY = {"start": 1.0, "stop": 32.0, "num": 11, "scale": "log"}


def _dataset(store):
    import xarray as xr

    if isinstance(store, xr.Dataset):
        return store
    return xr.open_zarr(str(store)).load()


def plot_sweep(store, path, output=None, title=None):
    """A line (one axis) or a heat map (two axes) of an output of a sweep.

    Parameters
    ----------
    store : path or xarray.Dataset
        A sweep's store (:mod:`siloheap.analyses.sweep`).
    path : path
        The figure (.png, .pdf, .svg).
    output : str, optional
        The variable drawn; default the sweep's first output.
    title : str, optional

    Returns
    -------
    pathlib.Path
    """
    from . import plotting

    ds = _dataset(store)
    names = [n for n in ds.data_vars if n not in ("status", "message")]
    output = names[0] if output is None else output
    if output not in ds.data_vars:
        raise CaseError("--plot-output", f"the store has no variable {output!r} (it has {', '.join(names)})")
    data = ds[output]
    if data.dtype.kind not in "biuf":
        raise CaseError("--plot-output", f"{output} is not a number and cannot be drawn")
    values = np.where(ds["status"].values == 0, data.values.astype(float), np.nan)
    dims = data.dims
    fig = plotting.figure(figsize=(6.4, 4.4))
    ax = fig.subplots()
    if len(dims) == 1:
        x, numeric = _axis(ds, dims[0])
        ax.plot(x, values, "o-")
        ax.set_xlabel(dims[0])
        ax.set_ylabel(output)
        if not numeric:
            ax.set_xticks(x, [str(v) for v in ds[dims[0]].values], rotation=30)
    elif len(dims) == 2:
        y, y_numeric = _axis(ds, dims[0])
        x, x_numeric = _axis(ds, dims[1])
        mesh = ax.pcolormesh(x, y, values, shading="nearest")
        fig.colorbar(mesh, ax=ax, label=output)
        ax.set_xlabel(dims[1])
        ax.set_ylabel(dims[0])
        if not x_numeric:
            ax.set_xticks(x, [str(v) for v in ds[dims[1]].values], rotation=30)
        if not y_numeric:
            ax.set_yticks(y, [str(v) for v in ds[dims[0]].values])
    else:
        raise CaseError("--plot", f"draws one or two axes; the sweep has {len(dims)}")
    ax.set_title(f"{title or ds.attrs.get('title') or ds.attrs.get('analysis', 'sweep')}: {output}")
    path = Path(path)
    plotting.save(fig, path)
    return path


def _axis(ds, dim):
    """The positions of an axis' values: the numbers themselves, or 0, 1, … for labels."""
    values = ds[dim].values
    if values.dtype.kind in "biuf":
        return values.astype(float), True
    return np.arange(len(values), dtype=float), False


def c_star_of(c, sigma):
    """c* along each row of a σ(α, c) table: the first sign change of σ, linearly interpolated.

    Parameters
    ----------
    c : ndarray, shape (m, k)
        Mean intensities (increasing along each row).
    sigma : ndarray, shape (m, k)

    Returns
    -------
    ndarray, shape (m,)
        NaN where σ does not change sign.
    """
    out = np.full(len(c), np.nan)
    for i, (cs, ss) in enumerate(zip(c, sigma)):
        for k in range(len(cs) - 1):
            a, b = ss[k], ss[k + 1]
            if np.isfinite(a) and np.isfinite(b) and (a < 0 <= b or a >= 0 > b):
                out[i] = cs[k] - a * (cs[k + 1] - cs[k]) / (b - a)
                break
    return out


def figure_c_star_map(out, quick=False, scheduler=None):
    """The leading growth rate σ over (α, intensity) on the unit square, and c*(α), by a sweep.

    The square (0, 1)², f on B((0.5, 0.5), 0.1), β = γ = 1, the stability of the grid
    scheme at its similarity state at each point (``analysis = "stability"``). The model
    is invariant under u → αu, v → αv, t → t/α, f → α²f, so σ(α, α²f) = α σ(1, f) and
    c*(α) = α² c*(1): the map's zero line is a parabola in (c, α). Writes the
    store ``c_star_map.zarr``, the figure ``fig_c_star_map.png`` and ``c_star_map.json``
    (c* for each α).

    Parameters
    ----------
    out : path
    quick : bool
        h = 0.1 on a 3 × 5 table, in this process (for tests); else h = 0.05 on 7 × 11 on a
        LocalCluster (or ``scheduler``).
    scheduler : str, optional
        As in :func:`siloheap.analyses.sweep.run_sweep`.
    """
    import shutil

    from matplotlib.ticker import NullFormatter

    from . import plotting
    from ..analyses.sweep import run_sweep
    from ..analyses.sweepfile import sweep_from_dict

    out = Path(out)
    alpha = [0.5, 1.0, 2.0] if quick else C_STAR_ALPHA
    intensity = {"start": 1.0, "stop": 16.0, "num": 5, "scale": "log"} if quick else C_STAR_INTENSITY
    case = {
        "title": "unit square, central inlet",
        "silo": {"shape": "rectangle", "size": [1.0, 1.0]},
        "source": [{"kind": "ball", "center": [0.5, 0.5], "radius": 0.1, "intensity": 1.0}],
        "grid": {"h": 0.1 if quick else 0.05},
    }
    sweep = sweep_from_dict({
        "title": "σ over (α, intensity): the square, a central inlet",
        "case": case,
        "analysis": "stability",
        "outputs": ["sigma", "omega", "c"],
        "axes": {"material.alpha": alpha, "source[0].intensity": intensity},
    })  # fmt: skip
    store = out / "c_star_map.zarr"
    shutil.rmtree(store, ignore_errors=True)
    run_sweep(sweep, store, scheduler="serial" if quick and scheduler is None else scheduler)
    ds = _dataset(store)
    alphas = ds["material.alpha"].values
    c = ds["c"].values
    sigma = np.where(ds["status"].values == 0, ds["sigma"].values, np.nan)
    c_star = c_star_of(c, sigma)
    fig = plotting.figure(figsize=(6.6, 4.6))
    ax = fig.subplots()
    bound = float(np.nanmax(np.abs(sigma))) or 1.0
    cmesh = ax.pcolormesh(c.mean(axis=0), alphas, sigma, shading="nearest", cmap="RdBu_r", vmin=-bound, vmax=bound)
    fig.colorbar(cmesh, ax=ax, label="σ (leading growth rate)")
    ax.contour(c.mean(axis=0), alphas, sigma, levels=[0.0], colors="k")
    ax.plot(c_star, alphas, "ko", ms=4, label="c*(α): σ = 0")
    ax.set_xscale("log")
    ax.xaxis.set_minor_formatter(NullFormatter())  # the minor ticks' labels of a short decade collide
    ax.set_xlabel("c (mean intensity)")
    ax.set_ylabel("α")
    ax.legend(loc="upper left")
    ax.set_title("stability of the square's similarity state, β = γ = 1")
    figure = out / "fig_c_star_map.png"
    plotting.save(fig, figure)
    numbers = out / "c_star_map.json"
    numbers.write_text(json.dumps({
        "alpha": alphas.tolist(), "c_star": [None if np.isnan(v) else float(v) for v in c_star],
        "h": case["grid"]["h"], "store": store.name,
    }, indent=2))  # fmt: skip
    return [figure, numbers]
