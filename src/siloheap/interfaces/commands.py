"""The commands of ``siloheap``: each parses nothing, builds the case, calls the library, prints or saves.

A command takes the parsed arguments and returns its exit status (docs/outputs.md names
what each prints; the README lists the statuses).
"""

import dataclasses
import math
from pathlib import Path

from ..errors import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_INTERNAL,
    EXIT_IO,
    EXIT_OK,
    EXIT_UNSTABLE,
    CaseError,
    EvolutionError,
)
from ..outputs import CheckSummary, Comparison, EvolutionSummary, SimilaritySummary
from ..problem.options import SECOND
from .arguments import (
    OUT_SUFFIXES,
    PLOT_SUFFIXES,
    check_directory,
    check_export,
    check_outputs,
    check_path,
    need_extra,
)
from .printing import error_line, finite_or_none, print_summary, to_json, with_units

__all__ = [
    "COMMANDS",
    "DEFAULT_CHECKPOINT_EVERY",
    "EXIT_BAD_INPUT",
    "EXIT_FAILED",
    "EXIT_INTERNAL",
    "EXIT_IO",
    "EXIT_OK",
    "EXIT_UNSTABLE",
    "NUMERICAL_FAILURES",
    "SCAN_POINTS",
    "cmd_check",
    "cmd_compare",
    "cmd_evolve",
    "cmd_fill",
    "cmd_fit",
    "cmd_paper",
    "cmd_place",
    "cmd_serve",
    "cmd_similarity",
    "cmd_stability",
    "cmd_steady",
    "cmd_sweep",
    "cmd_table1",
    "cmd_view",
]

#: The exit statuses live in siloheap.errors (documented in the README); imported here for the commands.
#: Exceptions that report a numerical failure on the case (exit 1, one line): Newton or
#: an iterative solver that does not converge, an exactly singular factorisation
#: (RuntimeError, scipy's ArpackNoConvergence among them), a floating-point trap or
#: overflow. (A ZeroDivisionError stays an internal error: the code divided by zero.)
NUMERICAL_FAILURES = (RuntimeError, FloatingPointError, OverflowError)
#: Intensities of ``stability --scan``.
SCAN_POINTS = 13
#: Seconds between checkpoints when --checkpoint-every is not given.
DEFAULT_CHECKPOINT_EVERY = 60.0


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
    from ..problem.validate import check_exchange_resolved, check_inlets_on_mesh

    case = load_case(args.case)
    g = Grid(case.silo, case.h)
    stepper = make_stepper(case, case.evolution)
    mesh = mesh_silo(case.silo, case.h)
    if not case.source.time_dependent:  # what similarity would refuse (a moving inlet has no similarity solution)
        check_inlets_on_mesh(case.source, case.h)
        check_exchange_resolved(case.silo, case.material, case.h)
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
        c=finite_or_none(stepper.mass_rate(0.0) / stepper.area),
        material={k: float(v) for k, v in asdict(case.material).items() if isinstance(v, (int, float))},
        scheme=case.evolution.scheme,
        slope=case.evolution.slope,
        fe_nodes=mesh.n,
    )
    print_summary(summary, args.json, f"{args.case}: valid")


def cmd_similarity(args):
    from ..problem.case import load_case
    from ..solutions.solve import similarity

    check_outputs(args, OUT_SUFFIXES["similarity"])
    if args.solver is not None and args.method == "exact":
        raise CaseError("--solver", "the exact method solves no linear system: drop --solver")
    case = load_case(args.case)
    if args.out and args.out.endswith((".vtu", ".stl")) and args.method == "exact":
        raise CaseError("--out", f"a {Path(args.out).suffix} file needs a finite-element mesh: use --method fe")
    check_export(args.out, case)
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
    print_summary(with_units(summary, case), args.json, f"similarity solution ({args.method}) of {args.case}")


