"""Sweeps: many cases at once, on Dask or in this process, into a zarr store (docs/sweeps.md).

The points are 1D silos whose similarity solution is exact (docs/method.md §3): Ω = (0, L),
F(x) = ∫_0^x f, G(x) = (x/L)F(L) − F(x), V = F(L)/(γαL) + |G|/(αβ),
U' = αG/(βF(L)/(γL) + |G|), and c = F(L)/L. Every sweep is checked against those formulas,
and the three ways of running one (serial, a LocalCluster, an external cluster started with
the ``dask scheduler`` / ``dask worker`` commands on 127.0.0.1) against each other.
"""

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

xr = pytest.importorskip("xarray")
pytest.importorskip("zarr")
pytest.importorskip("distributed")

from siloheap.analyses.sweep import run_sweep  # noqa: E402
from siloheap.analyses.sweepfile import load_sweep, sweep_from_dict  # noqa: E402
from siloheap.errors import EXIT_BAD_INPUT, EXIT_OK, EXIT_PENDING, CaseError  # noqa: E402
from siloheap.interfaces.cli import main  # noqa: E402
from siloheap.problem.material import Material  # noqa: E402
from siloheap.problem.sources import Box, Source  # noqa: E402
from siloheap.solutions.exact import similarity_1d  # noqa: E402

BASE_TOML = """\
[silo]
shape = "interval"
length = 1.0

[[source]]
kind = "box"
lower = [0.45]
upper = [0.55]
intensity = 0.1

[grid]
h = 0.1
"""
#: The smallest sweep file of issue 21, as written there.
SMALLEST = """\
case = "base.toml"                 # path relative to the sweep file
analysis = "similarity"
outputs = ["c", "max_U"]
[axes]
"source[0].intensity" = [0.1, 0.2, 0.4]
"material.alpha" = [0.6, 0.8, 1.0]
"""
#: Seconds an external cluster may take to start (its processes import dask and siloheap).
CLUSTER_START = 60


def _base(h=0.1, lower=0.45, upper=0.55):
    return {
        "silo": {"shape": "interval", "length": 1.0},
        "source": [{"kind": "box", "lower": [lower], "upper": [upper], "intensity": 0.1}],
        "grid": {"h": h},
    }


def _exact_max_U(intensity, alpha, beta=1.0, gamma=1.0, lower=0.45, upper=0.55, h=0.1):
    """max U of the exact 1D solution at the nodes of spacing h."""
    x = np.linspace(0.0, 1.0, round(1 / h) + 1)
    source = Source([Box([lower], [upper], intensity)])
    U, _, c = similarity_1d(source, 1.0, Material(alpha=alpha, beta=beta, gamma=gamma), x)
    return float(U.max()), c


def _fifty_points():
    """5 intensities × 5 slopes × 2 mobilities of the 1D box, h = 0.1: 50 exact solutions."""
    return sweep_from_dict({
        "case": _base(),
        "analysis": "similarity",
        "options": {"method": "exact"},
        "outputs": ["c", "max_U", "min_V", "max_V"],
        "axes": {
            "source[0].intensity": {"start": 0.1, "stop": 0.5, "num": 5},
            "material.alpha": [0.5, 0.75, 1.0, 1.5, 2.0],
            "material.beta": [0.5, 2.0],
        },
    })  # fmt: skip


@pytest.fixture(scope="module")
def serial_store(tmp_path_factory):
    """The 50-point sweep run in this process: the reference of the other two ways."""
    store = tmp_path_factory.mktemp("serial") / "serial.zarr"
    summary = run_sweep(_fifty_points(), store, scheduler="serial")
    assert (summary.points, summary.run, summary.failed) == (50, 50, 0)
    return xr.open_zarr(store).load()


