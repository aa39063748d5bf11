"""Case-file schema: validated values and the tables that build dataclasses.

Every value a case file (or a Python caller) can give goes through one of the
checks here, so that every key is refused the same way — one line naming the key —
and booleans are never numbers, strings never lists (docs/case-files.md).

The tables of a case file are read by :class:`Table`: a dataclass that subclasses
it with ``kind="..."`` registers itself under that name in its family's registry,
and its keys are its dataclass fields — required when the field has no default,
optional otherwise. The schema of a table exists once, in the dataclass.
"""

import math
from dataclasses import MISSING, fields
from numbers import Integral, Real

import numpy as np

from .errors import CaseError

__all__ = ["number", "integer", "vector", "points", "name", "text", "Table", "check_keys"]


def _is_number(value):
    return isinstance(value, Real) and not isinstance(value, (bool, np.bool_))


def number(value, key, *, positive=True, minimum=None, maximum=None):
    """A finite real number (never a boolean), as float.

    Parameters
    ----------
    value : object
    key : str
        Dotted name of the key, for the error message.
    positive : bool
        Require value > 0 (default).
    minimum, maximum : float, optional
        Closed bounds.

    Raises
    ------
    CaseError
    """
    what = "a positive number" if positive else "a number"
    if not _is_number(value):
        raise CaseError(key, f"must be {what} (got {_show(value)})")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise CaseError(key, f"must be a finite number (got {_show(value)})")
    if positive and not x > 0:
        raise CaseError(key, f"must be positive (got {_show(value)})")
    if minimum is not None and x < minimum:
        raise CaseError(key, f"must be at least {minimum:g} (got {_show(value)})")
    if maximum is not None and x > maximum:
        raise CaseError(key, f"must be at most {maximum:g} (got {_show(value)})")
    return x


def integer(value, key, *, minimum=1):
    """An integer ≥ minimum (never a boolean or a float)."""
    if not isinstance(value, Integral) or isinstance(value, (bool, np.bool_)):
        raise CaseError(key, f"must be an integer (got {_show(value)})")
    if value < minimum:
        raise CaseError(key, f"must be at least {minimum} (got {_show(value)})")
    return int(value)


def vector(value, dim, key):
    """A list of ``dim`` finite numbers, as an ndarray of shape (dim,)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != dim:
        raise CaseError(key, f"must be a list of {dim} numbers (got {_show(value)})")
    return np.array([number(x, f"{key}[{k}]", positive=False) for k, x in enumerate(value)])


def points(value, dim, key, *, least=1):
    """A list of at least ``least`` points of ``dim`` numbers, shape (k, dim)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) < least:
        raise CaseError(key, f"must be a list of at least {least} points of {dim} numbers (got {_show(value)})")
    return np.array([vector(p, dim, f"{key}[{k}]") for k, p in enumerate(value)]).reshape(-1, dim)


def name(value, key, choices):
    """One of the strings ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise CaseError(key, f"must be one of {', '.join(choices)} (got {_show(value)})")
    return value


def text(value, key):
    """A string."""
    if not isinstance(value, str):
        raise CaseError(key, f"must be a string (got {_show(value)})")
    return value


def _show(value):
    """A short representation of a refused value (long ones are cut)."""
    shown = repr(value)
    return shown if len(shown) <= 60 else shown[:57] + "..."


def check_keys(table, key, required, optional):
    """Refuse a non-table, unknown keys and missing keys, naming the key."""
    if not isinstance(table, dict):
        raise CaseError(key, f"must be a table (got {_show(table)})")
    allowed = set(required) | set(optional)
    for k in table:
        if k not in allowed:
            raise CaseError(f"{key}.{k}" if key else k, f"unknown key (expected one of: {', '.join(sorted(allowed))})")
    for k in sorted(required):
        if k not in table:
            raise CaseError(f"{key}.{k}" if key else k, "missing")


class Table:
    """Base of the dataclasses read from a case-file table.

    ``class Disk(Silo, kind="disk")`` registers ``Disk`` in ``Silo.registry`` under
    ``"disk"``; the family's base declares the registry with ``family="silo"`` and
    the name of its selector key (``shape``, ``kind``).
    """

    registry = None
    selector = None
    kind = None

    def __init_subclass__(cls, family=None, selector=None, kind=None, **kwargs):
        super().__init_subclass__(**kwargs)
        if family is not None:
            cls.registry = {}
            cls.selector = selector
        if kind is not None:
            cls.kind = kind
            cls.registry[kind] = cls

    @classmethod
    def keys(cls):
        """(required, optional) keys of this table, from the dataclass fields."""
        required, optional = [], []
        for f in fields(cls):
            if not f.init or f.name.startswith("_"):
                continue
            if f.default is MISSING and f.default_factory is MISSING and not f.metadata.get("optional"):
                required.append(f.name)
            else:
                optional.append(f.name)
        return required, optional

    @classmethod
    def from_table(cls, table, key):
        """Build the class (or, on a family base, the registered kind) from a table."""
        if not isinstance(table, dict):
            raise CaseError(key, f"must be a table (got {_show(table)})")
        target, params = cls, dict(table)
        if cls.selector is not None and cls.kind is None:
            choice = params.pop(cls.selector, None)
            if choice is None:
                raise CaseError(f"{key}.{cls.selector}", f"missing (expected one of: {', '.join(cls.registry)})")
            if not isinstance(choice, str) or choice not in cls.registry:
                raise CaseError(
                    f"{key}.{cls.selector}",
                    f"unknown {cls.selector} {_show(choice)} (expected one of: {', '.join(cls.registry)})",
                )
            target = cls.registry[choice]
        required, optional = target.keys()
        check_keys(params, key, required, optional)
        for f in fields(target):
            # A field that is optional in the table but positional in Python (a
            # ball's ``center``, when it moves along a ``path``) is given as None.
            if f.metadata.get("optional") and f.name not in params:
                params[f.name] = None
        return target(**params)
