"""Interruptions that reach a running evolution between its steps, never inside one.

SIGINT (Ctrl-C), SIGTERM and SIGHUP end a run of the command line the same way: the
evolution stops at the next state it can keep — between two steps or blocks of steps — its
trackers finalise (a configured checkpoint writes that state), and the command exits with
128 + the signal's number. Python's own SIGINT raises wherever the interpreter is, which
can be between the swap of a step's buffers and the update of the poured mass: a
checkpoint written then is off by a step in its mass balance. Here the handler only
records the signal while a loop runs inside :func:`deferred`, and the loop raises it at
its next safe point (:func:`check`); elsewhere (a finite-element solve) it raises at once.
"""

import signal
from contextlib import contextmanager

__all__ = ["Interrupted", "install", "deferred", "check", "SIGNALS"]

#: The signals treated as an interruption.
SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")

_pending = None
_depth = 0


class Interrupted(KeyboardInterrupt):
    """A run was interrupted by ``signum``."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = int(signum)


def _handler(signum, frame):
    global _pending
    if _depth:
        _pending = signum
        return
    raise Interrupted(signum)


def install():
    """Take over SIGINT, SIGTERM and SIGHUP for this process (call from the main thread)."""
    for name in SIGNALS:
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), _handler)


@contextmanager
def deferred():
    """Inside: a signal is recorded, and raised by the next :func:`check`."""
    global _depth
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1


def check():
    """Raise :class:`Interrupted` if a signal arrived since the last check."""
    global _pending
    if _pending is not None:
        signum, _pending = _pending, None
        raise Interrupted(signum)
