"""Trackers of the time loop: stop rules and observers.

A tracker has three methods the loop calls, each doing nothing unless a subclass
says otherwise (:class:`Tracker`): ``initialize(evolution, state)`` once,
``handle(evolution, state)`` after every accepted step, and ``finalize(evolution,
state, reason)`` at the end (``reason`` is None when the run failed). A stop rule
returns a reason (a string) from ``initialize`` or ``handle`` to end the run.

A tracker that need not see the layers after every step says how far the loop may go
without it: ``horizon(evolution, state)`` returns a :class:`Horizon` (a time, a spread
below a threshold), and the loop may then take the steps up to it in one compiled
block (docs/performance.md §5) and call ``handle_steps(evolution, state, steps)``
once, with the scalars of every step of the block (:class:`Steps`). The default
horizon is None — every step — so that a tracker written for ``handle`` alone sees
every state.

* stop rules: :class:`SimilarityStop`;
* observers: :class:`Snapshots` (records u and v into the state, so that a
  checkpoint keeps them), :class:`ProgressBar`, :class:`Checkpoint`.

Only stop rules mark the state (``state.converged``); observers never change the
layers.
"""

import json
import math
import sys
import time
from collections import deque
from typing import NamedTuple

import numpy as np

from ..errors import CaseError
from ..results import write_atomic
from ..problem.options import NUMERICAL_OPTIONS
from .checkpoint_fields import CHECKPOINT_MASS_RTOL, check_fields, check_state
from .state import State

__all__ = [
    "Tracker",
    "Horizon",
    "Steps",
    "SimilarityStop",
    "Snapshots",
    "ProgressBar",
    "Checkpoint",
    "save_checkpoint",
    "load_checkpoint",
    "check_resumable",
    "check_state",
    "CHECKPOINT_MASS_RTOL",
]

#: Seconds between progress-bar refreshes.
PROGRESS_INTERVAL = 0.25
CHECKPOINT_VERSION = 1


class Horizon(NamedTuple):
    """How far the loop may take steps before a tracker must see the state.

    The first step at or after ``t``, and the first step whose similarity spread falls
    below ``spread``, end a block; landings on snapshot times and t_max always do.
    Steps whose spread is below ``v_change_below`` have max |v^{n+1} − v^n| recorded
    (:attr:`Steps.v_change`).
    """

    t: float = math.inf
    spread: float = -math.inf
    v_change_below: float = -math.inf


class Steps(NamedTuple):
    """The scalars of the accepted steps of a block, one array entry per step (the last is the state's)."""

    t: np.ndarray
    dt: np.ndarray
    spread: np.ndarray
    growth: np.ndarray
    v_change: np.ndarray  #: max |v^{n+1} − v^n| where a horizon asked for it, NaN elsewhere


class Tracker:
    """Base of the trackers: every method does nothing by default."""

    def initialize(self, evolution, state):
        """Called once before the first step; may return a stop reason."""
        return None

    def handle(self, evolution, state):
        """Called after every accepted step; may return a stop reason."""
        return None

    def horizon(self, evolution, state):
        """How far the loop may go before this tracker sees a state: a :class:`Horizon`, or None.

        None (the default): after every step, with :meth:`handle`. A tracker that
        returns a horizon promises that no stop reason and nothing it records depends
        on the layers of the steps before it; it is then called once per block, with
        :meth:`handle_steps`.
        """
        return None

    def handle_steps(self, evolution, state, steps):
        """Called after a block of accepted steps (:class:`Steps`), ``state`` the last one's.

        By default :meth:`handle` on the last state: right for a tracker that needs
        only the state its horizon ends at.
        """
        return self.handle(evolution, state)

    def finalize(self, evolution, state, reason):
        """Called once at the end (``reason`` None when the run failed)."""


#: The horizon of a tracker that needs only the states the blocks end at.
ANY_TIME = Horizon()


