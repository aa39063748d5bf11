"""Trackers of the time loop: stop rules and observers.

A tracker has three methods the loop calls, each doing nothing unless a subclass
says otherwise (:class:`Tracker`): ``initialize(evolution, state)`` once,
``handle(evolution, state)`` after every accepted step, and ``finalize(evolution,
state, reason)`` at the end (``reason`` is None when the run failed). A stop rule
returns a reason (a string) from ``initialize`` or ``handle`` to end the run.

* stop rules: :class:`SimilarityStop`;
* observers: :class:`Snapshots` (records u and v into the state, so that a
  checkpoint keeps them), :class:`ProgressBar`, :class:`Checkpoint`.

Only stop rules mark the state (``state.converged``); observers never change the
layers.
"""

import json
import sys
import time

import numpy as np

from ..errors import CaseError
from ..results import write_atomic
from .options import NUMERICAL_OPTIONS
from .state import State

__all__ = [
    "Tracker",
    "SimilarityStop",
    "Snapshots",
    "ProgressBar",
    "Checkpoint",
    "save_checkpoint",
    "load_checkpoint",
    "check_resumable",
]

#: Seconds between progress-bar refreshes.
PROGRESS_INTERVAL = 0.25
CHECKPOINT_VERSION = 1


class Tracker:
    """Base of the trackers: every method does nothing by default."""

    def initialize(self, evolution, state):
        """Called once before the first step; may return a stop reason."""
        return None

    def handle(self, evolution, state):
        """Called after every accepted step; may return a stop reason."""
        return None

    def finalize(self, evolution, state, reason):
        """Called once at the end (``reason`` None when the run failed)."""


class SimilarityStop(Tracker):
    """Stop when the growth δu is nearly uniform: (max δu − min δu)/mean δu < tol.

    References
    ----------
    docs/method.md §5.5.
    """

    def __init__(self, tol):
        self.tol = tol

    def initialize(self, evolution, state):
        return "similarity" if state.converged else None

    def handle(self, evolution, state):
        state.converged = bool(state.spread < self.tol)
        return "similarity" if state.converged else None


class Snapshots(Tracker):
    """Record u and v at the active nodes when a step lands on one of ``times``."""

    def __init__(self, times):
        self.times = set(times)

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
    }
    scalars = {
        "version": CHECKPOINT_VERSION,
        "t": state.t,
        "steps": state.steps,
        "poured": state.poured,
        "rate": state.rate,
        "spread": state.spread,
        "growth": state.growth,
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
    state = State(
        u=arrays["u"].copy(),
        v=arrays["v"].copy(),
        t=float(meta["t"]),
        steps=meta["steps"],
        poured=float(meta["poured"]),
        rate=float(meta["rate"]),
        spread=float(meta["spread"]),
        growth=float(meta["growth"]),
        converged=meta["converged"],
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
    options : siloheap.solvers.options.EvolutionOptions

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
