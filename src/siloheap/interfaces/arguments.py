"""The command line's argument types and its checks of outputs, made before anything is computed.

Each refusal is a :class:`~siloheap.errors.CaseError` naming the option: one line, exit 2.
"""

import argparse
import math
from pathlib import Path

from ..errors import CaseError

__all__ = [
    "EXTRAS",
    "MAX_ORDER",
    "MAX_ORDERS",
    "OUT_SUFFIXES",
    "PLOT_SUFFIXES",
    "Parser",
    "check_directory",
    "check_export",
    "check_outputs",
    "check_path",
    "memory_option",
    "need_extra",
    "orders",
    "output_options",
    "port",
    "positive_float",
    "positive_int",
    "scheduler_options",
    "times",
]

OUT_SUFFIXES = {
    "similarity": (".npz", ".vtu", ".csv", ".stl"),
    "evolve": (".npz", ".vtu", ".pvd", ".csv", ".stl"),
    "steady": (".npz",),
}


PLOT_SUFFIXES = (".png", ".pdf", ".svg")


class Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def positive_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number (got {text!r})") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number (got {text!r})")
    return value


def positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer (got {text!r})") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer (got {text!r})")
    return value


def port(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a port number (got {text!r})") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port number from 0 to 65535 (got {text!r})")
    return value


#: ``--orders``: at most this many angular orders, none above MAX_ORDER (each is a
#: radial eigenproblem on the continuum's cells; a mode of order n varies over 1/n of
#: the circle, below any mesh for n in the thousands).
MAX_ORDERS, MAX_ORDER = 1000, 10_000


def orders(text):
    """Angular orders: "A:B" (A to B inclusive) or a comma-separated list of integers ≥ 0."""
    try:
        if ":" in text:
            first, last = (int(part) for part in text.split(":"))
            if last - first + 1 > MAX_ORDERS or last > MAX_ORDER:
                raise argparse.ArgumentTypeError(f"at most {MAX_ORDERS} orders, none above {MAX_ORDER} (got {text!r})")
            values = list(range(first, last + 1))
        else:
            values = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be A:B or comma-separated integers (got {text!r})") from None
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError(f"must be non-negative integers, at least one (got {text!r})")
    if len(values) > MAX_ORDERS or max(values) > MAX_ORDER:
        raise argparse.ArgumentTypeError(f"at most {MAX_ORDERS} orders, none above {MAX_ORDER} (got {text!r})")
    return values


def times(text):
    try:
        values = [float(t) for t in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers (got {text!r})") from None
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"must be comma-separated positive numbers (got {text!r})")
    return values


def scheduler_options(p, default):
    p.add_argument("--scheduler", default=default, help=f"serial, local (a LocalCluster) or an address ({default})")
    p.add_argument("--workers", type=positive_int, help="processes of the LocalCluster (default: the cores allowed)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")


def output_options(p, command):
    suffixes = "|".join(OUT_SUFFIXES[command])
    p.add_argument("--out", help=f"save the result ({suffixes})")
    p.add_argument("--plot", help="save a figure (.png|.pdf|.svg)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    memory_option(p)


def memory_option(p):
    p.add_argument(
        "--no-memory-check", action="store_true", help="build grids and meshes even when they seem not to fit in memory"
    )


def check_path(option, path, suffixes, avoid=()):
    """Refuse, before any computation, an output file that could not be written.

    The suffix must be one of ``suffixes``; the directory must exist and take a new file
    (probed by creating and removing one, which also catches read-only file systems and
    /proc); the name may not be a directory, nor one of the files in ``avoid`` (the case
    file, the checkpoint being resumed, another output).
    """
    if path is None:
        return
    path = Path(path)
    if suffixes and path.suffix not in suffixes:
        raise CaseError(option, f"must end in {' or '.join(suffixes)} (got {str(path)!r})")
    directory = path.parent if str(path.parent) else Path(".")
    check_directory(option, directory)
    _check_name_length(option, path, directory)
    if path.is_dir():
        raise CaseError(option, f"{str(path)!r} is a directory")
    for other_option, other in avoid:
        if other is not None and _same_file(path, Path(other)):
            raise CaseError(option, f"{str(path)!r} is also the {other_option}: it would be overwritten")


def check_directory(option, directory):
    import tempfile

    if not directory.is_dir():
        raise CaseError(option, f"the directory {str(directory)!r} does not exist")
    try:
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".siloheap-probe-"):
            pass
    except OSError as exc:
        raise CaseError(option, f"cannot write in {str(directory)!r}: {exc.strerror or exc}") from None


def _check_name_length(option, path, directory):
    """Refuse a file name longer than the directory's file system takes (255 bytes on most)."""
    import os

    try:
        limit = os.pathconf(directory, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    size = len(os.fsencode(path.name))
    if size > limit:
        raise CaseError(option, f"the file name has {size} bytes: the file system takes at most {limit}")


def _same_file(a, b):
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and a.samefile(b))
    except OSError:
        return False


#: The optional dependencies of each output, and the extra that installs them.
EXTRAS = {"plot": ("matplotlib", "PIL"), "io": ("meshio",), "web": ("plotly",)}


def need_extra(option, extra):
    """Refuse, before computing, an output whose optional dependency is not installed."""
    import importlib.util

    for module in EXTRAS[extra]:
        if importlib.util.find_spec(module) is None:
            raise CaseError(option, f"needs {module}, which is not installed: pip install 'siloheap[{extra}]'")


def check_outputs(args, out_suffixes):
    """--out and --plot: writable, not the case file nor the resumed checkpoint; extras installed."""
    avoid = [("case file", args.case), ("--resume checkpoint", getattr(args, "resume", None))]
    check_path("--out", args.out, out_suffixes, avoid=avoid)
    check_path("--plot", args.plot, PLOT_SUFFIXES, avoid=[*avoid, ("--out", args.out)])
    if args.plot:
        need_extra("--plot", "plot")


def check_export(out, case):
    """Refuse, before computing, an export that cannot be made: its extra missing, an STL of a 1D heap."""
    suffix = Path(out).suffix if out else None
    if suffix in (".vtu", ".pvd"):
        need_extra("--out", "io")
    if suffix == ".stl" and case.dim != 2:
        raise CaseError("--out", "an .stl surface needs a 2D silo (save .csv for a 1D profile)")