def relaxation_time(material, c, length):
    """The time scale of the approach to similarity: the shorter of exchange and transport.

    The exchange relaxes v towards c/(γα) at the rate γα; rolling grains cross a heap of
    slope α and size L, carried by V ≈ c/(γα), at the rate βαV/L = βc/(γL). The
    stop rules measure their holding and watching windows in this unit, so that they
    scale with the pouring rate (docs/method.md §5.5).

    Parameters
    ----------
    material : siloheap.problem.material.Material
    c : float
        Mean pouring intensity.
    length : float
        Size of the silo (its diameter).
    """
    return min(1.0 / (material.gamma * material.alpha), material.gamma * length / (material.beta * c))


#: Both similarity criteria must hold without a break for this many relaxation times.
HOLD_TIMES = 1.0


class SimilarityStop(Tracker):
    """Stop at similarity: uniform growth AND a stationary rolling layer, held over a relaxation time.

    The growth is uniform when (max δu − min δu)/mean δu < tol; the rolling layer is
    stationary when max |v^{n+1} − v^n| / (Δt c) < tol (a rate of v relative to the
    rise rate c: scale-free, as the similarity solution is). Both must hold without a
    break for ``HOLD_TIMES`` relaxation times (:func:`relaxation_time`): a transient
    that meets them for a moment — a uniform rain after its first step, a strong source
    between two swings of an unstable mode — does not stop the run.

    References
    ----------
    docs/method.md §5.5.
    """

    def __init__(self, tol, hold=HOLD_TIMES):
        self.tol = tol
        self.hold = hold

    def initialize(self, evolution, state):
        stepper = evolution.stepper
        self.c = stepper.mass_rate(state.t) / stepper.area
        self.hold_time = self.hold * relaxation_time(evolution.material, self.c, evolution.case.silo.span)
        return "similarity" if state.converged else None

    def handle(self, evolution, state):
        if state.spread < self.tol:
            _, v_before = evolution.previous
            state.v_residual = float(np.abs(state.v - v_before).max()) / (state.dt * self.c)
        return self._judge(state, state.t, state.spread)

    def _judge(self, state, t, spread):
        """Update the state's similarity marks with one step at time t; the stop reason or None."""
        if spread < self.tol and state.v_residual < self.tol:
            if not state.similar_since <= t:
                state.similar_since = t
        else:
            state.similar_since = np.nan
        state.converged = bool(t - state.similar_since >= self.hold_time)
        return "similarity" if state.converged else None

    def horizon(self, evolution, state):
        # Convergence needs both criteria held for hold_time: not before the time they
        # have held since plus hold_time, nor before now plus hold_time when they do not
        # hold now. The bound is taken a hair early; the steps past it by round-off only
        # are single steps. The rolling layer's change is measured where the spread is
        # below tol, as in handle.
        since = state.similar_since if state.similar_since <= state.t else state.t
        return Horizon(t=since + self.hold_time * (1.0 - 1e-9), v_change_below=self.tol)

    def handle_steps(self, evolution, state, steps):
        # handle's arithmetic on the block's arrays, step by step in effect: the marks
        # after the last step, where (by the horizon) the run may first converge.
        uniform = steps.spread < self.tol
        residual = steps.v_change / (steps.dt * self.c)
        if uniform.any():
            state.v_residual = float(residual[uniform][-1])
        breaks = np.flatnonzero(~(uniform & (residual < self.tol)))
        if breaks.size:
            after = breaks[-1] + 1
            state.similar_since = float(steps.t[after]) if after < steps.t.size else np.nan
        elif not state.similar_since <= steps.t[0]:
            state.similar_since = float(steps.t[0])
        state.converged = bool(steps.t[-1] - state.similar_since >= self.hold_time)
        return "similarity" if state.converged else None


#: Grids up to this many active nodes have the state they stop at checked for stability
#: (measured: 0.1–0.3 s in 1D, about 1.5 s on a 26² square); beyond, the result says
#: the check was not made and ``siloheap stability`` makes it.
STABILITY_CHECK_MAX_NODES = 2000


