r"""The evolution's step on the silo's own triangulation: walls without staircases.

.. math::

    v_t = \beta\nabla\cdot(v\nabla u) - \gamma(\alpha - |\nabla u|)v + f, \qquad
    u_t = \gamma(\alpha - |\nabla u|)v, \qquad \partial u/\partial n = 0 \text{ on the walls},

by vertex-centred finite volumes on the triangulation the finite elements use
(:func:`siloheap.discretisations.mesh.mesh_silo`): the median-dual control volumes of
:class:`~siloheap.discretisations.dual.DualMesh`, upwind two-point fluxes with the P1
transmissibility, a monotone upwind slope over the nodes' sectors, the pointwise
implicit exchange of the Cartesian step (:mod:`siloheap.evolution.mesh.kernels`). A
curved wall is the inscribed polygon Ω_h, and the control volumes of the wall nodes
end on it.

The source enters as the P1 load vector: node i receives the mass ∫ f φ_i per unit
time, spread over |C_i| = ∫ φ_i. The load vector sums to ∫_{Ω_h} f, so the poured mass
is exact; a uniform rain gives the rate f at every node. Moving inlets are
re-integrated at every step on the triangles their path can reach, until the end of
their path; from then on the load is integrated once and kept, as a fixed inlet's.

:class:`MeshStepper` holds the mesh and the source and does one step at a time; the
time loop (Δt, stopping, observers) is not here.

References
----------
Finzi Vita, MASCOT 2015, §4; docs/mesh-evolution.md.
"""

import numpy as np

from ...discretisations.dual import DualMesh
from ...errors import CaseError
from ...problem.options import SECOND
from ...threads import worth_threads
from ..stats import N_STATS, StepStats
from ..stepper import Stepper

__all__ = ["MeshStepper", "MeshSources"]

#: The boundary kinds the mesh kernel implements: walls (no flux across a boundary edge).
BOUNDARY_KINDS = ("wall",)


def _reach(mesh, term):
    """The sub-mesh of the triangles a time-dependent term can ever touch (its :meth:`extent`)."""
    extent = term.extent()
    if extent is None:
        return mesh
    from ...discretisations.mesh import Mesh

    lower, upper = extent
    simplex = mesh.points[mesh.cells]
    near = np.all((simplex.max(axis=1) >= lower) & (simplex.min(axis=1) <= upper), axis=1)
    return Mesh(mesh.points, mesh.cells[near])


class MeshSources:
    """The source as the mesh kernel sees it: a rate (mass/area/time) per control volume.

    Parameters
    ----------
    mesh : siloheap.discretisations.mesh.Mesh
    silo : siloheap.problem.domains.Silo
    source : siloheap.problem.sources.Source
    volume : ndarray, shape (n,)
        The control volumes |C_i| (= ∫ φ_i).

    Attributes
    ----------
    constant_after : float
        The time from which the rate no longer changes (0: static; inf: never known);
        from then on the rate at that time is integrated once and kept.
    """

    def __init__(self, mesh, silo, source, volume):
        self.silo = silo
        self.inv_volume = 1.0 / volume
        self.constant_after = source.constant_after
        self.dynamic = [(term, _reach(mesh, term)) for term in source if term.time_dependent]
        static = [term for term in source if not term.time_dependent]
        self.static_load = sum((term.load(mesh, silo) for term in static), np.zeros(len(volume)))
        self.static_rate = self.static_load * self.inv_volume
        self.static_total = float(self.static_load.sum())
        self._rate = self.static_rate.copy()
        self._t = None
        self._total = self.static_total
        self._final = None

    def at(self, t):
        """Rate array (n,) and total mass rate Σ |C_i| f_i = ∫ f at time t."""
        if not self.dynamic:
            return self.static_rate, self.static_total
        if t >= self.constant_after:
            if self._final is None:
                load = self._load(self.constant_after)
                self._final = (load * self.inv_volume, float(load.sum()))
            return self._final
        if t != self._t:
            load = self._load(t)
            np.multiply(load, self.inv_volume, out=self._rate)
            self._t, self._total = t, float(load.sum())
        return self._rate, self._total

    def _load(self, t):
        """The load vector (n,) at time t: the static terms' and the time-dependent terms' frozen at t."""
        load = self.static_load.copy()
        for term, reach in self.dynamic:
            load += term.frozen(t).load(reach, self.silo)
        return load


