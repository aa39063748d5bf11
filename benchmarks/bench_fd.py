"""Benchmark of the 2D grid step against two ceilings: a stencil that streams exactly what a step
must, and the main-memory triad.

    python benchmarks/bench_fd.py [--sizes 201 501 1001 2001] [--seconds 2] [--numpy]

Measured in one run, on this machine, for N² grids (the unit square, the central ball
f = 1 on B((0.5, 0.5), 0.1), a heap-shaped state u = max(0, 0.3 − |x − c|) + noise, v > 0):

* the **same-streams stencil**: a compiled loop that reads u (five points), v (five
  points), f and the mask and writes u and v — the same arrays, footprint and access
  pattern as a step, with a trivial update; its node updates per second on one thread
  and on numba's default threads are the honest ceiling of the step at that size
  (201² and 1001² sit in the caches, 2001² does not);
* a STREAM-like **triad** a = b + s·c on 2·10⁷ doubles (parallel): main-memory bandwidth B;
  B / 41 bytes per node update is the bound of a step whose arrays come from memory;
* the **kernel** on one thread, on the default threads, and **end to end** — the grid
  stepper's step, as the loop calls it, Python side and thread policy included, on one
  thread (``threads=1``) and as the policy chooses (after 1000 warm-up steps, as in a run
  past its first seconds; the probes made while timing are counted) — each as node updates per second and
  as a share of the stencil on the same threads (the policy's: of the better of the two
  stencils); the six are timed in turns, so that a change of the machine's speed falls on
  all of them;
* the share of the machine's time the hypervisor gave to others while a size was timed
  (``steal`` in /proc/stat: on a virtual machine the two cores are not always there).
* with ``--numpy``, the numpy twin on the same states (the plain numpy explicit scheme).

With ``--busy`` the table is measured again beside one busy background process. Then
(unless ``--kernel-only``) it runs :mod:`bench_threads` (the run to similarity on 201²,
threads 1 against the default, idle and beside a busy process) and :mod:`bench_fem` (the
FE stages at 10⁴…10⁶ nodes): one command for every speed figure of docs/performance.md.
Target: end to end at 1001² ≥ 55 % of the same-streams ceiling. Expected run time: about
6 minutes on 2 cores.
"""

import argparse
import os
import time

import numba
import numpy as np

import siloheap as sh
from siloheap.evolution.grid import kernels, scheme
from siloheap.threads import ThreadPolicy, worth_threads

#: Bytes a node update must move: u, v, f read (doubles), mask read (byte), u, v written.
BYTES_PER_UPDATE = 3 * 8 + 1 + 2 * 8
TRIAD_SIZE = 20_000_000
#: Steps the automatic policy takes before it is timed (at most WARM_WORK node updates).
WARM_STEPS = 1000
WARM_WORK = 1.5e9
SIZES = (201, 501, 1001, 2001)


@numba.njit(parallel=True)
def _triad(a, b, c, s):
    for i in numba.prange(a.size):
        a[i] = b[i] + s * c[i]


def triad_bandwidth(repeats=20):
    """Bytes per second of the triad a = b + s c (24 bytes an element, as STREAM counts)."""
    a, b, c = np.zeros(TRIAD_SIZE), np.ones(TRIAD_SIZE), np.ones(TRIAD_SIZE)
    _triad(a, b, c, 3.0)
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        _triad(a, b, c, 3.0)
        best = min(best, time.perf_counter() - start)
    return 24 * TRIAD_SIZE / best


@numba.njit(inline="always")
def _stream_row(j, u, v, f, mask, s, u_out, v_out):
    ny, nx = u.shape
    jn = min(j + 1, ny - 1)
    js = max(j - 1, 0)
    for i in range(1, nx - 1):
        m = mask[j, i] & mask[j, i + 1] & mask[j, i - 1] & mask[jn, i] & mask[js, i]
        u_out[j, i] = u[j, i] + s * m * (u[j, i + 1] + u[j, i - 1] + u[jn, i] + u[js, i] - 4.0 * u[j, i])
        v_out[j, i] = v[j, i] + s * (f[j, i] + v[j, i + 1] + v[j, i - 1] + v[jn, i] + v[js, i] - 4.0 * v[j, i])


