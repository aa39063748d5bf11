"""Many cases at once: a sweep's points run on Dask (or in this process), each written to a zarr store as it finishes.

The store is an xarray Dataset in zarr (format 2): its dimensions are the axes' key
paths with their values as coordinates (a zipped sweep has one dimension, the first
axis, the others as coordinates along it), its variables the sweep's outputs and, per
point, ``status`` (the command line's exit status: 0 done, 1 failed numerically, 2 bad
input, 4 does not settle, 70 internal error; −1 not run yet) and ``message`` (one line,
empty on success). Every array is chunked one point per chunk, and a finished point's
values are written first and its status last, each chunk atomically (a file renamed
into place): an interrupted sweep — Ctrl-C, ``kill -9`` of the client or of a worker —
loses at most the points that were running, and the same call resumes it, running only
the points still at −1.

Where the points run (:func:`run_sweep`):

* ``scheduler="serial"``: one after the other in this process;
* ``scheduler=None``: a Dask LocalCluster of :func:`~siloheap.threads.available_cores`
  worker *processes* of one thread each. A point is numba kernels and sparse linear
  algebra holding the GIL between numpy calls, so threads of one process would queue on
  it; and numba's and BLAS's own pools inside several busy threads would each take every
  core (docs/performance.md §4: BLAS threads beside a busy process cost 1.6 to 10 times
  the serial time). One process per core, each computing on one thread (serial BLAS, the
  evolution's serial kernel), is the layout that fights for nothing;
* ``scheduler="host:port"`` (or ``tcp://…``): an existing Dask cluster, e.g. started
  with ``dask scheduler`` and ``dask worker ADDRESS --nthreads 1``.

A LocalCluster for a new store starts while this process imports xarray and zarr and
makes the store. On a cluster the client keeps as many points in flight as there are
threads, submitting one as another finishes: no point waits in a worker's queue behind
another while a worker stands idle at the end of the sweep (docs/sweeps.md, where a
cluster's time goes).

A point's status is the command line's exit status of the same outcome
(:mod:`siloheap.errors`, their one home), and −1 (``EXIT_PENDING``) until it has run.
The client alone writes the store, so the workers need no access to it.

References
----------
docs/sweeps.md.
"""

import math
import os
import shutil
import sys
from pathlib import Path

import numpy as np

from ..errors import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_INTERNAL,
    EXIT_OK,
    EXIT_PENDING,
    EXIT_WORKER_LOST,
    CaseError,
    EvolutionError,
)
from ..outputs import SweepSummary
from .sweepfile import load_sweep

__all__ = [
    "load_sweep",
    "run_sweep",
    "require_engines",
    "run_point",
    "open_store",
    "create_store",
    "pending_points",
    "store_path",
    "local_cluster",
]

#: The longest message kept for a point (its first line).
MESSAGE_CHARS = 300
#: What a worker's environment fixes before it starts: one thread for numba and BLAS.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
#: Tasks a LocalCluster's scheduler sends a worker per thread (local_cluster).
WORKER_SATURATION = 1.0
#: A LocalCluster runs without what serves a dashboard it does not have, and with its
#: housekeeping slowed: Dask's statistical profiler (the running thread's stack every 10 ms),
#: the event-loop tick (20 ms: it only measures how long the loop was blocked), the system
#: monitor (500 ms: CPU and memory for the dashboard), the workers' memory monitor (100 ms;
#: 1 s here: a worker over its memory limit is still paused or restarted, a second later) and
#: work stealing (the scheduler already hands a point only to an idle thread, saturation 1.0).
#: Measured idle over 10 s on the 2-core machine (benchmarks/bench_sweep.py --housekeeping): the
#: scheduler's process 0.80 s of CPU and each worker 0.29 s by default, 0.12 s and 0.05 s so; on a
#: machine whose cores all compute points, that CPU comes out of the points' time (docs/sweeps.md).
WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "10s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.work-stealing": False,
}
#: What a sweep needs installed (the ``sweep`` extra).
ENGINES = ("dask", "distributed", "xarray", "zarr")
#: The attribute of the store holding the sweep it was made for.
SWEEP_ATTR = "siloheap_sweep"
#: Fill values of each output type in the store (a point not run, or one that failed).
FILL = {float: math.nan, int: -1, bool: False, str: ""}
DTYPES = {float: "float64", int: "int64", bool: "bool", str: object}


