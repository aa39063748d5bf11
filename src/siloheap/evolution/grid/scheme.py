r"""The grid scheme, defined once: its rate, its time update, and the Jacobian of its rate.

On the active nodes of the masked grid the scheme integrates the semi-discrete system

.. math::

    \frac{d}{dt}\begin{pmatrix} u \\ v \end{pmatrix} = R(u, v) =
    \begin{pmatrix} e\,v \\ G(u, v) + f - e\,v \end{pmatrix}, \qquad
    e = \gamma(\alpha - |Du|),

built from three pieces, each a function here that returns its value and, when asked,
its partial derivatives:

* the **face slopes** :math:`s = (u_b - u_a)/h` on the open faces of each direction
  (:func:`face_slopes`; no face crosses a wall, which is the homogeneous Neumann
  condition), and from them the one-sided differences :math:`D^+u`, :math:`D^-u` at
  the nodes (:func:`one_sided`);
* the **slope** per direction, combined as :math:`|Du| = \sqrt{\sum_k g_k^2}`:
  ``godunov`` :math:`g = \max(D^-u, -D^+u, 0)` (:func:`godunov_slope`) or the paper's
  ``maxabs`` :math:`g = \max(|D^-u|, |D^+u|)` (:func:`maxabs_slope`), and the
  **exchange** :math:`e = \gamma(\alpha - |Du|)` (:func:`exchange_rate`);
* the **transport** G: ``conservative`` upwind fluxes
  :math:`q = -\beta v_{up} s`, :math:`v_{up} = v_b` if s > 0 else :math:`v_a`, with
  :math:`G_a \mathrel{-}= q/|cell_a|`, :math:`G_b \mathrel{+}= q/|cell_b|` per unit
  extent along the direction (:func:`upwind_transport`), or the paper's node-based
  formula (:func:`node_transport`, neither conservative nor positive; kept for
  comparison).

The **time update** is semi-implicit (:func:`semi_implicit_update`): explicit in the
transport, pointwise implicit in the exchange,

.. math::

    v^{n+1} = \frac{v^n + \Delta t\,(G + f)}{1 + \Delta t\,e}, \qquad
    u^{n+1} = u^n + \Delta t\, e\, v^{n+1}.

:func:`step_numpy`, the readable reference of the evolution's step, is exactly these
pieces and this update (plus the step's statistics); the compiled rows of
:mod:`siloheap.evolution.grid.kernels` follow the same formulas and are tested against
it on random states.

**The Jacobian** of R (:class:`SemiDiscrete`, for the conservative transport and the
Godunov slope) is assembled from the partial derivatives the same piece functions
return, by the chain rule through the face slopes (∂s/∂u_b = 1/h = −∂s/∂u_a):
:math:`\partial R_u/\partial u = \mathrm{diag}(v) D`, :math:`\partial R_u/\partial v =
\mathrm{diag}(e)`, :math:`\partial R_v/\partial u = T_u - \mathrm{diag}(v) D`,
:math:`\partial R_v/\partial v = T_v - \mathrm{diag}(e)`, with D = ∂e/∂u, T_u = ∂G/∂u,
T_v = ∂G/∂v. A piece's value and its partials sit in one function, so the rate and the
Jacobian cannot drift apart. Where the Godunov maximum or the upwind switch has two
tied branches (within :data:`TIE_RTOL` · α) the partials are the mean of the tied
one-sided ones, an element of Clarke's generalised Jacobian (docs/stability.md §1).

:func:`newton_similarity` solves the steady equations R(U, V) = (c, 0) of the rising
heap by Newton's method with that Jacobian: the discrete similarity state.

References
----------
Finzi Vita, MASCOT 2015, §4 (the scheme); docs/method.md §5; docs/stability.md §1.
"""

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ...discretisations.grid import Grid
from ...problem.options import SLOPES, TRANSPORTS
from ..stats import record_step
from .kernels import SLOPE, TRANSPORT