@numba.njit
def _streams_serial(u, v, f, mask, s, u_out, v_out):
    for j in range(u.shape[0]):
        _stream_row(j, u, v, f, mask, s, u_out, v_out)


@numba.njit(parallel=True)
def _streams_parallel(u, v, f, mask, s, u_out, v_out):
    for j in numba.prange(u.shape[0]):
        _stream_row(j, u, v, f, mask, s, u_out, v_out)


def square_case(n, **options):
    return sh.Case(
        silo=sh.Rectangle((1.0, 1.0)),
        source=[sh.Ball([0.5, 0.5], 0.1, 1.0)],
        h=1.0 / (n - 1),
        evolution=sh.EvolutionOptions(**options),
    )


def heap_state(stepper, seed=0):
    """A heap-shaped state: a cone of slope 1 < α around the source, a thin rolling layer."""
    rng = np.random.default_rng(seed)
    ny, nx = stepper.shape
    y, x = np.mgrid[0:ny, 0:nx] / (max(nx, ny) - 1)
    r = np.hypot(x - 0.5, y - 0.5)
    u = (np.maximum(0.3 - r, 0.0) + 1e-3 * rng.random((ny, nx))) * stepper.grid.mask
    v = (0.01 + 1e-3 * rng.random((ny, nx))) * stepper.grid.mask
    return u, v


def best_rate(call, nodes, seconds):
    """Node updates per second of call() (the best of batches, ``seconds`` in all)."""
    call()
    best, spent, batch = np.inf, 0.0, 1
    while spent < seconds:
        start = time.perf_counter()
        for _ in range(batch):
            call()
        elapsed = time.perf_counter() - start
        spent += elapsed
        best = min(best, elapsed / batch)
        batch = min(2 * batch, 64)
    return nodes / best


def interleaved_rates(calls, nodes, seconds):
    """Node updates per second of each call, timed in turns (round-robin batches).

    On a shared machine the speed of the same loop changes by ±15 % within seconds; timed
    in turns, every call sees the same changes, so their ratios hold. Each call's rate is
    its best batch; batches double up to 64 calls, ``seconds`` per call in all.
    """
    for call in calls.values():
        call()
    best = dict.fromkeys(calls, np.inf)
    spent, batch = 0.0, 1
    while spent < seconds * len(calls):
        for name, call in calls.items():
            start = time.perf_counter()
            for _ in range(batch):
                call()
            elapsed = time.perf_counter() - start
            spent += elapsed
            best[name] = min(best[name], elapsed / batch)
        batch = min(2 * batch, 64)
    return {name: nodes / t for name, t in best.items()}


