r"""The ``[boundary]`` table of a case file: which parts of the silo's boundary are open.

A case opens parts of ∂Ω by their labels (docs/case-files.md, "Boundary parts")::

    [boundary]
    open = ["all"]                    # a stockpile: every edge open
    open = ["bottom"]                 # a storage bay: the front y = 0 open, walls elsewhere
    open = [{edge = 2}]               # a polygon's edge from vertex 2 to vertex 3
    open = [{angles = [-20, 20]}]     # a gate in a disk's (or an ellipse's) rim, polar angles in degrees

Each entry is ``"all"``, a part's label, ``{edge = i}`` (the i-th part of a silo whose
parts are straight edges: a polygon's ``edge_i``) or ``{angles = [a, b]}`` (the arc of a
disk's or an ellipse's rim between those polar angles, counter-clockwise, which becomes
a part of its own labelled ``rim[a,b]``; what is left of the rim stays a wall, ``rim``,
or ``rim_1``, ``rim_2``, … when the gates cut it into several arcs). The parts not
named stay walls. A label the silo does not have, an edge it does not have, angles on a
silo without a rim or overlapping arcs are refused with one line.

The open parts travel with the silo: :func:`opened` returns a copy of the silo whose
:meth:`~siloheap.problem.domains.Silo.boundary_parts` has them, so every discretisation
built from it (grid, triangulation, median dual) labels its faces with their kinds.

References
----------
docs/case-files.md; docs/open-edges.md §1.
"""

import copy
from dataclasses import dataclass, field

from .. import schema
from ..errors import CaseError
from .boundary import Arc, BoundaryPart, Segment

__all__ = ["Boundary", "opened", "open_parts", "is_open"]

KEY = "boundary.open"


@dataclass(frozen=True)
class Boundary(schema.Table):
    """The ``[boundary]`` table.

    Parameters
    ----------
    open : list
        The parts to open: ``"all"``, labels, ``{edge = i}``, ``{angles = [a, b]}``
        (module docstring). Empty: a closed silo (every part a wall).
    """

    open: tuple = field(default=())

    def __post_init__(self):
        entries = self.open
        if not isinstance(entries, (list, tuple)):
            raise CaseError(KEY, f"must be an array of labels, {{edge = i}} or {{angles = [a, b]}} (got {entries!r})")
        checked = []
        for k, entry in enumerate(entries):
            where = f"{KEY}[{k}]"
            if isinstance(entry, str):
                if not entry:
                    raise CaseError(where, "a part's label must be a non-empty string")
                checked.append(entry)
            elif isinstance(entry, dict) and set(entry) == {"edge"}:
                checked.append({"edge": schema.integer(entry["edge"], f"{where}.edge", minimum=0)})
            elif isinstance(entry, dict) and set(entry) == {"angles"}:
                angles = entry["angles"]
                if not isinstance(angles, (list, tuple)) or len(angles) != 2:
                    raise CaseError(f"{where}.angles", f"must be [a, b], two polar angles in degrees (got {angles!r})")
                a, b = (schema.number(x, f"{where}.angles", positive=False) for x in angles)
                if not a < b <= a + 360.0:
                    raise CaseError(f"{where}.angles", f"must be [a, b] with a < b ≤ a + 360 degrees (got {[a, b]})")
                checked.append({"angles": [a, b]})
            else:
                raise CaseError(where, f"must be a label, {{edge = i}} or {{angles = [a, b]}} (got {entry!r})")
        object.__setattr__(self, "open", tuple(checked))

    @property
    def closed(self):
        """True when nothing is opened."""
        return not self.open

    def to_table(self):
        """The table as a case file writes it."""
        return {"open": [dict(e) if isinstance(e, dict) else e for e in self.open]}


