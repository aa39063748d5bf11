"""Shared fixtures: small cases and a helper to write case files.

The suite runs many small sparse solves, where a multithreaded BLAS only adds
synchronisation on a 2-core machine (measured: ARPACK windows up to 8× slower with two
OpenBLAS threads while other processes ran): it runs them on one BLAS thread.
"""

import os
import textwrap

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest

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
