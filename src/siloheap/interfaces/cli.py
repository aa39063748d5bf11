"""The ``siloheap`` command: parse, build the case, call the library, print or save.

Exit codes: 0 on success, 1 when a run fails numerically (its last good state is
kept), 2 on bad input (one line on standard error naming the key and the reason),
3 when a file cannot be written, 4 when an evolution does not settle into a
similarity state (a sustained oscillation: see ``siloheap stability``), 128 + the
signal when interrupted by SIGINT, SIGTERM or SIGHUP (130, 143, 129).
"""

import argparse
import json
import math
import sys
from pathlib import Path

from ..version import __version__
from ..errors import CaseError, EvolutionError
from ..outputs import CheckSummary, EvolutionSummary, Output, SimilaritySummary

__all__ = ["main"]

#: Exit statuses (documented in the README).
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_IO, EXIT_UNSTABLE = 0, 1, 2, 3, 4
EXIT_INTERNAL = 70
#: Exceptions that report a numerical failure on the case (exit 1, one line): Newton or
#: an iterative solver that does not converge, an exactly singular factorisation
#: (RuntimeError, scipy's ArpackNoConvergence among them), a floating-point trap or
#: overflow. (A ZeroDivisionError stays an internal error: the code divided by zero.)
NUMERICAL_FAILURES = (RuntimeError, FloatingPointError, OverflowError)
#: Intensities of ``stability --scan``.
SCAN_POINTS = 13
#: Seconds between checkpoints when --checkpoint-every is not given.
DEFAULT_CHECKPOINT_EVERY = 60.0
OUT_SUFFIXES = {
    "similarity": (".npz", ".vtu", ".csv", ".stl"),
    "evolve": (".npz", ".vtu", ".pvd", ".csv", ".stl"),
    "steady": (".npz",),
}
PLOT_SUFFIXES = (".png", ".pdf", ".svg")


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number (got {text!r})") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number (got {text!r})")
    return value


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer (got {text!r})") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer (got {text!r})")
    return value


def _port(text):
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


def _orders(text):
    """Angular orders: "A:B" (A to B inclusive) or a comma-separated list of integers ≥ 0."""
    try:
        if ":" in text:
            first, last = (int(part) for part in text.split(":"))
            if last - first + 1 > MAX_ORDERS or last > MAX_ORDER:
                raise argparse.ArgumentTypeError(
                    f"at most {MAX_ORDERS} orders, none above {MAX_ORDER} (got {text!r})"
                )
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


def _times(text):
    try:
        values = [float(t) for t in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers (got {text!r})") from None
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"must be comma-separated positive numbers (got {text!r})")
    return values


