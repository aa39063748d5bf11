"""What the command line writes: results on standard output (JSON without NaN), one line on standard error."""

import json
import math
import sys

from ..outputs import Output, with_units  # with_units: the helper every output uses, here for the commands

__all__ = [
    "error_line",
    "finite_or_none",
    "print_summary",
    "to_json",
    "with_units",
]


def print_summary(summary, as_json, title):
    """A summary as JSON, or as lines ``key value`` under a title (each value with its unit, if any)."""
    if isinstance(summary, Output):
        summary = summary.to_dict()
    if as_json:
        print(to_json(summary))
        return
    units = summary.get("units") or {}
    print(title)
    for key, value in summary.items():
        if key == "units" and units:
            continue
        unit = f" {units[key]}" if key in units and units[key] != "1" else ""
        print(f"  {key:<14} {value:.6g}{unit}" if isinstance(value, float) else f"  {key:<14} {value}{unit}")


def to_json(data):
    """JSON text of a summary, never with NaN or Infinity (not JSON): null, and one line naming them on stderr."""
    bad = []

    def clean(value, key):
        if isinstance(value, dict):
            return {k: clean(v, f"{key}.{k}" if key else str(k)) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v, f"{key}[{i}]") for i, v in enumerate(value)]
        if hasattr(value, "item") and getattr(value, "shape", None) == ():  # a numpy scalar
            value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            bad.append(key)
            return None
        if isinstance(value, complex):
            return clean([value.real, value.imag], key)
        return value

    text = json.dumps(clean(data, ""), indent=2, default=_json_default, allow_nan=False)
    if bad:
        more = " ..." if len(bad) > 5 else ""
        error_line(f"siloheap: warning: not finite, written as null: {', '.join(bad[:5])}{more}")
    return text


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def finite_or_none(x):
    return x if math.isfinite(x) else None


def error_line(line):
    """One line on standard error; nothing where standard error is closed (never on stdout)."""
    stream = sys.stderr
    if stream is None:
        return
    error_line.lines += 1
    try:
        print(line, file=stream, flush=True)
    except (OSError, ValueError):
        pass


error_line.lines = 0
