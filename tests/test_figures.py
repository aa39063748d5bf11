"""Every figure is legible: no two pieces of text overlap, and the figures say what they draw.

Each figure of ``siloheap paper`` (quick grids) and of ``--plot`` is drawn, every text
that matplotlib actually renders is recorded with its bounding box in pixels
(``Text.get_window_extent``), and no two boxes may share more than a sliver
(:data:`SLIVER` square pixels: two glyph boxes that touch). Beside that: the panels
of a figure that compare fields share one colour scale, a 3D plot names its z axis, a
colour bar's ticks are round numbers, and ``--plot`` draws the case's title, the silo's
walls and its inlets.
"""

import contextlib
import itertools

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")

import siloheap as sh  # noqa: E402
from siloheap.interfaces import paper, plotting  # noqa: E402
from siloheap.problem.options import EvolutionOptions  # noqa: E402

#: Square pixels two text boxes may share (antialiased glyph boxes touching).
SLIVER = 4.0
#: Figures of the paper made without a matplotlib figure (a table, a GIF).
NOT_FIGURES = ("write_table1", "animation_cylinder")


@contextlib.contextmanager
def drawn_texts():
    """Record (text, bounding box) of every Text that matplotlib draws while inside."""
    from matplotlib.text import Text

    seen = []
    original = Text.draw

    def draw(self, renderer):
        original(self, renderer)
        if self.get_visible() and self.get_text().strip():
            seen.append((self, self.get_window_extent(renderer)))

    Text.draw = draw
    try:
        yield seen
    finally:
        Text.draw = original


def overlaps(fig):
    """Pairs of overlapping texts of a drawn figure: [(text a, text b, shared square pixels)]."""
    with drawn_texts() as seen:
        fig.canvas.draw()
    out = []
    for (a, box_a), (b, box_b) in itertools.combinations(seen, 2):
        width = min(box_a.x1, box_b.x1) - max(box_a.x0, box_b.x0)
        height = min(box_a.y1, box_b.y1) - max(box_a.y0, box_b.y0)
        if width > 0 and height > 0 and width * height > SLIVER:
            out.append((a.get_text(), b.get_text(), width * height))
    return out


@pytest.fixture
def figures(monkeypatch):
    """The matplotlib figures the code saves, kept (and drawn) instead of written."""
    kept = []

    def save(fig, path):
        kept.append((fig, str(path)))

    monkeypatch.setattr(plotting, "save", save)
    yield kept
    for fig, _ in kept:
        plotting._pyplot().close(fig)


def _assert_legible(kept):
    assert kept
    for fig, path in kept:
        assert overlaps(fig) == [], path


PAPER = [make for make in paper.FIGURES if make.__name__ not in NOT_FIGURES]


@pytest.mark.parametrize("make", PAPER, ids=lambda make: make.__name__)
def test_no_text_overlaps_in_the_papers_figures(make, figures, tmp_path):
    """Every figure of `siloheap paper --all` on its quick grids: no overlapping text."""
    make(tmp_path, quick=True)
    _assert_legible(figures)


def _colour_ranges(fig):
    return {(round(m.norm.vmin, 12), round(m.norm.vmax, 12)) for ax in fig.axes for m in ax.collections if m.norm}


def test_growing_square_shares_one_colour_scale_and_bar(figures, tmp_path):
    """The four times of the growing square are drawn on one colour scale with one colour bar,
    and every 3D panel names its z axis."""
    paper.figure_growing_square(tmp_path, quick=True)
    (fig, _), = figures
    surfaces = [ax for ax in fig.axes if ax.name == "3d"]
    assert len(surfaces) == len(paper.GROWTH_TIMES_2D)
    assert len({(ax.collections[0].norm.vmin, ax.collections[0].norm.vmax) for ax in surfaces}) == 1
    assert len(fig.axes) == len(surfaces) + 1  # the colour bar
    assert all(ax.get_zlabel() for ax in surfaces)


def test_colour_bar_ticks_are_round_numbers(figures, tmp_path):
    """Example 2's level lines: each colour-bar tick is a round number (at most 3 significant digits)."""
    paper.figure_example2(tmp_path, quick=True)
    (fig, _), = figures
    bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert bars
    for bar in bars:
        ticks = [t for t in bar.get_yticks() if bar.get_ylim()[0] <= t <= bar.get_ylim()[1]]
        assert len(ticks) >= 3
        assert all(float(f"{t:.3g}") == pytest.approx(t, abs=1e-12) for t in ticks)


def _disk_case(**evolution):
    return sh.Case(
        silo=sh.Disk(1.0), source=[sh.Ball([0.35, 0.0], 0.15, 1.0)], h=0.1, title="cylinder, eccentric inlet",
        evolution=EvolutionOptions(**evolution),
    )  # fmt: skip


def test_plot_draws_title_walls_inlets_and_the_snapshots(figures, tmp_path):
    """--plot of an evolution in a cylinder: the case's title, the wall |x| = 1 drawn, the inlet
    marked at (0.35, 0), one section curve per snapshot, and no overlapping text."""
    run = sh.evolve(_disk_case(snapshots=(0.5, 1.0, 2.0), t_max=2.0))
    plotting.plot_result(run, tmp_path / "run.png")
    (fig, _), = figures
    assert "cylinder, eccentric inlet" in fig._suptitle.get_text()
    walls = [line for ax in fig.axes for line in ax.lines if line.get_label() == "wall"]
    assert walls
    x, y = walls[0].get_data()
    finite = np.isfinite(x)
    assert np.allclose(np.hypot(x[finite], y[finite]), 1.0, atol=0.1 + 1e-9)  # the grid's wall, within h
    inlets = [line for ax in fig.axes for line in ax.lines if line.get_label() == "inlet"]
    assert inlets and np.allclose(np.column_stack(inlets[0].get_data()), [[0.35, 0.0]])
    sections = [line for ax in fig.axes for line in ax.lines if line.get_label().startswith("t = ")]
    assert len(sections) == 3
    _assert_legible(figures)


def test_plot_of_a_similarity_solution_is_legible(figures, tmp_path):
    """--plot of the 1D Example 1 and of a 2D finite-element solution: no overlapping text."""
    one = sh.Case(silo=sh.Interval(1.0), source=[sh.Point([0.5], 1.0)], h=0.05, title="Example 1")
    plotting.plot_result(sh.similarity(one, "exact"), tmp_path / "one.png")
    plotting.plot_result(sh.similarity(_disk_case(), "fe"), tmp_path / "two.png")
    assert figures[0][0]._suptitle.get_text() == "Example 1"
    _assert_legible(figures)
