"""Every output is defined once (siloheap.outputs), documented in docs/outputs.md, and filled.

The compare bug of 0.2 (it read ``residuals["start_exchange"]`` where the solver wrote
``paper_exchange``, so ``exchange_residual_paper`` was always None) is the reason for the
first test: on an annulus the paper's construction misses the exchange relation by O(1)
(docs/true-similarity.md §6: 0.76 c at every h for the inlet used there).
"""

import math
import re
from pathlib import Path

import numpy as np
import pytest

import siloheap as sh
from siloheap import outputs
from siloheap.analyses.compare import compare

DOCS = Path(__file__).resolve().parents[1] / "docs" / "outputs.md"


def _annulus(h):
    """The annulus of docs/true-similarity.md §6: R = 1, inner 0.3, f = 2 on B((0.6, 0.2), 0.15)."""
    return sh.Case(silo=sh.Annulus(1.0, 0.3), source=[sh.Ball([0.6, 0.2], 0.15, 2.0)], h=h)


def test_compare_fills_every_field_on_an_annulus():
    """compare on the annulus: every key of Comparison but the exact-only ones, all finite.

    The true solution satisfies the exchange relation γ(α − |∇U|)V = c to round-off; the
    paper's pair misses it by O(1) (measured 0.76 c at h = 0.05 … 0.0125, docs/true-similarity.md
    §6) — the field that was always None before.
    """
    out = compare(_annulus(0.1))
    exact_only = {"U_fe", "V_fe", "U_fd", "V_fd"}
    assert set(out) == set(outputs.Comparison.keys()) - exact_only - {"units"}  # units: a case in units only
    for key, value in out.items():
        if isinstance(value, float):
            assert math.isfinite(value), key
    assert out["exchange_residual_fe"] < 1e-8
    assert 0.5 < out["exchange_residual_paper"] < 1.0
    assert abs(out["mass_error"]) < 1e-12
    assert "exact" not in out["comparison"]  # the annulus has no exact solution


def test_compare_with_an_exact_solution_has_its_errors():
    """1D, f = 0.1 on [0.45, 0.55] (docs/method.md §3): the exact-solution errors are there too.

    V of the 1D finite elements at the element midpoints is exact (docs/method.md §4).
    """
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 0.1)], h=0.05)
    out = compare(case)
    assert set(out) == set(outputs.Comparison.keys()) - {"units"}
    assert out["V_fe"] < 1e-14
    assert out["U_fe"] < 0.05**2 and out["U_fd"] < 0.05
    assert out["exchange_residual_paper"] == pytest.approx(out["exchange_residual_fe"], abs=1e-10)


def test_the_paper_method_records_its_own_name(tmp_path):
    """A ``--method paper`` result file says paper (0.2 wrote fe); the true one says fe."""
    case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.0, 0.0], 0.3, 1.0)], h=0.2)
    for method in ("paper", "fe", "exact"):
        sh.similarity(case, method).save(tmp_path / f"{method}.npz")
        assert sh.load_result(tmp_path / f"{method}.npz").method == method


@pytest.mark.parametrize(
    "silo, discretisation",
    [(sh.Interval(1.0), "grid"), (sh.Disk(1.0), "mesh")],
)
def test_evolution_meta_names_its_discretisation(silo, discretisation):
    """The evolution's meta has the keys of EvolutionMeta (its optional ones where they have a value), and says where it ran."""
    center = [0.5] if silo.dim == 1 else [0.0, 0.0]
    case = sh.Case(silo=silo, source=[sh.Ball(center, 0.2, 1.0)], h=0.1)
    run = sh.evolve(case, case.evolution.replace(max_steps=20))
    written = outputs.EvolutionMeta(**{key: run.meta.get(key) for key in outputs.EvolutionMeta.keys()}).to_dict()
    assert set(run.meta) == set(written)
    assert run.meta["method"] == "fd" and run.meta["discretisation"] == discretisation


def test_a_misspelt_key_is_an_error():
    """Outputs are dataclasses: a key that does not exist cannot be written."""
    with pytest.raises(TypeError):
        outputs.Table1Row(h=0.1, U_fe=0, U_fd=0, V_fe=0, V_fd=0, t_stop=0, steps=0, converged=True, secs=0)
    with pytest.raises(TypeError):
        outputs.Residuals(exchange={}, weak={}, start_exchange={})


def _documented():
    """The keys of each table under a '## `name`' heading of docs/outputs.md, in order."""
    sections, name = {}, None
    for line in DOCS.read_text().splitlines():
        heading = re.match(r"^## `(.+)`$", line)
        if heading:
            name = heading.group(1)
            sections[name] = []
            continue
        row = re.match(r"^\| `([^`]+)` \|", line)
        if name and row:
            sections[name].append(row.group(1))
    return sections


def test_docs_list_every_output_key_in_order():
    """docs/outputs.md documents exactly the fields of each output of siloheap.outputs, in order."""
    documented = _documented()
    assert set(documented) == set(outputs.OUTPUTS)
    for name, cls in outputs.OUTPUTS.items():
        assert documented[name] == list(cls.keys()), name


def test_optional_fields_are_left_out_when_empty():
    """to_dict writes the required keys always and the optional ones only with a value."""
    summary = outputs.EvolutionSummary(
        t=1.0, steps=1, stop="t_max", converged=False, spread=None, rise_rate=0.0, c=0.1,
        mass=0.1, poured=0.1, mass_error=0.0, nodes=3, discretisation="grid",
    )  # fmt: skip
    written = summary.to_dict()
    assert written["spread"] is None  # required, even when None
    assert "instability_rate" not in written and "out" not in written
    assert np.isclose(written["c"], 0.1)
