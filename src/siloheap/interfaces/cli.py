"""The ``siloheap`` command: parse, build the case, call the library, print or save.

Exit codes: 0 on success, 1 when a run fails numerically (its last good state is
kept), 2 on bad input (one line on standard error naming the key and the reason),
3 when a file cannot be written, 4 when an evolution does not settle into a
similarity state (a sustained oscillation: see ``siloheap stability``), 128 + the
signal when interrupted by SIGINT, SIGTERM or SIGHUP (130, 143, 129).
"""

import argparse
import sys

from ..errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERNAL, EXIT_IO, EXIT_OK, CaseError
from ..problem.options import SCHEMES
from ..version import __version__
from .arguments import (
    Parser,
    memory_option,
    orders,
    output_options,
    port,
    positive_float,
    positive_int,
    scheduler_options,
    times,
)
from .commands import COMMANDS, NUMERICAL_FAILURES
from .printing import error_line

__all__ = ["main"]


def build_parser():
    parser = Parser(prog="siloheap", description="Heaps of granular matter growing in a silo (Hadeler–Kuttler model).")
    parser.add_argument("--version", action="version", version=f"siloheap {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    p = sub.add_parser("check", help="validate a case file and describe it")
    p.add_argument("case", help="TOML case file")
    p.add_argument("--json", action="store_true", help="print JSON")
    memory_option(p)

    p = sub.add_parser("similarity", help="similarity solution (exact or finite elements)")
    p.add_argument("case", help="TOML case file")
    p.add_argument(
        "--method",
        choices=("exact", "fe", "paper"),
        default="fe",
        help="exact formulas, the true finite-element solution (default) or the paper's construction",
    )
    p.add_argument("--solver", choices=("auto", "direct", "amg"), help="FE linear solver (default auto)")
    output_options(p, "similarity")

    p = sub.add_parser("evolve", help="time evolution by the explicit upwind scheme")
    p.add_argument("case", help="TOML case file")
    p.add_argument(
        "--scheme", choices=SCHEMES, help="transport formula, or the second-order scheme (default conservative)"
    )
    p.add_argument("--slope", choices=("godunov", "maxabs"), help="slope in the exchange term (default godunov)")
    p.add_argument("--tol", type=positive_float, help="similarity stopping tolerance (default 1e-3)")
    p.add_argument("--safety", type=positive_float, help="Δt as a fraction of the stability bound (default 0.4)")
    p.add_argument("--t-max", type=positive_float, help="final time at the latest (default 1000)")
    p.add_argument("--max-steps", type=int, help="stop after this many steps")
    p.add_argument("--snapshots", type=times, help="comma-separated times at which to record u and v")
    p.add_argument("--backend", choices=("numba", "numpy"), help="compiled kernel or its numpy twin (default numba)")
    p.add_argument("--wall-time", type=positive_float, help="stop after this many seconds")
    p.add_argument("--checkpoint", help="write the full state to this .npz file")
    p.add_argument("--checkpoint-every", type=positive_float, help="seconds between checkpoints (default 60)")
    p.add_argument("--resume", help="continue from this checkpoint")
    p.add_argument(
        "--unsettled",
        choices=("stop", "statistics"),
        help="a run that does not settle: stop (default, exit 4) or measure its rippling state",
    )
    p.add_argument(
        "--progress", action=argparse.BooleanOptionalAction, default=None, help="progress bar (default: on a terminal)"
    )
    output_options(p, "evolve")

    p = sub.add_parser("compare", help="exact vs finite elements vs stopped evolution")
    p.add_argument("case", help="TOML case file")
    p.add_argument("--json", action="store_true", help="print JSON")
    memory_option(p)

    p = sub.add_parser("stability", help="leading eigenvalues of the evolution at the similarity state")
    p.add_argument("case", help="TOML case file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--modes", type=positive_int, default=4, help="eigenvalues to compute (default 4)")
    p.add_argument("--scan", action="store_true", help="scan the intensity and locate the critical c*")
    p.add_argument(
        "--progress", action=argparse.BooleanOptionalAction, help="progress line of --scan (default: on a terminal)"
    )
    p.add_argument(
        "--scheme", choices=SCHEMES, help="the scheme linearised: conservative or second (default: the case's)"
    )
    p.add_argument(
        "--continuum",
        action="store_true",
        help="the continuum model's modes per angular order (1D silos; disks with a centred radial source)",
    )
    p.add_argument(
        "--orders", type=orders, help="angular orders of --continuum, A:B or a list (default: 20 orders from 0 to 100)"
    )
    memory_option(p)

    p = sub.add_parser("table1", help="the paper's convergence table (1D)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--tol", type=positive_float, help="stopping tolerance of the evolution (default 1e-5)")
    p.add_argument("--h", type=times, help="comma-separated grid spacings (default 0.01,0.005,0.0025,0.001)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, help="progress line (default: on a terminal)")

    p = sub.add_parser("view", help="a saved result as one self-contained HTML page (3D, time slider)")
    p.add_argument("result", help="a result saved with --out (.npz)")
    p.add_argument("--out", required=True, help="the page to write (.html)")

    p = sub.add_parser("serve", help="a page on this machine to edit the silo, material, inlets and height")
    p.add_argument("case", help="TOML case file (a 2D silo)")
    p.add_argument("--port", type=port, default=8765, help="port on 127.0.0.1 (default 8765; 0: any free one)")
    p.add_argument("--height", help="the top: a number in the case's length unit or a quantity (default 2 × size)")

    p = sub.add_parser("fill", help="the silo filled until the heap first touches the top: capacity and time")
    p.add_argument("case", help="TOML case file")
    p.add_argument(
        "--height",
        help="the wall's height: a quantity ('20 m') or a number in the case's length unit (optional with open edges)",
    )
    p.add_argument(
        "--roof-angle", help="a conical roof rising from the wall at the height, e.g. '30 deg' (default: flat)"
    )
    p.add_argument(
        "--method",
        choices=("auto", "exact", "fe"),
        default="auto",
        help="the heap's shape (default: exact where it exists)",
    )
    p.add_argument(
        "--evolve", action="store_true", help="run the evolution from the empty silo instead of the similarity shape"
    )
    p.add_argument("--plot", help="save a figure of the heap when it touches the top (.png|.pdf|.svg)")
    p.add_argument("--json", action="store_true", help="print JSON")
    memory_option(p)

    p = sub.add_parser("sweep", help="many cases at once on Dask: a sweep file's points into a zarr store")
    p.add_argument("sweep", help="TOML sweep file (docs/sweeps.md)")
    p.add_argument("--out", help="the zarr store (default: the sweep file's name with .zarr); resumed if it exists")
    p.add_argument("--plot", help="a line or heat map of an output over the axes (.png|.pdf|.svg)")
    p.add_argument("--plot-output", help="the output drawn by --plot (default the first)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, help="progress bar (default: on a terminal)")
    scheduler_options(p, "local")

    p = sub.add_parser("fit", help="the angle of repose and the rolling length that fit a scanned heap")
    p.add_argument("case", help="TOML case file: silo, source, h; its material is the starting guess")
    p.add_argument("scan", help="CSV of x, (y,) z points of the heap's surface (an optional header line)")
    p.add_argument("--method", choices=("exact", "fe"), help="how U is computed (default exact where it exists)")
    scheduler_options(p, "serial")

    p = sub.add_parser("place", help="the inlet positions that maximise the capacity (or flatten the heap)")
    p.add_argument("case", help="TOML case file: its first source term is the inlet copied --inlets times")
    p.add_argument("--inlets", type=positive_int, required=True, help="number of inlets")
    p.add_argument("--objective", choices=("capacity", "height-range"), default="capacity", help="(default capacity)")
    p.add_argument("--min-distance", type=positive_float, help="from the wall (default: the inlet's reach)")
    scheduler_options(p, "local")

    p = sub.add_parser("steady", help="the steady state of a silo with open edges (a stockpile, a bay, a bunker)")
    p.add_argument("case", help="TOML case file with a [boundary] table that opens some part")
    p.add_argument(
        "--method", choices=("exact", "evolve"),
        help="the distance-function state of a uniform rain, or the evolution (default: exact where it applies)",
    )  # fmt: skip
    output_options(p, "steady")

    p = sub.add_parser("paper", help="reproduce the paper's figures and table")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--quick", action="store_true", help="coarse grids: a fast check that every figure is made")
    p.add_argument("--all", action="store_true", help="also the studies beyond the paper (several minutes)")
    return parser


def _run_warned(command, args):
    """Run a command with Python's warnings caught: at most one line for them, and only if nothing else was said.

    A library's warning (numpy's overflow, scipy's singular matrix) would otherwise add
    its own lines — text and source line — to standard error, which carries one line.
    """
    import warnings

    before = error_line.lines
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        status = command(args) or EXIT_OK
    if caught and error_line.lines == before:
        first = caught[0]
        more = f" (and {len(caught) - 1} more)" if len(caught) > 1 else ""
        error_line(f"siloheap: warning: {first.category.__name__}: {str(first.message).splitlines()[0]}{more}")
    return status


def _check_thread_variable(value):
    """NUMBA_NUM_THREADS, where set, must be a positive integer (numba fails inside its first parallel call)."""
    if value is not None and not (value.strip().isdigit() and int(value) > 0):
        raise CaseError("NUMBA_NUM_THREADS", f"must be a positive integer where it is set (got {value!r})")


def _tolerant_streams():
    """Text that the output encoding cannot spell (a non-ASCII path under PYTHONIOENCODING=ascii) is escaped."""
    for stream in (sys.stdout, sys.stderr):
        if stream is not None and hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")


def main(argv=None):
    """Entry point of the ``siloheap`` command; returns the exit code.

    Every failure is one line on standard error and a distinct status: bad input (2),
    a file that cannot be written (3), an interruption by SIGINT, SIGTERM or SIGHUP
    (128 + the signal: 130, 143, 129; a configured checkpoint keeps the last state), a
    closed output pipe (quiet, 0), a numerical failure (1, from the commands), an
    evolution that does not settle (4). Anything else is an internal error (70);
    ``SILOHEAP_DEBUG=1`` shows its traceback. Standard output carries only the result.
    """
    import os
    import signal

    from .. import environment, interrupts

    _tolerant_streams()
    interrupts.install()
    try:
        args = build_parser().parse_args(None if argv is None else [str(a) for a in argv])
    except SystemExit as exc:  # --help, --version, or a usage error already printed
        return exc.code
    try:
        debug = environment.flag(environment.DEBUG)
        _check_thread_variable(os.environ.get("NUMBA_NUM_THREADS"))
        if getattr(args, "no_memory_check", False):
            os.environ[environment.NO_MEMORY_CHECK] = "1"
        return _run_warned(COMMANDS[args.command], args)
    except CaseError as exc:
        error_line(f"siloheap: error: {exc}")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        kept = f"; the last state is in {args.checkpoint}" if getattr(args, "checkpoint", None) else ""
        error_line(f"siloheap: interrupted by {signal.Signals(signum).name}{kept}")
        return 128 + int(signum)
    except BrokenPipeError:
        # The reader went away (siloheap ... | head): nothing more to say, to nobody.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:
        name = f" {exc.filename}" if exc.filename else ""
        error_line(f"siloheap: error: cannot write{name}: {exc.strerror or exc}")
        return EXIT_IO
    except MemoryError:
        error_line("siloheap: error: out of memory (try a coarser grid.h)")
        return EXIT_IO
    except NUMERICAL_FAILURES as exc:  # a solver that does not converge, a singular system: the case, not the code
        if debug:
            raise
        if isinstance(exc, (NotImplementedError, RecursionError)):  # RuntimeErrors that are the code's
            error_line(f"siloheap: internal error: {type(exc).__name__}: {exc} (SILOHEAP_DEBUG=1 shows where)")
            return EXIT_INTERNAL
        error_line(f"siloheap: the computation failed: {type(exc).__name__}: {exc}")
        return EXIT_FAILED
    except Exception as exc:
        if debug:
            raise
        error_line(f"siloheap: internal error: {type(exc).__name__}: {exc} (SILOHEAP_DEBUG=1 shows where)")
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