class StabilityCheck(Tracker):
    """When the similarity criteria stop a run, check that the state reached is stable.

    A run can reach a similarity state that is linearly unstable before its unstable
    mode has grown: from the empty silo a symmetric case stays symmetric to round-off,
    and an antisymmetric unstable mode needs a long time to grow out of 1e-16. The
    state is polished by Newton's method on the scheme's steady equations and the
    rightmost eigenvalue of the linearised scheme is computed
    (:func:`siloheap.eigen.rightmost_eigenvalues`, its windows scanned up the imaginary
    axis as ``siloheap stability`` scans them, the translation mode removed); if it has
    σ > 0 the run ends as ``"unstable"``, not ``"similarity"``. The stepper gives the linearisation
    (:meth:`~siloheap.evolution.stepper.Stepper.linearisation`: today the Cartesian
    grid's default scheme, conservative and Godunov); runs on up to
    ``STABILITY_CHECK_MAX_NODES`` nodes are checked.

    References
    ----------
    docs/stability.md.
    """

    def __init__(self, max_nodes=STABILITY_CHECK_MAX_NODES):
        self.max_nodes = max_nodes
        self.measured = None
        self.summary = {"checked": False}

    def linearisation(self, evolution, state):
        """The stepper's linearisation at the state's time, or None where none is checked."""
        stepper = evolution.stepper
        if stepper.n_active > self.max_nodes:
            return None
        return stepper.linearisation(state.t)

    def horizon(self, evolution, state):
        return ANY_TIME  # it acts on the state the similarity stop marks converged

    def handle(self, evolution, state):
        if not state.converged or self.summary["checked"]:
            return None
        linear = self.linearisation(evolution, state)
        if linear is None:
            self.summary = {"checked": False, "reason": "not checked here: use siloheap stability"}
            return None
        from ..eigen import SHIFT_REAL, growth_verdict, rightmost_eigenvalues, sign_resolution

        stepper = evolution.stepper
        u, v = stepper.to_nodes(state.u), stepper.to_nodes(state.v)
        U, V, _, _, _ = linear.polish(u - u.min(), v)
        # The windows scanned up the imaginary axis, as ``siloheap stability`` scans them: one
        # window on the real axis holds the eigenvalues nearest its shift, and the rightmost
        # one need not be among them (a masked disk, h = 0.025, c = 0.12: σ = −0.040 at ω = 3.76
        # from one window, −0.0075 at ω = 5.08 from the scan; 3–6 windows, 1.3–10 s on a
        # busy machine for 1352–3922 unknowns, where one window took 0.3–1.9 s).
        J = linear.jacobian(np.concatenate([U, V]))
        lam, _, info = rightmost_eigenvalues(J, 1, null=linear.null_vectors(), shift=SHIFT_REAL)
        sigma, omega = float(lam[0].real), float(abs(lam[0].imag))
        # A σ within the eigen-solver's resolution of 0 is no verdict of growth (eigen.SIGMA_RESOLUTION).
        self.summary = {"checked": True, "sigma": sigma, "omega": omega, "resolution": sign_resolution(info)}
        if growth_verdict(sigma, info) == "unstable":
            state.converged = False
            period = 2 * np.pi / omega if omega > 0 else None
            self.measured = {"growth": sigma, "period": period, "source": "eigenvalue"}
            return "unstable"
        return None


#: The oscillation watch compares the spread's maxima over windows of this many
#: relaxation times ...
WATCH_WINDOW_TIMES = 5.0
#: ... and ends the run when that many windows in a row did not decrease.
WATCH_WINDOWS = 3


