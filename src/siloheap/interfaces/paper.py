"""The paper's experiments (docs/method.md §6), each a function that computes and saves its figure.

``make_paper(out)`` runs the paper's (the ``siloheap paper`` command: about a minute,
one line per experiment as it ends), ``everything=True`` those beyond it too
(``siloheap paper --all``: several minutes); ``quick=True`` uses coarse grids, for
tests. α = β = γ = 1 throughout, as in the paper.

References
----------
Finzi Vita, "A numerical study of a two-layer model for the growth of granular
matter in a silo", MASCOT 2015, §5.
"""

import csv
from pathlib import Path

import numpy as np

from ..problem.case import Case
from ..problem.domains import Disk, Interval, Rectangle
from ..problem.material import Material
from ..problem.sources import Ball, Box, Point
from ..evolution.loop import EvolutionOptions, evolve
from ..solutions.exact import example1, example2, similarity_1d
from ..solutions.solve import similarity
from ..analyses.compare import compare_runs

__all__ = [
    "make_paper",
    "FIGURES",
    "figure_example1",
    "figure_growing_heaps_1d",
    "figure_small_source",
    "write_table1",
    "table1_markdown",
    "run_example",
]

#: The three supports of the 1D growing-heap figure: (label, [(lower, upper, intensity), ...]).
SUPPORTS_1D = (
    ("(a) f = 1 on [0.45, 0.55]", ((0.45, 0.55, 1.0),)),
    ("(b) f = 1 on [0.9, 1]", ((0.9, 1.0, 1.0),)),
    ("(c) f = 1 on [0.25, 0.35], 0.5 on [0.65, 0.75]", ((0.25, 0.35, 1.0), (0.65, 0.75, 0.5))),
)
#: Times at which the growing heaps are drawn.
GROWTH_TIMES_1D = (1.0, 2.0, 4.0, 8.0, 16.0)


def _plt():
    from . import plotting

    return plotting


def _save(fig, out, name):
    """Save a figure as out/name and return the list of files written."""
    path = Path(out) / name
    _plt().save(fig, path)
    return [path]


def figure_example1(out, quick=False):
    """Example 1: f = δ at 1/2 on (0, 1); the closed form against the finite elements."""
    plotting = _plt()
    h = 0.05 if quick else 0.01
    case = Case(silo=Interval(1.0), source=[Point([0.5], 1.0)], h=h)
    fe = similarity(case, "fe")
    x = np.linspace(0.0, 1.0, 801)
    U, V = example1(x, 1.0, Material())
    fig = plotting.figure(figsize=(9, 3.6))
    ax_u, ax_v = fig.subplots(1, 2)
    ax_u.plot(x, U, "k-", label="exact")
    ax_u.plot(fe.points[:, 0], fe.U, "o", ms=3, label=f"P1, h = {h:g}")
    ax_v.plot(x, V, "k-", label="exact")
    mid = fe.points[fe.cells, 0].mean(axis=1)
    ax_v.plot(mid, fe.V_cells, "s", ms=3, label="P0 at midpoints")
    for ax, name in ((ax_u, "U"), (ax_v, "V")):
        plotting.label_profile(ax, "x", name, legend=True)
    fig.suptitle("Example 1: point source at x = 1/2")
    return _save(fig, out, "fig_example1.png")


def figure_growing_heaps_1d(out, quick=False):
    """Growing heaps at successive times, the similarity profile dotted, for three supports."""
    plotting = _plt()
    h = 0.02 if quick else 0.005
    fig = plotting.figure(figsize=(14, 3.8))
    axes = fig.subplots(1, 3)
    for ax, (label, terms) in zip(axes, SUPPORTS_1D):
        source = [Box([a], [b], f) for a, b, f in terms]
        options = EvolutionOptions(snapshots=GROWTH_TIMES_1D, t_max=GROWTH_TIMES_1D[-1])
        case = Case(silo=Interval(1.0), source=source, h=h, evolution=options)
        run = evolve(case)
        x = run.points[:, 0]
        U, _, c = similarity_1d(case.source, 1.0, case.material, x)
        last = run.snapshot_u[-1]
        # The similarity profile first, wide and grey, so that the t = 16 curve lying on it stays seen.
        ax.plot(x, U + (last.mean() - U.mean()), color="0.6", lw=4.0, alpha=0.6, label="U + const (similarity)")
        for t, u in zip(run.snapshot_t, run.snapshot_u):
            ax.plot(x, u, lw=1.2, label=f"t = {t:g}")
        ax.set_title(label, fontsize=9)
        plotting.label_profile(ax, "x", "u")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.subplots_adjust(bottom=0.22, wspace=0.25)
    return _save(fig, out, "fig_growing_heaps_1d.png")


