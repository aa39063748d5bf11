"""The shape of the package: the problem apart from its discretisations, one schema per table.

Each discretisation is built from the case when a method asks for it and checks its own
h (docs/architecture.md); the keys of every case-file table are the fields of its
dataclass, and docs/case-files.md lists exactly those.
"""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import siloheap as sh
from siloheap.discretisations.grid import Grid
from siloheap.problem.domains import Silo
from siloheap.problem.sources import Term
from siloheap.solutions.exact import similarity_radial

DOCS = Path(__file__).resolve().parents[1] / "docs" / "case-files.md"


def _imported_after(code):
    heavy = ("numba", "matplotlib", "meshio", "skfem")
    probe = f"import sys\n{code}\nprint(sorted(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return out.stdout.strip().splitlines()[-1]


def test_import_loads_no_compiler_and_no_plotting():
    """``import siloheap`` loads neither numba, matplotlib, meshio nor scikit-fem."""
    assert _imported_after("import siloheap") == "[]"


def test_a_finite_element_solve_needs_no_compiler():
    """Checking a case and solving it by finite elements never compiles the evolution's kernel."""
    code = (
        "import siloheap as sh\n"
        "case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0, 0], 0.3, 1.0)], h=0.2)\n"
        "sh.similarity(case, 'fe')"
    )
    assert _imported_after(code) == "[]"


@pytest.mark.parametrize("h", [0.03, 0.045])
def test_fe_on_a_disk_at_an_h_that_does_not_divide_the_box(h):
    """The disk's FE solution (central ball r = 0.3) against the radial exact solution (docs/method.md §3).

    h = 0.03 does not divide the box's extent 2; the mesh does not care. Measured: max |U − U_exact|
    = 1.1e-4 (h = 0.03) and 2.4e-4 (h = 0.045), like the errors at h = 0.04 (2.9e-4) of the FE tests.
    """
    case = sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0, 0], 0.3, 1.0)], h=h)
    fe = sh.similarity(case, "fe")
    r = np.linalg.norm(fe.points, axis=1)
    U, _, _ = similarity_radial(case.source, 1.0, np.zeros(2), case.material, r)
    assert np.abs((fe.U - fe.U.min()) - (U - U.min())).max() < 10 * h**2


def test_fe_and_grid_on_an_ellipse_at_an_h_that_does_not_divide_the_box():
    """A uniform source on an ellipse: U flat and V = c/(γα) (docs/method.md §2), at h = 0.07.

    The evolution's grid covers the box with the smallest grid of spacing h, centred on it.
    """
    material = sh.Material(0.8, 1.2, 0.6)
    case = sh.Case(silo=sh.Ellipse((1.0, 0.6)), source=[sh.Uniform(0.3)], h=0.07, material=material)
    fe = sh.similarity(case, "fe")
    assert np.abs(fe.U).max() < 1e-12
    np.testing.assert_allclose(fe.V_cells, 0.3 / (0.6 * 0.8), rtol=1e-12)
    grid = Grid(case.silo, case.h)
    lower, upper = case.silo.bounds()
    for axis, x in enumerate(grid.axes):
        assert np.allclose(np.diff(x), 0.07)
        assert x[0] <= lower[axis] and x[-1] >= upper[axis]
        assert (x[0] - lower[axis]) == pytest.approx(upper[axis] - x[-1], abs=1e-12)  # centred


def _documented(section):
    """Backticked keys per row of the tables under a '## `[section]`' heading of docs/case-files.md."""
    text = DOCS.read_text(encoding="utf-8")
    part = text.split(f"## `{section}`", 1)[1].split("\n## ", 1)[0]
    rows, body = {}, False
    for line in part.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        body = body or cells[0].startswith("---")  # rows below a table's header
        if not body or len(cells) < 2 or not cells[0].startswith("`"):
            continue
        rows[cells[0].strip("`")] = set(re.findall(r"`([a-z_]+)(?: = [^`]*)?`", cells[1]))
    return rows


