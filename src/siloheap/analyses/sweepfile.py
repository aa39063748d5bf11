"""Sweep files: a base case, the axes along which it varies, the analysis per point.

A sweep file is TOML (docs/sweeps.md)::

    case = "base.toml"                 # path relative to the sweep file, or an inline table
    analysis = "similarity"            # an entry of siloheap.analyses.registry.ANALYSES
    outputs = ["c", "max_U"]           # named scalars of that analysis
    combine = "product"                # or "zip" (optional, default product)
    [options]                          # optional: keyword arguments of the analysis
    method = "exact"
    [axes]                             # key path of the case = values
    "source[0].intensity" = [0.1, 0.2, 0.4]
    "material.alpha" = { start = 0.6, stop = 1.0, num = 3 }

An axis is a key path into the case's tables (``source[0].center``: the ``center`` of the
first ``[[source]]`` term; ``grid.h``; ``material.alpha``) and its values: a list, or a
range ``{start, stop, num}`` (``num`` values from start to stop, both included; ``scale =
"log"`` for geometric spacing) or ``{start, stop, step}`` (start, start + step, … up to stop).
The points are the product of the axes (``combine = "product"``) or their rows taken
together (``"zip"``, every axis of the same length). Every key is checked when the file is
read, with a one-line :class:`~siloheap.errors.CaseError` naming it; a point whose case is
then invalid (a negative intensity, an h that does not divide the silo) is not refused
here: the sweep records it as a failed point.
"""

import copy
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CaseError
from ..problem.case import TOP_KEYS, Case, load_case

__all__ = ["Axis", "Sweep", "load_sweep", "sweep_from_dict", "set_path", "parse_path", "COMBINE", "SWEEP_KEYS"]

#: The keys of a sweep file.
SWEEP_KEYS = ("title", "case", "analysis", "outputs", "options", "axes", "combine")
#: How the axes are combined into points.
COMBINE = ("product", "zip")
#: The most points one sweep file may ask for (a typo in a range's step is not 10⁹ solves).
MAX_POINTS = 10**6
#: Tables of a case that may be absent from the base case and are then created by an axis.
OPTIONAL_TABLES = ("material", "evolution")
_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


def parse_path(path):
    """The steps of a key path: ``"source[0].center"`` → ``["source", 0, "center"]``.

    Raises
    ------
    CaseError
        When the path is not dotted names, each optionally followed by ``[index]``.
    """
    if not isinstance(path, str) or not path:
        raise CaseError("axes", f"a key path must be a non-empty string (got {path!r})")
    steps = []
    for segment in path.split("."):
        match = _SEGMENT.match(segment)
        if match is None:
            raise CaseError(f"axes.{path}", "not a key path: names joined by '.', each optionally with [index]")
        steps.append(match.group(1))
        steps.extend(int(i) for i in re.findall(r"\[(\d+)\]", match.group(2)))
    if steps[0] not in TOP_KEYS:
        raise CaseError(f"axes.{path}", f"must start with one of the case's tables: {', '.join(TOP_KEYS)}")
    return steps


def set_path(data, path, value):
    """Set the value at a key path of a case's tables, in place.

    A missing key of a table is added (the case's own validation then judges it); a list
    index must exist; a missing ``[material]`` or ``[evolution]`` table is created.

    Parameters
    ----------
    data : dict
        The tables of a case file.
    path : str
    value : object
    """
    steps = parse_path(path)
    node = data
    for k, (step, following) in enumerate(zip(steps[:-1], steps[1:])):
        where = ".".join(str(s) for s in steps[: k + 1])
        if isinstance(step, int):
            if not isinstance(node, list) or step >= len(node):
                raise CaseError(f"axes.{path}", f"{where} does not exist in the base case")
            node = node[step]
            continue
        if not isinstance(node, dict):
            raise CaseError(f"axes.{path}", f"{where} is not a table of the base case")
        if step not in node:
            if k == 0 and step in OPTIONAL_TABLES and isinstance(following, str):
                node[step] = {}
            else:
                raise CaseError(f"axes.{path}", f"{where} does not exist in the base case")
        node = node[step]
    last = steps[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise CaseError(f"axes.{path}", "the index does not exist in the base case")
    elif not isinstance(node, dict):
        raise CaseError(f"axes.{path}", "its parent is not a table of the base case")
    node[last] = value


@dataclass(frozen=True)
class Axis:
    """One axis of a sweep: a key path of the case and the values it takes.

    Attributes
    ----------
    path : str
        The key path (the store's dimension name).
    values : tuple
        Numbers, strings or lists (a centre: ``[x, y]``).
    """

    path: str
    values: tuple

    def coordinate(self):
        """The values as a coordinate array: numbers as they are, anything else as JSON text."""
        if all(isinstance(v, int) and not isinstance(v, bool) for v in self.values):
            return np.array(self.values, dtype=np.int64)
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in self.values):
            return np.array(self.values, dtype=float)
        return np.array([v if isinstance(v, str) else json.dumps(v) for v in self.values], dtype=object)


