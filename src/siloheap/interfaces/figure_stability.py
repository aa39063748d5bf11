"""Figures of the stability analysis: σ(c) with the critical intensity, and unstable modes.

Each function computes what it draws (through :mod:`siloheap.stability.analysis` and
:mod:`siloheap.stability.scan`), writes a PNG and the numbers behind it (JSON) into
``out``, and returns the paths written; ``quick=True`` uses coarse grids, for tests.
α = β = γ = 1 throughout.

References
----------
docs/stability.md.
"""

import json
from pathlib import Path

import numpy as np

from ..problem.case import Case
from ..problem.domains import Disk, Interval, Rectangle
from ..problem.sources import Ball, Box
from ..stability.analysis import stability, symmetry_projector
from ..stability.scan import scan as sigma_scan
from ..stability.state import similarity_state

__all__ = [
    "figure_sigma_of_c",
    "figure_unstable_modes",
    "box_case",
    "square_case",
    "disk_case",
    "angular_content",
    "corner_weight",
    "FIGURES",
]

#: Mean intensities of the σ(c) scans.
SCAN_C = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)
#: Intensity of the mode figure.
MODE_C = 0.5


def box_case(h):
    """Ω = (0, 1), f = 1 on [0.4, 0.6] (c = 0.2; any c by rescaling)."""
    return Case(silo=Interval(1.0), source=[Box([0.4], [0.6], 1.0)], h=h)


def square_case(h):
    """The unit square, f = 1 on B((0.5, 0.5), 0.1)."""
    return Case(silo=Rectangle((1.0, 1.0)), source=[Ball([0.5, 0.5], 0.1, 1.0)], h=h)


def disk_case(h):
    """The disk of radius 0.5 (a staircase of grid cells), f = 1 on B(0, 0.1)."""
    return Case(silo=Disk(0.5), source=[Ball([0.0, 0.0], 0.1, 1.0)], h=h)


def angular_content(grid, field, m, center=(0.0, 0.0), r_range=(0.1, 0.4)):
    """Share of a field's angular Fourier coefficient m on a ring, in [0, 1].

    |Σ_ring |cell| field e^{∓imθ}| summed over ±m, over the largest such sum for
    m = 0..12: 1 for the dominant angular number.
    """
    x = grid.points - np.asarray(center)
    r = np.hypot(x[:, 0], x[:, 1])
    theta = np.arctan2(x[:, 1], x[:, 0])
    ring = (r > r_range[0]) & (r < r_range[1])
    values = grid.to_nodes(field)[ring] * grid.to_nodes(grid.volume)[ring]

    def coefficient(k):
        return abs(np.sum(values * np.exp(-1j * k * theta[ring]))) + abs(np.sum(values * np.exp(1j * k * theta[ring])))

    return coefficient(m) / max(coefficient(k) for k in range(13))


def corner_weight(grid, field, radius=0.15):
    """Share of Σ|cell||field|² within ``radius`` of the corners of the grid's box."""
    lower, upper = grid.silo.bounds()
    p = grid.points
    d = np.min([np.hypot(p[:, 0] - a, p[:, 1] - b) for a in (lower[0], upper[0]) for b in (lower[1], upper[1])], axis=0)
    w = grid.to_nodes(grid.volume) * np.abs(grid.to_nodes(field)) ** 2
    return float(w[d < radius].sum() / w.sum())


def _plotting():
    from . import plotting

    return plotting


def _write_json(out, name, data):
    path = Path(out) / name
    path.write_text(json.dumps(data, indent=1), encoding="utf-8")
    return path


def figure_sigma_of_c(out, quick=False):
    """σ(c) of the leading mode, and c*, for the 1D box and the square (several h)."""
    plotting = _plotting()
    hs_1d = (0.05,) if quick else (0.02, 0.01, 0.005, 0.0025)
    hs_square = (0.1,) if quick else (0.04, 0.02)
    cs = SCAN_C[1::2] if quick else SCAN_C
    data = {"box_1d": [], "square": []}
    fig = plotting.figure(figsize=(11, 4))
    axes = fig.subplots(1, 2)
    for ax, key, make, hs, title in (
        (axes[0], "box_1d", box_case, hs_1d, "1D, f on [0.4, 0.6]"),
        (axes[1], "square", square_case, hs_square, "unit square, f on B(centre, 0.1)"),
    ):
        for h in hs:
            # The quick check takes the real-axis window only (same σ(c) at h = 0.04, 0.02).
            scan = sigma_scan(make(h), cs=cs, modes=4, **({"frequencies": [0.0]} if quick else {}))
            data[key].append(scan)
            c = [row["c"] for row in scan["rows"]]
            sigma = [row["sigma"] for row in scan["rows"]]
            # c* goes into the legend: labels beside its dotted lines overlapped one another.
            star = "" if scan["c_star"] is None else f", c* = {scan['c_star']:.3f}"
            (line,) = ax.plot(c, sigma, "o-", ms=3, label=f"h = {h:g}{star}")
            if scan["c_star"] is not None:
                ax.axvline(scan["c_star"], color=line.get_color(), ls=":", lw=1)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_title(title, fontsize=9)
        plotting.label_profile(ax, "c (mean intensity)", "σ (leading growth rate)", legend=True, fontsize=7)
    path = Path(out) / "fig_stability_sigma_of_c.png"
    plotting.save(fig, path)
    return [path, _write_json(out, "stability_sigma_of_c.json", data)]