def _one_line(text):
    lines = str(text).strip().splitlines()
    line = lines[0] if lines else ""
    return line if len(line) <= MESSAGE_CHARS else line[: MESSAGE_CHARS - 1] + "…"


def run_point(index, data, analysis, options, outputs):
    """Run one point: build its case, run the analysis, keep the outputs.

    Never raises for the point's own failure: a bad case (status 2), a numerical failure
    (1), an analysis' :class:`~siloheap.analyses.registry.PointFailure` (its status) or
    anything else (70) is returned with its one-line message.

    Parameters
    ----------
    index : tuple of int
        The point's index in the store (returned as given).
    data : dict
        The tables of the point's case.
    analysis : str
    options : dict
    outputs : sequence of str

    Returns
    -------
    tuple
        ``(index, status, message, values)``, values a dict of the outputs it has.
    """
    from ..problem.case import Case
    from .registry import ANALYSES, PointFailure

    try:
        case = Case.from_dict(data)
        values = ANALYSES[analysis](case, **options)
        status, message = EXIT_OK, ""
    except PointFailure as exc:
        values, status, message = exc.values, exc.status, str(exc)
    except CaseError as exc:
        values, status, message = {}, EXIT_BAD_INPUT, str(exc)
    except EvolutionError as exc:
        values, status, message = {}, EXIT_FAILED, f"evolution failed: {exc}"
    except TypeError as exc:
        # an option the analysis does not take: bad input, as on the command line
        bad = "argument" in str(exc)
        values, status = {}, EXIT_BAD_INPUT if bad else EXIT_INTERNAL
        message = f"options: {exc}" if bad else f"internal error: TypeError: {exc}"
    except (ArithmeticError, MemoryError, ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
        values, status, message = {}, EXIT_FAILED, f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # a point's bug is recorded, the sweep goes on
        values, status, message = {}, EXIT_INTERNAL, f"internal error: {type(exc).__name__}: {exc}"
    kept = {name: values[name] for name in outputs if name in values}
    return tuple(index), status, _one_line(message), kept


def create_store(sweep, path):
    """Write the empty store of a sweep: coordinates, outputs at their fill values, status −1.

    The store is written under a temporary name beside ``path`` and renamed to it, so that
    an interruption while it is made leaves no store (a half-made one would read its
    unwritten chunks as finished points).
    """
    import xarray as xr

    from .registry import output_types

    types = output_types(sweep.analysis)
    dims, shape = sweep.dims, sweep.shape
    coords = {}
    for k, axis in enumerate(sweep.axes):
        coords[axis.path] = ((axis.path,) if sweep.combine == "product" or k == 0 else dims, axis.coordinate())
    variables = {}
    for name in sweep.outputs:
        kind = types[name]
        variables[name] = (dims, np.full(shape, FILL[kind], dtype=DTYPES[kind]))
    variables["status"] = (dims, np.full(shape, EXIT_PENDING, dtype=np.int16))
    variables["message"] = (dims, np.full(shape, "", dtype=object))
    ds = xr.Dataset(variables, coords=coords, attrs={SWEEP_ATTR: sweep.to_json(), "title": sweep.title,
                                                      "analysis": sweep.analysis})  # fmt: skip
    encoding = {name: {"chunks": (1,) * len(dims)} for name in variables}
    # Made beside its place and renamed into it: a store is whole or absent, never half made.
    path = Path(path)
    temporary = path.parent / f".{path.name}.{os.getpid()}.creating"
    shutil.rmtree(temporary, ignore_errors=True)
    ds.to_zarr(str(temporary), mode="w", encoding=encoding, zarr_format=2, consolidated=True)
    os.rename(temporary, path)


def open_store(sweep, path):
    """The store of a sweep, made if it does not exist; a store of another sweep is refused.

    Returns
    -------
    zarr.Group
        Opened for writing.
    """
    import zarr

    path = Path(path)
    if path.exists():
        try:
            group = zarr.open_group(str(path), mode="r+", zarr_format=2)
            made_for = group.attrs.get(SWEEP_ATTR)
        except Exception:  # not a zarr group at all
            raise CaseError("--out", f"{str(path)!r} exists and is not a sweep's store") from None
        if made_for != sweep.to_json():
            raise CaseError("--out", f"{str(path)!r} holds another sweep: remove it or write elsewhere")
        return group
    create_store(sweep, str(path))
    return zarr.open_group(str(path), mode="r+", zarr_format=2)


def pending_points(sweep, group):
    """The indices of the points not yet run (status −1), in C order."""
    status = np.asarray(group["status"][...])
    return [index for index in sweep.indices() if status[index] == EXIT_PENDING]


class _Store:
    """A store's arrays, each opened once (a lookup in the group reads its metadata from disk)."""

    def __init__(self, group, sweep):
        self.outputs = {name: group[name] for name in sweep.outputs}
        self.message, self.status = group["message"], group["status"]

    def write(self, result):
        """One finished point: its outputs, its message, and its status last."""
        index, status, message, values = result
        for name, array in self.outputs.items():
            if name in values:
                array[index] = values[name]
        self.message[index] = message
        self.status[index] = status


def local_cluster(workers=None):
    """A LocalCluster of worker processes, one thread each (the module's docstring says why).

    Its scheduler sends a worker one task per thread (``worker-saturation`` 1.0, where
    Dask's default 1.1 gives a one-thread worker ⌈1.1⌉ = 2: a point queued behind a
    running one while another worker may fall idle at the end of the sweep).

    Parameters
    ----------
    workers : int, optional
        Default :func:`siloheap.threads.available_cores`.
    """
    import dask
    from distributed import LocalCluster

    from ..threads import available_cores

    n = available_cores() if workers is None else int(workers)
    with dask.config.set({"distributed.scheduler.worker-saturation": WORKER_SATURATION, **WORKER_CONFIG}):
        return LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None, env=dict(WORKER_ENV)
        )