def cpu_times():
    """(steal, total) jiffies of the machine so far (/proc/stat), or None where it is not readable."""
    try:
        with open("/proc/stat") as stat:
            fields = [int(x) for x in stat.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return fields[7] if len(fields) > 7 else 0, sum(fields[:8])


def steal_share(before, after):
    """The hypervisor's share of the time between two :func:`cpu_times` readings (NaN if unknown)."""
    if before is None or after is None or after[1] == before[1]:
        return float("nan")
    return (after[0] - before[0]) / (after[1] - before[1])


def measure(n, seconds, numpy_twin=False):
    """The rates of one size: stencils, kernel serial/parallel, the stepper's step."""
    case = square_case(n)
    stepper = sh.Evolution(case).stepper
    u, v = heap_state(stepper)
    u1, v1 = np.empty_like(u), np.empty_like(v)
    f, _ = stepper.sources.at(0.0)
    mask = stepper._mask
    dt = 0.4 / stepper.stability_rate(stepper.step(u, v, 0.0, 0.0, u1, v1)[0])
    stepper._params[kernels.DT] = dt
    args = (u, v, f, mask, stepper._inv_ext[0], stepper._inv_ext[1], stepper._params, u1, v1, stepper._stats)
    spans = kernels.open_spans(mask)
    pool = numba.get_num_threads()
    nodes = u.size
    stepper.policy = ThreadPolicy(worth_threads(u.size, u.shape[0]))  # a fresh automatic policy
    # Warmed as in any run past its first seconds: the probes, every 64 steps at first,
    # are then REPROBE_MAX apart or as their budget allows (docs/performance.md §1).
    for _ in range(min(WARM_STEPS, int(WARM_WORK / u.size))):
        stepper.step(u, v, 0.0, dt, u1, v1)
    probes = stepper.policy.probes
    serial = sh.Evolution(square_case(n, threads=1)).stepper
    out = {"n": n, "MB": sum(a.nbytes for a in (u, v, f, mask, u1, v1)) / 1e6}
    calls = {
        "streams 1": lambda: _streams_serial(u, v, f, mask, 0.1, u1, v1),
        f"streams {pool}": lambda: _streams_parallel(u, v, f, mask, 0.1, u1, v1),
        "kernel 1": lambda: kernels.step(1, *args, spans),
        f"kernel {pool}": lambda: kernels.step(pool, *args, spans),
        "step 1": lambda: serial.step(u, v, 0.0, dt, u1, v1),
        "step auto": lambda: stepper.step(u, v, 0.0, dt, u1, v1),
    }
    before = cpu_times()
    out.update(interleaved_rates(calls, nodes, seconds))
    out["steal"] = steal_share(before, cpu_times())
    out["auto threads"] = stepper.policy.threads
    out["probes"] = stepper.policy.probes - probes
    if numpy_twin:
        out["numpy"] = best_rate(lambda: scheme.step_numpy(*args), nodes, seconds)
    return out


def table(args, pool, bound):
    """Measure and print the rates of every size."""
    head = f"{'N²':>6} {'MB':>6} | {'streams 1':>9} {'kernel 1':>9} {'%':>4} | {f'streams {pool}':>9} "
    head += f"{f'kernel {pool}':>9} {'%':>4} | {'step 1':>9} {'%':>4} | {'step':>9} {'thr':>3} {'% best':>6} "
    head += f"{'% triad':>7} {'steal':>5}"
    print(head + (f" | {'numpy':>9} {'x':>5}" if args.numpy else ""))
    for n in args.sizes:
        r = measure(n, args.seconds, args.numpy)
        ceiling = max(r["streams 1"], r[f"streams {pool}"])
        line = (
            f"{n:>6} {r['MB']:>6.1f} | {r['streams 1']:>9.3e} {r['kernel 1']:>9.3e} "
            f"{r['kernel 1'] / r['streams 1']:>4.0%} | {r[f'streams {pool}']:>9.3e} {r[f'kernel {pool}']:>9.3e} "
            f"{r[f'kernel {pool}'] / r[f'streams {pool}']:>4.0%} | "
            f"{r['step 1']:>9.3e} {r['step 1'] / r['streams 1']:>4.0%} | "
            f"{r['step auto']:>9.3e} {r['auto threads']:>3} {r['step auto'] / ceiling:>6.0%} "
            f"{r['step auto'] / bound:>7.0%} {r['steal']:>5.0%}"
        )
        if args.numpy:
            line += f" | {r['numpy']:>9.3e} {r['step auto'] / r['numpy']:>5.1f}"
        print(line, flush=True)
        print(f"{'':>6} probes of the policy while timed: {r['probes']}", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=SIZES)
    parser.add_argument("--seconds", type=float, default=2.0, help="timing per measurement")
    parser.add_argument("--numpy", action="store_true", help="also time the numpy twin")
    parser.add_argument("--kernel-only", action="store_true", help="skip the runs of bench_threads and bench_fem")
    parser.add_argument("--busy", action="store_true", help="the table again beside one busy process")
    args = parser.parse_args()
    pool = numba.get_num_threads()
    print(f"numba threads: {pool}, cores of this process: {len(os.sched_getaffinity(0))}, "
          f"load average: {os.getloadavg()[0]:.2f}")  # fmt: skip
    bandwidth = triad_bandwidth()
    bound = bandwidth / BYTES_PER_UPDATE
    print(f"triad: {bandwidth / 1e9:.2f} GB/s -> {bound:.3e} node-updates/s at {BYTES_PER_UPDATE} B each")
    from bench_threads import busy_process  # benchmarks/ is the script's directory

    for label in ("idle", "busy") if args.busy else ("idle",):
        with busy_process(int(label == "busy")):
            print(f"-- {label}" + (": one background process spinning" if label == "busy" else ""))
            table(args, pool, bound)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    if not args.kernel_only:
        import bench_fem
        import bench_threads

        bench_threads.main([])
        bench_fem.main([])


if __name__ == "__main__":
    main()
