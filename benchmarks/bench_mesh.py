"""Benchmark of the mesh evolution's step: what a mesh node update costs in grid node updates, against a
trivial stencil that moves the same data.

    python benchmarks/bench_mesh.py [--sizes 1e5 1e6] [--seconds 2] [--busy]

Measured in one run, on this machine, at about 10⁵ and 10⁶ nodes of the unit disk, on a smooth heap
(u = 0.5 (1 − r) with 1 % noise, v = 0.1 ± 10 %, the central ball's source):

* ``mesh``: the compiled median-dual step (:mod:`siloheap.evolution.mesh.kernels`) on Triangle's mesh
  (``mesh_silo``), as the stepper runs it: u, v, f gathered into the layout's reverse Cuthill–McKee
  order (:mod:`siloheap.evolution.mesh.layout`), u⁺ and v⁺ written back at the mesh's indices; and the
  same step with the layout in Triangle's own node order and in a Morton (Z-order) curve's;
* ``same streams``: a trivial stencil that reads every array the ring step reads — u, v, f, 1/|C|, |C|
  and the rings (neighbour, T, 1/length, c, 1/(1 − c²)) with the gathers u[j], v[j] — and writes u and
  v, with one multiply-add per value: the cost of the data movement alone on this footprint;
* ``grid``: the Cartesian kernel (:mod:`siloheap.evolution.grid.kernels`) on the masked grid of the same disk
  with about as many active nodes.

Each is timed serially (CPU time of the calling thread, best of repeated batches, so that other load on
the machine counts as little as it can) and with numba's threads (wall-clock time, best of batches). The
last line of each size is the issue's figure: how many grid node updates one mesh node update costs,
serial and on threads. With ``--busy`` the whole table is measured a second time beside one busy
background process, in the same run.
Expected run time: about 3 minutes with 10⁶ nodes (meshing and building the dual take most of it), twice
that with ``--busy``.
"""

import argparse
import math
import time

import numba
import numpy as np

import siloheap as sh
from siloheap.discretisations.dual import DualMesh
from siloheap.discretisations.grid import Grid
from siloheap.discretisations.mesh import mesh_silo
from siloheap.evolution.grid import kernels
from siloheap.evolution.mesh import kernels as mesh_kernels
from siloheap.evolution.mesh.kernels import DualArrays

#: Nodes per unit area of Triangle's mesh with mean edge h (measured on disks, 1.22–1.23): n ≈ DENSITY · |Ω| / h².
DENSITY = 1.22
ALPHA, BETA, GAMMA, DT = 1.0, 1.0, 1.0, 1e-4


@numba.njit(error_model="numpy")
def _same_streams_nodes(start, stop, u, v, f, arrays, dt, u_out, v_out):
    order, ptr, node, coef = arrays.ring_order, arrays.ring_ptr, arrays.ring_node, arrays.ring_coef
    volume, inv_volume = arrays.ring_volume, arrays.ring_inv_volume
    for m in range(start, stop):
        acc_u = 0.0
        acc_v = 0.0
        for s in range(ptr[m], ptr[m + 1]):
            j = node[s]
            acc_u += coef[s, 0] * u[j] + coef[s, 1] * coef[s, 3]
            acc_v += coef[s, 2] * v[j]
        i = order[m]
        u_out[i] = u[m] + dt * acc_u * volume[m]
        v_out[i] = v[m] + dt * (acc_v + f[m]) * inv_volume[m]


@numba.njit(error_model="numpy")
def same_streams_serial(u, v, f, arrays, dt, u_out, v_out):
    _same_streams_nodes(0, u.size, u, v, f, arrays, dt, u_out, v_out)