def _split_rim(part, gates, where):
    """The rim ``part`` (a whole Arc) cut into open arcs at ``gates`` [(a, b)] and wall arcs between them."""
    lo = gates[0][0]
    spans = sorted(((lo + (a - lo) % 360.0, lo + (a - lo) % 360.0 + (b - a)), (a, b)) for a, b in gates)
    for (first, _), (second, given) in zip(spans, spans[1:]):
        if second[0] < first[1]:
            raise CaseError(where, f"the arcs {list(given)} and another overlap: open each stretch of the rim once")
    if spans[-1][0][1] > spans[0][0][0] + 360.0:
        raise CaseError(where, "the arcs overlap across the angle where they start: open each stretch of the rim once")
    geom = part.geometry
    opens, walls = [], []
    for k, ((a, b), given) in enumerate(spans):
        label = "rim" if b - a == 360.0 else f"rim[{given[0]:g},{given[1]:g}]"
        opens.append(BoundaryPart(label, Arc(geom.center, geom.semi_axes, (a, b)), "open"))
        end = spans[0][0][0] + 360.0 if k == len(spans) - 1 else spans[k + 1][0][0]
        if end > b:
            walls.append((b, end))
    names = ["rim"] if len(walls) == 1 else [f"rim_{k + 1}" for k in range(len(walls))]
    return opens + [BoundaryPart(n, Arc(geom.center, geom.semi_axes, w)) for n, w in zip(names, walls)]


def open_parts(parts, boundary, shape="silo"):
    """The parts of a boundary with those named by a ``[boundary]`` table opened.

    Parameters
    ----------
    parts : tuple of BoundaryPart
        The silo's parts, every one a wall.
    boundary : Boundary
    shape : str
        The silo's shape, for the messages.

    Returns
    -------
    tuple of BoundaryPart
        The same parts (kind ``"open"`` where named), a rim cut into arcs where
        ``{angles = [a, b]}`` asks for it.

    Raises
    ------
    CaseError
        A label the silo does not have (the message lists its labels), an edge index
        out of range, angles on a silo without a single rim, overlapping arcs.
    """
    labels = [p.label for p in parts]
    chosen, gates = set(), []
    for k, entry in enumerate(boundary.open):
        where = f"{KEY}[{k}]"
        if entry == "all":
            chosen.update(labels)
        elif isinstance(entry, str):
            if entry not in labels:
                raise CaseError(where, f"unknown part {entry!r} of a {shape} silo (its parts: {', '.join(labels)}, or all)")
            chosen.add(entry)
        elif "edge" in entry:
            i = entry["edge"]
            if not all(isinstance(p.geometry, Segment) for p in parts):
                raise CaseError(where, f"a {shape} silo has no straight edges to number: name its parts ({', '.join(labels)})")
            if i >= len(parts):
                raise CaseError(f"{where}.edge", f"a {shape} silo has edges 0 to {len(parts) - 1} (got {i})")
            chosen.add(labels[i])
        else:
            if len(parts) != 1 or not isinstance(parts[0].geometry, Arc):
                raise CaseError(where, f"{{angles = [a, b]}} cuts a disk's or an ellipse's rim; a {shape} silo has parts "
                                       f"{', '.join(labels)}")  # fmt: skip
            gates.append(tuple(entry["angles"]))
    out = []
    for part in parts:
        if part.label in chosen:
            out.append(BoundaryPart(part.label, part.geometry, "open"))
        elif gates:
            out.extend(_split_rim(part, gates, KEY))
        else:
            out.append(part)
    return tuple(out)


class _Parts:
    """The opened parts of one silo, answered as its ``boundary_parts()`` (picklable)."""

    def __init__(self, parts):
        self.parts = parts

    def __call__(self):
        return self.parts


def opened(silo, boundary):
    """A copy of ``silo`` whose boundary parts are opened as ``boundary`` says.

    The copy is the same shape with the same fields (it compares equal, and writes the
    same ``[silo]`` table); only :meth:`boundary_parts` differs. A closed ``boundary``
    returns the silo itself.
    """
    if boundary.closed:
        if "boundary_parts" not in vars(silo):
            return silo
        out = copy.copy(silo)
        del out.__dict__["boundary_parts"]
        return out
    parts = open_parts(type(silo).boundary_parts(silo), boundary, silo.kind)
    out = copy.copy(silo)
    object.__setattr__(out, "boundary_parts", _Parts(parts))
    return out


def is_open(silo):
    """Whether some part of the silo's boundary is open."""
    return any(part.kind == "open" for part in silo.boundary_parts())
