"""Steppers: one step of a discretised evolution, with named statistics.

A stepper is the part of the evolution that a discretisation provides: the layers'
storage, the source as a rate per control volume, one step of the scheme, and the
stability rate that sets the next Δt. The loop (:mod:`siloheap.evolution.loop`)
knows nothing else of the discretisation, and asks the stepper classes which of them
a case's ``discretisation = "auto"`` takes (:meth:`Stepper.suits`). Every stepper is
made the same way, ``Stepper(case, options)``. The grid's stepper is
:class:`siloheap.evolution.grid.stepper.GridStepper`, the triangulation's
:class:`siloheap.evolution.mesh.stepper.MeshStepper`.

What the steppers share is here: the backend (the compiled kernels or their numpy
twins) and, for the compiled ones, the thread count of each call, chosen by a
:class:`~siloheap.threads.ThreadPolicy` and run through a
:class:`~siloheap.threads.Threaded` pair of serial and parallel kernels.

References
----------
docs/method.md §5; docs/performance.md §1.
"""

from abc import ABC, abstractmethod

import numpy as np

from ..errors import CaseError
from ..problem.options import BACKENDS
from ..threads import ThreadPolicy, worth_threads

__all__ = ["Stepper"]


class Stepper(ABC):
    """One step of a discretised evolution.

    Parameters
    ----------
    case : siloheap.problem.case.Case
        The silo, the source, the material and the size h of the discretisation.
    options : siloheap.problem.options.EvolutionOptions, optional
        The scheme, the backend and the threads (``options.threads``, where the options
        have it); ``case.evolution`` by default.

    Attributes
    ----------
    name : str
        The discretisation, as outputs name it ("grid", "mesh").
    shape : tuple
        Shape of the layer arrays u and v.
    area : float
        Measure of the discrete silo (the sum of the control volumes).
    points : ndarray, shape (n, d)
        The active nodes, in the order of :meth:`to_nodes`.
    first_rate : float
        The rate that sets the first step from the empty silo, which has none.
    static : bool
        True when the source does not change with time.
    constant_after : float
        The time from which the source no longer changes (0 when static, the end of a
        moving inlet's path, inf with a function of t): the step is a static source's
        from then on, blocks may be taken and the stop rules are armed.
    """

    shape: tuple
    area: float
    points: np.ndarray
    first_rate: float
    static: bool
    constant_after: float = 0.0
    name: str
    #: The most steps :meth:`block` takes in one call; 1: the stepper has no blocks.
    block_steps: int = 1
    #: The open faces of a silo with open edges and their outflow (None: every face a wall).
    outlets = None
    #: The thread policy of the compiled kernels; None with the numpy twins.
    policy = None

    @abstractmethod
    def __init__(self, case, options=None):
        """Build the discretisation of ``case`` and its step as ``options`` ask."""

    @classmethod
    def suits(cls, case):
        """Whether ``discretisation = "auto"`` takes this stepper for ``case`` (asked in turn, grid first)."""
        return False

    def _compiled(self, options, nodes, parts):
        """Whether ``options.backend`` asks for the compiled kernels; sets :attr:`policy` if so.

        ``nodes`` and ``parts`` (the independent parts a parallel step shares out: the
        grid's rows, the mesh's nodes) say whether the work is worth threads at all
        (:func:`~siloheap.threads.worth_threads`).

        Raises
        ------
        siloheap.errors.CaseError
            If the backend is not one of :data:`~siloheap.problem.options.BACKENDS`.
        """
        backend = options.backend
        if backend not in BACKENDS:
            raise CaseError("evolution.backend", f"must be one of {', '.join(BACKENDS)} (got {backend!r})")
        if backend != "numba":
            self.policy = None
            return False
        self.policy = ThreadPolicy(worth_threads(nodes, parts), getattr(options, "threads", None))
        return True

    def _on_threads(self, kernel, *args, steps=None):
        """``kernel(threads, *args)`` on the thread count the policy chooses now, timed by it; its value.

        ``kernel`` is a :class:`~siloheap.threads.Threaded` pair; ``steps`` gives the
        number of steps a call took from its value (a block of steps; one by default),
        so that the policy times a step.
        """
        self._call = (kernel, args, steps)
        try:
            self.policy.run(self._run_call)
            return self._value
        finally:
            self._call = self._value = None

    def _run_call(self, threads):
        """The call under way (:meth:`_on_threads`) on this many threads; the steps it took."""
        kernel, args, steps = self._call
        self._value = value = kernel(threads, *args)
        return None if steps is None else steps(value)

    def initial_state(self):
        """The empty silo: u = v = 0, two arrays of :attr:`shape`."""
        return np.zeros(self.shape), np.zeros(self.shape)

    @abstractmethod
    def step(self, u, v, t, dt, u_out, v_out):
        """Advance (u, v) at time t by dt into (u_out, v_out).

        Returns
        -------
        stats : siloheap.evolution.stats.StepStats
        mass_rate : float
            Σ |cell| f at time t: the mass poured per unit time during the step.
        """

    def block(self, u, v, u_next, v_next, t, rate, poured, target, controller, horizon, max_steps):
        """Up to ``max_steps`` steps of the loop from (u, v) at time t in one call (where :attr:`block_steps` > 1).

        Each step takes the loop's Δt (``controller``'s rule from the stability rate,
        ``rate`` the state's, NaN before the first step), lands on ``target`` at the
        latest, and the block ends at the trackers' ``horizon``
        (:class:`~siloheap.evolution.trackers.Horizon`) or before a step the loop must
        take itself. The states alternate between (u, v) and (u_next, v_next) (see
        :data:`siloheap.evolution.grid.blocks.block`).

        Returns
        -------
        n : int
            Accepted steps.
        steps : dict of ndarray
            The scalars of each accepted step by the names of
            :data:`siloheap.evolution.grid.blocks.RECORD`, n entries each.
        """
        raise NotImplementedError

    @abstractmethod
    def stability_rate(self, stats):
        """The rate whose inverse bounds Δt, from a step's statistics."""

    @abstractmethod
    def mass(self, u, v):
        """Σ |cell| (u + v): the mass the scheme conserves."""

    @abstractmethod
    def to_nodes(self, field):
        """Values of a layer array at the active nodes, shape (n,)."""

    @property
    @abstractmethod
    def n_active(self):
        """Number of active nodes."""

    def mass_rate(self, t):
        """Σ |cell| f at time t."""
        raise NotImplementedError

    def linearisation(self, t=0.0):
        """The scheme's semi-discrete system at the source of time t, for the stability analysis.

        An object with the rate and its Jacobian on the active nodes (``rate_vector(x)``,
        ``jacobian(x)``, ``null_vectors()``, ``polish(U, V)``: Newton's method for the
        similarity state), as :class:`siloheap.evolution.grid.scheme.SemiDiscrete`; None
        where the discretisation or its scheme has no Jacobian (the default).
        """
        return None