def figure_small_source(out, quick=False):
    """A small central source: U tends to Example 1's as the support shrinks; V (per unit mass) has a dip over it."""
    plotting = _plt()
    mat = Material()
    x = np.linspace(0.0, 1.0, 401 if quick else 4001)
    fig = plotting.figure(figsize=(9, 3.6))
    ax_u, ax_v = fig.subplots(1, 2)
    for half in (0.1, 0.05, 0.02, 0.005):
        case = Case(silo=Interval(1.0), source=[Box([0.5 - half], [0.5 + half], 0.1)], h=0.01)
        mass = 0.1 * 2 * half
        U, V, _ = similarity_1d(case.source, 1.0, mat, x)
        ax_u.plot(x, U, label=f"support width {2 * half:g}")
        ax_v.plot(x, V / mass, label=f"support width {2 * half:g}")
    U1, V1 = example1(x, 1.0, mat)
    ax_u.plot(x, U1, "k:", lw=1.8, label="Example 1 (point)")
    ax_v.plot(x, V1, "k:", lw=1.8, label="Example 1 (point)")
    plotting.label_profile(ax_u, "x", "U")
    plotting.label_profile(ax_v, "x", "V / mass")
    handles, labels = ax_u.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.subplots_adjust(bottom=0.24, wspace=0.3)
    fig.suptitle("Small central source of intensity 0.1: standing and rolling layers")
    return _save(fig, out, "fig_small_source.png")