@numba.njit(parallel=True, error_model="numpy")
def same_streams_parallel(u, v, f, arrays, dt, u_out, v_out):
    n = u.size
    chunks = mesh_kernels.CHUNKS
    for c in numba.prange(chunks):
        _same_streams_nodes(c * n // chunks, (c + 1) * n // chunks, u, v, f, arrays, dt, u_out, v_out)


def morton_order(points, bits=16):
    """Indices sorting the points along a Z-order curve over their bounding box."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    q = ((points - lo) / (hi - lo).max() * (2**bits - 1)).astype(np.uint64)
    code = np.zeros(len(points), dtype=np.uint64)
    for b in range(bits):
        for axis in range(2):
            code |= ((q[:, axis] >> np.uint64(b)) & np.uint64(1)) << np.uint64(2 * b + axis)
    return np.argsort(code, kind="stable")


def heap(points, seed=0):
    """The benchmark state at the given nodes: u, v, f."""
    rng = np.random.default_rng(seed)
    r = np.linalg.norm(points, axis=1)
    u = 0.5 * (1.0 - r) * (1.0 + 0.01 * rng.random(len(r)))
    v = 0.1 * (1.0 + 0.1 * rng.random(len(r)))
    f = np.where(r < 0.3, 1.0, 0.0)
    return u, v, f


def rate(call, n, seconds, clock):
    """Node updates per second of call(): best of batches that double until `seconds` are spent."""
    call()
    best, spent, batch = np.inf, 0.0, 1
    while spent < seconds:
        start = clock()
        for _ in range(batch):
            call()
        elapsed = clock() - start
        spent += elapsed
        if elapsed > 0:
            best = min(best, elapsed / batch)
        batch = min(2 * batch, 64)
    return n / best


def mesh_rates(dual, seconds, order=None, streams=False):
    """Node updates per second of the compiled step with its layout in ``order`` (None: the stepper's)
    and, with ``streams``, of the same-streams stencil on that layout."""
    arrays = DualArrays.from_dual(dual, order=order)
    n = dual.n_nodes
    u, v, f = heap(dual.points)
    u1, v1, stats = np.empty(n), np.empty(n), np.empty(mesh_kernels.N_STATS)
    out = {}
    for label, kernel, clock in (
        ("serial", mesh_kernels._step_serial, time.thread_time),
        ("threads", mesh_kernels._step_parallel, time.perf_counter),
    ):
        out[label] = rate(lambda k=kernel: k(u, v, f, arrays, ALPHA, BETA, GAMMA, DT, u1, v1, stats), n, seconds, clock)
    if not streams:
        return out, None
    ring_u, ring_v, ring_f = u[arrays.ring_order], v[arrays.ring_order], f[arrays.ring_order]
    stencil = {}
    for label, kernel, clock in (
        ("serial", same_streams_serial, time.thread_time),
        ("threads", same_streams_parallel, time.perf_counter),
    ):
        stencil[label] = rate(lambda k=kernel: k(ring_u, ring_v, ring_f, arrays, DT, u1, v1), n, seconds, clock)
    return out, stencil


def grid_rates(n_target, seconds):
    silo = sh.Disk(1.0)
    h = 2.0 / round(2.0 / math.sqrt(silo.area / n_target))
    grid = Grid(silo, h)
    u, v, f = (grid.from_nodes(a, fill=0.0) for a in heap(grid.points))
    params = kernels.step_parameters(1 / h, 1 / h, ALPHA, BETA, GAMMA, DT)
    inv_ext = [1.0 / e for e in grid.extents]
    mask = grid.mask.astype(np.uint8)
    u1, v1 = np.empty(grid.shape), np.empty(grid.shape)
    stats = np.empty((grid.shape[0] + 1, kernels.N_STATS))
    out = {}
    for label, kernel, clock in (
        ("serial", kernels._step_serial, time.thread_time),
        ("threads", kernels._step_parallel, time.perf_counter),
    ):
        out[label] = rate(
            lambda k=kernel: k(u, v, f, mask, inv_ext[0], inv_ext[1], params, u1, v1, stats),
            grid.n_active,
            seconds,
            clock,
        )
    return grid, out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[1e5, 1e6])
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--busy", action="store_true", help="measure again beside one busy background process")
    args = parser.parse_args()
    from bench_threads import busy_process  # benchmarks/ is the script's directory

    meshes = [build(size) for size in args.sizes]
    ratios = {"idle": table(meshes, args.seconds)}
    if args.busy:
        with busy_process(1):
            print("-- beside one busy background process")
            ratios["beside one busy process"] = table(meshes, args.seconds)
    print("grid node updates per mesh node update (serial / threads):")
    for label, rows in ratios.items():
        for n, serial, threads in rows:
            print(f"   {label:<26s} {n:>8d} nodes   {serial:6.2f} / {threads:6.2f}")


def build(size):
    """The disk's mesh of about ``size`` nodes and its dual, with the time they took."""
    h = math.sqrt(DENSITY * math.pi / size)
    start = time.perf_counter()
    dual = DualMesh.from_mesh(mesh_silo(sh.Disk(1.0), h))
    return h, dual, time.perf_counter() - start


def table(meshes, seconds):
    """Measure and print every size; returns (nodes, serial, threads) grid updates per mesh update."""
    print(f"threads: {numba.get_num_threads()}; load average before: {open('/proc/loadavg').read().split()[:3]}")
    print("node updates per second (serial: CPU time of the thread; threads: wall clock)")
    ratios = []
    for h, dual, built in meshes:
        slots = len(dual.slot_node) / dual.n_nodes
        print(
            f"-- {dual.n_nodes} mesh nodes (h = {h:.4g}, {slots:.2f} slots a node; mesh + dual built in {built:.1f} s)"
        )
        mesh_out, streams = mesh_rates(dual, seconds, streams=True)
        triangle_out, _ = mesh_rates(dual, seconds, order=np.arange(dual.n_nodes))
        morton_out, _ = mesh_rates(dual, seconds, order=morton_order(dual.points))
        grid, grid_out = grid_rates(dual.n_nodes, seconds)
        rows = [
            ("mesh (reverse Cuthill-McKee layout)", mesh_out),
            ("same streams", streams),
            ("mesh, layout in Triangle's order", triangle_out),
            ("mesh, layout in Morton order", morton_out),
            (f"grid {grid.shape[1]}x{grid.shape[0]}, {grid.n_active} active", grid_out),
        ]
        for label, out in rows:
            print(f"   {label:<40s} serial {out['serial']:.3e}   threads {out['threads']:.3e}")
        serial = grid_out["serial"] / mesh_out["serial"]
        threads = grid_out["threads"] / mesh_out["threads"]
        print(
            f"   a mesh node update costs {serial:.1f} grid node updates serial, {threads:.1f} on threads; "
            f"the mesh step runs at {mesh_out['serial'] / streams['serial']:.2f} of its same-streams stencil"
        )
        ratios.append((dual.n_nodes, serial, threads))
    print(f"load average after: {open('/proc/loadavg').read().split()[:3]}")
    return ratios


if __name__ == "__main__":
    main()
