"""``siloheap serve``: the page in a real browser — drag an inlet, read the capacity, a bad value.

The server runs in a thread on 127.0.0.1; the page is driven by headless Chromium (the
operating system's package, through Playwright; ``.ci/run`` installs it). What the page
shows is compared with ``siloheap.analyses.fill.fill`` of the same case to the digits
shown, and with the mathematics of filling: an inlet moved off the centre of a cylinder
makes the heap lean on one wall, so less is stored when it first touches the top (the
issue's check, docs/interface.md). A bad value shows the CLI's own line. Skipped, with
the reason, only where Chromium or Playwright is absent. Set SILOHEAP_SCREENSHOTS to a
folder to keep the page's screenshot there (this test's case; docs/images/serve.png is the
wheat silo's, docs/units.md §4).
"""

import os
import threading
from pathlib import Path

import pytest

from siloheap.interfaces.cli import main
from siloheap.interfaces.serve import DIGITS, make_server, page_case, page_height, read_tables, solve_page

pytest.importorskip("plotly", reason="siloheap serve needs plotly: pip install 'siloheap[web]'")

#: Milliseconds the page may take to answer an edit, the first one included.
DRAW_MS = 20000

#: A cylinder of radius 1 with its inlet at the centre; rolling length ℓ = β/γ = 0.1, a slow feed
#: (the rolling layer, proportional to the feed, holds a small part of the volume).
CASE = """title = "cylinder, one inlet"
[silo]
shape = "disk"
radius = 1.0
[material]
alpha = 1.0
beta = 0.1
gamma = 1.0
[[source]]
kind = "point"
at = [0.0, 0.0]
mass = 0.01
[grid]
h = 0.05
"""
#: The height of the top: the heap (0.9 tall) fits under it.
HEIGHT = "2"
#: Pixels the inlet is dragged to the right, about 0.4 of the radius on the page.
DRAG_PIXELS = 60


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    case = tmp_path_factory.mktemp("serve") / "cylinder.toml"
    case.write_text(CASE, encoding="utf-8")
    server = make_server(read_tables(case), HEIGHT)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/", case
    finally:
        server.shutdown()
        server.server_close()


@pytest.fixture(scope="module")
def page(site, chromium):
    """A tab of conftest's Chromium on the page, every request elsewhere refused and recorded."""
    tab = chromium.new_page(viewport={"width": 1400, "height": 860})
    errors, elsewhere = [], []
    tab.on("pageerror", lambda exc: errors.append(str(exc)))
    tab.route(
        "**/*",
        lambda route: route.continue_()
        if route.request.url.startswith(site[0])
        else (elsewhere.append(route.request.url), route.abort()),
    )
    try:
        tab.goto(site[0])
        _wait(tab, 1)
        tab.errors, tab.elsewhere = errors, elsewhere
        yield tab
    finally:
        tab.close()


def _wait(page, solves):
    """Until the page has had ``solves`` answers and has none pending."""
    page.wait_for_function(
        f"document.body.dataset.state === 'ready' && Number(document.body.dataset.solves) >= {solves}",
        timeout=DRAW_MS,
    )
    return int(page.evaluate("document.body.dataset.solves"))


def _shown(page, key):
    return page.locator(f"#numbers tr[data-key='{key}'] td.value").inner_text()


def _filled(page):
    """fill of the case the page shows, on its mesh size, the way the page rounds it."""
    from siloheap.analyses.fill import fill

    tables = page.evaluate("window.siloheap.state.tables")
    height = page.locator("#height").input_value()
    return fill(page_case(tables), page_height(height)), tables


