"""The environment variables the package reads, and how a flag among them is read.

A flag is on for ``1``, ``true``, ``yes`` or ``on`` and off for an empty value, ``0``,
``false``, ``no`` or ``off`` (any case); anything else is refused with one line naming the
variable, rather than read as on (``SILOHEAP_DEBUG=0`` used to show tracebacks).
"""

import os

from .errors import CaseError

__all__ = ["flag", "DEBUG", "NO_MEMORY_CHECK"]

#: Show the traceback of an internal error instead of its one line.
DEBUG = "SILOHEAP_DEBUG"
#: Skip the memory check before a grid or mesh is allocated (the CLI's --no-memory-check).
NO_MEMORY_CHECK = "SILOHEAP_NO_MEMORY_CHECK"

_ON = ("1", "true", "yes", "on")
_OFF = ("", "0", "false", "no", "off")


def flag(name):
    """Whether the environment variable ``name`` is set to an "on" value.

    Raises
    ------
    CaseError
        If its value is neither on nor off.
    """
    value = os.environ.get(name, "").strip().lower()
    if value in _ON:
        return True
    if value in _OFF:
        return False
    raise CaseError(name, f"must be one of 1, true, yes, on or 0, false, no, off (got {os.environ[name]!r})")