def test_the_serial_sweep_matches_the_exact_solutions(serial_store):
    """Each of the 50 points against the exact 1D solution: c = F(L)/L = 0.1 f, max U at the nodes.

    V = c/(γα) + |G|/(αβ) has its minimum c/(γα) at the walls (G = 0 there).
    """
    ds = serial_store
    assert dict(ds.sizes) == {"source[0].intensity": 5, "material.alpha": 5, "material.beta": 2}
    assert np.all(ds["status"].values == EXIT_OK)
    assert np.all(ds["message"].values == "")
    for f in ds["source[0].intensity"].values:
        for a in ds["material.alpha"].values:
            for b in ds["material.beta"].values:
                point = ds.sel({"source[0].intensity": f, "material.alpha": a, "material.beta": b})
                max_U, c = _exact_max_U(f, a, beta=b)
                assert float(point["c"]) == pytest.approx(0.1 * f, rel=1e-12)
                assert float(point["max_U"]) == pytest.approx(max_U, rel=1e-12)
                assert float(point["min_V"]) == pytest.approx(c / a, rel=1e-12)
    # the shape does not depend on the intensity (docs/method.md §2): max U is the same along it
    spread = ds["max_U"].max("source[0].intensity") - ds["max_U"].min("source[0].intensity")
    assert float(spread.max()) < 1e-12


def test_a_local_cluster_gives_the_serial_store(serial_store, tmp_path):
    """The same 50 points on a LocalCluster of two worker processes: the store is identical."""
    store = tmp_path / "local.zarr"
    summary = run_sweep(_fifty_points(), store, scheduler="local", workers=2)
    assert summary.scheduler == "LocalCluster" and summary.workers == 2
    assert xr.open_zarr(store).load().identical(serial_store)


def _dask_command():
    command = Path(sys.executable).parent / "dask"
    if not command.exists():
        pytest.skip("the dask command is not installed beside this Python")
    return str(command)


