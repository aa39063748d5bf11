"""Shared fixtures: small cases and a helper to write case files."""

import textwrap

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