def test_the_page_shows_fill_and_an_eccentric_inlet_stores_less(page):
    """The effective capacity shown is fill's to DIGITS digits; dragging the inlet from the centre
    towards the wall changes it to fill's for the new position, which is smaller (an eccentric
    inlet wastes more of the silo than a central one)."""
    pytest.importorskip("siloheap.analyses.fill", reason="the fill numbers need siloheap.analyses.fill")
    before = _shown(page, "effective_capacity")
    filled, _ = _filled(page)
    assert before == f"{filled.effective_capacity:.{DIGITS}g}"
    assert _shown(page, "time_to_full") == f"{filled.time_to_full:.{DIGITS}g}"
    solves = int(page.evaluate("document.body.dataset.solves"))
    start = page.evaluate("window.siloheap.inletPixel(0)")
    page.mouse.move(start["x"], start["y"])
    page.mouse.down()
    page.mouse.move(start["x"] + DRAG_PIXELS / 2, start["y"], steps=4)
    page.mouse.move(start["x"] + DRAG_PIXELS, start["y"], steps=4)
    page.mouse.up()
    _wait(page, solves + 1)
    moved, tables = _filled(page)
    x, y = (float(part) for part in tables["source"][0]["at"].split(","))
    assert 0.2 < x < 0.8 and abs(y) < 0.05  # the inlet went right, along the section
    after = _shown(page, "effective_capacity")
    assert after == f"{moved.effective_capacity:.{DIGITS}g}" != before
    assert moved.effective_capacity < filled.effective_capacity
    assert moved.wall_height_max > moved.wall_height_min  # the heap leans on the near wall
    assert page.errors == [] and page.elsewhere == []
    folder = os.environ.get("SILOHEAP_SCREENSHOTS")
    if folder:
        page.screenshot(path=str(Path(folder) / "serve.png"))


def test_a_bad_value_shows_the_cli_line(page, site, tmp_path, capsys):
    """A negative radius typed in the page gives the line that `siloheap check` prints for the same file."""
    solves = int(page.evaluate("document.body.dataset.solves"))
    page.locator("#silo input[name='radius']").fill("-1")
    page.locator("#silo input[name='radius']").dispatch_event("change")
    _wait(page, solves + 1)
    shown = page.locator("#error").inner_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(site[1].read_text(encoding="utf-8").replace("radius = 1.0", "radius = -1"), encoding="utf-8")
    assert main(["check", bad]) == 2
    assert shown == capsys.readouterr().err.strip()
    assert shown.startswith("siloheap: error: silo.radius")
    page.locator("#silo input[name='radius']").fill("1")
    page.locator("#silo input[name='radius']").dispatch_event("change")
    _wait(page, solves + 2)
    assert page.locator("#error").inner_text() == ""


def test_the_answer_is_the_similarity_heap_raised_to_the_top(site):
    """The surface sent is the standing layer U − max g + H when the free surface first touches
    the top: below the top, and with the rolling layer V on it (the standing layer alone within h
    of the point inlet, docs/units.md §3) its peak is at the height of the top; the walls drawn
    lie on the circle |x| = 1."""
    import numpy as np

    from siloheap.analyses.fill import fill_with_heap

    tables = read_tables(site[1])
    answer = solve_page(tables, HEIGHT)
    assert answer["ok"]
    z = np.array(answer["surface"]["z"])
    case = page_case(tables)
    heap = fill_with_heap(case, page_height(HEIGHT))[1]
    assert np.array_equal(z, heap.U)
    near = np.hypot(*heap.points.T) < case.h
    assert z.max() < float(HEIGHT)
    assert abs(np.where(near, z, z + heap.V).max() - float(HEIGHT)) < 1e-12
    wall = np.array([v for v in answer["outline"]["x"] if v is not None]), np.array(
        [v for v in answer["outline"]["y"] if v is not None]
    )
    assert np.allclose(np.hypot(*wall), 1.0, atol=1e-9)
    assert answer["h"] == pytest.approx(2.0 / 40)
    bad = solve_page({**tables, "silo": {"shape": "disk", "radius": "x"}}, HEIGHT)
    assert not bad["ok"] and bad["error"].startswith("siloheap: error: silo.radius")