def cmd_evolve(args):
    from ..evolution.loop import Evolution
    from ..evolution.trackers import Checkpoint
    from ..problem.case import load_case
    from .progress import EstimatingProgressBar

    if args.checkpoint_every is not None and args.checkpoint is None:
        raise CaseError("--checkpoint-every", "needs --checkpoint (the file to write)")
    check_outputs(args, OUT_SUFFIXES["evolve"])
    check_path(
        "--checkpoint", args.checkpoint, (".npz",),
        avoid=[("case file", args.case), ("--out", args.out), ("--plot", args.plot)],
    )  # fmt: skip
    case = load_case(args.case)
    check_export(args.out, case)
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
        error_line(f"siloheap: evolution failed: {exc}{kept}")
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
        spread=finite_or_none(result.spread),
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
        summary.mean_change = finite_or_none(statistics["mean_change"])
        summary.ripple_rms = statistics["u_rms"]
        summary.ripple_max = statistics["u_max_deviation"]
        summary.ripple_orders = statistics.get("orders")
        summary.ripple_frequencies = statistics.get("frequencies")
    print_summary(with_units(summary, case), args.json, f"evolution of {args.case}")
    if statistics and statistics.get("regime"):
        return 0
    if result.meta["stop"] == "unstable":
        period = instability["period"]
        error_line(
            f"siloheap: the evolution does not settle: its similarity spread stopped decreasing at "
            f"t = {result.t:.4g} (growth {instability['growth']:.3g} per unit time"
            + (f", period {period:.3g}" if period else "")
            + f"); see `siloheap stability {args.case}`"
        )
        return EXIT_UNSTABLE
    return 0


def cmd_compare(args):
    from ..analyses.compare import compare
    from ..problem.case import load_case

    case = load_case(args.case)
    from ..problem.openings import is_open

    if is_open(case.silo):  # the evolution against the exact steady state (docs/open-edges.md §5)
        from ..analyses.steady import exact_applies, steady_orders

        if not exact_applies(case):
            raise CaseError("source", "compare on an open silo needs a uniform rain (the exact steady state)")
        summary = steady_orders(case, [case.h, case.h / 2, case.h / 4])
        print_summary(summary, args.json, f"steady state of {args.case}: evolution against exact")
        return
    summary = Comparison(**compare(case))
    print_summary(with_units(summary, case), args.json, f"comparison for {args.case}")


def _outflow(result):
    """The mass that left through open edges (0 in a closed silo: every part a wall)."""
    return float(sum(((result.meta.get("steady") or {}).get("outflow") or {}).values()))


def cmd_steady(args):
    from ..analyses.steady import steady
    from ..problem.case import load_case

    check_outputs(args, OUT_SUFFIXES["steady"])
    case = load_case(args.case)
    summary, result = steady(case, args.method)
    if args.out:
        result.save(args.out)
        summary.out = args.out
    if args.plot:
        from .figure_open import plot_steady

        plot_steady(result, args.plot, case)
        summary.plot = args.plot
    rates = dict.fromkeys(("poured", "outflow", "outflow_parts"), "volume_rate") if summary.method == "exact" else {}
    print_summary(with_units(summary, case, **rates), args.json, f"steady state of {args.case} ({summary.method})")
    return EXIT_OK if summary.converged else EXIT_UNSTABLE


def cmd_fill(args):
    from ..analyses.fill import fill_with_heap, labelled
    from ..problem.case import load_case

    if args.evolve and args.method != "auto":
        raise CaseError("--evolve", "the evolution is its own method: drop --method")
    check_path("--plot", args.plot, PLOT_SUFFIXES, avoid=[("case file", args.case)])
    if args.plot:
        need_extra("--plot", "plot")
    case, method = load_case(args.case), "evolution" if args.evolve else args.method
    result, heap = fill_with_heap(case, args.height, roof_angle=args.roof_angle, method=method)
    spills = result.steady_converged is not None  # open edges: the spill and the steady state (docs/units.md §6)
    if args.plot:
        from .plotting import plot_result

        moment = f"full at H = {args.height}"
        if spills:
            moment = "steady state" if result.steady_converged else f"unsettled at t = {result.steady_time:.4g}"
        plot_result(heap, args.plot, title=f"{case.title or args.case}: {moment}")
    what = "filled until it spills and settles" if spills else "filled to the top"
    print_summary(result if args.json else labelled(result), args.json, f"{args.case} {what} ({result.method})")
    return EXIT_UNSTABLE if result.steady_converged is False else EXIT_OK


