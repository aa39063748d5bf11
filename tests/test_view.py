"""``siloheap view``: the saved result as one HTML page, opened in a real browser.

The page is opened from a file in headless Chromium (the operating system's package,
driven by Playwright; ``.ci/run`` installs it) and the data that plotly.js holds is read
back and compared with the result it was made from, and with the exact solution where
there is one (Example 1, docs/method.md §6). Skipped, with the reason, only where
Chromium or Playwright is absent.
"""

import numpy as np
import pytest

import siloheap as sh
from siloheap.interfaces.cli import main
from siloheap.problem.options import EvolutionOptions
from siloheap.solutions.exact import example1

pytest.importorskip("plotly", reason="siloheap view needs plotly: pip install 'siloheap[web]'")

#: Milliseconds a page may take to draw its first plot.
DRAW_MS = 20000


@pytest.fixture(scope="module")
def page(chromium):
    """A tab of conftest's Chromium that refuses, and records, every request to the network."""
    tab = chromium.new_page(viewport={"width": 1200, "height": 700})
    errors, network = [], []
    tab.on("pageerror", lambda exc: errors.append(str(exc)))
    tab.route("http*://**", lambda route: (network.append(route.request.url), route.abort()))
    tab.errors, tab.network = errors, network
    try:
        yield tab
    finally:
        tab.close()


def _open(page, html):
    page.goto(html.as_uri())
    page.wait_for_selector("#siloheap-view .main-svg", timeout=DRAW_MS)
    assert page.errors == []
    assert page.network == []  # self-contained: nothing asked of the network
    return page


def _trace(page, k, key):
    """What plotly.js draws: trace k's decoded array ``key``."""
    return np.array(page.evaluate(f"Array.from(document.getElementById('siloheap-view')._fullData[{k}].{key})"))


def _slide_to(page, step):
    """Move the time slider to ``step`` as a click on it would (plotly's animate, no transition)."""
    page.evaluate(
        """async (k) => {
            const gd = document.getElementById('siloheap-view');
            const step = gd.layout.sliders[0].steps[k];
            await Plotly.animate(gd, step.args[0], {frame: {duration: 0, redraw: true}, transition: {duration: 0}});
        }""",
        step,
    )


def test_a_1d_page_draws_example1_exact_profiles(page, tmp_path):
    """Example 1 (f = δ at 1/2 on (0, 1)): the page's two curves are U and V of the closed form."""
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Point([0.5], 1.0)], h=0.05)
    sh.similarity(case, "exact").save(tmp_path / "ex1.npz")
    assert main(["view", tmp_path / "ex1.npz", "--out", tmp_path / "ex1.html"]) == 0
    _open(page, tmp_path / "ex1.html")
    x = _trace(page, 0, "x")
    U, V = example1(x, 1.0, sh.Material())
    assert np.allclose(_trace(page, 0, "y"), U, atol=1e-12)
    finite = np.isfinite(V)
    assert np.allclose(_trace(page, 1, "y")[finite], V[finite], atol=1e-12)


def test_an_evolution_page_has_a_frame_per_snapshot(page, tmp_path):
    """A heap growing in the square: one slider step and one frame per snapshot; moved to a
    step, the page draws that snapshot's u and v, as WebGL surfaces (the mass balance of each snapshot holds
    in the result itself, tests/test_evolution_2d.py)."""
    times = (0.5, 1.0, 2.0)
    case = sh.Case(
        silo=sh.Rectangle((1.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=0.1,
        evolution=EvolutionOptions(snapshots=times, t_max=2.0),
    )  # fmt: skip
    run = sh.evolve(case)
    run.save(tmp_path / "run.npz")
    assert main(["view", tmp_path / "run.npz", "--out", tmp_path / "run.html"]) == 0
    _open(page, tmp_path / "run.html")
    kinds = page.evaluate("document.getElementById('siloheap-view').data.map(t => t.type)")
    assert kinds == ["mesh3d", "mesh3d"]
    frames = page.evaluate("document.getElementById('siloheap-view')._transitionData._frames.length")
    steps = page.evaluate("document.getElementById('siloheap-view').layout.sliders[0].steps.length")
    assert frames == steps == len(times)
    assert np.allclose(_trace(page, 0, "z"), run.u, atol=1e-12)
    for k in range(len(times)):
        _slide_to(page, k)
        assert np.allclose(_trace(page, 0, "z"), run.snapshot_u[k], atol=1e-12)
        assert np.allclose(_trace(page, 1, "z"), run.snapshot_v[k], atol=1e-12)
    assert page.locator("#siloheap-view canvas").count() >= 2


def test_view_refuses_a_file_that_is_not_a_result(tmp_path, capsys):
    """A file that is not a saved result is refused with one line naming it (exit 2)."""
    (tmp_path / "x.npz").write_bytes(b"not a zip")
    assert main(["view", tmp_path / "x.npz", "--out", tmp_path / "x.html"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x.npz" in err[0]
    assert main(["view", tmp_path / "x.npz", "--out", tmp_path / "x.png"]) == 2
