"""Observers of the time loop: a progress bar and checkpoints.

A tracker has three methods the loop calls: ``initialize(evolution, state)`` once,
``handle(evolution, state)`` after every accepted step, and ``finalize(evolution,
state, reason)`` at the end (``reason`` is None when the run failed). Trackers only
watch: they never change the state.
"""

import json
import sys
import time

import numpy as np

from ..errors import CaseError
from ..results import write_atomic
from .evolution import State

__all__ = ["ProgressBar", "Checkpoint", "save_checkpoint", "load_checkpoint"]

#: Seconds between progress-bar refreshes.
PROGRESS_INTERVAL = 0.25
CHECKPOINT_VERSION = 1


class ProgressBar:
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
    arrays = {
        "u": state.u,
        "v": state.v,
        "snapshot_t": np.array(state.snapshot_t, dtype=float),
        "snapshot_u": np.array(state.snapshot_u, dtype=float).reshape(len(state.snapshot_t), evolution.grid.n_active),
        "snapshot_v": np.array(state.snapshot_v, dtype=float).reshape(len(state.snapshot_t), evolution.grid.n_active),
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


def load_checkpoint(path):
    """Read a checkpoint.

    Returns
    -------
    case : dict
        The case tables it was written for.
    options : dict
        The evolution options it was written with.
    state : State
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] for k in ("u", "v", "snapshot_t", "snapshot_u", "snapshot_v")}
    except (OSError, KeyError, ValueError) as exc:
        raise CaseError("resume", f"cannot read the checkpoint {str(path)!r}: {exc}") from None
    if meta.get("version") != CHECKPOINT_VERSION:
        raise CaseError("resume", f"{str(path)!r} is not a siloheap checkpoint of version {CHECKPOINT_VERSION}")
    state = State(
        u=arrays["u"].copy(),
        v=arrays["v"].copy(),
        t=meta["t"],
        steps=meta["steps"],
        poured=meta["poured"],
        rate=meta["rate"],
        spread=meta["spread"],
        growth=meta["growth"],
        converged=meta["converged"],
        snapshot_t=list(arrays["snapshot_t"]),
        snapshot_u=list(arrays["snapshot_u"]),
        snapshot_v=list(arrays["snapshot_v"]),
    )
    return meta["case"], meta["options"], state


class Checkpoint:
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