def cmd_stability(args):
    from ..problem.case import load_case
    from ..stability.analysis import stability
    from ..stability.scan import scan
    from ..stability.state import scheme_order, similarity_state

    case = load_case(args.case)
    if args.orders is not None and not args.continuum:
        raise CaseError("--orders", "only with --continuum")
    if args.continuum:
        if args.scan:
            raise CaseError("--scan", "not with --continuum")
        if args.scheme is not None:
            raise CaseError("--scheme", "not with --continuum (the continuum has no scheme)")
        return _continuum_stability(case, args)
    if case.source.time_dependent:
        raise CaseError("source", "a moving or time-dependent source has no similarity state to linearise about")
    if args.scheme is not None:
        case = dataclasses.replace(case, evolution=case.evolution.replace(scheme=args.scheme))
    if case.evolution.scheme not in ("conservative", SECOND):
        raise CaseError(
            "--scheme" if args.scheme is not None else "evolution.scheme",
            f"the stability analysis linearises the conservative or the second scheme (got {case.evolution.scheme!r})",
        )
    if case.evolution.slope != "godunov":
        raise CaseError("evolution.slope", "the stability analysis linearises the Godunov slope")
    from .progress import PartsProgress

    progress = PartsProgress(args.progress if args.scan else False, "stability --scan")
    progress(0, 1, "the similarity state (its evolution, then Newton's polish)")
    try:
        state = similarity_state(case, order=scheme_order(case))
        result = stability(case, modes=args.modes, state=state)
        summary = result.to_dict()
        if args.scan:
            import numpy as np

            # Intensities over four decades around the natural scale βL/γ of the critical c*
            # (measured c* = 0.18 βL/γ for the 1D box, 0.13 for the square's central ball).
            natural = case.material.beta * case.silo.span / case.material.gamma
            table = scan(case, cs=natural * np.geomspace(1e-3, 10.0, SCAN_POINTS), state=state, report=progress)
    finally:
        progress.close()
    if args.scan:
        summary["c_star"] = table["c_star"]
        summary["rows"] = table["rows"]
    if args.json:
        print(to_json(summary))
        return EXIT_OK
    verdict = summary["verdict"]
    if verdict == "marginal":
        verdict = f"marginal (|sigma| is below the eigen-solver's resolution {summary['resolution']:.2g})"
    scheme = ", second-order scheme" if scheme_order(case) == 2 else ""
    print(f"stability of the similarity state of {args.case} (c = {result.c:.6g}, h = {result.h:g}{scheme}): {verdict}")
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
        print(to_json(result.to_dict()))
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
    from .progress import PartsProgress

    progress = PartsProgress(args.progress, "table1", warmup=1)
    try:
        table = table1(hs, tol=args.tol, report=progress)
    finally:
        progress.close()
    if args.json:
        print(to_json(table))
        return
    from .paper import table1_markdown

    print(table1_markdown(table))


def cmd_paper(args):
    from .paper import make_paper

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CaseError("--out", f"{str(out)!r} exists and is not a directory")
    need_extra("--out", "plot")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CaseError("--out", f"cannot make the directory {str(out)!r}: {exc.strerror or exc}") from None
    check_directory("--out", out)
    report = lambda line: error_line(f"siloheap paper: {line}")  # noqa: E731 - progress on standard error
    for path in make_paper(out, quick=args.quick, everything=args.all, report=report):
        print(path)


def cmd_view(args):
    from .view import write_view

    check_path("--out", args.out, (".html",), avoid=[("result", args.result)])
    need_extra("--out", "web")
    result = _load_result(args.result)
    print(write_view(result, args.out))


def cmd_serve(args):
    from .serve import serve

    need_extra("serve", "web")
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
        check_path("--plot", args.plot, PLOT_SUFFIXES, avoid=[("sweep file", args.sweep)])
        need_extra("--plot", "plot")
        sweep.check_plot(args.plot, args.plot_output)
    summary = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers, progress=args.progress)
    if args.plot:
        from .figure_sweep import plot_sweep

        summary.plot = str(plot_sweep(out, args.plot, output=args.plot_output))
    print_summary(
        summary, args.json, f"sweep {args.sweep}: {summary.points - summary.failed} of {summary.points} points done"
    )


def cmd_fit(args):
    from ..analyses.fit import fit_heap, read_scan
    from ..problem.case import load_case

    case = load_case(args.case)
    result = fit_heap(case, *read_scan(args.scan, case.dim), args.method, args.scheduler, args.workers)
    print_summary(result.summary(), args.json, f"fit of {args.scan} to the similarity heap of {args.case}")
    return EXIT_OK if result.success else EXIT_FAILED


def cmd_place(args):
    from ..analyses.place import place
    from ..problem.case import load_case

    case, options = load_case(args.case), {"scheduler": args.scheduler, "workers": args.workers}
    result = place(case, args.inlets, args.objective, min_distance=args.min_distance, **options)
    print_summary(result.summary(), args.json, f"{args.inlets} inlets placed in {args.case} ({args.objective})")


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
    "place": cmd_place,
    "steady": cmd_steady,
}