def _keys(cls):
    required, optional = cls.keys()
    return set(required) | set(optional)


def test_documented_silo_and_source_keys_are_the_dataclass_fields():
    """docs/case-files.md lists, for every shape and kind, exactly the keys its dataclass has."""
    silos = _documented("[silo]")
    assert set(silos) == set(Silo.registry)
    for shape, cls in Silo.registry.items():
        assert silos[shape] == _keys(cls), shape
    sources = _documented("[[source]]")
    assert set(sources) == set(Term.registry)
    for kind, cls in Term.registry.items():
        assert sources[kind] == _keys(cls), kind


def test_documented_material_and_evolution_keys_are_the_dataclass_fields():
    assert set(_documented("[material]")) == _keys(sh.Material)
    assert set(_documented("[evolution]")) == _keys(sh.EvolutionOptions)


#: One table per shape and kind with every key it accepts.
FULL_SILOS = {
    "interval": {"length": 2.0},
    "rectangle": {"size": [2.0, 1.0]},
    "disk": {"radius": 1.0, "center": [0.5, 0.5]},
    "ellipse": {"semi_axes": [1.0, 0.5], "center": [0.5, 0.5]},
    "annulus": {"radius": 1.0, "inner_radius": 0.3, "center": [0.5, 0.5]},
    "lshape": {"size": 2.0},
    "polygon": {"vertices": [[0, 0], [2, 0], [2, 1], [0, 1]]},
}


@pytest.mark.parametrize("shape", sorted(FULL_SILOS))
def test_every_documented_key_is_accepted_and_no_other(shape):
    """A table with every key of a shape round-trips; one more key is refused, naming it."""
    table = {"shape": shape, **FULL_SILOS[shape]}
    assert set(FULL_SILOS[shape]) == _keys(Silo.registry[shape])
    silo = Silo.from_table(table, "silo")
    assert Silo.from_table(silo.params(), "silo") == silo
    with pytest.raises(sh.CaseError, match=r"^silo\.colour: unknown key"):
        Silo.from_table({**table, "colour": 1}, "silo")


def test_every_source_kind_round_trips():
    silo = sh.Rectangle((2.0, 1.0))
    tables = [
        {"kind": "box", "lower": [0.1, 0.1], "upper": [0.3, 0.4], "intensity": 1.0},
        {"kind": "ball", "center": [1.0, 0.5], "radius": 0.1, "intensity": 2.0},
        {"kind": "ball", "path": [[0, 0.5, 0.5], [1, 1.5, 0.5]], "radius": 0.1, "intensity": 2.0},
        {"kind": "point", "at": [0.5, 0.5], "mass": 1.0},
        {"kind": "uniform", "intensity": 0.1},
    ]
    case = sh.Case(silo=silo, source=[Term.from_table(t, f"source[{k}]") for k, t in enumerate(tables)], h=0.1)
    again = sh.Case.from_dict(case.to_dict())
    assert again.to_dict() == case.to_dict()
    for table in tables:
        with pytest.raises(sh.CaseError, match=r"^source\[0\]\.colour: unknown key"):
            Term.from_table({**table, "colour": 1}, "source[0]")


@pytest.mark.parametrize(
    "value, reason",
    [(True, "positive number"), ("1", "positive number"), (float("nan"), "finite"), (10**400, "finite")],
)
def test_one_number_check_everywhere(value, reason):
    """Booleans, strings, NaN and huge integers are refused the same way by every table."""
    for build, key in (
        (lambda x: sh.Material(alpha=x), "material.alpha"),
        (lambda x: sh.Interval(x), "silo.length"),
        (lambda x: sh.EvolutionOptions(tol=x), "evolution.tol"),
        (lambda x: sh.Case(silo=sh.Interval(1.0), source=[sh.Uniform(1.0)], h=x), "grid.h"),
    ):
        with pytest.raises(sh.CaseError, match=rf"^{re.escape(key)}: must be .*{reason}"):
            build(value)



