r"""Physical units: quantities such as ``"3 m"`` read into SI numbers, in one place.

The model's fields and constants have units (docs/units.md §1): u, v and the intensity f
are a length, a length and a speed (m, m, m/s), β a speed, γ a rate (1/s) and α the
tangent of the angle of repose; the rolling length ℓ = β/γ is a length. A case file may
give every such value as a string with units — ``radius = "3 m"``, ``angle_of_repose =
"25 deg"``, ``feed = "50 t/h"``, ``bulk_density = "780 kg/m^3"`` — read here by pint
(imported only when a string is read: ``import siloheap`` does not load it) and
converted to SI. A number is taken as it is: in SI in a case with units, in the model's
own units in a dimensionless case, which stays exactly as it was.

The kind of each key (what it must measure) is named once, in :data:`KIND_OF_KEY`; a
value of another kind is refused with one line naming the key
(``silo.radius: must be a length (got '3 s')``).

.. math::

    \alpha = \tan\varphi, \qquad \beta = \ell\,\gamma, \qquad
    f = \frac{\text{feed}}{\rho_b\,|\text{inlet}|}
    \quad(\text{a point inlet: mass} = \text{feed}/\rho_b).

References
----------
docs/units.md §1–§2; docs/case-files.md.
"""

import dataclasses
import functools
import math
import re
from dataclasses import dataclass
from numbers import Real

import numpy as np

from .. import schema
from ..errors import CaseError

__all__ = [
    "KINDS",
    "KIND_OF_KEY",
    "UNIT_KEYS",
    "Units",
    "si",
    "number",
    "vector",
    "points",
    "declared",
    "resolve_feeds",
    "tan_of",
]

#: What a key may measure: (pint dimensionality, words for the message, SI unit) — the
#: dimensionalities of ``volume_rate`` and ``feed`` are those of a 2D silo; a 1D silo's
#: are per unit width (:func:`_dimensionality`).
KINDS = {
    "length": ("[length]", "a length", "m"),
    "time": ("[time]", "a time", "s"),
    "speed": ("[length] / [time]", "a speed (length per time)", "m/s"),
    "rate": ("1 / [time]", "a rate (per time)", "1/s"),
    "density": ("[mass] / [length] ** 3", "a density (mass per volume)", "kg/m^3"),
    "volume_rate": ("[length] ** 3 / [time]", "a volume per time", "m^3/s"),
    "feed": ("[mass] / [time]", "a mass per time", "kg/s"),
    "angle": ("", "an angle", "rad"),
}

#: The kind of each case-file key that has units (the last part of its dotted name).
KIND_OF_KEY = {
    "length": "length",
    "radius": "length",
    "inner_radius": "length",
    "size": "length",
    "semi_axes": "length",
    "center": "length",
    "vertices": "length",
    "lower": "length",
    "upper": "length",
    "at": "length",
    "h": "length",
    "intensity": "speed",
    "mass": "volume_rate",
    "feed": "feed",
    "beta": "speed",
    "gamma": "rate",
    "angle_of_repose": "angle",
    "rolling_length": "length",
    "exchange_rate": "rate",
    "bulk_density": "density",
}

#: Keys that exist only in a case with units (a case that names one of them is in SI).
UNIT_KEYS = ("angle_of_repose", "rolling_length", "exchange_rate", "bulk_density", "feed")

#: The tables of a case file whose values may carry units.
_TABLES = ("silo", "material", "source", "grid")