def table1_markdown(table):
    """The convergence table as Markdown, with the observed orders and how V is compared."""
    lines = [
        "| h | ‖U − u^e‖∞ | ‖U − u^d‖∞ | ‖V − v^e‖∞ | ‖V − v^d‖∞ | t_stop | steps |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in table["rows"]:
        lines.append(
            f"| {row['h']:g} | {row['U_fe']:.2e} | {row['U_fd']:.2e} | {row['V_fe']:.2e} | {row['V_fd']:.2e} "
            f"| {row['t_stop']:.2f} | {row['steps']} |"
        )
    orders = table["orders"]
    cells = []
    for key in ("U_fe", "U_fd", "V_fe", "V_fd"):
        if orders.get(key):
            pair = ", ".join(f"{p:.2f}" for p in orders[key]["pairwise"])
            cells.append(f"{pair} (fit {orders[key]['fitted']:.2f})")
        else:
            cells.append("— (exact to round-off)")
    lines.append(f"| order | {' | '.join(cells)} | | |")
    lines.append("")
    lines.append(
        f"f = 0.1 on [0.45, 0.55], α = β = γ = 1, Ω = (0, 1); stopping tol = {table['tol']:g}. {table['comparison']}."
    )
    return "\n".join(lines)


def write_table1(out, quick=False):
    """The convergence table as Markdown and CSV."""
    from ..analyses.compare import TABLE1_H, table1

    hs = (0.025, 0.0125) if quick else TABLE1_H
    table = table1(hs)
    md = Path(out) / "table1.md"
    md.write_text(table1_markdown(table) + "\n", encoding="utf-8")
    path_csv = Path(out) / "table1.csv"
    with open(path_csv, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(["h", "U_fe", "U_fd", "V_fe", "V_fd", "t_stop", "steps"])
        for row in table["rows"]:
            writer.writerow([row[k] for k in ("h", "U_fe", "U_fd", "V_fe", "V_fd", "t_stop", "steps")])
    return [md, path_csv]


def figure_example2(out, quick=False):
    """Example 2: f = δ at the centre of the unit disk; finite elements against the closed form."""
    plotting = _plt()
    h = 0.1 if quick else 0.02
    case = Case(silo=Disk(1.0), source=[Point([0.0, 0.0], 1.0)], h=h)
    fe = similarity(case, "fe")
    fig = plotting.figure(figsize=(11, 8.6))
    tri = fe.cells
    plotting.surface(fig.add_subplot(2, 2, 1, projection="3d"), fe.points, tri, fe.U, title="U (P1)")
    V_plot = np.minimum(fe.V, np.quantile(fe.V, 0.99))
    plotting.level_lines(
        fig.add_subplot(2, 2, 2), fe.points, tri, V_plot, title="level lines of V (clipped near r = 0)"
    )
    r = np.linspace(0.0, 1.0, 801)
    U2, V2 = example2(r, 1.0, Material())
    ax_u, ax_v = fig.add_subplot(2, 2, 3), fig.add_subplot(2, 2, 4)
    ax_u.plot(np.linalg.norm(fe.points, axis=1), fe.U, ".", ms=2, alpha=0.5, label=f"P1 nodes, h = {h:g}")
    ax_u.plot(r, U2, "k-", label="exact")
    centroids = np.linalg.norm(fe.points[fe.cells].mean(axis=1), axis=1)
    ax_v.semilogy(centroids, fe.V_cells, ".", ms=2, alpha=0.5, label="P0 at centroids")
    ax_v.semilogy(r[1:], V2[1:], "k-", label="exact")
    for ax, name in ((ax_u, "U"), (ax_v, "V")):
        plotting.label_profile(ax, "r", name, legend=True)
    fig.suptitle("Example 2: point source at the centre of the unit disk")
    return _save(fig, out, "fig_example2.png")


def _square_case(source, quick, **options):
    h = 0.05 if quick else 0.01
    return Case(silo=Rectangle((1.0, 1.0)), source=source, h=h, evolution=EvolutionOptions(**options))


def _similarity_vs_evolution(out, name, source, title, quick):
    plotting = _plt()
    case = _square_case(source, quick)
    fe, fd, errors = compare_runs(case)
    plotting.plot_rows(
        [fe, fd],
        Path(out) / name,
        ["similarity (FE)", "asymptotic profile (FD)"],
        title=f"{title}; N = {round(1 / case.h) + 1} nodes a side\n"
        f"U, V: finite-element similarity solution; u − min u, v: finite-difference evolution stopped at "
        f"t = {fd.t:.1f}\n‖U − (u − min u)‖∞ = {errors.U_fd_vs_fe:.2e}, ‖V − v‖∞ = {errors.V_fd_vs_fe:.2e}",
    )
    return [Path(out) / name]


def figure_square_center_ball(out, quick=False):
    """The square with a small central ball: FE similarity solution above, stopped FD below."""
    return _similarity_vs_evolution(
        out, "fig_square_center_ball.png", [Ball([0.5, 0.5], 0.1, 1.0)], "f = 1 on B((0.5, 0.5), 0.1)", quick
    )


def figure_square_two_balls(out, quick=False):
    """The square with two disjoint balls of different intensities: FE above, FD below."""
    source = [Ball([0.3, 0.3], 0.1, 1.0), Ball([0.7, 0.65], 0.1, 0.5)]
    return _similarity_vs_evolution(out, "fig_square_two_balls.png", source, "f = 1 and 0.5 on two balls", quick)


#: Times of the growing heap in the square.
GROWTH_TIMES_2D = (1.0, 3.0, 6.0, 12.0)


def figure_growing_square(out, quick=False):
    """The heap growing in the square from the central ball, at four successive times."""
    plotting = _plt()
    case = _square_case([Ball([0.5, 0.5], 0.1, 1.0)], quick, snapshots=GROWTH_TIMES_2D, t_max=GROWTH_TIMES_2D[-1])
    run = evolve(case)
    tri = plotting.grid_triangulation(run)
    fig = plotting.figure(figsize=(17, 4.4))
    top = float(run.snapshot_u.max())
    axes = []
    for k, (t, u) in enumerate(zip(run.snapshot_t, run.snapshot_u)):
        ax = fig.add_subplot(1, len(run.snapshot_t), k + 1, projection="3d")
        drawn = plotting.surface(ax, run.points, tri, u, title=f"u at t = {t:g}", zlabel="u", limits=(0.0, top))
        ax.set_zlim(0.0, top)
        axes.append(ax)
    plotting.colour_bar(fig, drawn, axes, shrink=0.7, pad=0.04, label="u (one scale for all four times)")
    return _save(fig, out, "fig_growing_square.png")


#: Frames of the cylinder animation.
ANIMATION_FRAMES = 40


def animation_cylinder(out, quick=False):
    """A GIF of a heap growing in a cylindrical silo from an off-centre inlet."""
    plotting = _plt()
    h = 0.1 if quick else 0.02
    times = tuple(np.linspace(0.25, 20.0, 8 if quick else ANIMATION_FRAMES).round(6))
    options = EvolutionOptions(snapshots=times, t_max=times[-1])
    case = Case(silo=Disk(1.0), source=[Ball([0.35, 0.0], 0.12, 1.0)], h=h, evolution=options)
    run = evolve(case)
    path = Path(out) / "cylinder.gif"
    plotting.animate_evolution(run, path, title="cylindrical silo")
    return [path]


def _beyond():
    """The experiments beyond the paper: the true similarity solution, and its stability (of the
    scheme and of the continuum)."""
    from . import figure_open, figure_stability, figure_sweep, figure_true

    return (
        figure_true.figure_true_vs_paper,
        figure_stability.figure_sigma_of_c,
        figure_stability.figure_unstable_modes,
        figure_stability.figure_continuum_orders,
        figure_sweep.figure_c_star_map,
        *figure_open.OPEN_FIGURES,
    )


#: Every experiment of the paper reproduced by ``siloheap paper``, in order ...
PAPER_FIGURES = (
    figure_example1,
    figure_growing_heaps_1d,
    figure_small_source,
    figure_example2,
    figure_square_center_ball,
    figure_square_two_balls,
    figure_growing_square,
    write_table1,
    animation_cylinder,
)
#: ... followed by those beyond it.
FIGURES = PAPER_FIGURES + _beyond()


def run_example(figure, argv=None):
    """Command line of an ``examples/`` script: ``[--out DIR] [--quick]``; prints the files written."""
    import argparse

    doc = (figure.__doc__ or "").strip().splitlines()
    parser = argparse.ArgumentParser(description=doc[0] if doc else None)
    parser.add_argument("--out", default=".", help="output directory (default: here)")
    parser.add_argument("--quick", action="store_true", help="coarse grids, for a fast check")
    args = parser.parse_args(argv)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    for path in figure(args.out, quick=args.quick):
        print(path)


#: Seconds each experiment took in one full run of ``siloheap paper`` (69 s in all, on a
#: 2-core machine busy with other work; the animation after its Pillow writer), for the
#: estimate of the time left; an experiment missing here counts as their mean.
EXPECTED_SECONDS = {
    "figure_example1": 1.3,
    "figure_growing_heaps_1d": 1.4,
    "figure_small_source": 0.7,
    "figure_example2": 3.9,
    "figure_square_center_ball": 3.8,
    "figure_square_two_balls": 4.1,
    "figure_growing_square": 2.5,
    "write_table1": 0.7,
    "animation_cylinder": 35.0,
}


def _eta(done, elapsed, remaining):
    """Seconds left: the remaining experiments' expected times, scaled by how the run has gone so far."""
    mean = sum(EXPECTED_SECONDS.values()) / len(EXPECTED_SECONDS) if EXPECTED_SECONDS else 1.0
    expect = lambda make: EXPECTED_SECONDS.get(make.__name__, mean)  # noqa: E731
    spent = sum(expect(make) for make in done)
    scale = elapsed / spent if spent > 0 else 1.0
    return scale * sum(expect(make) for make in remaining)


def make_paper(out, quick=False, everything=False, report=None):
    """Run the paper's experiments and write their files into ``out``; return their paths.

    Parameters
    ----------
    out : str or Path
    quick : bool
        Coarse grids: a fast check that every figure is made.
    everything : bool
        Also the experiments beyond the paper (:func:`_beyond`: the true similarity
        solution and the stability studies), which take several minutes.
    report : callable, optional
        Called with one line per experiment as it ends: its name, its seconds, and an
        estimate of the time left.
    """
    import time

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    makes = FIGURES if everything else PAPER_FIGURES
    paths, done, start = [], [], time.perf_counter()
    for k, make in enumerate(makes):
        began = time.perf_counter()
        paths.extend(make(out, quick=quick))
        done.append(make)
        now = time.perf_counter()
        if report is not None:
            left = makes[k + 1 :]
            eta = f", about {_eta(done, now - start, left):.0f} s left" if left else ""
            report(f"[{k + 1}/{len(makes)}] {make.__name__}: {now - began:.1f} s (total {now - start:.0f} s{eta})")
    return paths
