"""Cases: a silo, a material, a source and a discretisation, read from TOML.

A case file looks like::

    title = "central inlet"          # optional

    [silo]
    shape = "interval"               # interval | rectangle | disk | ellipse | annulus | lshape | polygon
    length = 1.0

    [material]                       # all default to 1.0
    alpha = 1.0
    beta = 1.0
    gamma = 1.0

    [[source]]                       # the source is the sum of these terms
    kind = "box"
    lower = [0.45]
    upper = [0.55]
    intensity = 0.1

    [grid]
    h = 0.01                         # FD grid spacing / FE target mesh size

    [evolution]                      # optional, see siloheap.evolution.EvolutionOptions
    tol = 1e-3

Every key is checked before anything is computed; a bad one raises
:class:`~siloheap.errors.CaseError` whose one-line message names it. The keys of
each table are listed in :data:`SILO_KEYS`, :data:`SOURCE_KEYS` and the docstring of
:class:`~siloheap.evolution.EvolutionOptions`; ``docs/case-files.md`` documents them.
"""

import tomllib
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path

import numpy as np

from ..discretisations.grid import Grid
from ..errors import CaseError
from ..solvers.evolution import EvolutionOptions
from .domains import SILO_KINDS
from .material import Material
from .sources import SOURCE_KINDS, Source

__all__ = ["Case", "load_case", "SILO_KEYS", "SOURCE_KEYS"]

#: Keys of [silo] for each shape: (required, optional).
SILO_KEYS = {
    "interval": ({"length"}, set()),
    "rectangle": ({"size"}, set()),
    "disk": ({"radius"}, {"center"}),
    "ellipse": ({"semi_axes"}, {"center"}),
    "annulus": ({"radius", "inner_radius"}, {"center"}),
    "lshape": (set(), {"size"}),
    "polygon": ({"vertices"}, set()),
}

#: Keys of a [[source]] term for each kind: (required, optional, alternatives).
#: A ball needs either ``center`` (fixed) or ``path`` (moving), not both.
SOURCE_KEYS = {
    "box": ({"lower", "upper", "intensity"}, set()),
    "ball": ({"radius", "intensity"}, {"center", "path"}),
    "point": ({"at", "mass"}, set()),
    "uniform": ({"intensity"}, set()),
}

TOP_KEYS = {"title", "silo", "material", "source", "grid", "evolution"}


def _check_keys(table, key, required, optional):
    if not isinstance(table, dict):
        raise CaseError(key, f"must be a table (got {table!r})")
    allowed = required | optional
    for name in table:
        if name not in allowed:
            raise CaseError(
                f"{key}.{name}" if key else name, f"unknown key (expected one of: {', '.join(sorted(allowed))})"
            )
    for name in sorted(required):
        if name not in table:
            raise CaseError(f"{key}.{name}" if key else name, "missing")


def _silo_from_dict(table):
    _check_keys(table, "silo", {"shape"}, set().union(*(r | o for r, o in SILO_KEYS.values())))
    shape = table["shape"]
    if shape not in SILO_KEYS:
        raise CaseError("silo.shape", f"unknown shape {shape!r} (expected one of: {', '.join(SILO_KEYS)})")
    required, optional = SILO_KEYS[shape]
    params = {k: v for k, v in table.items() if k != "shape"}
    _check_keys(params, "silo", required, optional)
    return SILO_KINDS[shape](**params)


def _term_from_dict(table, key):
    if not isinstance(table, dict):
        raise CaseError(key, f"must be a table (got {table!r})")
    kind = table.get("kind")
    if kind not in SOURCE_KEYS:
        raise CaseError(f"{key}.kind", f"unknown kind {kind!r} (expected one of: {', '.join(SOURCE_KEYS)})")
    required, optional = SOURCE_KEYS[kind]
    params = {k: v for k, v in table.items() if k != "kind"}
    _check_keys(params, key, required, optional)
    if kind == "ball":
        if ("center" in params) == ("path" in params):
            raise CaseError(key, "a ball needs exactly one of center (fixed) or path (moving)")
        params.setdefault("center", None)
    return SOURCE_KINDS[kind](**params)


@dataclass
class Case:
    """A complete problem: silo, material, source and discretisation.

    Parameters
    ----------
    silo : siloheap.domains.Silo
    source : siloheap.sources.Source or list of terms
    material : siloheap.material.Material, optional
    h : float
        Grid spacing of the evolution and target mesh size of the finite elements.
    evolution : siloheap.evolution.EvolutionOptions, optional
    title : str, optional
    """

    silo: object
    source: Source
    h: float
    material: Material = field(default_factory=Material)
    evolution: EvolutionOptions = field(default_factory=EvolutionOptions)
    title: str = ""

    def __post_init__(self):
        if not isinstance(self.source, Source):
            self.source = Source(self.source)
        self.source.validate(self.silo)
        self.grid  # noqa: B018 -- checks that h fits the silo

    @cached_property
    def grid(self):
        """The finite-difference grid of this case (built once)."""
        return Grid(self.silo, self.h)

    @property
    def dim(self):
        return self.silo.dim

    @classmethod
    def from_dict(cls, data):
        """Build and validate a case from the tables of a case file."""
        _check_keys(data, "", {"silo", "source", "grid"}, TOP_KEYS)
        silo = _silo_from_dict(data["silo"])
        material_table = data.get("material", {})
        _check_keys(material_table, "material", set(), {f.name for f in fields(Material)})
        material = Material(**material_table)
        terms = data["source"]
        if not isinstance(terms, list):
            raise CaseError("source", "must be an array of tables: write [[source]]")
        source = Source([_term_from_dict(t, f"source[{k}]") for k, t in enumerate(terms)])
        grid_table = data["grid"]
        _check_keys(grid_table, "grid", {"h"}, set())
        evolution_table = data.get("evolution", {})
        _check_keys(evolution_table, "evolution", set(), {f.name for f in fields(EvolutionOptions)})
        evolution = EvolutionOptions(**evolution_table)
        title = data.get("title", "")
        if not isinstance(title, str):
            raise CaseError("title", f"must be a string (got {title!r})")
        return cls(silo=silo, source=source, h=grid_table["h"], material=material, evolution=evolution, title=title)

    def to_dict(self):
        """The case as case-file tables (sources given as functions are left out)."""
        terms = []
        for term in self.source:
            if term.kind == "function":
                terms.append({"kind": "function"})
                continue
            entry = {"kind": term.kind}
            for f in fields(term):
                value = getattr(term, f.name)
                if value is None:
                    continue
                entry[f.name] = value.tolist() if isinstance(value, np.ndarray) else value
            terms.append(entry)
        material = {f.name: getattr(self.material, f.name) for f in fields(Material)}
        return {
            "title": self.title,
            "silo": self.silo.params(),
            "material": material,
            "source": terms,
            "grid": {"h": self.h},
            "evolution": self.evolution.to_dict(),
        }

    def replace(self, **changes):
        """A copy of the case with some fields changed (re-validated)."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data.update(changes)
        return Case(**data)


def load_case(path):
    """Read and validate a TOML case file.

    Raises
    ------
    CaseError
        If the file is missing, is not valid TOML, or any key is invalid.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CaseError("", f"cannot read the case file {str(path)!r}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError("", f"{path.name} is not valid TOML: {exc}") from None
    return Case.from_dict(data)
