"""The package's exceptions: bad input and numerical failure."""

__all__ = ["CaseError", "EvolutionError"]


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