@dataclass(frozen=True)
class Units:
    """The units of a case that was given in physical units: SI, to which it was converted.

    Parameters
    ----------
    length, time, mass : str
        The units of the case's numbers after loading (always m, s and kg).
    """

    length: str = "m"
    time: str = "s"
    mass: str = "kg"

    @classmethod
    def from_table(cls, table, key="units"):
        """The ``units`` table a case written back by :meth:`Case.to_dict` carries (its numbers in SI).

        Each of ``length``, ``time``, ``mass`` (all optional) must name the SI unit the case was
        converted to: the table says that the bare numbers are SI, it converts nothing.
        """
        schema.check_keys(table, key, (), tuple(f.name for f in dataclasses.fields(cls)))
        for f in dataclasses.fields(cls):
            if f.name in table and table[f.name] != f.default:
                raise CaseError(
                    f"{key}.{f.name}", f"must be {f.default!r}: a case in units is in SI (got {table[f.name]!r})"
                )
        return cls()

    def to_table(self):
        """The ``units`` table of :meth:`Case.to_dict`."""
        return dataclasses.asdict(self)

    def labels(self, quantities, dim=2):
        """``{key: unit}`` for a map ``{key: quantity}`` (an output's :data:`QUANTITIES`)."""
        return {key: self.of(quantity, dim) for key, quantity in quantities.items()}

    def of(self, quantity, dim=2):
        """The unit of an output quantity, as a string.

        Parameters
        ----------
        quantity : {"length", "time", "volume", "mass", "fraction", "volume_rate", "mass_rate", "speed", \
                    "rate", "angular_frequency", "angle"}
        dim : int
            The silo's dimension: in 1D a volume is an area per unit width (m^2) and a
            mass a mass per unit width (kg/m).
        """
        length, time, mass = self.length, self.time, self.mass
        volume = f"{length}^3" if dim == 2 else f"{length}^2"
        labels = {
            "length": length,
            "time": time,
            "volume": volume,
            "mass": mass if dim == 2 else f"{mass}/{length}",
            "fraction": "1",
            "rate": f"1/{time}",
            "angular_frequency": f"rad/{time}",
            "volume_rate": f"{volume}/{time}",
            "mass_rate": f"{mass}/{time}" if dim == 2 else f"{mass}/({time} {length})",
            "speed": f"{length}/{time}",
            "angle": "deg",
        }
        return labels[quantity]


@functools.lru_cache(maxsize=1)
def _registry():
    """pint's unit registry, built once and only when a quantity is read."""
    try:
        import pint
    except ImportError:  # pragma: no cover - pint is in the units and test extras
        raise CaseError("units", "quantities with units need pint: pip install 'siloheap[units]'") from None
    return pint.UnitRegistry()


def _dimensionality(kind, dim):
    """The pint dimensionality of a kind in a silo of dimension ``dim`` (None: any)."""
    text = KINDS[kind][0]
    if dim == 1 and kind in ("volume_rate", "feed"):
        text = f"({text}) / [length]"
    return text


def _words(kind, dim):
    words = KINDS[kind][1]
    return f"{words} per unit width" if dim == 1 and kind in ("volume_rate", "feed") else words


def _kind_of(key):
    """The kind of a dotted key such as ``source[0].radius`` or ``silo.center[1]`` (None: no units)."""
    last = re.sub(r"\[\d+\]", "", key.rsplit(".", 1)[-1])
    return KIND_OF_KEY.get(last)


def si(value, key, kind=None, dim=2):
    """A value in SI: a quantity string converted, anything else returned as it is.

    Parameters
    ----------
    value : object
        A string such as ``"3 m"`` or ``"50 t/h"``, or a number (taken as SI).
    key : str
        Dotted name of the key, for the message and (when ``kind`` is None) its kind.
    kind : str, optional
        A key of :data:`KINDS`; default from :data:`KIND_OF_KEY`.
    dim : int
        The silo's dimension (a 1D feed is a mass per time and unit width).

    Returns
    -------
    float or object
        The magnitude in SI (radians for an angle) for a string with units; ``value``
        otherwise (a number, or a string with no unit, which the number checks refuse).

    Raises
    ------
    CaseError
        A quantity of another kind; an angle given without a unit. (A string that is no
        quantity is returned as it is, for the number checks to refuse.)
    """
    kind = kind or _kind_of(key)
    if kind == "angle" and isinstance(value, Real) and not isinstance(value, bool):
        raise CaseError(key, f"needs a unit of angle, e.g. '{value} deg' (got {value!r})")
    if not isinstance(value, str) or kind is None:
        return value
    ureg = _registry()
    try:
        quantity = ureg.Quantity(value)
    except Exception:  # pint raises several kinds of errors for text it cannot read
        return value  # not a quantity ("one"): refused as a number by schema.number
    if not isinstance(quantity, ureg.Quantity):
        quantity = ureg.Quantity(quantity)
    if quantity.unitless and kind != "angle":
        return value  # a number written as a string ("1"): refused as such by schema.number
    if kind == "angle":
        if not (quantity.dimensionless and ureg.get_root_units(quantity.units)[1] == ureg.radian):
            raise CaseError(key, f"must be an angle (got {value!r})")
        return float(quantity.to("radian").magnitude)
    if not quantity.check(_dimensionality(kind, dim)):
        raise CaseError(key, f"must be {_words(kind, dim)} (got {value!r})")
    magnitude = quantity.to_base_units().magnitude
    if not isinstance(magnitude, Real):
        raise CaseError(key, f"must be one number with units (got {value!r})")
    return float(magnitude)


def number(value, key, *, kind=None, dim=2, **bounds):
    """:func:`siloheap.schema.number` of a value that may carry units (converted to SI first)."""
    return schema.number(si(value, key, kind, dim), key, **bounds)