__all__ = [
    "TIE_RTOL", "TIES", "NEWTON_RTOL", "NEWTON_MAX_ITER", "LINEARISED",
    "Direction", "open_faces",
    "face_slopes", "one_sided", "godunov_slope", "maxabs_slope", "exchange_rate", "upwind_transport", "node_transport",
    "SLOPE_PIECES", "TRANSPORT_PIECES",
    "semi_implicit_update", "step_numpy",
    "SemiDiscrete", "rate", "source_rates",
    "mean_intensity", "newton_similarity", "iterations_converged",
]  # fmt: skip

#: Branches of a maximum (or the sign of a face slope) closer than TIE_RTOL·α count as
#: tied; the Jacobian then takes the mean of their derivatives. Newton's method leaves
#: the mirror-image differences of a symmetric state equal to ~1e-14.
TIE_RTOL = 1e-9
#: The Jacobian's rule where two branches tie: their mean, or the D⁻ (D⁺) branch.
TIES = ("mean", "minus", "plus")
#: Newton on the steady equations stops when max|R − (c, 0)| < NEWTON_RTOL · c.
NEWTON_RTOL = 1e-11
NEWTON_MAX_ITER = 30
#: The variants (transport, slope) whose pieces give their partial derivatives, so
#: that :class:`SemiDiscrete` has their Jacobian.
LINEARISED = (("conservative", "godunov"),)


# ---------------------------------------------------------------------------------------
# The faces of the masked grid
# ---------------------------------------------------------------------------------------


class Direction(NamedTuple):
    """The open faces of one grid direction, on a numbering of the active nodes."""

    a: np.ndarray  #: lower (left) node of each open face, shape (faces,)
    b: np.ndarray  #: upper (right) node of each open face
    h: float  #: grid spacing along the direction
    inv: np.ndarray  #: 1 / extent along the direction of each node's control volume, shape (n,)


def open_faces(mask, inv_ext_x, inv_ext_y, spacing):
    """The active nodes of a masked grid and the open faces between them, per direction.

    A face is open when both its nodes are active; a face towards an inactive node
    (or the grid's edge) is a wall, through which nothing flows.

    Parameters
    ----------
    mask : ndarray of bool, shape (Ny, Nx)
    inv_ext_x : ndarray, shape (Nx,)
        1 / (x-extent of the control volumes).
    inv_ext_y : ndarray, shape (Ny,)
        1 / (y-extent of the control volumes) (unused when Ny = 1).
    spacing : (float, float)
        Grid spacing along x and y.

    Returns
    -------
    index : ndarray of int, shape (n,)
        Flat grid index of each active node (C order): node k is ``index[k]``.
    directions : list of Direction
        x first, then y (none along an axis of one node).
    """
    mask = np.asarray(mask, dtype=bool)
    index = np.flatnonzero(mask)
    n = len(index)
    number = np.full(mask.size, -1, dtype=np.int64)
    number[index] = np.arange(n)
    number = number.reshape(mask.shape)
    directions = []
    for axis, h, inv in ((1, spacing[0], inv_ext_x[None, :]), (0, spacing[1], inv_ext_y[:, None])):
        if mask.shape[axis] == 1:
            continue
        lo = [slice(None), slice(None)]
        hi = [slice(None), slice(None)]
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        a, b = number[tuple(lo)], number[tuple(hi)]
        open_ = (a >= 0) & (b >= 0)
        inv_nodes = np.broadcast_to(inv, mask.shape).reshape(-1)[index]
        directions.append(Direction(a[open_], b[open_], h, inv_nodes))
    return index, directions


# ---------------------------------------------------------------------------------------
# The pieces of the rate, each with its partial derivatives
# ---------------------------------------------------------------------------------------


def face_slopes(directions, u):
    """The face slopes s = (u_b − u_a)/h of each direction's open faces.

    Linear in u: ∂s/∂u_b = 1/h, ∂s/∂u_a = −1/h (the chain rule of the Jacobian divides
    by h).
    """
    return [(u[d.b] - u[d.a]) / d.h for d in directions]


