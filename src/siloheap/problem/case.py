"""Cases: a silo, a material and a source — the problem — read from TOML.

A case file looks like::

    title = "central inlet"          # optional

    [silo]
    shape = "interval"               # interval | rectangle | disk | ellipse | annulus | lshape | polygon
    length = 1.0

    [material]                       # all default to 1.0
    alpha = 1.0
    beta = 1.0
    gamma = 1.0
    # or, in physical units (docs/units.md): angle_of_repose = "25 deg",
    # rolling_length = "0.05 m", exchange_rate = "10 /s", bulk_density = "780 kg/m^3"

    [[source]]                       # the source is the sum of these terms
    kind = "box"
    lower = [0.45]
    upper = [0.55]
    intensity = 0.1

    [grid]
    h = 0.01                         # FD grid spacing / FE target mesh size

    [evolution]                      # optional, see siloheap.problem.options.EvolutionOptions
    tol = 1e-3

The problem is the silo, the material and the source. A case also carries the size
h its discretisations are asked for and the settings of the evolution, but builds
no discretisation: the Cartesian grid and the triangulation are made from the case
by the method that needs them, and check h themselves
(:mod:`siloheap.discretisations`).

Every key is checked before anything is computed; a bad one raises
:class:`~siloheap.errors.CaseError` whose one-line message names it. The keys of
each table are the fields of its dataclass (:mod:`siloheap.schema`);
``docs/case-files.md`` documents them.
"""

import stat
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from .. import schema
from ..errors import CaseError
from . import units as _units
from .domains import Silo
from .material import Material
from .openings import Boundary, opened
from .options import EvolutionOptions
from .sources import Source, Term

__all__ = ["Case", "load_case", "TOP_KEYS"]

TOP_KEYS = ("title", "silo", "material", "source", "grid", "evolution", "boundary", "units")
#: Keys of the ``[grid]`` table.
GRID_KEYS = ("h",)
#: The largest case file read: a case is a few hundred bytes, a polygon of the largest
#: accepted vertex count some hundred kilobytes; /dev/zero or a stray log is refused.
MAX_CASE_BYTES = 2**20


@dataclass
class Case:
    """A complete problem: silo, material and source, with the discretisation size h.

    Parameters
    ----------
    silo : siloheap.problem.domains.Silo
    source : siloheap.problem.sources.Source or list of terms
    h : float
        Grid spacing of the evolution and target mesh size of the finite elements.
    material : siloheap.problem.material.Material, optional
    evolution : siloheap.problem.options.EvolutionOptions, optional
    title : str, optional
    boundary : siloheap.problem.openings.Boundary, optional
        The ``[boundary]`` table: the parts of ∂Ω that are open (default none). The
        case's silo is then a copy whose boundary parts have those kinds.
    units : siloheap.problem.units.Units, optional
        Set for a case given in physical units (converted to SI when it was read):
        its outputs are labelled with them. None for a dimensionless case.
    """

    silo: Silo
    source: Source
    h: float
    material: Material = field(default_factory=Material)
    evolution: EvolutionOptions = field(default_factory=EvolutionOptions)
    title: str = ""
    boundary: Boundary = field(default_factory=Boundary)
    units: _units.Units | None = None

    def __post_init__(self):
        if not isinstance(self.silo, Silo):
            raise CaseError("silo", f"must be a silo shape (got {type(self.silo).__name__})")
        if not isinstance(self.source, Source):
            self.source = Source(self.source)
        self.source = _units.resolve_feeds(self.source, self.material, self.silo)
        self.source.validate(self.silo)
        self.h = _units.number(self.h, "grid.h")
        schema.text(self.title, "title")
        if not isinstance(self.boundary, Boundary):
            raise CaseError("boundary", f"must be a [boundary] table (got {type(self.boundary).__name__})")
        self.silo = opened(self.silo, self.boundary)

    @property
    def dim(self):
        return self.silo.dim

    @classmethod
    def from_dict(cls, data):
        """Build and validate a case from the tables of a case file."""
        schema.check_keys(data, "", ("silo", "source", "grid"), TOP_KEYS)
        silo = Silo.from_table(data["silo"], "silo")
        material = Material.from_table(data.get("material", {}), "material")
        terms = data["source"]
        if not isinstance(terms, list):
            raise CaseError("source", "must be an array of tables: write [[source]]")
        source = Source([Term.from_table(t, f"source[{k}]") for k, t in enumerate(terms)])
        schema.check_keys(data["grid"], "grid", GRID_KEYS, ())
        evolution = EvolutionOptions.from_table(data.get("evolution", {}), "evolution")
        return cls(
            silo=silo,
            source=source,
            h=data["grid"]["h"],
            material=material,
            evolution=evolution,
            title=data.get("title", ""),
            boundary=Boundary.from_table(data.get("boundary", {}), "boundary"),
            units=_units.Units.from_table(data["units"]) if "units" in data else _units.declared(data),
        )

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
        material = {k: v for k, v in material.items() if v is not None}
        return {
            "title": self.title,
            "silo": self.silo.params(),
            "material": material,
            "source": terms,
            "grid": {"h": self.h},
            "evolution": self.evolution.to_dict(),
            **({} if self.boundary.closed else {"boundary": self.boundary.to_table()}),
            **({} if self.units is None else {"units": self.units.to_table()}),
        }

    def problem_dict(self):
        """The mathematical problem alone: silo, material, source and h (no title or settings)."""
        data = self.to_dict()
        return {k: data[k] for k in ("silo", "material", "source", "grid", "boundary") if k in data}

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
        If the file is missing, is not UTF-8 TOML, or any key is invalid.
    """
    path = Path(path)
    try:
        info = path.stat()  # before opening: a FIFO with no writer would block the open
    except OSError as exc:
        raise CaseError("", f"cannot read the case file {str(path)!r}: {exc.strerror}") from None
    if not stat.S_ISREG(info.st_mode):
        raise CaseError("", f"the case file {str(path)!r} is not a regular file")
    if info.st_size > MAX_CASE_BYTES:
        raise CaseError("", f"the case file {str(path)!r} has {info.st_size} bytes: more than {MAX_CASE_BYTES}")
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CASE_BYTES + 1)
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise CaseError("", f"{path.name} is not a text file in UTF-8") from None
    except OSError as exc:
        raise CaseError("", f"cannot read the case file {str(path)!r}: {exc.strerror}") from None
    if len(raw) > MAX_CASE_BYTES:
        raise CaseError("", f"the case file {str(path)!r} has more than {MAX_CASE_BYTES} bytes")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError("", f"{path.name} is not valid TOML: {exc}") from None
    except RecursionError:
        raise CaseError("", f"{path.name} nests its tables or arrays too deeply") from None
    return Case.from_dict(data)
