"""What a checkpoint's contents must satisfy before a run resumes from it, field by field.

A checkpoint (:func:`siloheap.evolution.trackers.save_checkpoint`) is a file a user can
edit or damage; resuming from a wrong one would run to "converged" on a state with the
mass off (a tripled u gave 200 %). :func:`check_fields` judges the file alone — kinds,
shapes, finiteness, signs, times —, :func:`check_state` the state against the run's
discretisation and its own mass balance Σ|cell|(u + v) + out = poured (docs/method.md §5;
out the mass that has left through the open parts of a silo, docs/open-edges.md §3).
"""

import math

import numpy as np

from ..errors import CaseError

__all__ = ["CHECKPOINT_MASS_RTOL", "check_fields", "check_state"]


#: A checkpoint's mass Σ|cell|(u + v) must equal what was poured to this fraction (the
#: scheme conserves it to round-off: measured below 1e-13 relative after 10⁵ steps).
CHECKPOINT_MASS_RTOL = 1e-9


def check_fields(name, meta, arrays):
    """Refuse a checkpoint whose fields have the wrong kind, shape, sign or are not finite.

    u and v are 1D or 2D float arrays of one shape, finite, v ≥ 0; the snapshots one
    row per time, as many columns as each other; t, poured finite and ≥ 0, steps ≥ 0;
    the snapshot times increasing, none after t; the mass out per open part a 1D array,
    finite and ≥ 0.
    """

    def refuse(what):
        raise CaseError("resume", f"{name!r} is not a valid checkpoint: {what}")

    for key in ("u", "v", "snapshot_u", "snapshot_v", "snapshot_t", "out"):
        if arrays[key].dtype.kind != "f":
            refuse(f"its {key} holds {arrays[key].dtype} values, not floating-point numbers")
        if not np.all(np.isfinite(arrays[key])):
            refuse(f"its {key} is not finite everywhere")
    u, v = arrays["u"], arrays["v"]
    if u.ndim not in (1, 2) or u.shape != v.shape or u.size == 0:
        refuse(f"its u and v have shapes {u.shape} and {v.shape}")
    if np.any(v < 0):
        refuse(f"its rolling layer v is negative somewhere (min {v.min():.3g})")
    if arrays["out"].ndim != 1 or np.any(arrays["out"] < 0):
        refuse(f"its mass out per open part, out = {arrays['out'].tolist()}, is not a list of numbers ≥ 0")
    times, su, sv = arrays["snapshot_t"], arrays["snapshot_u"], arrays["snapshot_v"]
    if times.ndim != 1 or su.shape != sv.shape or su.shape[:1] != times.shape or su.ndim != 2:
        refuse(f"its snapshots have shapes {times.shape}, {su.shape} and {sv.shape}")
    for key in ("t", "poured", "rate", "spread", "growth"):
        if key in ("t", "poured") and not (math.isfinite(meta[key]) and meta[key] >= 0):
            refuse(f"its {key} = {meta[key]!r} is not a finite number ≥ 0")
    if meta["steps"] < 0:
        refuse(f"its steps = {meta['steps']} is negative")
    if len(times) and (np.any(np.diff(times) <= 0) or times[-1] > meta["t"] or times[0] < 0):
        refuse("its snapshot times are not increasing from 0 up to its t")


def check_state(path, state, stepper):
    """Refuse a checkpoint's state that does not fit the run's discretisation or its own mass balance.

    Parameters
    ----------
    path : str or Path
        The checkpoint (for the message).
    state : State
        What :func:`load_checkpoint` read.
    stepper : siloheap.evolution.stepper.Stepper
        The run's stepper: its layer shape, node count, open parts and mass Σ|cell|(u + v).

    Raises
    ------
    CaseError
        If the shapes differ from the stepper's, the mass out is not one number per
        open part, or the mass plus the mass out differs from what was poured by more
        than CHECKPOINT_MASS_RTOL (a state edited or written for another source).
    """
    name = str(path)
    if state.u.shape != tuple(stepper.shape):
        raise CaseError("resume", f"the checkpoint has grid shape {state.u.shape}, the case {tuple(stepper.shape)}")
    columns = np.shape(state.snapshot_u)[1:] if len(state.snapshot_t) else (stepper.n_active,)
    if tuple(columns) != (stepper.n_active,):
        raise CaseError(
            "resume", f"{name!r} holds snapshots of {columns} values, the case has {stepper.n_active} nodes"
        )
    parts = 0 if stepper.outlets is None else len(stepper.outlets.labels)
    if state.out.shape != (parts,):
        raise CaseError(
            "resume", f"{name!r} holds the mass out of {state.out.size} open parts, the case has {parts}"
        )
    mass = float(stepper.mass(state.u, state.v))
    out = float(state.out.sum())
    if not abs(mass + out - state.poured) <= CHECKPOINT_MASS_RTOL * max(abs(mass) + out, state.poured):
        stored = f"Σ|cell|(u + v) = {mass:.17g}" + (f" and its mass out {out:.17g} are" if parts else " is")
        raise CaseError(
            "resume",
            f"{name!r} is not a valid checkpoint: its mass {stored} not what it poured, {state.poured:.17g}",
        )