def one_sided(direction, s, n):
    """D⁺u and D⁻u at the n nodes from one direction's face slopes; 0 across a wall."""
    plus = np.zeros(n)
    minus = np.zeros(n)
    plus[direction.a] = s
    minus[direction.b] = s
    return plus, minus


def godunov_slope(direction, s, n, derivative=False, tol=0.0, tie="mean"):
    """The Godunov slope g = max(D⁻u, −D⁺u, 0) of one direction at the n nodes, from its slopes s.

    Returns g, shape (n,), and with ``derivative`` also wm, wp: ∂g/∂D⁻u = wm and
    ∂g/∂D⁺u = −wp, the weights of the branches tied within ``tol`` (0 where the
    maximum is 0 alone); where D⁻u and −D⁺u tie (not with 0), ``tie`` takes their
    mean or the named one.
    """
    cand_m = np.full(n, -np.inf)
    cand_p = np.full(n, -np.inf)
    cand_m[direction.b] = s
    cand_p[direction.a] = -s
    g = np.maximum(np.maximum(cand_m, cand_p), 0.0)
    if not derivative:
        return g
    tm = np.abs(cand_m - g) <= tol
    tp = np.abs(cand_p - g) <= tol
    tz = np.abs(0.0 - g) <= tol
    count = tm.astype(float) + tp + tz
    wm, wp = tm / count, tp / count
    if tie != "mean":
        # One-sided: where the two differences tie (and not with 0), the named one.
        both = tm & tp & ~tz
        wm = np.where(both, float(tie == "minus"), wm)
        wp = np.where(both, float(tie == "plus"), wp)
    return g, wm, wp


def maxabs_slope(direction, s, n, derivative=False):
    """The paper's slope g = max(|D⁻u|, |D⁺u|) of one direction at the nodes (no partials)."""
    if derivative:
        raise NotImplementedError("the maxabs slope has no Jacobian here (LINEARISED)")
    plus, minus = one_sided(direction, s, n)
    return np.maximum(np.abs(minus), np.abs(plus))


#: The slope piece of each variant of :data:`SLOPES`.
SLOPE_PIECES = {"godunov": godunov_slope, "maxabs": maxabs_slope}


def exchange_rate(gs, alpha, gamma, derivative=False):
    """e = γ(α − |Du|), |Du| = √(Σ_k g_k²), from the slopes g_k of the directions.

    With ``derivative`` also the list of ∂e/∂g_k = −γ g_k/|Du| (0 where |Du| = 0: a
    zero gradient contributes nothing).
    """
    g2 = 0
    for g in gs:
        g2 = g2 + g * g
    norm = np.sqrt(g2)
    e = gamma * (alpha - norm)
    if not derivative:
        return e
    safe = np.where(norm > 0, norm, 1.0)
    return e, [np.where(norm > 0, -gamma * g / safe, 0.0) for g in gs]


def upwind_transport(direction, s, v, n, beta, out=None, derivative=False, tol=0.0):
    """The conservative upwind transport of one direction at the nodes.

    q = −β v_up s on each open face (v_up = v_b if s > 0, else v_a); node a loses
    q/|cell_a| and node b gains q/|cell_b| (per unit extent along the direction).

    Returns ``out`` (default zeros) with this direction's part of G added, and with
    ``derivative`` also the partials [(rows, dG_ds, dG_dvb, dG_dva)] of G at the
    a-ends and then the b-ends of the faces with respect to the face's s, v_b and v_a
    (where |s| ≤ tol the upwind value is the mean of v_a and v_b).
    """
    a, b, inv = direction.a, direction.b, direction.inv
    v_up = np.where(s > 0, v[b], v[a])
    q = -beta * v_up * s
    out = np.zeros(n) if out is None else out
    out -= np.bincount(a, q * inv[a], minlength=n)
    out += np.bincount(b, q * inv[b], minlength=n)
    if not derivative:
        return out
    theta = np.where(s > tol, 1.0, np.where(s < -tol, 0.0, 0.5))
    v_up = theta * v[b] + (1 - theta) * v[a]
    partials = []
    # dq = −β [v_up ds + s (θ dv_b + (1 − θ) dv_a)]; dG_a = −dq/|cell_a|, dG_b = +dq/|cell_b|.
    for rows, sign in ((a, 1.0), (b, -1.0)):
        c = sign * beta * inv[rows]
        partials.append((rows, c * v_up, c * s * theta, c * s * (1 - theta)))
    return out, partials