class OscillationWatch(Tracker):
    """End a run whose similarity spread stops decreasing: a run that does not settle.

    The watch starts once every node grows (the spread first falls below 1, when the
    heap has reached every wall). It then takes the largest spread in successive
    windows of ``WATCH_WINDOW_TIMES`` relaxation times; when ``WATCH_WINDOWS`` windows
    in a row are no smaller than the one before, the run ends with reason
    ``"unstable"``: a sustained oscillation, growing or saturated. Whether the model's
    similarity state is unstable there or the discretisation keeps the oscillation
    going is what ``siloheap stability`` tells (docs/stability.md). The fitted growth
    rate of the spread's maxima and the period are kept in :attr:`measured` (the period
    is twice the mean spacing of the spread's peaks: an oscillating mode p(x) cos ωt
    has a spread ∝ |cos ωt|).

    References
    ----------
    docs/stability.md.
    """

    def __init__(self, window=WATCH_WINDOW_TIMES, windows=WATCH_WINDOWS):
        self.window_times = window
        self.windows = windows
        self.measured = None

    def initialize(self, evolution, state):
        stepper = evolution.stepper
        c = stepper.mass_rate(state.t) / stepper.area
        self.tau = relaxation_time(evolution.material, c, evolution.case.silo.span)
        self.window = self.window_times * self.tau
        self.start = None
        self.maxima = []  # (window centre, largest spread in it), the last windows + 1 of them
        self.closed = 0  # windows closed since start
        self.current = -np.inf
        self.samples = deque()  # (t, spread) over the windows kept

    def horizon(self, evolution, state):
        # Nothing is decided before the spread first falls below 1, then only at the
        # first step of each new window (the maxima change only there). The window's
        # end is taken a hair early: a step that lands past it by round-off only is
        # followed by single steps until the window index moves.
        if self.start is None:
            return Horizon(spread=1.0)
        return Horizon(t=self.start + (self.closed + 1) * self.window * (1.0 - 1e-9))

    def handle(self, evolution, state):
        return self._sample(state.t, state.spread)

    def handle_steps(self, evolution, state, steps):
        t, spread = steps.t.tolist(), steps.spread.tolist()
        if self.start is not None:
            # By the horizon every step but the last lies in the current window: their
            # spreads only raise its maximum and join the samples.
            current = self.current
            for value in spread[:-1]:
                current = max(current, value)
            self.current = current
            self.samples.extend(zip(t[:-1], spread[:-1]))
            t, spread = t[-1:], spread[-1:]
        reason = None
        for time_, value in zip(t, spread):
            reason = self._sample(time_, value) or reason
        return reason

    def _sample(self, t, spread):
        """Take the spread of one step at time t in; the stop reason, or None."""
        if self.start is None:
            if not spread < 1.0:
                return None
            self.start = t
        k = int((t - self.start) // self.window)
        changed = self.closed < k
        # Only the last windows + 1 maxima are ever compared: a step that closes more windows
        # than that (a run whose steps are long against its relaxation time) appends just those,
        # instead of one entry per window it spans (which could be billions).
        first = max(self.closed, k - (self.windows + 1))
        if first > self.closed:
            self.current = -np.inf
        for index in range(first, k):
            self.maxima.append((self.start + (index + 0.5) * self.window, self.current))
            self.current = -np.inf
        self.closed = max(self.closed, k)
        del self.maxima[: -(self.windows + 1)]
        self.current = max(self.current, spread)
        self.samples.append((t, spread))
        # Never beyond t: where the window is below t's rounding (2.3e-93 at t = 3.9e-72, a silo
        # of length 1e-90) the windows' start rounds past the sample just taken.
        keep = min(self.start + (k - self.windows) * self.window, t)
        while self.samples[0][0] < keep:
            self.samples.popleft()
        # The verdict depends on the maxima only: it can change only where they do.
        if not changed or len(self.maxima) <= self.windows:
            return None
        last = [m for _, m in self.maxima[-(self.windows + 1):]]
        # A window no step sampled (one long step spanned it) has no maximum to compare: −∞ ≥ −∞
        # is no sustained oscillation.
        if not all(np.isfinite(last)) or not all(b >= a for a, b in zip(last[:-1], last[1:])):
            return None
        times = np.array([t for t, _ in self.maxima[-(self.windows + 1):]])
        growth = float(np.polyfit(times, np.log(np.maximum(last, 1e-300)), 1)[0])
        self.measured = {"growth": growth, "period": self._period(), "relaxation_time": self.tau}
        return "unstable"

    def _period(self):
        t = np.array([s[0] for s in self.samples])
        s = np.array([s[1] for s in self.samples])
        if len(s) < 3:
            return None
        peaks = t[1:-1][(s[1:-1] > s[:-2]) & (s[1:-1] >= s[2:])]
        return float(2.0 * np.diff(peaks).mean()) if len(peaks) > 1 else None


class Snapshots(Tracker):
    """Record u and v at the active nodes when a step lands on one of ``times``."""

    def __init__(self, times):
        self.times = set(times)

    def horizon(self, evolution, state):
        return ANY_TIME  # the steps land on the snapshot times, and a landing ends a block

    def handle(self, evolution, state):
        if state.t in self.times:
            state.snapshot_t.append(state.t)
            state.snapshot_u.append(evolution.stepper.to_nodes(state.u).copy())
            state.snapshot_v.append(evolution.stepper.to_nodes(state.v).copy())


class ProgressBar(Tracker):
    """A tqdm status line: simulated time, step and the similarity spread against tol.

    There is no bar to fill: a run ends when the spread falls below tol, at a time
    not known in advance (or at t_max).

    Parameters
    ----------
    enabled : bool, optional
        Default: only when standard error is a terminal.
    """

    def __init__(self, enabled=None):
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.bar = None

    def initialize(self, evolution, state):
        if not self.enabled:
            return
        from tqdm import tqdm

        self.bar = tqdm(file=sys.stderr, leave=False, bar_format="{desc} [{elapsed}]")
        self._tol = evolution.options.tol
        self._t_max = evolution.options.t_max
        self._last = -float("inf")
        self.handle(evolution, state)

    def horizon(self, evolution, state):
        return ANY_TIME  # a refresh every PROGRESS_INTERVAL seconds: the last state is enough

    def handle(self, evolution, state):
        if self.bar is None:
            return
        now = time.monotonic()
        if now - self._last < PROGRESS_INTERVAL:
            return
        self._last = now
        self.bar.set_description_str(
            f"t={state.t:.4g}/{self._t_max:g} step {state.steps} spread {state.spread:.2e} (tol {self._tol:g})"
        )

    def finalize(self, evolution, state, reason):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def save_checkpoint(path, evolution, state):
    """Write the full state and the case atomically to ``path`` (an .npz file)."""
    shape = (len(state.snapshot_t), evolution.stepper.n_active)
    arrays = {
        "u": state.u,
        "v": state.v,
        "snapshot_t": np.array(state.snapshot_t, dtype=float),
        "snapshot_u": np.array(state.snapshot_u, dtype=float).reshape(shape),
        "snapshot_v": np.array(state.snapshot_v, dtype=float).reshape(shape),
        "out": np.asarray(state.out, dtype=float),  # the mass out per open part (empty: a closed silo)
    }
    scalars = {
        "version": CHECKPOINT_VERSION,
        "t": state.t,
        "steps": state.steps,
        "poured": state.poured,
        "rate": state.rate,
        "spread": state.spread,
        "growth": state.growth,
        "dt": state.dt,
        "v_residual": state.v_residual,
        "similar_since": state.similar_since,
        "converged": state.converged,
        "case": evolution.case.to_dict(),
        "options": evolution.options.to_dict(),
    }

    def save(tmp):
        with open(tmp, "wb") as fh:
            # json writes the floats in full (repr), so t, poured and rate round-trip exactly.
            np.savez(fh, meta=np.array(json.dumps(scalars)), **arrays)

    write_atomic(path, save)


#: Scalars a checkpoint's meta must hold, with their types.
CHECKPOINT_SCALARS = {
    "t": float,
    "steps": int,
    "poured": float,
    "rate": float,
    "spread": float,
    "growth": float,
    "converged": bool,
    "case": dict,
    "options": dict,
}


def load_checkpoint(path):
    """Read a checkpoint; any file that is not a complete one is refused in one line.

    Returns
    -------
    case : dict
        The case tables it was written for.
    options : dict
        The evolution options it was written with.
    state : State

    Raises
    ------
    CaseError
        If the file cannot be read, is not a siloheap checkpoint, or is incomplete.
    """
    import zipfile

    name = str(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] for k in ("u", "v", "snapshot_t", "snapshot_u", "snapshot_v")}
            arrays["out"] = data["out"] if "out" in data.files else np.zeros(0)  # older: none
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise CaseError("resume", f"cannot read the checkpoint {name!r}: {reason}") from None
    except (KeyError, ValueError, EOFError, zipfile.BadZipFile, json.JSONDecodeError, UnicodeDecodeError):
        raise CaseError("resume", f"{name!r} is not a siloheap checkpoint (or it is truncated)") from None
    if not isinstance(meta, dict) or meta.get("version") != CHECKPOINT_VERSION:
        raise CaseError("resume", f"{name!r} is not a siloheap checkpoint of version {CHECKPOINT_VERSION}")
    for key, kind in CHECKPOINT_SCALARS.items():
        value = meta.get(key)
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = number if kind is float else isinstance(value, kind) and not (kind is int and isinstance(value, bool))
        if not ok:
            raise CaseError("resume", f"{name!r} is an incomplete checkpoint: its {key!r} is missing or wrong")
    check_fields(name, meta, arrays)
    state = State(
        u=arrays["u"].copy(),
        v=arrays["v"].copy(),
        t=float(meta["t"]),
        steps=meta["steps"],
        poured=float(meta["poured"]),
        rate=float(meta["rate"]),
        spread=float(meta["spread"]),
        growth=float(meta["growth"]),
        dt=float(meta.get("dt", np.nan)),
        v_residual=float(meta.get("v_residual", np.inf)),
        similar_since=float(meta.get("similar_since", np.nan)),
        converged=meta["converged"],
        out=arrays["out"].copy(),
        snapshot_t=list(arrays["snapshot_t"]),
        snapshot_u=list(arrays["snapshot_u"]),
        snapshot_v=list(arrays["snapshot_v"]),
    )
    return meta["case"], meta["options"], state


