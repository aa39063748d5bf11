"""Every script in examples/ runs (on coarse grids) and writes the files it promises."""

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).parent.parent / "examples").glob("*.py"))


def _load(path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_there_is_an_example_per_figure_of_the_paper():
    from siloheap.interfaces.paper import FIGURES

    used = {getattr(_load(p), "main", None) for p in EXAMPLES}
    assert set(FIGURES) <= used


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_example_runs_on_a_coarse_grid(path, tmp_path):
    module = _load(path)
    assert "Expected run time" in module.__doc__
    written = module.main(tmp_path, quick=True)
    assert written and all(Path(p).stat().st_size > 0 for p in written)