def test_resume_is_refused_for_another_case_and_accepted_to_go_further(tmp_path):
    """Evolution.resume checks the problem and the numerical options; the stop conditions may change."""
    from siloheap.evolution.trackers import Checkpoint

    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 0.1)], h=0.05)
    path = tmp_path / "state.npz"
    first = sh.Evolution(case, case.evolution.replace(max_steps=20))
    first.run(trackers=[Checkpoint(path, every=1e9)])
    further = sh.Evolution(case.replace(title="renamed"), case.evolution.replace(max_steps=40, t_max=2000.0))
    state = further.resume(path)
    assert state.steps == 20
    assert further.run(state=state).steps == 40
    other = case.replace(source=[sh.Box([0.45], [0.55], 0.2)])
    with pytest.raises(sh.CaseError, match=r"^resume: .*different case: its source differ"):
        sh.Evolution(other).resume(path)
    with pytest.raises(sh.CaseError, match=r"^resume: .*other numerical options: evolution\.safety differ"):
        sh.Evolution(case, case.evolution.replace(safety=0.3)).resume(path)


# ---------------------------------------------------------------------------------------
# Layers: each module imports only from its own layer or lower ones, and no import cycles
# ---------------------------------------------------------------------------------------

PACKAGE = Path(sh.__file__).resolve().parent

#: The layers, lowest first (docs/architecture.md). A top-level module not named here is
#: base-layer plumbing only if listed in BASE.
BASE = ("version", "errors", "environment", "interrupts", "schema", "threads", "results", "outputs", "eigen", "streams")
LAYERS = ("base", "problem", "discretisations", "solutions", "evolution", "stability", "analyses", "interfaces")


def _module_name(path):
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module):
    parts = module.split(".")
    if len(parts) == 1:
        return len(LAYERS)  # the package's __init__: the public API, above everything
    if parts[1] in BASE:
        return 0
    assert parts[1] in LAYERS, f"{module} is in no layer of docs/architecture.md"
    return LAYERS.index(parts[1])


def _imports(path):
    """Every siloheap module a file imports, at module level or inside functions."""
    import ast

    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] == "siloheap")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            elif node.module and node.module.split(".")[0] == "siloheap":
                target = node.module
            else:
                continue
            for alias in node.names:  # `from . import kernels` imports a module
                candidate = f"{target}.{alias.name}"
                found.add(candidate if _exists(candidate) else target)
    return found - {module}


def _exists(module):
    relative = Path(*module.split(".")[1:])
    return (PACKAGE / relative).with_suffix(".py").exists() or (PACKAGE / relative / "__init__.py").exists()


def _graph():
    return {_module_name(p): _imports(p) for p in PACKAGE.rglob("*.py")}


def test_no_module_imports_from_a_higher_layer():
    """Lazy imports inside functions count too: a lower layer never reaches up."""
    upward = [
        f"{module} ({LAYERS[min(_layer(module), len(LAYERS) - 1)]}) imports {target}"
        for module, targets in _graph().items()
        for target in targets
        if _layer(target) > _layer(module)
    ]
    assert upward == []


def test_the_imports_have_no_cycle():
    """Depth-first search over every import (lazy ones included) finds no cycle."""
    graph = _graph()
    state, cycles = {}, []

    def visit(node, trail):
        state[node] = "open"
        for target in sorted(graph.get(node, ())):
            if target == "siloheap" or target not in graph:
                continue
            if state.get(target) == "open":
                cycles.append(trail[trail.index(target):] + [target])
            elif target not in state:
                visit(target, trail + [target])
        state[node] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert cycles == []


def test_no_module_is_longer_than_700_lines():
    """One concern per module: none of the package's modules exceeds 700 lines."""
    long = {_module_name(p): n for p in PACKAGE.rglob("*.py") if (n := len(p.read_text().splitlines())) > 700}
    assert long == {}
