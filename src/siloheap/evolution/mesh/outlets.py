r"""The triangulation's open edges: the standing layer held at the floor and the rolling layer let out.

The median-dual control volume C_i of a node i on ∂Ω_h ends on half of each boundary
edge at i. Where such an edge lies on an open part of ∂Ω (the triangulation labels its
boundary edges with the silo's parts, :class:`~siloheap.discretisations.dual.DualFaces`)
the node is an *open node* and carries the open edge's condition, as on the grid
(:mod:`siloheap.evolution.grid.outlets`, docs/open-edges.md §2):

* **u = 0** — the node neither deposits nor erodes;
* **upwind outflow** — the rolling layer leaves through the node's open half-edges
  (total length L_i) with the flux β v_i σ_i L_i, σ_i = max(|Du|_i^up, α): the node's
  uphill slope (the sector slope of :func:`~siloheap.evolution.mesh.kernels.slope_numpy`
  applied to −u: the gradient that the interior's rise towards the node fits, normal to
  the edge in the steady state u = αd), at least the angle of repose.

The outflow is implicit in the exchange's place, v_i ← (v_i + Δt(G_i + f_i))/(1 + Δt o_i),
o_i = β σ_i L_i/|C_i|: v ≥ 0 at any Δt, and the mass that leaves in a step is Δt Σ o_i
v_i^{n+1} |C_i|, recorded per open part. :class:`OpenMeshStepper` is the mesh's stepper
with these terms: the numpy step with ``outlets``, or with the compiled backend the
compiled walled step and :meth:`MeshOutlets.correct` (the open nodes' v + Δt(G + f)
recovered as v^{n+1}(1 + Δt e), then divided by 1 + Δt o; the statistics recomputed).

References
----------
docs/open-edges.md §2; docs/mesh-evolution.md.
"""

from functools import partial

import numpy as np

from ...errors import CaseError
from ...problem.openings import Boundary
from ...problem.options import SECOND
from ..stats import DU_MAX, DU_MIN, DU_SUM, DU_VOLUME, NOT_FINITE, V_MAX, V_MIN
from .stepper import MeshStepper

__all__ = ["MeshOutlets", "OpenMeshStepper", "compiled_open_step"]


class MeshOutlets:
    """The open half-edges of a median dual and the pieces of the scheme they add.

    Parameters
    ----------
    dual : siloheap.discretisations.dual.DualMesh
        With its boundary faces labelled by the silo's parts.

    Attributes
    ----------
    labels : tuple of str
        The open parts.
    nodes : ndarray of int
        The open nodes.
    share : ndarray, shape (len(nodes), len(labels))
        Open boundary length of each open node on each open part (half of each edge).
    rate : ndarray, shape (len(labels),)
        Mass per unit time that left through each open part in the last step.
    """

    def __init__(self, dual):
        faces = dual.boundary
        parts = faces.parts
        opened = [k for k, p in enumerate(parts) if p.kind == "open"]
        self.labels = tuple(parts[k].label for k in opened)
        position = np.full(len(parts), -1)
        position[opened] = np.arange(len(opened))
        which = position[faces.label] if len(faces) else np.zeros(0, dtype=int)
        chosen = which >= 0
        n = dual.n_nodes
        share = np.zeros((n, len(opened)))
        for end in (0, 1):
            np.add.at(share, (faces.nodes[chosen, end], which[chosen]), 0.5 * faces.length[chosen])
        self.nodes = np.flatnonzero(share.sum(axis=1) > 0)
        self.share = share[self.nodes]
        self.inv_volume = dual.inv_volume[self.nodes]
        self.rate = np.zeros(len(self.labels))
        self._sigma = np.zeros(len(self.nodes))

    def exchange(self, e, u, alpha, beta, arrays):
        """The exchange with the outflow rate o_i = β σ_i L_i/|C_i| in its place at the open nodes."""
        from .kernels import slope_numpy

        self._sigma = np.maximum(slope_numpy(-u, arrays)[self.nodes], alpha)
        self._beta = beta
        e = np.array(e, dtype=float)
        e[self.nodes] = beta * self._sigma * self.share.sum(axis=1) * self.inv_volume
        return e

    def drain(self, du, v_new):
        """δu with 0 at the open nodes; records :attr:`rate` from the new v (after :meth:`exchange`)."""
        flux = self._beta * (v_new[self.nodes] * self._sigma)[:, None] * self.share
        self.rate = flux.sum(axis=0)
        du = np.array(du, dtype=float)
        du[self.nodes] = 0.0
        return du


    def correct(self, u, v, u_out, v_out, arrays, alpha, beta, gamma, dt, stats):
        """Turn a step of the walled mesh into the open one: the open nodes' update, the outflow, the statistics."""
        from .kernels import slope_numpy

        e = gamma * (alpha - slope_numpy(u, arrays)[self.nodes])
        supply = v_out[self.nodes] * (1.0 + dt * e)  # v + Δt(G + f)
        o = self.exchange(np.zeros(len(u)), u, alpha, beta, arrays)[self.nodes]
        v_out[self.nodes] = supply / (1.0 + dt * o)
        u_out[self.nodes] = u[self.nodes]
        self.drain(np.zeros(len(u)), v_out)
        du = u_out - u
        stats[DU_MIN], stats[DU_MAX], stats[DU_SUM] = du.min(), du.max(), du.sum()
        stats[V_MIN], stats[V_MAX] = v_out.min(), v_out.max()
        stats[NOT_FINITE] = float(not (np.all(np.isfinite(v_out)) and np.all(np.isfinite(u_out))))
        stats[DU_VOLUME] = (du * arrays.volume).sum()


def compiled_open_step(kernel, outlets):
    """A step with the signature of the mesh's ``step_numpy``: the compiled walled ``kernel``, then :meth:`MeshOutlets.correct`."""

    def step(u, v, f, arrays, alpha, beta, gamma, dt, u_out, v_out, stats):
        kernel(u, v, f, arrays, alpha, beta, gamma, dt, u_out, v_out, stats)
        outlets.correct(u, v, u_out, v_out, arrays, alpha, beta, gamma, dt, stats)

    return step


class OpenMeshStepper(MeshStepper):
    """The mesh's stepper on a silo with open parts: :class:`MeshStepper` with :class:`MeshOutlets`.

    The numpy step with ``outlets``, or with the compiled backend the compiled walled step
    and :meth:`MeshOutlets.correct` (:func:`compiled_open_step`), on one thread.

    Attributes
    ----------
    outlets : MeshOutlets
    """

    def __init__(self, case, options=None):
        from ...discretisations.dual import DualMesh
        from ...discretisations.mesh import mesh_silo
        from .kernels import step_numpy

        if (case.evolution if options is None else options).scheme == SECOND:
            raise CaseError("evolution.scheme", "the second-order mesh step has no open edges: use the first-order one")
        super().__init__(case.replace(boundary=Boundary()), options)
        self.silo = case.silo
        self.mesh = mesh_silo(case.silo, case.h)
        self.dual = DualMesh.from_mesh(self.mesh)
        self.outlets = MeshOutlets(self.dual)
        options = case.evolution if options is None else options
        if options.backend == "numpy":
            self.kernel = partial(step_numpy, outlets=self.outlets)
        else:
            self.kernel = compiled_open_step(self._kernels.numba_step(1), self.outlets)
        self.policy = None