def _range(spec, key):
    """The values of a range table ``{start, stop, num[, scale]}`` or ``{start, stop, step}``."""
    allowed = {"start", "stop", "num", "step", "scale"}
    unknown = set(spec) - allowed
    if unknown:
        raise CaseError(f"{key}.{sorted(unknown)[0]}", "unknown key of a range (start, stop, num or step, scale)")
    for name in ("start", "stop"):
        if name not in spec:
            raise CaseError(f"{key}.{name}", "a range needs start and stop")
        if not _is_number(spec[name]):
            raise CaseError(f"{key}.{name}", f"must be a number (got {spec[name]!r})")
    start, stop = float(spec["start"]), float(spec["stop"])
    if ("num" in spec) == ("step" in spec):
        raise CaseError(key, "a range needs exactly one of num and step")
    scale = spec.get("scale", "linear")
    if scale not in ("linear", "log"):
        raise CaseError(f"{key}.scale", f"must be linear or log (got {scale!r})")
    if "num" in spec:
        num = spec["num"]
        if not isinstance(num, int) or isinstance(num, bool) or not 1 <= num <= MAX_POINTS:
            raise CaseError(f"{key}.num", f"must be an integer from 1 to {MAX_POINTS} (got {num!r})")
        if scale == "log":
            if start <= 0 or stop <= 0:
                raise CaseError(key, "a log range needs positive start and stop")
            return tuple(float(v) for v in np.geomspace(start, stop, num))
        return tuple(float(v) for v in np.linspace(start, stop, num))
    if scale != "linear":
        raise CaseError(f"{key}.scale", "a log range takes num, not step")
    step = spec["step"]
    if not _is_number(step) or step == 0 or (stop - start) / step < 0:
        raise CaseError(f"{key}.step", f"must be a number that leads from start to stop (got {step!r})")
    count = math.floor((stop - start) / step * (1 + 1e-12)) + 1
    if count > MAX_POINTS:
        raise CaseError(f"{key}.step", f"gives {count} values: more than {MAX_POINTS}")
    return tuple(float(start + k * step) for k in range(count))


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class Sweep:
    """A sweep: the base case's tables, the axes, the analysis and what to keep of it.

    Attributes
    ----------
    case : dict
        The tables of the base case (as in a case file).
    analysis : str
    outputs : tuple of str
    axes : tuple of Axis
    combine : {"product", "zip"}
    options : dict
        Keyword arguments of the analysis.
    title : str
    """

    case: dict
    analysis: str
    outputs: tuple
    axes: tuple
    combine: str = "product"
    options: dict = field(default_factory=dict)
    title: str = ""

    @property
    def dims(self):
        """The store's dimensions: every axis' key path (product), or the first one (zip)."""
        return tuple(a.path for a in self.axes) if self.combine == "product" else (self.axes[0].path,)

    @property
    def shape(self):
        """The store's shape: the axes' lengths (product), or the common length (zip)."""
        if self.combine == "product":
            return tuple(len(a.values) for a in self.axes)
        return (len(self.axes[0].values),)

    @property
    def size(self):
        return math.prod(self.shape)

    def indices(self):
        """Every point's index in the store, in C order."""
        return list(np.ndindex(*self.shape))

    def values_at(self, index):
        """{key path: value} of the point at an index of the store."""
        if self.combine == "product":
            return {a.path: a.values[i] for a, i in zip(self.axes, index)}
        return {a.path: a.values[index[0]] for a in self.axes}

    def case_at(self, index):
        """The tables of the case at a point: the base case with the axes' values set."""
        data = copy.deepcopy(self.case)
        for path, value in self.values_at(index).items():
            set_path(data, path, copy.deepcopy(value))
        return data

    def check_plot(self, plot, output=None):
        """Refuse, before running, a ``--plot-output`` without ``--plot`` or that is not an output."""
        if not plot:
            raise CaseError("--plot-output", "only with --plot")
        if output is not None and output not in self.outputs:
            raise CaseError("--plot-output", f"must be an output of the sweep ({', '.join(self.outputs)})")
        if len(self.dims) > 2:
            raise CaseError("--plot", f"draws one or two axes; the sweep has {len(self.dims)}")

    def to_json(self):
        """The sweep as canonical JSON: a store remembers it and resumes only the same sweep."""
        return json.dumps(
            {
                "title": self.title,
                "case": self.case,
                "analysis": self.analysis,
                "outputs": list(self.outputs),
                "options": self.options,
                "combine": self.combine,
                "axes": [[a.path, list(a.values)] for a in self.axes],
            },
            sort_keys=True,
        )


