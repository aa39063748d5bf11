"""The command line's contract over geometry and scales, by property-based testing (hypothesis).

Cases are generated over every silo shape, sizes from 1e-8 to 1e8 (and beyond floating
point's comfort, to 1e±120), silos placed up to 1e10 of their size from the origin,
thin features (aspect ratios to 1e-4, annuli whose hole is tiny or almost touches the
wall), intensities and materials over many decades, and every source kind placed
inside. Each command — ``check``, ``similarity``, ``evolve``, ``compare``,
``stability``, ``steady`` (the case with its whole boundary open) and ``fill`` (a wall
ten cells high) — runs on each case and must keep the contract:

* exit status in {0, 1, 2, 3, 4} (never 70, an internal error; never a crash);
* at most one line on standard error;
* standard output valid JSON (``--json``), with no NaN or Infinity;
* no file left behind in the working directory but the case and the outputs asked for;
* on exit 0, a finite result and, for an evolution, the mass balance Σ|cell|(u + v) =
  ∫∫f to 1e-9 (the scheme conserves mass to round-off: docs/method.md §5); for a
  similarity solution c > 0 and finite.

The CI suite draws a few examples per command (``HYPOTHESIS_CLI_EXAMPLES``, default 4);
``pytest -m slow tests/test_hypothesis_cli.py`` draws 500 per command with the fixed seed
SLOW_SEED.
"""

import json
import math
import os
import time

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from siloheap.interfaces.cli import main

COMMANDS = ("check", "similarity", "evolve", "compare", "stability", "steady", "fill")
CI_EXAMPLES = int(os.environ.get("HYPOTHESIS_CLI_EXAMPLES", "4"))
SLOW_EXAMPLES = 500
SLOW_SEED = 20261217
#: Steps of every generated evolution (compare's and stability's included): bounds each run.
MAX_STEPS = 150
ALLOWED = {0, 1, 2, 3, 4}
MASS_RTOL = 1e-9


def _decades(low, high):
    return st.floats(low, high).map(lambda e: 10.0**e)


def _scale():
    """A length: mostly 1e-8..1e8, sometimes far beyond what floating point carries comfortably."""
    return st.one_of(_decades(-8, 8), _decades(-8, 8), _decades(-8, 8), _decades(90, 120), _decades(-120, -90))


@st.composite
def cases(draw):
    """A case file's tables, with the inside point and the inradius its sources are placed by."""
    kind = draw(st.sampled_from(["interval", "rectangle", "disk", "ellipse", "annulus", "lshape", "polygon"]))
    L = draw(_scale())
    far = draw(st.one_of(st.just(0.0), _decades(0, 10)))
    angle = draw(st.floats(0, 2 * math.pi))
    center = [far * L * math.cos(angle), far * L * math.sin(angle)]
    cells = draw(st.integers(4, 24))
    h = L / cells
    if kind == "interval":
        silo, inside, reach = {"length": L}, [L / 2], L / 2
    elif kind == "rectangle":
        n = draw(st.integers(2, 24))
        silo, inside, reach = {"size": [L, n * h]}, [L / 2, n * h / 2], min(L, n * h) / 2
    elif kind == "lshape":
        size = 2 * (cells // 2 + 1) * h
        silo, inside, reach = {"size": size}, [size / 4, size / 4], size / 4
    elif kind == "disk":
        silo, inside, reach = {"radius": L, "center": center}, center, L
    elif kind == "ellipse":
        b = L * draw(_decades(-4, 0))
        silo, inside, reach = {"semi_axes": [L, b], "center": center}, center, b
    elif kind == "annulus":
        inner = L * draw(st.one_of(st.floats(0.05, 0.9), _decades(-7, -1), st.floats(0.99, 1 - 1e-7)))
        mid = (L + inner) / 2
        silo = {"radius": L, "inner_radius": inner, "center": center}
        inside, reach = [center[0] + mid, center[1]], (L - inner) / 2
    else:
        k = draw(st.integers(5, 12))
        jitter = draw(st.lists(st.floats(0, 0.8), min_size=k, max_size=k))
        radii = draw(st.lists(st.floats(0.5, 1.0), min_size=k, max_size=k))
        thin = draw(st.one_of(st.just(1.0), _decades(-5, 0)))  # squash the star: slivers
        turns = [2 * math.pi * (i + j) / k for i, j in enumerate(jitter)]
        vertices = [[center[0] + L * r * math.cos(a), center[1] + thin * L * r * math.sin(a)] for r, a in zip(radii, turns)]
        # Angular gaps below 1.8 · 2π/k ≤ 2.27 rad: the centre is inside, 0.21 · thin · L from every edge.
        silo, inside, reach = {"vertices": vertices}, center, 0.2 * thin * L
    silo = {"shape": kind, **silo}
    dim = 1 if kind == "interval" else 2
    inside = inside[:dim]
    intensity = draw(st.one_of(_decades(-3, 3), _decades(-3, 3), _decades(-320, 307)))
    term = draw(st.sampled_from(["uniform", "box", "ball", "point"] if dim == 2 else ["uniform", "box", "point"]))
    size = reach * draw(st.one_of(st.floats(0.05, 0.5), _decades(-9, -1)))
    if term == "uniform":
        source = {"kind": "uniform", "intensity": intensity}
    elif term == "box":
        source = {"kind": "box", "lower": [x - size / 2 for x in inside], "upper": [x + size / 2 for x in inside],
                  "intensity": intensity}  # fmt: skip
    elif term == "ball":
        source = {"kind": "ball", "center": inside, "radius": size, "intensity": intensity}
    else:
        source = {"kind": "point", "at": inside, "mass": intensity * L**dim}
    material = {key: draw(_decades(-3, 3)) for key in ("alpha", "beta", "gamma")}
    return {"silo": silo, "material": material, "source": [source], "grid": {"h": h},
            "evolution": {"max_steps": MAX_STEPS}}  # fmt: skip


def _toml(value):
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(float(value)) if isinstance(value, float) else str(value)


def _write(tables, path):
    lines = []
    for name in ("silo", "material", "grid", "evolution", "boundary"):
        if name not in tables:
            continue
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml(v)}" for k, v in tables[name].items()]
    for term in tables["source"]:
        lines.append("[[source]]")
        lines += [f"{k} = {_toml(v)}" for k, v in term.items()]
    path.write_text("\n".join(lines) + "\n")