class MeshStepper(Stepper):
    r"""One step of the two-layer model on the median-dual cells of a silo's triangulation.

    .. math::

        v^{n+1}_i = \frac{v^n_i + \Delta t\,(G_i + f_i)}{1 + \Delta t\,e_i}, \qquad
        u^{n+1}_i = u^n_i + \Delta t\, e_i\, v^{n+1}_i,

    with :math:`G_i = \beta \sum_j T_{ij} v_{up}(u_j - u_i)/|C_i|` and
    :math:`e_i = \gamma(\alpha - |Du|_i)` (:mod:`siloheap.evolution.mesh.kernels`).

    Parameters
    ----------
    case : siloheap.problem.case.Case
        A 2D silo, its source and material, and the mesh size h: the triangulation is
        ``mesh_silo(case.silo, case.h)``.
    options : siloheap.problem.options.EvolutionOptions, optional
        ``case.evolution`` by default: the backend (the compiled kernel or its numpy
        twin) and ``options.threads``, the compiled kernel's thread count (1 = serial; at
        most ``NUMBA_NUM_THREADS`` and the cores of the CPU affinity; None chooses at
        every step, as on the grid: :class:`~siloheap.threads.ThreadPolicy`,
        docs/performance.md §1). The scheme is the conservative upwind one with the
        mesh's own upwind slope, or the second-order one (``scheme = "second"``:
        :mod:`.second_kernels` compiled, :mod:`.second` with the numpy backend); the
        paper's variants are refused.

    Raises
    ------
    siloheap.errors.CaseError
        For a 1D silo, the paper's variants, a source that misses every control volume.

    Attributes
    ----------
    silo, h, source, material
        The case's.
    dual : DualMesh
    mesh : siloheap.discretisations.mesh.Mesh
    shape : tuple
        (n,): layers are node arrays.
    points : ndarray, shape (n, 2)
    volume : ndarray, shape (n,)
        |C_i|.
    area : float
        |Ω_h|.
    first_rate : float
        The rate of the first step from the empty silo, which has none of its own:
        αβ A, A the mesh's largest inverse altitude (αβ√2/h on a Courant
        triangulation, the grid's αβ√d/h).
    inv_altitude, laplacian_rate : float
        A and Λ of :func:`siloheap.evolution.mesh.kernels.stability_rate`.
    static : bool
        True when the source does not change with time.
    policy : siloheap.threads.ThreadPolicy or None
        The thread policy of the compiled kernel (None with the numpy twin): it picks
        the serial or the parallel build of the scheme's compiled step at every step.

    References
    ----------
    Finzi Vita, MASCOT 2015, §4; docs/mesh-evolution.md.
    """

    #: The discretisation, as outputs name it.
    name = "mesh"

    @classmethod
    def suits(cls, case):
        """The triangulation for every 2D silo (asked after the grid): a curved wall is a wall, not a staircase."""
        return case.dim == 2

    def __init__(self, case, options=None):
        from ...discretisations.mesh import mesh_silo
        from . import kernels

        options = case.evolution if options is None else options
        if case.dim != 2:
            raise CaseError("evolution.discretisation", "the triangulation is for 2D silos: use grid in 1D")
        if (options.scheme, options.slope) not in (("conservative", "godunov"), (SECOND, "godunov")):
            raise CaseError(
                "evolution.discretisation",
                "the mesh evolution has the conservative upwind scheme (or the second-order one) and its own "
                "upwind slope: use discretisation = \"grid\" for the paper's variants",
            )
        self._kernels = kernels
        self.silo, self.h, self.source, self.material = case.silo, case.h, case.source, case.material
        self.mesh = mesh = mesh_silo(case.silo, case.h)
        self.dual = DualMesh.from_mesh(mesh)
        self.dual.boundary.require(BOUNDARY_KINDS, "the mesh evolution")
        self.sources = MeshSources(mesh, case.silo, case.source, self.dual.volume)
        if self.sources.static_total <= 0 and not self.sources.dynamic:
            raise CaseError("source", "no mass falls on the mesh")
        self.arrays = kernels.DualArrays.from_dual(self.dual)
        n = self.dual.n_nodes
        compiled = self._compiled(options, n, n)
        #: The compiled step's serial and parallel builds, which the thread policy picks from.
        self._threaded = kernels.step
        if options.scheme == SECOND and compiled:
            from .second_kernels import second_step

            self._threaded = second_step(self.dual)
            self.kernel = self._threaded.for_work(worth_threads(n, n))
        elif options.scheme == SECOND:
            from .second import second_step

            self.kernel = second_step(self.dual)
        else:
            self.kernel = kernels.numba_step(n) if compiled else kernels.step_numpy
        self.shape = (n,)
        self.points = self.dual.points
        self.volume = self.dual.volume
        self.area = self.dual.area
        self.static = not self.sources.dynamic
        self.constant_after = self.sources.constant_after
        self.inv_altitude = float(self.dual.inv_altitude.max())
        self.laplacian_rate = float(self.dual.laplacian_rate.max())
        mat = self.material
        self.first_rate = mat.alpha * mat.beta * self.inv_altitude
        self._stats = np.empty(N_STATS)

    @property
    def n_active(self):
        """Number of nodes (every node is active)."""
        return self.dual.n_nodes

    def initial_state(self):
        """The empty silo: u = v = 0, two arrays of shape (n,)."""
        return np.zeros(self.shape), np.zeros(self.shape)

    def step(self, u, v, t, dt, u_out, v_out):
        """Advance (u, v) at time t by dt into (u_out, v_out).

        Parameters
        ----------
        u, v : ndarray, shape (n,)
        t, dt : float
        u_out, v_out : ndarray, shape (n,)

        Returns
        -------
        stats : StepStats
        mass_rate : float
            Σ |C_i| f_i at time t.
        """
        f, mass_rate = self.sources.at(t)
        mat = self.material
        args = (u, v, f, self.arrays, mat.alpha, mat.beta, mat.gamma, dt, u_out, v_out, self._stats)
        if self.policy is None:
            self.kernel(*args)
        else:
            self._on_threads(self._threaded, *args)
        return StepStats(*self._stats.tolist()), mass_rate

    def stability_rate(self, stats):
        """The rate whose inverse bounds Δt, from a step's statistics."""
        mat = self.material
        return self._kernels.stability_rate(
            stats.outflow_max, stats.v_max, self.inv_altitude, self.laplacian_rate, mat.alpha, mat.beta, mat.gamma
        )

    def mass_rate(self, t):
        """Σ |C_i| f_i = ∫_{Ω_h} f at time t."""
        return self.sources.at(t)[1]

    def source_rate(self, t):
        """The source rate per control volume at time t, shape (n,)."""
        return self.sources.at(t)[0]

    def mass(self, u, v):
        """Σ |C_i| (u_i + v_i): the mass the scheme conserves."""
        return float(self.volume @ (u + v))

    def to_nodes(self, field):
        """Values of a layer at the nodes, shape (n,) (layers already are)."""
        return np.asarray(field)

    def layout(self):
        """What an evolution result needs to draw its node values: the triangles."""
        return {"cells": self.mesh.cells}
