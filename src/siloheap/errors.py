"""The package's exceptions (bad input, numerical failure) and the exit statuses that report them.

The statuses are the command line's (``siloheap.interfaces.cli``) and, point by point,
a sweep's store (``siloheap.analyses.sweep``): one outcome has one number everywhere.
"""

__all__ = [
    "CaseError",
    "EvolutionError",
    "EXIT_OK",
    "EXIT_FAILED",
    "EXIT_BAD_INPUT",
    "EXIT_IO",
    "EXIT_UNSTABLE",
    "EXIT_INTERNAL",
    "EXIT_WORKER_LOST",
    "EXIT_PENDING",
]

#: Done.
EXIT_OK = 0
#: The computation failed numerically (a run's last good state is kept).
EXIT_FAILED = 1
#: Bad input: one line naming the key and the reason (:class:`CaseError`).
EXIT_BAD_INPUT = 2
#: A file could not be written (or memory ran out).
EXIT_IO = 3
#: An evolution that does not settle into a similarity (or steady) state.
EXIT_UNSTABLE = 4
#: An internal error: the code's, not the case's.
EXIT_INTERNAL = 70
#: A sweep's point whose worker died each time Dask ran it (128 + SIGKILL).
EXIT_WORKER_LOST = 137
#: A sweep's point not run yet (a store's status only, never a process's).
EXIT_PENDING = -1


class CaseError(ValueError):
    """A case (silo, material, source, discretisation) is invalid.

    The message is one line that names the offending key, e.g.
    ``source[1].intensity: must be positive (got -0.1)``.

    Parameters
    ----------
    key : str
        Dotted path of the offending key in the case (``""`` for the whole case).
    reason : str
        Why the value is refused.
    """

    def __init__(self, key, reason):
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}" if key else reason)


class EvolutionError(RuntimeError):
    """The time evolution failed numerically (a NaN, or a negative rolling layer).

    Attributes
    ----------
    state : siloheap.evolution.State or None
        The last good state, from which the run can be inspected or resumed.
    """

    def __init__(self, message, state=None):
        self.state = state
        super().__init__(message)