def _progress_bar(total, done, enabled):
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="point", desc="sweep", disable=not enabled, file=sys.stderr,
                dynamic_ncols=True)  # fmt: skip


def store_path(sweep_file, out=None):
    """The store of a sweep: ``out``, or the sweep file's name with ``.zarr``.

    Raises
    ------
    CaseError
        When the name does not end in ``.zarr`` or its directory does not exist or cannot
        be written.
    """
    path = Path(out) if out else Path(sweep_file).with_suffix(".zarr")
    if path.suffix != ".zarr":
        raise CaseError("--out", f"must end in .zarr (got {str(path)!r})")
    directory = path.parent
    if not directory.is_dir():
        raise CaseError("--out", f"the directory {str(directory)!r} does not exist")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise CaseError("--out", f"cannot write in {str(directory)!r}")
    return path


def require_engines():
    """Refuse, with one line, a sweep where Dask, xarray or zarr is not installed."""
    import importlib.util

    for module in ENGINES:
        if importlib.util.find_spec(module) is None:
            raise CaseError("sweep", f"needs {module}, which is not installed: pip install 'siloheap[sweep]'")


def run_sweep(sweep, store, scheduler=None, workers=None, progress=None):
    """Run every point of a sweep not yet in its store, writing each as it finishes.

    Parameters
    ----------
    sweep : siloheap.analyses.sweepfile.Sweep
    store : path
        The zarr store (made if absent; resumed if it holds the same sweep).
    scheduler : str, optional
        ``"serial"`` (in this process), an address of a running Dask scheduler, or None
        for a LocalCluster.
    workers : int, optional
        Processes of the LocalCluster (default: the cores this process may use).
    progress : bool, optional
        A progress bar with the ETA on standard error (default: when it is a terminal).

    Returns
    -------
    siloheap.outputs.SweepSummary
    """
    require_engines()
    if progress is None:
        progress = sys.stderr is not None and sys.stderr.isatty()
    if scheduler == "local":
        scheduler = None
    elif workers is not None:
        raise CaseError("--workers", "sizes a LocalCluster: only with --scheduler local")
    # A new store's every point is to run: its LocalCluster starts (worker processes spawned,
    # importing Dask) while this process imports xarray and zarr and makes the store.
    starting = _start_cluster(workers) if scheduler is None and not Path(store).exists() else None
    bar = None
    try:
        group = open_store(sweep, store)
        todo = pending_points(sweep, group)
        bar = _progress_bar(sweep.size, sweep.size - len(todo), progress)
        payloads = [(index, sweep.case_at(index), sweep.analysis, sweep.options, sweep.outputs) for index in todo]
        if scheduler == "serial":
            used, n = "serial", 1
            writer = _Store(group, sweep)
            for payload in payloads:
                writer.write(run_point(*payload))
                bar.update(1)
        else:
            cluster, starting = (starting.result() if starting is not None else None), None
            used, n = _run_dask(_Store(group, sweep), payloads, scheduler, workers, bar, cluster)
    finally:
        if starting is not None:  # interrupted, or the store refused, before the cluster was taken
            _close_started(starting)
        if bar is not None:
            bar.close()
        _consolidate(store)
    status = np.asarray(group["status"][...])
    return SweepSummary(
        points=sweep.size,
        skipped=sweep.size - len(todo),
        run=len(todo),
        failed=int(np.count_nonzero((status != EXIT_OK) & (status != EXIT_PENDING))),
        store=str(store),
        scheduler=used,
        workers=n,
    )