def node_transport(direction, s, v, n, beta, out=None, derivative=False):
    """The paper's node-based transport of one direction, added to ``out`` (no partials).

    G_i = β(v_{i+1}D_{i+1} − v_iD_i)/|cell_i| if D_i > 0, else β(v_iD_i − v_{i−1}D_{i−1})/|cell_i|,
    D the one-sided difference of larger absolute value (0 beyond a wall).
    """
    if derivative:
        raise NotImplementedError("the node transport has no Jacobian here (LINEARISED)")
    plus, minus = one_sided(direction, s, n)
    d = np.where(np.abs(plus) >= np.abs(minus), plus, minus)
    vd = v * d
    ahead = np.zeros(n)
    behind = np.zeros(n)
    ahead[direction.a] = vd[direction.b]
    behind[direction.b] = vd[direction.a]
    forward = ahead - vd
    backward = vd - behind
    out = np.zeros(n) if out is None else out
    out += beta * np.where(d > 0, forward, backward) * direction.inv
    return out


#: The transport piece of each variant of :data:`TRANSPORTS`.
TRANSPORT_PIECES = {"conservative": upwind_transport, "node": node_transport}


def _outflow(direction, s, n, beta, transport):
    """β Σ_out |s| / |cell| of one direction: the rate at which transport empties a node."""
    plus, minus = one_sided(direction, s, n)
    if transport == "conservative":
        return beta * (np.where(plus < 0, -plus, 0.0) + np.where(minus > 0, minus, 0.0)) * direction.inv
    return beta * np.abs(np.where(np.abs(plus) >= np.abs(minus), plus, minus)) * direction.inv


def semi_implicit_update(v, e, supply, dt):
    """The time update: v ← (v + Δt (G + f))/(1 + Δt e), u ← u + Δt e v.

    From the rolling layer v, the exchange e and the supply G + f at the nodes (each
    shape (n,)): the growth δu = Δt e v^{n+1} of the standing layer and v^{n+1}.
    """
    v_new = (v + dt * supply) / (1.0 + dt * e)
    return dt * e * v_new, v_new


# ---------------------------------------------------------------------------------------
# The step's numpy twin: the pieces and the update, with the step's statistics
# ---------------------------------------------------------------------------------------


