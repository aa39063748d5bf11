"""Property test of the case parser: whatever a case file holds, one line or a run, never a traceback.

Case tables are generated — valid ones, and valid ones with one value or key mutated into
something else (a wrong type, a string for a list, a boolean for a number, a nested list,
a huge integer, an unknown key, a missing key). For each: ``siloheap check`` either accepts
it (status 0) or refuses it in one line naming a key (status 2); whatever it accepts,
``similarity`` and ``evolve`` run (an evolution may end unsettled, status 4, with its
one line).
"""

import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from siloheap.interfaces.cli import main

SILOS = {
    "interval": ({"length": 1.0}, [0.5]),
    "rectangle": ({"size": [1.0, 0.8]}, [0.5, 0.4]),
    "disk": ({"radius": 1.0}, [0.1, 0.2]),
    "ellipse": ({"semi_axes": [1.0, 0.6]}, [0.1, 0.1]),
    "annulus": ({"radius": 1.0, "inner_radius": 0.3}, [0.6, 0.1]),
    "lshape": ({"size": 1.0}, [0.25, 0.25]),
    "polygon": ({"vertices": [[0, 0], [1, 0], [1, 1], [0.5, 0.4], [0, 1]]}, [0.3, 0.2]),
}

ODD_VALUES = st.sampled_from(
    [True, "1", "a", [], [[0.1]], ["a", 1], [0, [0]], 10**400, -1.0, 0.0, float("inf"), {"x": 1}, "interval"]
)


def _term(kind, inside):
    d = len(inside)
    if kind == "box":
        lower, upper = [x - 0.05 for x in inside], [x + 0.05 for x in inside]
        return {"kind": "box", "lower": lower, "upper": upper, "intensity": 1.0}
    if kind == "ball":
        return {"kind": "ball", "center": inside, "radius": 0.05, "intensity": 1.0}
    if kind == "point":
        return {"kind": "point", "at": inside, "mass": 0.2}
    return {"kind": "uniform", "intensity": 0.1} if d else {}


@st.composite
def case_tables(draw):
    shape = draw(st.sampled_from(sorted(SILOS)))
    params, inside = SILOS[shape]
    kinds = draw(st.lists(st.sampled_from(["box", "ball", "point", "uniform"]), min_size=1, max_size=2))
    data = {
        "silo": {"shape": shape, **params},
        "source": [_term(k, inside) for k in kinds],
        "grid": {"h": 0.1 if len(inside) == 2 else 0.05},
        "evolution": {"max_steps": 20},
    }
    mutation = draw(st.sampled_from(["none", "value", "unknown", "missing"]))
    tables = [data["silo"], data["grid"], data["evolution"], *data["source"]]
    table = draw(st.sampled_from(tables))
    key = draw(st.sampled_from(sorted(table)))
    if mutation == "value":
        table[key] = draw(ODD_VALUES)
    elif mutation == "unknown":
        table["colour"] = draw(ODD_VALUES)
    elif mutation == "missing":
        del table[key]
    return data


def _toml(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and value == float("inf"):
        return "inf"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"


def _write(data, path):
    lines = []
    for name in ("silo", "grid", "evolution"):
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml(v)}" for k, v in data[name].items()]
    for term in data["source"]:
        lines.append("[[source]]")
        lines += [f"{k} = {_toml(v)}" for k, v in term.items()]
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)  # the generator writes TOML; what it means is the parser's business
    path.write_text(text)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=case_tables())
def test_any_case_table_is_a_run_or_one_line(data, tmp_path, capsys):
    path = tmp_path / "case.toml"
    _write(data, path)
    code = main(["check", str(path)])
    err = capsys.readouterr().err
    assert code in (0, 2), err
    if code == 2:
        assert err.count("\n") == 1 and err.startswith("siloheap: error: ") and ":" in err[17:], err
        return
    assert err == ""
    assert main(["similarity", str(path)]) == 0, capsys.readouterr().err
    # A run may end at similarity (0) or, above the critical pouring rate, unsettled (4).
    code = main(["evolve", str(path)])
    err = capsys.readouterr().err
    assert code in (0, 4), err
    assert code == 0 or (err.count("\n") == 1 and "does not settle" in err), err


@pytest.mark.parametrize("shape", sorted(SILOS))
def test_every_valid_shape_runs(shape, tmp_path, capsys):
    """The unmutated table of every shape passes check, similarity and evolve."""
    params, inside = SILOS[shape]
    data = {
        "silo": {"shape": shape, **params},
        "source": [_term("ball", inside)],
        "grid": {"h": 0.1 if len(inside) == 2 else 0.05},
        "evolution": {"max_steps": 20},
    }
    path = tmp_path / "case.toml"
    _write(data, path)
    for argv in (["check", str(path)], ["similarity", str(path)], ["evolve", str(path)]):
        assert main(argv) == 0, capsys.readouterr().err