def check_resumable(path, saved_case, saved_options, case, options):
    """Refuse a checkpoint written for another problem or with other numerical options.

    Parameters
    ----------
    path : str or Path
        The checkpoint (for the message).
    saved_case, saved_options : dict
        What :func:`load_checkpoint` read.
    case : siloheap.problem.case.Case
    options : siloheap.problem.options.EvolutionOptions

    Raises
    ------
    CaseError
        Naming the tables or options that differ.
    """
    from ..problem.case import Case

    try:
        saved = Case.from_dict(saved_case).problem_dict()
    except CaseError:
        raise CaseError("resume", f"{str(path)!r} holds a case this version cannot read") from None
    now = case.problem_dict()
    tables = [key for key in now if now[key] != saved.get(key)]
    if tables:
        raise CaseError("resume", f"{str(path)!r} was written for a different case: its {', '.join(tables)} differ")
    defaults = type(options)().to_dict()
    current = options.to_dict()
    changed = [
        f"evolution.{key}"
        for key in NUMERICAL_OPTIONS
        if saved_options.get(key, defaults.get(key)) != current.get(key, defaults.get(key))
    ]
    if changed:
        raise CaseError(
            "resume", f"{str(path)!r} was written with other numerical options: {', '.join(changed)} differ"
        )


class Checkpoint(Tracker):
    """Write the state to a file every ``every`` seconds of wall-clock time, and at the end.

    After a failure the file keeps the last good state (the failing step is never
    written).

    Parameters
    ----------
    path : str or Path
    every : float
        Seconds between checkpoints.
    """

    def __init__(self, path, every):
        if not every > 0:
            raise CaseError("checkpoint-every", f"must be a positive number of seconds (got {every!r})")
        self.path = path
        self.every = float(every)
        self.written = 0

    def initialize(self, evolution, state):
        self._last = time.monotonic()

    def horizon(self, evolution, state):
        return ANY_TIME  # by the wall clock: the state a block ends at is a state of the run

    def handle(self, evolution, state):
        now = time.monotonic()
        if now - self._last >= self.every:
            save_checkpoint(self.path, evolution, state)
            self.written += 1
            self._last = time.monotonic()

    def finalize(self, evolution, state, reason):
        # On failure the loop's state is still the last good one: write it.
        save_checkpoint(self.path, evolution, state)
        self.written += 1
