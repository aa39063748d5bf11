r"""The grid scheme's open edges: the standing layer held at the floor and the rolling layer let out.

A node of the masked grid with a boundary face on an open part of ∂Ω (an *open node*:
on the edge itself in the vertex layout, beside it on a staircase or in the cell
layout) carries the open edge's condition (docs/open-edges.md §2):

* **u = 0** — the standing layer is held at the floor: the node neither deposits nor
  erodes (its exchange is replaced), so that u stays at its initial 0;
* **upwind outflow, no condition on v** — the rolling layer leaves through each open
  face F of the node with the flux β v σ_F |F|, σ_F = max((u_in − u_node)/h, α): the
  slope down to the edge from the node's inward neighbour across it (the one-sided
  difference of the interior, as upwinding takes it for a face whose upwind side is
  the node itself), and at least the angle of repose α — grains on the edge fall off
  it, as they roll down a critical slope, even where the heap beside them is still
  flat (a corner between two open edges, the empty table); in the steady state the
  slope at the edge is α and the floor does not act.

In the semi-implicit update the outflow takes the exchange's place at open nodes,

.. math::

    o_i = \frac{\beta}{|cell_i|}\sum_{F \subset \partial cell_i \cap \Gamma_o} \sigma_F |F|, \qquad
    v_i^{n+1} = \frac{v_i^n + \Delta t\,(G_i + f_i)}{1 + \Delta t\, o_i}, \qquad u_i^{n+1} = u_i^n = 0,

implicit in the outflow (v ≥ 0 at any Δt) and conservative: the mass that leaves in the
step is Δt Σ_i o_i v_i^{n+1} |cell_i|, exactly what v loses to the open faces, recorded
per open part (:attr:`Outlets.rate`). :class:`OpenGridStepper` is the grid's stepper with
these terms, on the numpy step (:func:`~siloheap.evolution.grid.scheme.step_numpy`).

References
----------
docs/open-edges.md §2; docs/method.md §5.
"""

from functools import partial

import numpy as np

from ...discretisations.grid import Grid
from ...problem.openings import Boundary
from .stepper import GridStepper

__all__ = ["Outlets", "OpenGridStepper"]


class Outlets:
    """The open faces of a grid and the pieces of the scheme they add.

    Parameters
    ----------
    grid : siloheap.discretisations.grid.Grid
        A grid whose silo has open parts (``grid.boundary`` labels its faces).

    Attributes
    ----------
    node : ndarray of int, shape (k,)
        Position among the active nodes of each open face's node.
    inner : ndarray of int, shape (k,)
        Position of the node's neighbour across it, on the inward side (−1: none).
    coef : ndarray, shape (k,)
        |F| / |cell| of each face.
    length : ndarray, shape (k,)
        |F| (1 at the end of an interval).
    part : ndarray of int, shape (k,)
        Position of each face's part among :attr:`labels`.
    labels : tuple of str
        The open parts, in the order of the silo's boundary parts.
    nodes : ndarray of int
        The open nodes (sorted, unique).
    rate : ndarray, shape (len(labels),)
        Mass per unit time that left through each open part in the last step
        (β v^{n+1} σ_F |F| summed over its faces).
    """

    def __init__(self, grid):
        faces = grid.boundary
        parts = faces.parts
        kinds = np.array([p.kind == "open" for p in parts], dtype=bool)
        chosen = kinds[faces.label] if len(faces) else np.zeros(0, dtype=bool)
        opened = [k for k in range(len(parts)) if kinds[k]]
        self.labels = tuple(parts[k].label for k in opened)
        position = np.full(len(parts), -1)
        position[opened] = np.arange(len(opened))
        ny, nx = grid.shape
        flat = faces.flat[chosen]
        axis, side = faces.axis[chosen], faces.side[chosen]
        row, col = flat // nx, flat % nx
        ncol = col - np.where(axis == 0, side, 0)
        nrow = row - np.where(axis == 1, side, 0)
        inside = (ncol >= 0) & (ncol < nx) & (nrow >= 0) & (nrow < ny)
        neighbour = nrow * nx + ncol
        active = np.zeros(nx * ny, dtype=bool)
        active[grid.index] = True
        inside[inside] &= active[neighbour[inside]]
        self.node = faces.node[chosen]
        self.inner = np.where(inside, np.searchsorted(grid.index, np.where(inside, neighbour, 0)), -1)
        self.length = faces.length[chosen]
        self.coef = self.length / grid.volume.reshape(-1)[flat]
        self.part = position[faces.label[chosen]]
        self.nodes = np.unique(self.node)
        self.h = grid.h
        self.n = grid.n_active
        self.rate = np.zeros(len(self.labels))
        self._sigma = np.zeros(len(self.node))

    def __len__(self):
        return len(self.node)

    def slopes(self, u, alpha):
        """σ_F = max((u_in − u_node)/h, α) on each open face, shape (k,); u at the active nodes (n,)."""
        up = np.where(self.inner >= 0, u[np.maximum(self.inner, 0)], u[self.node])
        return np.maximum((up - u[self.node]) / self.h, alpha)

    def outflow_rate(self, u, alpha, beta):
        """o_i = β Σ_F σ_F |F| / |cell_i| at the n nodes (0 away from the open nodes)."""
        self._sigma = self.slopes(u, alpha)
        return np.bincount(self.node, beta * self.coef * self._sigma, minlength=self.n)

    def exchange(self, e, u, alpha, beta):
        """The exchange e with the outflow rate o in its place at the open nodes (u = 0 held there)."""
        e = np.array(e, dtype=float)
        e[self.nodes] = self.outflow_rate(u, alpha, beta)[self.nodes]
        self._beta = beta
        return e

    def drain(self, du, v_new, dt):
        """The growth δu with 0 at the open nodes; records :attr:`rate` from the new v (call after :meth:`exchange`)."""
        flux = self._beta * v_new[self.node] * self._sigma * self.length
        self.rate = np.bincount(self.part, flux, minlength=len(self.labels))
        du = np.array(du, dtype=float)
        du[self.nodes] = 0.0
        return du


class OpenGridStepper(GridStepper):
    """The grid's stepper on a silo with open parts: :class:`GridStepper` with :class:`Outlets`.

    The step is the numpy step of the scheme with the open faces' terms
    (:func:`~siloheap.evolution.grid.scheme.step_numpy` with ``outlets``), one step at a
    time (no compiled blocks) whatever the backend.

    Attributes
    ----------
    outlets : Outlets
    """

    def __init__(self, case, options=None):
        from ...errors import CaseError
        from .scheme import step_numpy

        if (case.evolution if options is None else options).scheme == "second":  # the second-order scheme (issue 19)
            raise CaseError("evolution.scheme", "open edges have the first-order scheme only: drop scheme = \"second\"")
        super().__init__(case.replace(boundary=Boundary()), options)
        self.grid = Grid(case.silo, case.h)
        self.outlets = Outlets(self.grid)
        self.kernel = partial(step_numpy, outlets=self.outlets)
        self.policy = None
        self.block_steps = 1

    def linearisation(self, t=0.0):
        """None: the open grid has no Jacobian here (and no similarity state)."""
        return None