def vector(value, dim, key, *, kind=None):
    """:func:`siloheap.schema.vector` whose entries may carry units, shape (dim,)."""
    kind = kind or _kind_of(key)
    if isinstance(value, (list, tuple)):
        value = [si(x, f"{key}[{k}]", kind) for k, x in enumerate(value)]
    return schema.vector(value, dim, key)


def points(value, dim, key, *, least=1, columns=None):
    """:func:`siloheap.schema.points` whose entries may carry units, shape (k, dim).

    ``columns`` names the kind of each column (a moving ball's path: a time, then
    lengths); default the key's kind for all.
    """
    columns = columns or (_kind_of(key),) * dim
    if isinstance(value, (list, tuple)):
        value = [
            [si(x, f"{key}[{k}][{j}]", columns[j] if j < len(columns) else None) for j, x in enumerate(p)]
            if isinstance(p, (list, tuple))
            else p
            for k, p in enumerate(value)
        ]
    return schema.points(value, dim, key, least=least)


def _has_quantity(value):
    if isinstance(value, str):
        return True
    if isinstance(value, (list, tuple)):
        return any(_has_quantity(x) for x in value)
    return False


def declared(data):
    """The :class:`Units` of a case file's tables, or None for a dimensionless case.

    A case is in units when a value of a key with units is a string (``"3 m"``) or when
    it names a key that only a case with units has (:data:`UNIT_KEYS`).
    """
    if not isinstance(data, dict):
        return None
    tables = []
    for name in _TABLES:
        table = data.get(name)
        tables.extend(table if isinstance(table, list) else [table])
    for table in tables:
        if not isinstance(table, dict):
            continue
        for key, value in table.items():
            if key in UNIT_KEYS or (key in KIND_OF_KEY and _has_quantity(value)):
                return Units()
    return None


def resolve_feeds(source, material, silo):
    """The source with every ``feed`` (a mass per time) turned into the model's intensity.

    f = feed / (ρ_b |inlet|) on a box, a ball or the whole silo (a uniform feed), and a
    point inlet's mass (volume per time) feed / ρ_b: the same total volume per time.

    Parameters
    ----------
    source : siloheap.problem.sources.Source
    material : siloheap.problem.material.Material
        Its ``bulk_density`` ρ_b (kg/m³).
    silo : siloheap.problem.domains.Silo

    Returns
    -------
    siloheap.problem.sources.Source
        ``source`` itself when no term has a feed.

    Raises
    ------
    CaseError
        A feed with no bulk density, a term with both a feed and an intensity (or
        mass), a term with neither.
    """
    terms, changed = [], False
    for k, term in enumerate(source):
        key = f"source[{k}]"
        feed = getattr(term, "feed", None)
        rate_key = term.rate_key
        if feed is None:
            if rate_key is not None and getattr(term, rate_key) is None:
                raise CaseError(f"{key}.{rate_key}", "missing (or give feed, with [material] bulk_density)")
            terms.append(term)
            continue
        if getattr(term, rate_key) is not None:
            raise CaseError(f"{key}.feed", f"give {rate_key} or feed, not both")
        if material.bulk_density is None:
            raise CaseError(f"{key}.feed", "needs [material] bulk_density")
        feed = number(feed, f"{key}.feed", dim=silo.dim)
        rate = feed / (material.bulk_density * _inlet_measure(term, silo, key))
        terms.append(dataclasses.replace(term, **{rate_key: rate, "feed": None}))
        changed = True
    return type(source)(terms) if changed else source


def _inlet_measure(term, silo, key):
    """|inlet|: what the term pours at unit rate — its area (its length in 1D), 1 for a point.

    Measured with the term's own integrals on a copy of rate 1, validated (so its lengths
    are read into SI and it must lie in the silo): in 1D its mass on the interval (a
    moving ball's where it starts), in 2D
    its total mass (a uniform term's: the silo's area).
    """
    probe = dataclasses.replace(term, **{term.rate_key: 1.0, "feed": None})
    probe.validate(silo, key)
    if silo.dim == 1:
        return float(probe.frozen(0.0).cumulative(silo.bounds()[1])[0])
    return float(probe.total_mass(silo.area, None))


def tan_of(angle, key):
    """tan φ of an angle of repose φ in (0°, 90°) given with units (a float in radians from SI)."""
    phi = number(angle, key, kind="angle")
    if not phi < math.pi / 2:
        raise CaseError(key, f"must be less than 90 deg (got {angle!r})")
    return float(np.tan(phi))