def _argv(command, case, directory, height):
    if command == "similarity":
        return ["similarity", case, "--json", "--out", directory / "sim.npz"], {"case.toml", "sim.npz"}
    if command == "evolve":
        return ["evolve", case, "--json", "--out", directory / "run.npz"], {"case.toml", "run.npz"}
    if command == "stability":
        return ["stability", case, "--json", "--modes", "2"], {"case.toml"}
    if command == "steady":
        return ["steady", case, "--json", "--out", directory / "steady.npz"], {"case.toml", "steady.npz"}
    if command == "fill":
        return ["fill", case, "--json", "--height", repr(10 * height)], {"case.toml"}
    return [command, case, "--json"], {"case.toml"}


def _finite_numbers(value):
    if isinstance(value, dict):
        return all(_finite_numbers(v) for v in value.values())
    if isinstance(value, list):
        return all(_finite_numbers(v) for v in value)
    return not isinstance(value, float) or math.isfinite(value)


def _contract(command, tables, tmp_path_factory, capfd):
    directory = tmp_path_factory.mktemp(command)
    case = directory / "case.toml"
    if command == "steady":  # a silo with an open edge tends to a steady state: open all of it
        tables = {**tables, "boundary": {"open": ["all"]}}
    _write(tables, case)
    argv, allowed_files = _argv(command, case, directory, tables["grid"]["h"])
    cwd = os.getcwd()
    os.chdir(directory)
    if os.environ.get("HYPOTHESIS_CLI_LOG"):  # the case before it runs: a hang names its case
        with open(os.environ["HYPOTHESIS_CLI_LOG"] + ".running", "w") as log:
            log.write(f"{command} {json.dumps(tables)}\n")
    started = time.perf_counter()
    try:
        status = main([str(a) for a in argv])
    finally:
        os.chdir(cwd)
    elapsed = time.perf_counter() - started
    out, err = capfd.readouterr()
    context = f"{command} on {case.read_text()!r}: status {status}, stderr {err!r}"
    if os.environ.get("HYPOTHESIS_CLI_LOG"):  # one line per example run: command, status, seconds, case
        with open(os.environ["HYPOTHESIS_CLI_LOG"], "a") as log:
            log.write(f"{command} {status} {elapsed:.2f} {json.dumps(tables)}\n")
    assert status in ALLOWED, context
    assert len(err.strip().splitlines()) <= 1, context
    if out.strip():
        summary = json.loads(out, parse_constant=lambda name: pytest.fail(f"{name} in the JSON; {context}"))
    else:
        summary = None
    left = {p.name for p in directory.iterdir()}
    assert left <= allowed_files, f"left behind: {sorted(left - allowed_files)}; {context}"
    if status != 0:
        assert summary is None or command in ("evolve", "steady"), context  # their summaries say how far they got
        return
    assert summary is not None, context
    if command == "check":
        assert summary["area"] > 0 and math.isfinite(summary["area"]), context
    elif command == "similarity":
        assert summary["c"] > 0 and math.isfinite(summary["c"]), context
        assert math.isfinite(summary["U_max"]), context
    elif command == "evolve":
        assert summary["poured"] > 0 and math.isfinite(summary["mass"]), context
        assert abs(summary["mass"] - summary["poured"]) <= MASS_RTOL * summary["poured"], context
    elif command == "stability":
        assert summary["eigenvalues"] and _finite_numbers(summary["eigenvalues"]), context
    else:
        assert _finite_numbers({k: v for k, v in summary.items() if v is not None}), context


def _property(command, examples, fixed_seed=None):
    @settings(
        max_examples=examples,
        deadline=None,
        derandomize=fixed_seed is None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
        database=None,
    )
    @given(tables=cases())
    def run(tables, tmp_path_factory, capfd):
        _contract(command, tables, tmp_path_factory, capfd)

    return run if fixed_seed is None else seed(fixed_seed)(run)


@pytest.mark.parametrize("command", COMMANDS)
def test_the_contract_holds_on_generated_cases(command, tmp_path_factory, capfd):
    """A few generated cases per command (derandomized): status, one line, valid JSON, no file left, balances."""
    _property(command, CI_EXAMPLES)(tmp_path_factory=tmp_path_factory, capfd=capfd)


@pytest.mark.slow
@pytest.mark.parametrize("command", COMMANDS)
def test_the_contract_holds_on_500_generated_cases(command, tmp_path_factory, capfd):
    """SLOW_EXAMPLES generated cases per command, seed SLOW_SEED."""
    _property(command, SLOW_EXAMPLES, fixed_seed=SLOW_SEED)(tmp_path_factory=tmp_path_factory, capfd=capfd)