def _draw_mode(ax, grid, field, title):
    lower, upper = grid.silo.bounds()
    values = np.where(grid.mask, field, np.nan)
    top = np.nanmax(np.abs(values))
    im = ax.imshow(
        values, origin="lower", extent=(lower[0], upper[0], lower[1], upper[1]), cmap="RdBu_r", vmin=-top, vmax=top,
    )  # fmt: skip
    _plotting().colour_bar(ax.figure, im, ax, shrink=0.75)
    ax.set_title(title, fontsize=8)
    ax.set_xlabel("x")
    ax.set_ylabel("y")


def _quadrupole(state, result_modes=8, omega_max=10.0):
    """The disk's two quadrupoles (m = 2, both orientations): the B1 and B2 modes of
    largest m = 2 content among each class's rightmost."""
    picks = []
    for kind in ("B1", "B2"):
        res = stability(
            None, modes=result_modes, state=state, omega_max=omega_max, subspace=symmetry_projector(state.grid, kind)
        )
        share = [angular_content(state.grid, mode[0].real, 2) + angular_content(state.grid, mode[0].imag, 2)
                 for mode in res.modes]  # fmt: skip
        k = int(np.argmax(share))
        picks.append((kind, res.eigenvalues[k], res.modes[k]))
    return picks


def figure_unstable_modes(out, quick=False):
    """The unstable eigenmodes at c = 0.5: square (quadrupole, corner mode) and disk."""
    plotting = _plotting()
    h_square = 0.05 if quick else 0.02
    h_disk = 0.1 if quick else 0.02
    square = similarity_state(square_case(h_square)).at(MODE_C)
    disk = similarity_state(disk_case(h_disk)).at(MODE_C)
    lead = stability(None, modes=4, state=square, omega_max=12.0)
    corner = stability(
        None, modes=2, state=square, omega_max=16.0, subspace=symmetry_projector(square.grid, "A1")
    )
    disk_lead = stability(None, modes=4, state=disk)
    quads = _quadrupole(disk, result_modes=4 if quick else 8)
    panels = [
        (square.grid, lead.eigenvalues[0], lead.modes[0], f"square h = {h_square:g}: leading"),
        (square.grid, corner.eigenvalues[0], corner.modes[0], "square: leading symmetric (A1)"),
        (disk.grid, disk_lead.eigenvalues[0], disk_lead.modes[0], f"disk h = {h_disk:g}: leading"),
    ] + [(disk.grid, lam, mode, f"disk: quadrupole ({kind})") for kind, lam, mode in quads]
    fig = plotting.figure(figsize=(4.2 * len(panels), 7.4))
    data = []
    for k, (grid, lam, mode, title) in enumerate(panels):
        label = f"{title}\nσ = {lam.real:.3f}, ω = {abs(lam.imag):.2f}"
        _draw_mode(fig.add_subplot(2, len(panels), k + 1), grid, mode[0].real, f"{label}: Re δu")
        _draw_mode(fig.add_subplot(2, len(panels), len(panels) + k + 1), grid, mode[0].imag, "Im δu")
        data.append({"panel": title, "sigma": float(lam.real), "omega": float(abs(lam.imag)), "h": grid.h})
    fig.subplots_adjust(wspace=0.45, hspace=0.35)
    path = Path(out) / "fig_stability_modes.png"
    plotting.save(fig, path)
    return [path, _write_json(out, "stability_modes.json", data)]


#: The figures of this module, in order.
FIGURES = (figure_sigma_of_c, figure_unstable_modes)


#: Intensities of the cylinder's inlet in :func:`figure_continuum_orders` (c = 0.09 I).
CYLINDER_INTENSITIES = (1.0, 0.5, 0.2)


def figure_continuum_orders(out, quick=False):
    """σ(m) of the continuum on the cylinder, per angular order, at three inlet intensities.

    The unit disk with f = I on B(0, 0.3) (c = 0.09 I), linearised about the exact radial
    similarity solution (docs/stability.md §6): at I = 1 the waves along the wall grow
    from m = 18 on, at I = 0.5 from m ≈ 65, at I = 0.2 no order up to 100 grows.
    """
    from ..stability.continuum import continuum_stability

    plotting = _plotting()
    orders = tuple(range(0, 101, 10)) if quick else tuple(range(0, 101))
    cells = (50, 100, 200) if quick else (100, 200, 400, 800)
    fig = plotting.figure(figsize=(6, 4))
    ax = fig.subplots()
    data = []
    for intensity in CYLINDER_INTENSITIES:
        case = Case(silo=Disk(1.0), source=[Ball([0.0, 0.0], 0.3, intensity)], h=0.05)
        result = continuum_stability(case, orders=orders, cells=cells, method="cells")
        data.append({"intensity": intensity, **result.to_dict()})
        ax.plot(orders, [row.sigma for row in result.rows], ".-", ms=3, label=f"c = {result.c:g}")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_title("cylinder, central inlet: the continuum's modes", fontsize=9)
    plotting.label_profile(ax, "angular order m", "σ (leading growth rate)", legend=True, fontsize=7)
    path = Path(out) / "fig_continuum_orders.png"
    plotting.save(fig, path)
    return [path, _write_json(out, "continuum_orders.json", data)]