def step_numpy(u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats, outlets=None):
    """One step of the scheme in plain numpy: the rate's pieces and the semi-implicit update.

    The reference of the compiled step (:func:`siloheap.evolution.grid.kernels.numba_step`,
    same signature). Like it, it also writes, per row and for the grid, the statistics
    the time loop needs (:data:`siloheap.evolution.grid.kernels.STATS`): the largest
    outflow-and-erosion rate β Σ_out |s|/|cell| + γ max(|Du| − α, 0) of the starting
    state, the extremes and sums of the growth δu, the extremes of the new v, and
    whether a new value is not finite.

    Parameters
    ----------
    u, v : ndarray, shape (Ny, Nx)
        Standing and rolling layers at step n (zero at inactive nodes).
    f : ndarray, shape (Ny, Nx)
        Source rate: mass per unit volume and time in each control volume.
    mask : ndarray of bool or uint8, shape (Ny, Nx)
        Active nodes.
    inv_ext_x : ndarray, shape (Nx,)
        1 / (x-extent of the control volumes).
    inv_ext_y : ndarray, shape (Ny,)
        1 / (y-extent of the control volumes) (unused when Ny = 1).
    params : ndarray, shape (len(PARAMS),)
        1 / grid spacing along x and y, α, β, γ, Δt and the flags from
        :data:`TRANSPORTS` and :data:`SLOPES`
        (:func:`siloheap.evolution.grid.kernels.step_parameters`).
    u_out, v_out : ndarray, shape (Ny, Nx)
        Receive the state at step n + 1 (inactive nodes unchanged).
    stats : ndarray, shape (Ny + 1, N_STATS)
        Receives the statistics of each row, and in its last row those of the grid.
    outlets : siloheap.evolution.grid.outlets.Outlets, optional
        Open faces: u held at 0 and an implicit outflow at their nodes (docs/open-edges.md §2).
    """
    inv_hx, inv_hy, alpha, beta, gamma, dt = params[:TRANSPORT]
    transport, slope = TRANSPORTS[int(params[TRANSPORT])], SLOPES[int(params[SLOPE])]
    m = mask.astype(bool)
    index, directions = open_faces(m, inv_ext_x, inv_ext_y, (1.0 / inv_hx, 1.0 / inv_hy))
    n = len(index)
    un, vn, fn = (np.asarray(a, dtype=float).reshape(-1)[index] for a in (u, v, f))
    slopes = face_slopes(directions, un)
    e = exchange_rate([SLOPE_PIECES[slope](d, s, n) for d, s in zip(directions, slopes)], alpha, gamma)
    e = e if outlets is None else outlets.exchange(e, un, alpha, beta)
    g = np.zeros(n)
    outflow = np.zeros(n)
    for d, s in zip(directions, slopes):
        TRANSPORT_PIECES[transport](d, s, vn, n, beta, out=g)
        outflow += _outflow(d, s, n, beta, transport)
    outflow += np.maximum(-e, 0.0)
    du_n, v_new_n = semi_implicit_update(vn, e, g + fn, dt)
    du_n = du_n if outlets is None else outlets.drain(du_n, v_new_n, dt)
    v_new = np.array(v, dtype=float)
    du = np.zeros(u.shape)
    out = np.zeros(u.shape)
    v_new.reshape(-1)[index] = v_new_n
    du.reshape(-1)[index] = du_n
    out.reshape(-1)[index] = outflow
    u_out[...] = u + du
    v_out[...] = v_new
    record_step(stats, m, u, du, v_new, out, inv_ext_x, inv_ext_y)


# ---------------------------------------------------------------------------------------
# The semi-discrete system on the active nodes, and its Jacobian
# ---------------------------------------------------------------------------------------