def _start_cluster(workers):
    """A LocalCluster starting in a thread of its own: a future of it."""
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="siloheap-cluster")
    future = pool.submit(local_cluster, workers)
    pool.shutdown(wait=False)  # the start goes on; the thread ends with it
    return future


def _close_started(starting):
    """Close a cluster started for a sweep that did not take it (waiting for its start to end)."""
    try:
        starting.result().close()
    except Exception:  # it failed to start: nothing to close
        pass


def _run_dask(writer, payloads, scheduler, workers, bar, cluster=None):
    """The points on a Dask cluster, as many in flight as the cluster has threads.

    A point is submitted when a thread is free for it (before the finished one is written),
    so that no point waits in a worker's queue behind another while a worker is idle, on
    any cluster whatever its scheduler's settings; an interruption loses only the points
    running.
    """
    from distributed import Client, as_completed

    if scheduler is None:
        cluster = local_cluster(workers) if cluster is None else cluster
        try:
            client = Client(cluster)
        except BaseException:
            cluster.close()
            raise
        used = "LocalCluster"
    else:
        try:
            client = Client(scheduler, timeout=30)
        except (OSError, TimeoutError) as exc:
            raise CaseError("--scheduler", f"no Dask scheduler answers at {scheduler!r}: {exc}") from None
        used = scheduler
    try:
        waiting, where, running = iter(payloads), {}, as_completed()

        def fill():
            """Submit points until every thread of the cluster (as it is now) has one; its workers."""
            threads = client.nthreads()
            while running.count() < max(sum(threads.values()), 1):
                payload = next(waiting, None)
                if payload is None:
                    break
                future = client.submit(run_point, *payload, pure=False)
                where[future.key] = payload[0]
                running.add(future)
            return len(threads)

        n = fill()
        for future in running:
            n = max(n, fill())  # the freed thread's next point, before this one is written
            try:
                result = future.result()
            except Exception as exc:  # the worker running it died each time (distributed's allowed-failures)
                result = (where[future.key], EXIT_WORKER_LOST, _one_line(f"the worker running it died: {exc}"), {})
            writer.write(result)
            bar.update(1)
        return used, n
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _consolidate(store):
    """Refresh the store's consolidated metadata (xarray opens it in one read)."""
    import zarr

    try:
        zarr.consolidate_metadata(str(store), zarr_format=2)
    except Exception:  # a store that could not be made: nothing to refresh
        pass