def build_parser():
    parser = _Parser(prog="siloheap", description="Heaps of granular matter growing in a silo (Hadeler–Kuttler model).")
    parser.add_argument("--version", action="version", version=f"siloheap {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("check", help="validate a case file and describe it")
    p.add_argument("case", help="TOML case file")
    p.add_argument("--json", action="store_true", help="print JSON")
    _memory_option(p)

    p = sub.add_parser("similarity", help="similarity solution (exact or finite elements)")
    p.add_argument("case", help="TOML case file")
    p.add_argument(
        "--method",
        choices=("exact", "fe", "paper"),
        default="fe",
        help="exact formulas, the true finite-element solution (default) or the paper's construction",
    )
    p.add_argument("--solver", choices=("auto", "direct", "amg"), help="FE linear solver (default auto)")
    _outputs(p, "similarity")

    p = sub.add_parser("evolve", help="time evolution by the explicit upwind scheme")
    p.add_argument("case", help="TOML case file")
    p.add_argument("--scheme", choices=("conservative", "node"), help="transport formula (default conservative)")
    p.add_argument("--slope", choices=("godunov", "maxabs"), help="slope in the exchange term (default godunov)")
    p.add_argument("--tol", type=_positive_float, help="similarity stopping tolerance (default 1e-3)")
    p.add_argument("--safety", type=_positive_float, help="Δt as a fraction of the stability bound (default 0.4)")
    p.add_argument("--t-max", type=_positive_float, help="final time at the latest (default 1000)")
    p.add_argument("--max-steps", type=int, help="stop after this many steps")
    p.add_argument("--snapshots", type=_times, help="comma-separated times at which to record u and v")
    p.add_argument("--backend", choices=("numba", "numpy"), help="compiled kernel or its numpy twin (default numba)")
    p.add_argument("--wall-time", type=_positive_float, help="stop after this many seconds")
    p.add_argument("--checkpoint", help="write the full state to this .npz file")
    p.add_argument("--checkpoint-every", type=_positive_float, help="seconds between checkpoints (default 60)")
    p.add_argument("--resume", help="continue from this checkpoint")
    p.add_argument(
        "--unsettled",
        choices=("stop", "statistics"),
        help="a run that does not settle: stop (default, exit 4) or measure its rippling state",
    )
    p.add_argument(
        "--progress", action=argparse.BooleanOptionalAction, default=None, help="progress bar (default: on a terminal)"
    )
    _outputs(p, "evolve")

    p = sub.add_parser("compare", help="exact vs finite elements vs stopped evolution")
    p.add_argument("case", help="TOML case file")
    p.add_argument("--json", action="store_true", help="print JSON")
    _memory_option(p)

    p = sub.add_parser("stability", help="leading eigenvalues of the evolution at the similarity state")
    p.add_argument("case", help="TOML case file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--modes", type=_positive_int, default=4, help="eigenvalues to compute (default 4)")
    p.add_argument("--scan", action="store_true", help="scan the intensity and locate the critical c*")
    p.add_argument(
        "--continuum",
        action="store_true",
        help="the continuum model's modes per angular order (1D silos; disks with a centred radial source)",
    )
    p.add_argument("--orders", type=_orders, help="angular orders of --continuum, A:B or a list (default: 20 orders from 0 to 100)")
    _memory_option(p)

    p = sub.add_parser("table1", help="the paper's convergence table (1D)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--tol", type=_positive_float, help="stopping tolerance of the evolution (default 1e-5)")
    p.add_argument("--h", type=_times, help="comma-separated grid spacings (default 0.01,0.005,0.0025,0.001)")

    p = sub.add_parser("view", help="a saved result as one self-contained HTML page (3D, time slider)")
    p.add_argument("result", help="a result saved with --out (.npz)")
    p.add_argument("--out", required=True, help="the page to write (.html)")

    p = sub.add_parser("serve", help="a page on this machine to edit the silo, material, inlets and height")
    p.add_argument("case", help="TOML case file (a 2D silo)")
    p.add_argument("--port", type=_port, default=8765, help="port on 127.0.0.1 (default 8765; 0: any free one)")
    p.add_argument("--height", help="the top: a number in the case's length unit or a quantity (default 2 × size)")

    p = sub.add_parser("fill", help="the silo filled until the heap first touches the top: capacity and time")
    p.add_argument("case", help="TOML case file")
    p.add_argument("--height", required=True, help="the wall's height: a quantity ('20 m') or a number in the case's length unit")
    p.add_argument("--roof-angle", help="a conical roof rising from the wall at the height, e.g. '30 deg' (default: flat)")
    p.add_argument("--method", choices=("auto", "exact", "fe"), default="auto", help="the heap's shape (default: exact where it exists)")
    p.add_argument("--evolve", action="store_true", help="run the evolution from the empty silo instead of the similarity shape")
    p.add_argument("--plot", help="save a figure of the heap when it touches the top (.png|.pdf|.svg)")
    p.add_argument("--json", action="store_true", help="print JSON")
    _memory_option(p)

    p = sub.add_parser("sweep", help="many cases at once on Dask: a sweep file's points into a zarr store")
    p.add_argument("sweep", help="TOML sweep file (docs/sweeps.md)")
    p.add_argument("--out", help="the zarr store (default: the sweep file's name with .zarr); resumed if it exists")
    p.add_argument("--plot", help="a line or heat map of an output over the axes (.png|.pdf|.svg)")
    p.add_argument("--plot-output", help="the output drawn by --plot (default the first)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, help="progress bar (default: on a terminal)")
    _scheduler_options(p, "local")

    p = sub.add_parser("fit", help="the angle of repose and the rolling length that fit a scanned heap")
    p.add_argument("case", help="TOML case file: silo, source, h; its material is the starting guess")
    p.add_argument("scan", help="CSV of x, (y,) z points of the heap's surface (an optional header line)")
    p.add_argument("--method", choices=("exact", "fe"), help="how U is computed (default exact where it exists)")
    _scheduler_options(p, "serial")

    p = sub.add_parser("place", help="the inlet positions that maximise the capacity (or flatten the heap)")
    p.add_argument("case", help="TOML case file: its first source term is the inlet copied --inlets times")
    p.add_argument("--inlets", type=_positive_int, required=True, help="number of inlets")
    p.add_argument("--objective", choices=("capacity", "height-range"), default="capacity", help="(default capacity)")
    p.add_argument("--min-distance", type=_positive_float, help="from the wall (default: the inlet's reach)")
    _scheduler_options(p, "local")

    p = sub.add_parser("steady", help="the steady state of a silo with open edges (a stockpile, a bay, a bunker)")
    p.add_argument("case", help="TOML case file with a [boundary] table that opens some part")
    p.add_argument(
        "--method", choices=("exact", "evolve"),
        help="the distance-function state of a uniform rain, or the evolution (default: exact where it applies)",
    )  # fmt: skip
    _outputs(p, "steady")

    p = sub.add_parser("paper", help="reproduce the paper's figures and table")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--quick", action="store_true", help="coarse grids: a fast check that every figure is made")
    p.add_argument("--all", action="store_true", help="also the studies beyond the paper (several minutes)")
    return parser


def _scheduler_options(p, default):
    p.add_argument("--scheduler", default=default, help=f"serial, local (a LocalCluster) or an address ({default})")
    p.add_argument("--workers", type=_positive_int, help="processes of the LocalCluster (default: the cores allowed)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")


def _outputs(p, command):
    suffixes = "|".join(OUT_SUFFIXES[command])
    p.add_argument("--out", help=f"save the result ({suffixes})")
    p.add_argument("--plot", help="save a figure (.png|.pdf|.svg)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    _memory_option(p)


def _memory_option(p):
    p.add_argument(
        "--no-memory-check", action="store_true", help="build grids and meshes even when they seem not to fit in memory"
    )


def _check_path(option, path, suffixes, avoid=()):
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
    _check_directory(option, directory)
    _check_name_length(option, path, directory)
    if path.is_dir():
        raise CaseError(option, f"{str(path)!r} is a directory")
    for other_option, other in avoid:
        if other is not None and _same_file(path, Path(other)):
            raise CaseError(option, f"{str(path)!r} is also the {other_option}: it would be overwritten")


def _check_directory(option, directory):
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


def _need_extra(option, extra):
    """Refuse, before computing, an output whose optional dependency is not installed."""
    import importlib.util

    for module in EXTRAS[extra]:
        if importlib.util.find_spec(module) is None:
            raise CaseError(option, f"needs {module}, which is not installed: pip install 'siloheap[{extra}]'")


def _check_outputs(args, out_suffixes):
    """--out and --plot: writable, not the case file nor the resumed checkpoint; extras installed."""
    avoid = [("case file", args.case), ("--resume checkpoint", getattr(args, "resume", None))]
    _check_path("--out", args.out, out_suffixes, avoid=avoid)
    _check_path("--plot", args.plot, PLOT_SUFFIXES, avoid=[*avoid, ("--out", args.out)])
    if args.plot:
        _need_extra("--plot", "plot")


def _print(summary, as_json, title):
    if isinstance(summary, Output):
        summary = summary.to_dict()
    if as_json:
        print(_json(summary))
        return
    print(title)
    for key, value in summary.items():
        print(f"  {key:<14} {value:.6g}" if isinstance(value, float) else f"  {key:<14} {value}")


def _json(data):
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
        _error(f"siloheap: warning: not finite, written as null: {', '.join(bad[:5])}{more}")
    return text


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def _finite(x):
    return x if math.isfinite(x) else None


def _check_export(out, case):
    """Refuse, before computing, an export that cannot be made: its extra missing, an STL of a 1D heap."""
    suffix = Path(out).suffix if out else None
    if suffix in (".vtu", ".pvd"):
        _need_extra("--out", "io")
    if suffix == ".stl" and case.dim != 2:
        raise CaseError("--out", "an .stl surface needs a 2D silo (save .csv for a 1D profile)")


def _save_result(result, out):
    """.npz (and a finite-element similarity's .vtu) by the result itself; the other formats by export."""
    if out.endswith(".npz") or (result.kind == "similarity" and out.endswith(".vtu")):
        result.save(out)
        return
    from .export import export

    export(result, out)


def cmd_check(args):
    """Every validation a command would make on the case, and what will run on it.

    The Cartesian grid (stability, compare), the discretisation ``evolve`` takes with
    its [evolution] table (built: it refuses what it cannot do), the finite-element mesh
    of ``similarity`` (its silo's features against h checked before the mesher).
    """
    from dataclasses import asdict

    from ..discretisations.grid import Grid
    from ..discretisations.mesh import mesh_silo
    from ..evolution.loop import make_stepper
    from ..problem.case import load_case
    from ..problem.validate import check_inlets_on_mesh

    case = load_case(args.case)
    g = Grid(case.silo, case.h)
    stepper = make_stepper(case, case.evolution)
    mesh = mesh_silo(case.silo, case.h)
    if not case.source.time_dependent:  # what similarity would refuse (a moving inlet has no similarity solution)
        check_inlets_on_mesh(case.source, case.h)
    summary = CheckSummary(
        silo=case.silo.kind,
        dim=case.dim,
        area=case.silo.area,
        terms=len(case.source),
        h=case.h,
        grid=list(g.shape[::-1][: case.dim]),
        active_nodes=g.n_active,
        grid_area=g.area,
        discretisation=stepper.name,
        nodes=stepper.n_active,
        discrete_area=stepper.area,
        c=_finite(stepper.mass_rate(0.0) / stepper.area),
        material={k: float(v) for k, v in asdict(case.material).items() if isinstance(v, (int, float))},
        scheme=case.evolution.scheme,
        slope=case.evolution.slope,
        fe_nodes=mesh.n,
    )
    _print(summary, args.json, f"{args.case}: valid")


def cmd_similarity(args):
    from ..problem.case import load_case
    from ..solutions.solve import similarity

    _check_outputs(args, OUT_SUFFIXES["similarity"])
    if args.solver is not None and args.method == "exact":
        raise CaseError("--solver", "the exact method solves no linear system: drop --solver")
    case = load_case(args.case)
    if args.out and args.out.endswith((".vtu", ".stl")) and args.method == "exact":
        raise CaseError("--out", f"a {Path(args.out).suffix} file needs a finite-element mesh: use --method fe")
    _check_export(args.out, case)
    options = {"solver": args.solver} if args.solver is not None else {}
    result = similarity(case, args.method, **options)
    if args.out:
        _save_result(result, args.out)
    if args.plot:
        from .plotting import plot_result

        plot_result(result, args.plot)
    finite_V = result.V[[math.isfinite(x) for x in result.V]]
    summary = SimilaritySummary(
        method=args.method,
        c=result.c,
        nodes=len(result.points),
        U_max=float(result.U.max()),
        V_min=float(finite_V.min()),
        V_max=float(finite_V.max()),
        out=args.out,
    )
    if args.method != "exact":
        summary.cells = len(result.cells)
        summary.seconds = sum(result.meta["timings"].values())
    for key in ("newton_iterations", "newton_decrement", "exchange_residual_max", "exchange_residual_l1"):
        setattr(summary, key, result.meta.get(key))
    _print(summary, args.json, f"similarity solution ({args.method}) of {args.case}")


def cmd_evolve(args):
    from ..problem.case import load_case
    from ..evolution.loop import Evolution
    from ..evolution.trackers import Checkpoint
    from .progress import EstimatingProgressBar

    if args.checkpoint_every is not None and args.checkpoint is None:
        raise CaseError("--checkpoint-every", "needs --checkpoint (the file to write)")
    _check_outputs(args, OUT_SUFFIXES["evolve"])
    _check_path(
        "--checkpoint", args.checkpoint, (".npz",),
        avoid=[("case file", args.case), ("--out", args.out), ("--plot", args.plot)],
    )  # fmt: skip
    case = load_case(args.case)
    _check_export(args.out, case)
    options = case.evolution.replace(
        scheme=args.scheme,
        slope=args.slope,
        tol=args.tol,
        safety=args.safety,
        t_max=args.t_max,
        max_steps=args.max_steps,
        snapshots=args.snapshots,
        backend=args.backend,
        unsettled=args.unsettled,
    )
    evolution = Evolution(case, options)
    state = evolution.resume(args.resume) if args.resume else None
    trackers = [EstimatingProgressBar(args.progress)]
    if args.checkpoint:
        every = DEFAULT_CHECKPOINT_EVERY if args.checkpoint_every is None else args.checkpoint_every
        trackers.append(Checkpoint(args.checkpoint, every))
    try:
        result = evolution.run(state=state, trackers=trackers, wall_time=args.wall_time)
    except EvolutionError as exc:
        kept = f"; last good state saved to {args.checkpoint}" if args.checkpoint else ""
        _error(f"siloheap: evolution failed: {exc}{kept}")
        return EXIT_FAILED
    if args.out:
        _save_result(result, args.out)
    if args.plot:
        from .plotting import plot_result, plot_statistics

        (plot_statistics if result.u_mean is not None else plot_result)(result, args.plot)
    instability = result.meta.get("instability") or {}
    summary = EvolutionSummary(
        t=result.t,
        steps=result.steps,
        stop=result.meta["stop"],
        converged=result.converged,
        spread=_finite(result.spread),
        rise_rate=result.rise_rate,
        c=result.c,
        mass=result.mass,
        poured=result.poured,
        mass_error=(result.mass + _outflow(result) - result.poured) / result.poured if result.poured else 0.0,
        nodes=len(result.points),
        discretisation=result.meta["discretisation"],
        out=args.out,
        instability_rate=instability.get("growth"),
        instability_period=instability.get("period"),
    )
    if result.converged:
        from ..stability.verdict import run_verdict, statement

        summary.stability = statement(run_verdict(case, result), converged=True)
    statistics = result.meta.get("statistics")
    if statistics and statistics.get("regime"):
        summary.regime = statistics["regime"]
        summary.mean_converged = statistics["mean_converged"]
        summary.mean_change = _finite(statistics["mean_change"])
        summary.ripple_rms = statistics["u_rms"]
        summary.ripple_max = statistics["u_max_deviation"]
        summary.ripple_orders = statistics.get("orders")
        summary.ripple_frequencies = statistics.get("frequencies")
    _print(summary, args.json, f"evolution of {args.case}")
    if statistics and statistics.get("regime"):
        return 0
    if result.meta["stop"] == "unstable":
        period = instability["period"]
        _error(
            f"siloheap: the evolution does not settle: its similarity spread stopped decreasing at "
            f"t = {result.t:.4g} (growth {instability['growth']:.3g} per unit time"
            + (f", period {period:.3g}" if period else "")
            + f"); see `siloheap stability {args.case}`"
        )
        return EXIT_UNSTABLE
    return 0


def cmd_compare(args):
    from ..problem.case import load_case
    from ..analyses.compare import compare

    case = load_case(args.case)
    from ..problem.openings import is_open

    if is_open(case.silo):  # the evolution against the exact steady state (docs/open-edges.md §5)
        from ..analyses.steady import exact_applies, steady_orders

        if not exact_applies(case):
            raise CaseError("source", "compare on an open silo needs a uniform rain (the exact steady state)")
        summary = steady_orders(case, [case.h, case.h / 2, case.h / 4])
        _print(summary, args.json, f"steady state of {args.case}: evolution against exact")
        return
    summary = compare(case)
    _print(summary, args.json, f"comparison for {args.case}")


def _outflow(result):
    """The mass that left through open edges (0 in a closed silo: every part a wall)."""
    return float(sum(((result.meta.get("steady") or {}).get("outflow") or {}).values()))


def cmd_steady(args):
    from ..analyses.steady import steady
    from ..problem.case import load_case

    _check_outputs(args, OUT_SUFFIXES["steady"])
    case = load_case(args.case)
    summary, result = steady(case, args.method)
    if args.out:
        result.save(args.out)
        summary.out = args.out
    if args.plot:
        from .figure_open import plot_steady

        plot_steady(result, args.plot, case)
        summary.plot = args.plot
    _print(summary, args.json, f"steady state of {args.case} ({summary.method})")
    return EXIT_OK if summary.converged else EXIT_UNSTABLE


def cmd_fill(args):
    from ..analyses.fill import fill_with_heap, labelled
    from ..problem.case import load_case

    if args.evolve and args.method != "auto":
        raise CaseError("--evolve", "the evolution is its own method: drop --method")
    _check_path("--plot", args.plot, PLOT_SUFFIXES, avoid=[("case file", args.case)])
    if args.plot:
        _need_extra("--plot", "plot")
    case, method = load_case(args.case), "evolution" if args.evolve else args.method
    result, heap = fill_with_heap(case, args.height, roof_angle=args.roof_angle, method=method)
    if args.plot:
        from .plotting import plot_result

        plot_result(heap, args.plot, title=f"{case.title or args.case}: full at H = {args.height}")
    _print(result if args.json else labelled(result), args.json, f"{args.case} filled to the top ({result.method})")


def cmd_stability(args):
    from ..problem.case import load_case
    from ..stability.analysis import stability
    from ..stability.scan import scan
    from ..stability.state import similarity_state

    case = load_case(args.case)
    if args.orders is not None and not args.continuum:
        raise CaseError("--orders", "only with --continuum")
    if args.continuum:
        if args.scan:
            raise CaseError("--scan", "not with --continuum")
        return _continuum_stability(case, args)
    if case.source.time_dependent:
        raise CaseError("source", "a moving or time-dependent source has no similarity state to linearise about")
    if (case.evolution.scheme, case.evolution.slope) != ("conservative", "godunov"):
        raise CaseError(
            "evolution.scheme", "the stability analysis linearises the default scheme (conservative, godunov)"
        )
    state = similarity_state(case)
    result = stability(case, modes=args.modes, state=state)
    summary = result.to_dict()
    if args.scan:
        import numpy as np

        # Intensities over four decades around the natural scale βL/γ of the critical c*
        # (measured c* = 0.18 βL/γ for the 1D box, 0.13 for the square's central ball).
        lower, upper = case.silo.bounds()
        natural = case.material.beta * float(np.max(upper - lower)) / case.material.gamma
        table = scan(case, cs=natural * np.geomspace(1e-3, 10.0, SCAN_POINTS), state=state)
        summary["c_star"] = table["c_star"]
        summary["rows"] = table["rows"]
    if args.json:
        print(_json(summary))
        return EXIT_OK
    verdict = "unstable" if result.sigma > 0 else "stable"
    print(f"stability of the similarity state of {args.case} (c = {result.c:.6g}, h = {result.h:g}): {verdict}")
    print(f"  {'sigma':>12} {'omega':>12}")
    for z in result.eigenvalues:
        print(f"  {z.real:12.5g} {abs(z.imag):12.5g}")
    if args.scan:
        c_star = summary["c_star"]
        print("critical intensity c* = " + (f"{c_star:.6g}" if c_star is not None else "not found in the scan"))
        print(f"  {'c':>12} {'sigma':>12} {'omega':>12}")
        for row in summary["rows"]:
            print(f"  {row['c']:12.5g} {row['sigma']:12.5g} {row['omega']:12.5g}")
    return EXIT_OK


def _continuum_stability(case, args):
    from ..stability.continuum import continuum_stability

    result = continuum_stability(case, orders=args.orders)
    if args.json:
        print(_json(result.to_dict()))
        return EXIT_OK
    rows = result.rows
    orders = [row.order for row in rows]
    if len(orders) == 1:
        scanned = f"order {orders[0]}"
    elif orders == list(range(orders[0], orders[-1] + 1)):
        scanned = f"orders {orders[0]}–{orders[-1]}"
    else:
        scanned = "orders " + ", ".join(map(str, orders))
    unstable = result.unstable_orders
    verdict = f"unstable at {len(unstable)} of them (the lowest: order {unstable[0]})" if unstable else "stable"
    print(f"continuum stability of the similarity state of {args.case} (c = {result.c:.6g}), {scanned}: {verdict}")
    lead = result.leading
    print(f"  leading: order {lead.order}, sigma = {lead.sigma:.4g}, omega = {lead.omega:.4g}")
    unit = "collocation points" if result.method == "spectral" else "cells"
    print(f"  {'order':>5} {'sigma':>11} {'omega':>10}   sigma on {', '.join(str(n) for n in result.cells)} {unit}")
    for row in rows:
        on_cells = " ".join(f"{s:+.4f}" for s in row.sigmas)
        print(f"  {row.order:5d} {row.sigma:+11.4g} {row.omega:10.4g}   {on_cells}")
    return EXIT_OK


def cmd_table1(args):
    from ..analyses.compare import TABLE1_H, table1

    hs = tuple(args.h) if args.h else TABLE1_H
    for h in hs:
        if not (h > 0 and abs(round(1 / h) - 1 / h) < 1e-6 * (1 / h)):
            raise CaseError("--h", f"every spacing must divide 1 (got {h})")
    table = table1(hs, tol=args.tol)
    if args.json:
        print(_json(table))
        return
    from .paper import table1_markdown

    print(table1_markdown(table))


def cmd_paper(args):
    from .paper import make_paper

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CaseError("--out", f"{str(out)!r} exists and is not a directory")
    _need_extra("--out", "plot")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CaseError("--out", f"cannot make the directory {str(out)!r}: {exc.strerror or exc}") from None
    _check_directory("--out", out)
    report = lambda line: _error(f"siloheap paper: {line}")  # noqa: E731 - progress on standard error
    for path in make_paper(out, quick=args.quick, everything=args.all, report=report):
        print(path)


def cmd_view(args):
    from .view import write_view

    _check_path("--out", args.out, (".html",), avoid=[("result", args.result)])
    _need_extra("--out", "web")
    result = _load_result(args.result)
    print(write_view(result, args.out))


def cmd_serve(args):
    from .serve import serve

    _need_extra("serve", "web")
    try:
        ready = lambda url: print(f"siloheap: serving {url}", flush=True)  # noqa: E731
        serve(args.case, port=args.port, height=args.height, ready=ready)
    except OSError as exc:
        if exc.filename is None:
            raise CaseError("--port", f"cannot listen on 127.0.0.1:{args.port}: {exc.strerror or exc}") from None
        raise


def cmd_sweep(args):
    from ..analyses.sweep import load_sweep, run_sweep, store_path

    sweep, out = load_sweep(args.sweep), store_path(args.sweep, args.out)
    if args.plot or args.plot_output:
        _check_path("--plot", args.plot, PLOT_SUFFIXES, avoid=[("sweep file", args.sweep)])
        _need_extra("--plot", "plot")
        sweep.check_plot(args.plot, args.plot_output)
    summary = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers, progress=args.progress)
    if args.plot:
        from .figure_sweep import plot_sweep

        summary.plot = str(plot_sweep(out, args.plot, output=args.plot_output))
    _print(summary, args.json, f"sweep {args.sweep}: {summary.points - summary.failed} of {summary.points} points done")


def cmd_fit(args):
    from ..analyses.fit import fit_heap, read_scan
    from ..problem.case import load_case

    case = load_case(args.case)
    result = fit_heap(case, *read_scan(args.scan, case.dim), args.method, args.scheduler, args.workers)
    _print(result.summary(), args.json, f"fit of {args.scan} to the similarity heap of {args.case}")
    return EXIT_OK if result.success else EXIT_FAILED


def cmd_place(args):
    from ..analyses.place import place
    from ..problem.case import load_case

    case, options = load_case(args.case), {"scheduler": args.scheduler, "workers": args.workers}
    result = place(case, args.inlets, args.objective, min_distance=args.min_distance, **options)
    _print(result.summary(), args.json, f"{args.inlets} inlets placed in {args.case} ({args.objective})")


def _load_result(path):
    """A saved result, or a one-line refusal naming the file."""
    import zipfile

    from ..results import load_result

    if not Path(path).is_file():
        raise CaseError("", f"the result file {str(path)!r} does not exist")
    try:
        return load_result(path)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise CaseError("", f"{str(path)!r} is not a result saved by siloheap ({exc})") from None


COMMANDS = {
    "check": cmd_check,
    "similarity": cmd_similarity,
    "evolve": cmd_evolve,
    "compare": cmd_compare,
    "fill": cmd_fill,
    "stability": cmd_stability,
    "table1": cmd_table1,
    "paper": cmd_paper,
    "view": cmd_view,
    "serve": cmd_serve,
    "sweep": cmd_sweep,
    "fit": cmd_fit,
    "steady": cmd_steady,
    "place": cmd_place,
}


def _error(line):
    """One line on standard error; nothing where standard error is closed (never on stdout)."""
    stream = sys.stderr
    if stream is None:
        return
    _error.lines += 1
    try:
        print(line, file=stream, flush=True)
    except (OSError, ValueError):
        pass


_error.lines = 0


def _run_warned(command, args):
    """Run a command with Python's warnings caught: at most one line for them, and only if nothing else was said.

    A library's warning (numpy's overflow, scipy's singular matrix) would otherwise add
    its own lines — text and source line — to standard error, which carries one line.
    """
    import warnings

    before = _error.lines
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        status = command(args) or EXIT_OK
    if caught and _error.lines == before:
        first = caught[0]
        more = f" (and {len(caught) - 1} more)" if len(caught) > 1 else ""
        _error(f"siloheap: warning: {first.category.__name__}: {str(first.message).splitlines()[0]}{more}")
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
        _error(f"siloheap: error: {exc}")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        kept = f"; the last state is in {args.checkpoint}" if getattr(args, "checkpoint", None) else ""
        _error(f"siloheap: interrupted by {signal.Signals(signum).name}{kept}")
        return 128 + int(signum)
    except BrokenPipeError:
        # The reader went away (siloheap ... | head): nothing more to say, to nobody.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:
        name = f" {exc.filename}" if exc.filename else ""
        _error(f"siloheap: error: cannot write{name}: {exc.strerror or exc}")
        return EXIT_IO
    except MemoryError:
        _error("siloheap: error: out of memory (try a coarser grid.h)")
        return EXIT_IO
    except NUMERICAL_FAILURES as exc:  # a solver that does not converge, a singular system: the case, not the code
        if debug:
            raise
        if isinstance(exc, (NotImplementedError, RecursionError)):  # RuntimeErrors that are the code's
            _error(f"siloheap: internal error: {type(exc).__name__}: {exc} (SILOHEAP_DEBUG=1 shows where)")
            return EXIT_INTERNAL
        _error(f"siloheap: the computation failed: {type(exc).__name__}: {exc}")
        return EXIT_FAILED
    except Exception as exc:
        if debug:
            raise
        _error(f"siloheap: internal error: {type(exc).__name__}: {exc} (SILOHEAP_DEBUG=1 shows where)")
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