def _stop(process):
    """End a process group started here: SIGTERM, then SIGKILL after 10 s."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)


@contextlib.contextmanager
def _external_cluster(tmp_path, workers=2):
    """``dask scheduler`` and ``dask worker`` on 127.0.0.1, bounded in time, killed on the way out; yields the address."""
    dask = _dask_command()
    address_file = tmp_path / "scheduler.json"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "start_new_session": True}
    scheduler = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
         "--scheduler-file", str(address_file)], **quiet,
    )  # fmt: skip
    worker = None
    try:
        deadline = time.monotonic() + CLUSTER_START
        while not address_file.exists() or not address_file.read_text().strip():
            assert time.monotonic() < deadline, "the scheduler did not start"
            assert scheduler.poll() is None, "the scheduler exited"
            time.sleep(0.1)
        address = json.loads(address_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen(
            [dask, "worker", address, "--nthreads", "1", "--nworkers", str(workers), "--host", "127.0.0.1",
             "--no-dashboard"], **quiet,
        )  # fmt: skip
        from distributed import Client

        with Client(address, timeout=CLUSTER_START) as client:
            client.wait_for_workers(workers, timeout=CLUSTER_START)
        yield address
    finally:
        for process in (worker, scheduler):
            if process is not None:
                _stop(process)


def test_an_external_cluster_gives_the_serial_store(serial_store, tmp_path):
    """``dask scheduler`` and ``dask worker`` started on 127.0.0.1: the 50 points give the serial store.

    The cluster is two processes bounded in time and killed at the end; nothing leaves
    the loopback interface.
    """
    with _external_cluster(tmp_path) as address:
        store = tmp_path / "external.zarr"
        summary = run_sweep(_fifty_points(), store, scheduler=address)
        assert summary.scheduler == address and summary.workers == 2
        assert xr.open_zarr(store).load().identical(serial_store)


@pytest.mark.slow
def test_kill_9_of_a_worker_loses_no_point(tmp_path):
    """A worker killed (SIGKILL) in mid-sweep: its nanny starts another, Dask runs its point again,
    and the store equals the serial one (the square's 16 FE solutions of the resume test).

    Slow: 20–36 s on a shared 2-core machine (a serial run, a cluster's start, the sweep).
    """
    from distributed import Client

    sweep = load_sweep(_slow_sweep(tmp_path))
    reference = tmp_path / "serial.zarr"
    run_sweep(sweep, reference, scheduler="serial")
    with _external_cluster(tmp_path) as address:
        with Client(address, timeout=CLUSTER_START) as client:
            victim = sorted(client.run(os.getpid).values())[0]
        store = tmp_path / "cluster.zarr"

        done_at_kill = []

        def kill_when_running():
            deadline = time.monotonic() + CLUSTER_START
            while time.monotonic() < deadline:
                status = _statuses(store)
                if status is not None and np.count_nonzero(status != EXIT_PENDING) >= 2:
                    os.kill(victim, signal.SIGKILL)
                    done_at_kill.append(int(np.count_nonzero(status != EXIT_PENDING)))
                    return
                time.sleep(0.01)

        killer = threading.Thread(target=kill_when_running)
        killer.start()
        summary = run_sweep(sweep, store, scheduler=address)
        killer.join()
    assert done_at_kill and done_at_kill[0] < 16  # killed in mid-sweep
    assert summary.failed == 0
    assert xr.open_zarr(store).load().identical(xr.open_zarr(reference).load())


def test_the_smallest_sweep_file_works_as_written(tmp_path):
    """The issue's smallest sweep file (a base case by path; the finite elements, the default).

    The box's edges 0.45 and 0.55 fall inside elements of h = 0.1, so the finite-element U
    is first order at the nodes (second order needs the jumps on nodes, docs/method.md §4):
    within h · max U of the exact one (measured 1.3 % of max U at α = 0.6); c is exactly
    0.1 f. The store's dimensions are the axes' key paths, its coordinates their values.
    """
    (tmp_path / "base.toml").write_text(BASE_TOML)
    (tmp_path / "sweep.toml").write_text(SMALLEST)
    store = tmp_path / "store.zarr"
    code = main(["sweep", str(tmp_path / "sweep.toml"), "--out", str(store), "--scheduler", "serial", "--json"])
    assert code == 0
    ds = xr.open_zarr(store).load()
    assert ds["c"].dims == ("source[0].intensity", "material.alpha")
    assert ds["source[0].intensity"].values.tolist() == [0.1, 0.2, 0.4]
    assert ds["material.alpha"].values.tolist() == [0.6, 0.8, 1.0]
    assert set(ds.data_vars) == {"c", "max_U", "status", "message"}
    assert np.all(ds["status"].values == EXIT_OK)
    for f in (0.1, 0.2, 0.4):
        for a in (0.6, 0.8, 1.0):
            point = ds.sel({"source[0].intensity": f, "material.alpha": a})
            max_U, c = _exact_max_U(f, a)
            assert float(point["c"]) == pytest.approx(c, rel=1e-12)
            assert abs(float(point["max_U"]) - max_U) < 0.1 * max_U


def test_a_failing_point_is_recorded_and_the_sweep_goes_on(tmp_path):
    """A negative intensity and an h that does not divide the silo are bad input (status 2, one line).

    The others are the exact solutions (c = 0.1 f) on their grids.
    """
    sweep = sweep_from_dict({
        "case": _base(), "analysis": "similarity", "options": {"method": "exact"}, "outputs": ["c", "max_U"],
        "axes": {"source[0].intensity": [0.1, -0.1, 0.2], "grid.h": [0.1, 0.3, 0.05]},
    })  # fmt: skip
    store = tmp_path / "fail.zarr"
    summary = run_sweep(sweep, store, scheduler="serial")
    ds = xr.open_zarr(store).load()
    status = ds["status"].values
    bad = np.zeros((3, 3), bool)
    bad[1, :] = True  # the negative intensity
    bad[:, 1] = True  # h = 0.3
    assert np.all(status[bad] == EXIT_BAD_INPUT) and np.all(status[~bad] == EXIT_OK)
    assert summary.failed == int(bad.sum()) == 5
    messages = ds["message"].values
    assert all("\n" not in m and m for m in messages[bad])
    assert "intensity" in messages[1, 0] and "grid.h" in messages[0, 1]
    assert np.all(np.isnan(ds["c"].values[bad]))
    for i, f in ((0, 0.1), (2, 0.2)):
        for j, h in ((0, 0.1), (2, 0.05)):
            assert ds["c"].values[i, j] == pytest.approx(0.1 * f, rel=1e-12)
            assert ds["max_U"].values[i, j] == pytest.approx(_exact_max_U(f, 1.0, h=h)[0], rel=1e-12)


def test_a_vector_axis_and_zipped_axes(tmp_path):
    """Boxes mirrored about x = 1/2 have mirrored exact solutions: the same max U and c.

    ``source[0].lower`` and ``source[0].upper`` zipped move the box; their coordinates
    are the lists as JSON text, along the first axis' dimension.
    """
    sweep = sweep_from_dict({
        "case": _base(), "analysis": "similarity", "options": {"method": "exact"}, "outputs": ["c", "max_U"],
        "combine": "zip",
        "axes": {"source[0].lower": [[0.1], [0.3], [0.6], [0.8]], "source[0].upper": [[0.2], [0.4], [0.7], [0.9]]},
    })  # fmt: skip
    store = tmp_path / "zip.zarr"
    run_sweep(sweep, store, scheduler="serial")
    ds = xr.open_zarr(store).load()
    assert ds["max_U"].dims == ("source[0].lower",)
    assert ds["source[0].upper"].values.tolist() == ["[0.2]", "[0.4]", "[0.7]", "[0.9]"]
    max_U = ds["max_U"].values
    assert max_U[0] == pytest.approx(max_U[3], rel=1e-12) and max_U[1] == pytest.approx(max_U[2], rel=1e-12)
    assert max_U[0] == pytest.approx(_exact_max_U(0.1, 1.0, lower=0.1, upper=0.2)[0], rel=1e-12)
    assert np.allclose(ds["c"].values, 0.01, rtol=1e-12)


def _slow_sweep(tmp_path):
    """16 true finite-element solutions on the unit square, h = 0.025 (a quarter of a second each)."""
    (tmp_path / "square.toml").write_text(
        '[silo]\nshape = "rectangle"\nsize = [1.0, 1.0]\n'
        '[[source]]\nkind = "ball"\ncenter = [0.5, 0.5]\nradius = 0.1\nintensity = 1.0\n[grid]\nh = 0.025\n'
    )
    (tmp_path / "slow.toml").write_text(
        'case = "square.toml"\nanalysis = "similarity"\noutputs = ["c", "max_U", "max_V", "newton_iterations"]\n'
        '[axes]\n"material.alpha" = [0.6, 0.8, 1.0, 1.2]\n"source[0].intensity" = { start = 1, stop = 4, num = 4 }\n'
    )
    return tmp_path / "slow.toml"


def _statuses(store):
    import zarr

    try:
        return np.asarray(zarr.open_group(str(store), mode="r", zarr_format=2)["status"][...])
    except Exception:  # not made yet
        return None


def test_kill_9_then_resume_gives_the_uninterrupted_store(tmp_path):
    """``kill -9`` of a running sweep loses only the running point; the same command finishes it.

    The resumed store equals an uninterrupted run's. Its points are the square's true
    similarity solutions: U does not change when f is multiplied by λ and V, c are
    multiplied by λ (docs/method.md §2), so max U is constant along the intensity and
    c/f too.
    """
    sweep_file = _slow_sweep(tmp_path)
    command = [sys.executable, "-m", "siloheap.interfaces.cli", "sweep", str(sweep_file), "--scheduler", "serial"]
    store = tmp_path / "killed.zarr"
    process = subprocess.Popen([*command, "--out", str(store)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + CLUSTER_START
        while True:
            status = _statuses(store)
            if status is not None and np.count_nonzero(status != EXIT_PENDING) >= 2:
                break
            assert process.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.01)
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    done = np.count_nonzero(_statuses(store) != EXIT_PENDING)
    assert 2 <= done < 16
    assert subprocess.run([*command, "--out", str(store), "--json"], capture_output=True, timeout=120).returncode == 0
    reference = tmp_path / "whole.zarr"
    assert subprocess.run([*command, "--out", str(reference)], capture_output=True, timeout=120).returncode == 0
    resumed, whole = xr.open_zarr(store).load(), xr.open_zarr(reference).load()
    assert resumed.identical(whole)
    assert np.all(whole["status"].values == EXIT_OK)
    intensity = whole["source[0].intensity"].values
    max_U, c, max_V = (whole[name].values for name in ("max_U", "c", "max_V"))
    assert np.allclose(max_U, max_U[:, :1], rtol=1e-9)
    assert np.allclose(c / intensity, c[:1, :1] / intensity[0], rtol=1e-12)
    assert np.allclose(max_V / intensity, max_V[:, :1] / intensity[0], rtol=1e-9)


def test_a_store_of_another_sweep_is_refused(tmp_path):
    """Resuming into a store made for other axes would mix two sweeps: refused, store untouched."""
    store = tmp_path / "a.zarr"
    run_sweep(sweep_from_dict({"case": _base(), "analysis": "similarity", "options": {"method": "exact"},
                               "outputs": ["c"], "axes": {"material.alpha": [1.0, 2.0]}}), store, scheduler="serial")
    other = sweep_from_dict({"case": _base(), "analysis": "similarity", "options": {"method": "exact"},
                             "outputs": ["c"], "axes": {"material.alpha": [1.0, 3.0]}})
    with pytest.raises(CaseError, match="another sweep"):
        run_sweep(other, store, scheduler="serial")
    assert xr.open_zarr(store).load()["material.alpha"].values.tolist() == [1.0, 2.0]


@pytest.mark.parametrize(
    "text, key",
    [
        ('case = "base.toml"\nanalysis = "similarity"\noutputs = ["c"]\n[axes]\n"material.alpha" = [1]\nextra = 1\n',
         "axes.extra"),
        ('case = "base.toml"\nanalysis = "nonsense"\noutputs = ["c"]\n[axes]\n"material.alpha" = [1]\n', "analysis"),
        ('case = "base.toml"\nanalysis = "similarity"\noutputs = ["sigma"]\n[axes]\n"material.alpha" = [1]\n',
         "outputs"),
        ('case = "base.toml"\nanalysis = "similarity"\noutputs = ["c"]\n[axes]\n"source[3].intensity" = [1]\n',
         "axes.source[3].intensity"),
        ('case = "base.toml"\nanalysis = "similarity"\noutputs = ["c"]\n[axes]\n"material.alpha" = {start = 1}\n',
         "axes.material.alpha.stop"),
        ('case = "missing.toml"\nanalysis = "similarity"\noutputs = ["c"]\n[axes]\n"material.alpha" = [1]\n',
         "case"),
    ],
)
def test_a_bad_sweep_file_is_refused_with_one_line(tmp_path, capsys, text, key):
    """Bad sweep files exit 2 before any point runs, with one line naming the key."""
    (tmp_path / "base.toml").write_text(BASE_TOML)
    (tmp_path / "bad.toml").write_text(text)
    assert main(["sweep", str(tmp_path / "bad.toml"), "--scheduler", "serial"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and key in err
    assert not (tmp_path / "bad.zarr").exists()


def test_ranges_give_their_values(tmp_path):
    """``{start, stop, num}`` is linspace with both ends, ``scale = "log"`` geomspace, ``step`` an arithmetic run."""
    (tmp_path / "base.toml").write_text(BASE_TOML)
    (tmp_path / "r.toml").write_text(
        'case = "base.toml"\nanalysis = "similarity"\noutputs = ["c"]\n[axes]\n'
        '"material.alpha" = { start = 0.5, stop = 1.5, num = 5 }\n'
        '"material.beta" = { start = 0.1, stop = 10, num = 3, scale = "log" }\n'
        '"material.gamma" = { start = 1, stop = 2, step = 0.25 }\n'
    )
    sweep = load_sweep(tmp_path / "r.toml")
    assert [a.values for a in sweep.axes] == [
        tuple(np.linspace(0.5, 1.5, 5)), tuple(np.geomspace(0.1, 10, 3)), (1.0, 1.25, 1.5, 1.75, 2.0)
    ]
    assert sweep.size == 75 and sweep.dims == ("material.alpha", "material.beta", "material.gamma")


def test_the_c_star_map_is_the_stability_scan(tmp_path):
    """The c* map's sweep of the stability analysis gives, at each α, the σ(c) of the scan.

    σ(c) of the scheme at its similarity state (docs/stability.md §3) computed per point
    (the state solved at each intensity) equals the scan's (the state scaled, J re-formed),
    and so does c*, the linear interpolant's root. The model is invariant under u → αu,
    v → αv, t → t/α, f → α²f, and so is the scheme on a fixed grid: σ(α, α²f) = α σ(1, f),
    ω likewise (intensities doubling, α = 0.5, 1, 2: four steps of f per factor 4 of α²).
    """
    pytest.importorskip("matplotlib")
    from siloheap.interfaces.figure_sweep import figure_c_star_map
    from siloheap.problem.case import Case
    from siloheap.stability.scan import scan

    paths = figure_c_star_map(tmp_path, quick=True)
    assert [p.name for p in paths] == ["fig_c_star_map.png", "c_star_map.json"]
    ds = xr.open_zarr(tmp_path / "c_star_map.zarr").load()
    assert np.all(ds["status"].values == EXIT_OK)
    numbers = json.loads((tmp_path / "c_star_map.json").read_text())
    for i, alpha in enumerate(ds["material.alpha"].values):
        data = {
            "silo": {"shape": "rectangle", "size": [1.0, 1.0]}, "material": {"alpha": float(alpha)},
            "source": [{"kind": "ball", "center": [0.5, 0.5], "radius": 0.1, "intensity": 1.0}],
            "grid": {"h": 0.1},
        }  # fmt: skip
        table = scan(Case.from_dict(data), cs=ds["c"].values[i], refine=False)
        sigma = [row["sigma"] for row in table["rows"]]
        assert np.allclose(ds["sigma"].values[i], sigma, rtol=1e-6, atol=1e-8)
        expected = table["c_star"]
        assert (numbers["c_star"][i] is None) == (expected is None)
        if expected is not None:
            assert numbers["c_star"][i] == pytest.approx(expected, rel=1e-6)
    assert ds["material.alpha"].values.tolist() == [0.5, 1.0, 2.0]
    assert np.allclose(ds["source[0].intensity"].values, [1.0, 2.0, 4.0, 8.0, 16.0], rtol=1e-14)
    for name in ("sigma", "omega"):
        value = ds[name].values
        assert np.allclose(value[2, 2:] / 2.0, value[1, :3], rtol=1e-9, atol=1e-12)
        assert np.allclose(value[1, 2:] / 1.0, 2.0 * value[0, :3], rtol=1e-9, atol=1e-12)


#: A bay open at both ends under a uniform rain (docs/open-edges.md §4): u = α min(x, 1 − x),
#: v = f₀|x − 1/2|/(βα), every grain leaving through the ends.
OPEN_TOML = """\
[silo]
shape = "interval"
length = 1.0
[boundary]
open = ["left", "right"]
[material]
alpha = {alpha!r}
[[source]]
kind = "uniform"
intensity = {intensity!r}
[grid]
h = 0.1
[evolution]
backend = "numpy"
tol = 1e-4
"""


def _steady_json(tmp_path, capsys, method, intensity, alpha):
    path = tmp_path / f"open-{method}-{intensity}-{alpha}.toml"
    path.write_text(OPEN_TOML.format(intensity=float(intensity), alpha=float(alpha)))
    assert main(["steady", str(path), "--method", method, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("method", ["exact", "evolve"])
def test_the_steady_analysis_is_siloheap_steady_at_every_point(tmp_path, capsys, method):
    """A sweep of ``steady`` over the rain's intensity and α: each point is ``siloheap steady --json``'s.

    The exact state (docs/open-edges.md §4) u = α min(x, 1 − x), v = f₀|x − 1/2|/(βα) is piecewise
    linear with its kinks on nodes, so the nodal volumes integrate it exactly: stored =
    α/4 + f₀/(4βα), max height α/2, outflow = poured = f₀. The evolution's outflow balances
    the rain: poured − stored − outflow = 0 to round-off (its mass_error).
    """
    intensities, alphas = [0.5, 2.0], [0.5, 1.0]
    base = tomllib.loads(OPEN_TOML.format(intensity=1.0, alpha=1.0))
    sweep = sweep_from_dict({
        "case": base, "analysis": "steady", "options": {"method": method},
        "outputs": ["method", "converged", "poured", "stored", "outflow", "max_height", "mass_error", "t_stop",
                    "steps"],
        "axes": {"source[0].intensity": intensities, "material.alpha": alphas},
    })  # fmt: skip
    store = tmp_path / "steady.zarr"
    assert run_sweep(sweep, store, scheduler="serial").failed == 0
    ds = xr.open_zarr(store).load()
    assert np.all(ds["status"].values == EXIT_OK)
    for i, f in enumerate(intensities):
        for j, a in enumerate(alphas):
            point = {name: ds[name].values[i, j] for name in sweep.outputs}
            command = _steady_json(tmp_path, capsys, method, f, a)
            for name in ("poured", "stored", "outflow", "max_height", "mass_error"):
                assert point[name] == command[name], name
            assert point["method"] == command["method"] == method and point["converged"] == command["converged"]
            if method == "exact":
                assert np.isnan(point["t_stop"]) and point["steps"] == -1 and command["t"] is None
                assert point["stored"] == pytest.approx(a / 4 + f / (4 * a), rel=1e-12)
                assert point["max_height"] == pytest.approx(a / 2, rel=1e-14)
                assert point["outflow"] == pytest.approx(f, rel=1e-12)
                assert point["poured"] == pytest.approx(f, rel=1e-12)
            else:
                assert (point["t_stop"], point["steps"]) == (command["t"], command["steps"])
                assert abs(point["poured"] - point["stored"] - point["outflow"]) <= 1e-12 * point["poured"]


def test_the_steady_analysis_refuses_what_steady_refuses(tmp_path):
    """A closed silo has no steady state, an unknown option is not the evolution's: bad input (status 2)."""
    base = tomllib.loads(OPEN_TOML.format(intensity=1.0, alpha=1.0))
    closed = {k: v for k, v in base.items() if k != "boundary"}
    for case, options, key in ((closed, {}, "boundary"), (base, {"nonsense": 1}, "options.nonsense")):
        sweep = sweep_from_dict({"case": case, "analysis": "steady", "options": options, "outputs": ["stored"],
                                 "axes": {"source[0].intensity": [1.0]}})  # fmt: skip
        store = tmp_path / f"{key}.zarr"
        run_sweep(sweep, store, scheduler="serial")
        ds = xr.open_zarr(store).load()
        assert ds["status"].values.tolist() == [EXIT_BAD_INPUT]
        assert ds["message"].values[0].startswith(f"{key}:")


def test_import_siloheap_loads_no_dask_xarray_or_zarr():
    """``import siloheap`` stays light: the sweep's engines are imported when a sweep runs."""
    code = "import sys, siloheap; print(sorted(m for m in ('dask', 'distributed', 'xarray', 'zarr') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.slow
def test_a_store_that_cannot_be_made_leaves_no_cluster_behind(tmp_path):
    """A LocalCluster starts beside the store's making; when the store cannot be made the error is
    the store's and the cluster's worker processes are gone when run_sweep returns.

    Slow: a LocalCluster's start, 8–20 s on a shared 2-core machine.
    """
    import psutil

    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    sweep = sweep_from_dict({"case": _base(), "analysis": "similarity", "options": {"method": "exact"},
                             "outputs": ["c"], "axes": {"material.alpha": [1.0, 2.0]}})  # fmt: skip
    before = {p.pid for p in psutil.Process().children(recursive=True)}
    with pytest.raises(OSError):
        run_sweep(sweep, blocker / "store.zarr", scheduler="local", workers=2)
    def workers():
        """Processes started here by multiprocessing's spawn (not its resource tracker, which stays)."""
        found = []
        for p in psutil.Process().children(recursive=True):
            try:
                if p.pid not in before and "spawn_main" in " ".join(p.cmdline()):
                    found.append(p)
            except psutil.NoSuchProcess:
                pass
        return found

    _, alive = psutil.wait_procs(workers(), timeout=10)
    assert alive == []
