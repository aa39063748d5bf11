"""Shared fixtures: small cases and a helper to write case files.

The suite runs many small sparse solves, where a multithreaded BLAS only adds
synchronisation on a 2-core machine (measured: ARPACK windows up to 8× slower with two
OpenBLAS threads while other processes ran): it runs them on one BLAS thread.

Property-based tests (hypothesis) draw the same examples on every run (the profile ``ci``,
derandomised, no example database): a run of the suite is reproducible, and a property
that fails on a rare input fails every time, not one CI run in ten. ``HYPOTHESIS_PROFILE=explore``
draws new examples (and keeps failing ones in ``.hypothesis/``) for looking for such inputs.
"""

import os
import shutil
import textwrap

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

#: Where the operating system's Chromium may be (the browser tests drive it; .ci/run installs it).
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")

TABLE_CASE = """
[silo]
shape = "interval"
length = 1.0

[[source]]
kind = "box"
lower = [0.45]
upper = [0.55]
intensity = 0.1

[grid]
h = 0.025
"""


@pytest.fixture
def write_case(tmp_path):
    """Write a TOML case file from text and return its path."""

    def write(text, name="case.toml"):
        path = tmp_path / name
        path.write_text(textwrap.dedent(text), encoding="utf-8")
        return path

    return write


def chromium_path():
    """The system Chromium, or None."""
    return next((shutil.which(name) for name in CHROMIUM_NAMES if shutil.which(name)), None)


@pytest.fixture(scope="session")
def chromium():
    """Headless Chromium, the operating system's, driven by Playwright (its own browser download is
    not used), launched once for the browser tests; skipped, with the reason, where either is absent."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="the browser tests need playwright")
    path = chromium_path()
    if path is None:
        pytest.skip("no Chromium on this machine (apt-get install chromium; .ci/run installs it)")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=path, args=["--no-sandbox"])
        try:
            yield browser
        finally:
            browser.close()