def load_sweep(path):
    """Read and check a sweep file.

    Raises
    ------
    CaseError
        When the file cannot be read, is not TOML, or a key is invalid (one line naming it).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise CaseError("", f"{path.name} is not a text file in UTF-8") from None
    except OSError as exc:
        raise CaseError("", f"cannot read the sweep file {str(path)!r}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError("", f"{path.name} is not valid TOML: {exc}") from None
    return sweep_from_dict(data, base=path.parent)


def sweep_from_dict(data, base="."):
    """Build and check a sweep from the tables of a sweep file.

    Parameters
    ----------
    data : dict
    base : path
        The directory a ``case`` path is relative to (the sweep file's).

    Returns
    -------
    Sweep
    """
    from .registry import ANALYSES, check_outputs

    unknown = [k for k in data if k not in SWEEP_KEYS]
    if unknown:
        raise CaseError(unknown[0], f"unknown key of a sweep file (known: {', '.join(SWEEP_KEYS)})")
    for key in ("case", "analysis", "outputs", "axes"):
        if key not in data:
            raise CaseError(key, "missing")
    case = data["case"]
    if isinstance(case, str):
        case_path = Path(base) / case
        try:
            load_case(case_path)
        except CaseError as exc:
            raise CaseError("case", f"{case}: {exc}") from None
        with open(case_path, "rb") as fh:
            case = tomllib.load(fh)
    elif isinstance(case, dict):
        try:
            Case.from_dict(case)
        except CaseError as exc:
            raise CaseError("case", str(exc)) from None
    else:
        raise CaseError("case", "must be a path to a case file or an inline table")
    analysis = data["analysis"]
    if analysis not in ANALYSES:
        raise CaseError("analysis", f"must be one of {', '.join(ANALYSES)} (got {analysis!r})")
    outputs = data["outputs"]
    if not isinstance(outputs, list) or not outputs or not all(isinstance(o, str) for o in outputs):
        raise CaseError("outputs", "must be a non-empty list of output names")
    if len(set(outputs)) != len(outputs):
        raise CaseError("outputs", "names an output twice")
    check_outputs(analysis, outputs)
    options = data.get("options", {})
    if not isinstance(options, dict):
        raise CaseError("options", "must be a table of the analysis' options")
    combine = data.get("combine", "product")
    if combine not in COMBINE:
        raise CaseError("combine", f"must be one of {', '.join(COMBINE)} (got {combine!r})")
    title = data.get("title", "")
    if not isinstance(title, str):
        raise CaseError("title", "must be a string")
    axes = _axes(data["axes"], case)
    if combine == "zip" and len({len(a.values) for a in axes}) != 1:
        raise CaseError("axes", "zipped axes must all have the same number of values")
    for axis in axes if combine == "product" else axes[:1]:  # the dimensions' coordinates
        labels = axis.coordinate().tolist()
        if len(set(labels)) != len(labels):
            raise CaseError(f"axes.{axis.path}", "repeats a value: a dimension's coordinates must differ")
    sweep = Sweep(case=case, analysis=analysis, outputs=tuple(outputs), axes=axes, combine=combine,
                  options=options, title=title)  # fmt: skip
    if sweep.size > MAX_POINTS:
        raise CaseError("axes", f"{sweep.size} points: more than {MAX_POINTS}")
    return sweep


def _axes(table, case):
    if not isinstance(table, dict) or not table:
        raise CaseError("axes", "must be a table of key paths and their values, at least one")
    axes = []
    for path, spec in table.items():
        key = f"axes.{path}"
        parse_path(path)
        if isinstance(spec, dict):
            values = _range(spec, key)
        elif isinstance(spec, list) and spec:
            values = tuple(spec)
        else:
            raise CaseError(key, "must be a non-empty list of values or a range {start, stop, num}")
        probe = copy.deepcopy(case)
        set_path(probe, path, copy.deepcopy(values[0]))  # the path leads somewhere in the base case
        axes.append(Axis(path, values))
    for a, b in itertools.combinations(axes, 2):
        if a.path == b.path:
            raise CaseError(f"axes.{a.path}", "given twice")
    return tuple(axes)