class SemiDiscrete:
    """The scheme's rate R(u, v) on the active nodes of a grid, and its Jacobian.

    Parameters
    ----------
    grid : siloheap.discretisations.grid.Grid
    material : siloheap.problem.material.Material
    f : ndarray, shape (Ny, Nx)
        Source rate (mass per unit volume and time) of each control volume.
    tie : {"mean", "minus", "plus"}
        Derivative of the Godunov maximum where two branches tie: the mean of the
        tied one-sided derivatives (default), or the D⁻ (D⁺) branch when it is one
        of them.
    transport, slope : str
        The scheme's variant (:data:`TRANSPORTS`, :data:`SLOPES`); the Jacobian is
        there for those of :data:`LINEARISED`, the rate for all.

    Attributes
    ----------
    n : int
        Number of active nodes; states are vectors x = (u, v) of length 2n on them.
    weights : ndarray, shape (2n,)
        w = (|cell|, |cell|): wᵀR(x) = Σ|cell| f for every x (mass balance).
    """

    def __init__(self, grid, material, f, tie="mean", transport="conservative", slope="godunov"):
        if tie not in TIES:
            raise ValueError(f"tie must be one of {TIES} (got {tie!r})")
        if transport not in TRANSPORTS or slope not in SLOPES:
            raise ValueError(f"no scheme ({transport!r}, {slope!r}): transports {TRANSPORTS}, slopes {SLOPES}")
        self.grid = grid
        self.material = material
        self.alpha, self.beta, self.gamma = float(material.alpha), float(material.beta), float(material.gamma)
        self.f = np.where(grid.mask, np.asarray(f, dtype=float), 0.0)
        self.tie = tie
        self.transport_kind, self.slope_kind = transport, slope
        self.n = grid.n_active
        self.index = grid.index
        self.h = grid.h
        self.tol = TIE_RTOL * self.alpha
        vol = grid.to_nodes(grid.volume)
        self.weights = np.concatenate([vol, vol])
        _, self.directions = open_faces(grid.mask, 1.0 / grid.extents[0], 1.0 / grid.extents[1], (grid.h, grid.h))
        self.f_nodes = grid.to_nodes(self.f)

    @classmethod
    def from_case(cls, case, h=None, scale=1.0, tie="mean"):
        """The rate of a case's scheme on its grid (spacing ``h``, default the case's).

        The source is ``scale`` times the case's.
        """
        grid = Grid(case.silo, case.h if h is None else h)
        return cls(grid, case.material, scale * source_rates(case, grid), tie=tie)

    def scaled(self, factor):
        """The same system with the source factor · f."""
        return SemiDiscrete(
            self.grid, self.material, factor * self.f, tie=self.tie, transport=self.transport_kind,
            slope=self.slope_kind,
        )  # fmt: skip

    @property
    def linearised(self):
        """Whether this variant of the scheme has its Jacobian here (:data:`LINEARISED`)."""
        return (self.transport_kind, self.slope_kind) in LINEARISED

    # -- plumbing -----------------------------------------------------------------------

    def split(self, x):
        """(u, v) at the active nodes from a state vector x of length 2n."""
        return x[: self.n], x[self.n :]

    def to_grid(self, values):
        """A grid array (Ny, Nx) from values at the active nodes (zero elsewhere)."""
        return self.grid.from_nodes(values, fill=0.0)

    def null_vectors(self):
        """The translation mode r = (1, 0) (Jr = 0) and the mass balance l = w (lᵀJ = 0), each (2n,)."""
        return np.concatenate([np.ones(self.n), np.zeros(self.n)]), self.weights

    def _differences(self, u):
        """Per direction: the face slopes and the nodes' D⁺u, D⁻u (0 across walls)."""
        return [(s, *one_sided(d, s, self.n)) for d, s in zip(self.directions, face_slopes(self.directions, u))]

    # -- the rate -----------------------------------------------------------------------

    def exchange(self, u):
        """e(u) = γ(α − |Du|) at the active nodes, shape (n,)."""
        piece = SLOPE_PIECES[self.slope_kind]
        gs = [piece(d, s, self.n) for d, s in zip(self.directions, face_slopes(self.directions, u))]
        return exchange_rate(gs, self.alpha, self.gamma)

    def transport(self, u, v):
        """G(u, v) at the active nodes, shape (n,)."""
        piece = TRANSPORT_PIECES[self.transport_kind]
        out = np.zeros(self.n)
        for d, s in zip(self.directions, face_slopes(self.directions, u)):
            piece(d, s, v, self.n, self.beta, out=out)
        return out

    def rate_vector(self, x, f_scale=1.0):
        """R(x) for the state vector x = (u, v), shape (2n,); source f_scale·f."""
        u, v = self.split(x)
        ev = self.exchange(u) * v
        return np.concatenate([ev, self.transport(u, v) + f_scale * self.f_nodes - ev])

    def rate(self, u, v):
        """R(u, v) on grid arrays (Ny, Nx): (R_u, R_v), zero at inactive nodes."""
        r = self.rate_vector(np.concatenate([self.grid.to_nodes(u), self.grid.to_nodes(v)]))
        ru, rv = self.split(r)
        return self.to_grid(ru), self.to_grid(rv)

    # -- the Jacobian -------------------------------------------------------------------

    def _require_linearised(self):
        if not self.linearised:
            raise NotImplementedError(
                f"the scheme ({self.transport_kind}, {self.slope_kind}) has no Jacobian here: only {LINEARISED}"
            )

    def _exchange_derivative(self, u):
        """e(u) and D = ∂e/∂u (sparse n × n): the slope's and the exchange's partials."""
        n = self.n
        slopes = face_slopes(self.directions, u)
        gs, weights = [], []
        for d, s in zip(self.directions, slopes):
            g, wm, wp = godunov_slope(d, s, n, derivative=True, tol=self.tol, tie=self.tie)
            gs.append(g)
            weights.append((wm, wp))
        e, de_dg = exchange_rate(gs, self.alpha, self.gamma, derivative=True)
        nodes = np.arange(n)
        rows, cols, vals = [], [], []
        # D⁻u_i = (u_i − u_left)/h and D⁺u_i = (u_right − u_i)/h.
        for d, dg, (wm, wp) in zip(self.directions, de_dg, weights):
            left = np.full(n, -1)
            right = np.full(n, -1)
            left[d.b] = d.a
            right[d.a] = d.b
            coef = dg / d.h
            m = wm > 0
            p = wp > 0
            rows += [nodes, nodes[m], nodes[p]]
            cols += [nodes, left[m], right[p]]
            vals += [coef * (wm + wp), -coef[m] * wm[m], -coef[p] * wp[p]]
        D = (
            sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
            if rows
            else sp.csr_matrix((n, n))
        )
        return e, D

    def _transport_derivative(self, u, v):
        """T_u = ∂G/∂u and T_v = ∂G/∂v (sparse n × n each): the transport's partials."""
        n = self.n
        tu, tv = ([], [], []), ([], [], [])
        for d, s in zip(self.directions, face_slopes(self.directions, u)):
            _, partials = upwind_transport(d, s, v, n, self.beta, derivative=True, tol=self.tol)
            for rows, dg_ds, dg_dvb, dg_dva in partials:
                # ∂s/∂u_b = 1/h, ∂s/∂u_a = −1/h.
                tu[0].extend([rows, rows])
                tu[1].extend([d.b, d.a])
                tu[2].extend([dg_ds / d.h, -dg_ds / d.h])
                tv[0].extend([rows, rows])
                tv[1].extend([d.b, d.a])
                tv[2].extend([dg_dvb, dg_dva])

        def assemble(t):
            if not t[0]:
                return sp.csr_matrix((n, n))
            return sp.csr_matrix((np.concatenate(t[2]), (np.concatenate(t[0]), np.concatenate(t[1]))), shape=(n, n))

        return assemble(tu), assemble(tv)

    def parts(self, u, v):
        """The two halves of the Jacobian at (u, v), each sparse (2n × n).

        J(u, λv) = [λ A | B] for every λ > 0: A = ∂R/∂u at (u, v) is linear in v,
        B = ∂R/∂v depends on u only.
        """
        self._require_linearised()
        e, D = self._exchange_derivative(u)
        Tu, Tv = self._transport_derivative(u, v)
        VD = sp.diags(v) @ D
        E = sp.diags(e)
        A = sp.vstack([VD, Tu - VD]).tocsr()
        B = sp.vstack([E, Tv - E]).tocsr()
        return A, B

    def jacobian(self, x):
        """∂R/∂x at the state vector x = (u, v), sparse (2n × 2n)."""
        A, B = self.parts(*self.split(x))
        return sp.hstack([A, B]).tocsc()

    def polish(self, U, V):
        """Newton's method on the steady equations from (U, V): :func:`newton_similarity`."""
        return newton_similarity(self, U, V)


