"""The package as a user meets it: a light import, the version in one place, a progress bar."""

import subprocess
import sys

import numpy as np

import siloheap as sh
from siloheap.evolution.trackers import ProgressBar


def test_import_is_light():
    """import siloheap loads neither numba, matplotlib, meshio nor the finite-element stack."""
    heavy = ("numba", "matplotlib", "meshio", "skfem", "pyamg", "triangle")
    code = f"import sys, siloheap; print(sorted(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_version_in_one_place():
    from importlib.metadata import version

    assert version("siloheap") == sh.__version__


def test_progress_bar_draws_on_request(capsys):
    """The bar reports simulated time and step on standard error; the numbers are the run's."""
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 0.1)], h=0.05)
    bar = ProgressBar(enabled=True)
    import siloheap.evolution.trackers as trackers

    interval, trackers.PROGRESS_INTERVAL = trackers.PROGRESS_INTERVAL, 0.0
    try:
        run = sh.evolve(case, trackers=[bar])
    finally:
        trackers.PROGRESS_INTERVAL = interval
    err = capsys.readouterr().err
    assert "t=" in err and "step" in err
    assert run.converged and np.isfinite(run.t)
    assert not ProgressBar().enabled  # not a terminal under pytest