def rate(grid, material, f, u, v):
    """The scheme's semi-discrete rate R(u, v) on grid arrays.

    Parameters
    ----------
    grid : Grid
    material : Material
    f : ndarray, shape (Ny, Nx)
        Source rate per control volume.
    u, v : ndarray, shape (Ny, Nx)

    Returns
    -------
    R_u, R_v : ndarray, shape (Ny, Nx)
        e(u)v and G(u, v) + f − e(u)v at the active nodes, zero elsewhere.
    """
    return SemiDiscrete(grid, material, f).rate(u, v)


def source_rates(case, grid):
    """The case's source as mass per unit volume and time in each control volume, (Ny, Nx)."""
    masses = case.source.cell_masses(grid.bounds, 0.0) * grid.mask
    vol = grid.volume
    return np.divide(masses, vol, out=np.zeros_like(masses), where=vol > 0)


# ---------------------------------------------------------------------------------------
# The discrete similarity state: Newton's method on the steady equations
# ---------------------------------------------------------------------------------------


def mean_intensity(semi):
    """c = Σ|cell| f / |Ω_h| on the grid of a SemiDiscrete."""
    return float((semi.grid.volume * semi.f).sum() / semi.grid.area)


def newton_similarity(semi, U, V, rtol=NEWTON_RTOL, max_iter=NEWTON_MAX_ITER):
    """Newton's method for the steady equations R(U, V) = (c, 0) in the rising frame.

    The unknowns are (U, V, c); the translation mode is fixed by keeping Σ|cell| U
    at its starting value (the bordered system below is regular when 0 is a simple
    eigenvalue of J):

    .. math::

        \\begin{pmatrix} J & -(\\mathbf 1, 0)^T \\\\ (|cell|, 0) & 0 \\end{pmatrix}
        \\begin{pmatrix} \\delta x \\\\ \\delta c \\end{pmatrix} =
        -\\begin{pmatrix} R(x) - (c\\mathbf 1, 0) \\\\ 0 \\end{pmatrix}.

    Steps are halved until the residual decreases (and e > 0 stays).

    Parameters
    ----------
    semi : SemiDiscrete
    U, V : ndarray, shape (n,)
        The starting point (an evolution's end state, or an interpolated one).

    Returns
    -------
    U, V : ndarray, shape (n,)
        min U = 0.
    c : float
    residual : float
        max |R − (c, 0)| / c.
    iterations : int
    """
    from ...streams import captured_stdout  # C output off standard output, as for Triangle

    n = semi.n
    c = mean_intensity(semi)
    vol = semi.weights[:n]
    b = np.concatenate([-np.ones(n), np.zeros(n)])[:, None]
    r = np.concatenate([vol, np.zeros(n)])[None, :]
    x = np.concatenate([U, V])

    def residual(x, c):
        out = semi.rate_vector(x)
        out[:n] -= c
        return out

    F = residual(x, c)
    norm = np.abs(F).max()
    it = 0
    while norm > rtol * c and it < max_iter:
        it += 1
        M = sp.bmat([[semi.jacobian(x), sp.csr_matrix(b)], [sp.csr_matrix(r), None]], format="csc")
        try:
            # A singular system ends the iteration where it is (spsolve went on with NaN), and
            # SuperLU's BLAS writes "On entry to DGEMV ..." on descriptor 1 while it finds out:
            # kept off the standard output, which holds the result (--json).
            with captured_stdout():
                lu = spla.splu(M)
            step = lu.solve(-np.concatenate([F, [0.0]]))
        except RuntimeError:  # "Factor is exactly singular"
            break
        for _ in range(30):
            x_new, c_new = x + step[:-1], c + step[-1]
            F_new = residual(x_new, c_new)
            new = np.abs(F_new).max()
            if np.isfinite(new) and new < norm and semi.exchange(x_new[:n]).min() > 0:
                break
            step = 0.5 * step
        else:
            break
        x, c, F, norm = x_new, c_new, F_new, new
    U, V = x[:n], x[n:]
    return U - U.min(), V, c, norm / c, it


def iterations_converged(semi, U, V, c, rtol=1e3 * NEWTON_RTOL):
    """Whether (U, V, c) solves the steady equations to rtol · c."""
    res = semi.rate_vector(np.concatenate([U, V]))
    res[: semi.n] -= c
    return bool(np.abs(res).max() < rtol * c)
