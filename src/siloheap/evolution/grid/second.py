r"""The second-order grid scheme: weighted ENO2 slopes and reconstructions in space, SSP Runge–Kutta 2 in time.

The same semi-discrete system as the first-order scheme (:mod:`.scheme`),

.. math::

    \frac{d}{dt}\begin{pmatrix} u \\ v \end{pmatrix} =
    \begin{pmatrix} e\,v \\ G(u, v) + f - e\,v \end{pmatrix}, \qquad
    e = \gamma(\alpha - |Du|),

with two of its pieces raised to second order and the third kept:

* the **face slopes** :math:`s = (u_b - u_a)/h` are already second order at the face
  midpoints (:func:`.scheme.face_slopes`, unchanged);
* the **slope** |Du| takes the Godunov Hamiltonian :math:`g = \max(D^-_2u, -D^+_2u, 0)`
  of second-order one-sided differences (:func:`eno2_differences`),

  .. math::

      D^-_2u_i = s_{i-1/2} + \tfrac12\,W(d_{i-1}, d_i), \qquad
      D^+_2u_i = s_{i+1/2} - \tfrac12\,W(d_{i+1}, d_i), \qquad d_i = s_{i+1/2} - s_{i-1/2},

  the ENO2 difference (Osher–Shu) with its choice between the upwind-biased stencil and
  the central one made by smooth weights (:func:`weighted`, :func:`smoothness`: the
  indicator of d_i is about the smaller square of its third differences), so that no
  branch switches from step to step. Where both stencils are smooth the weights are
  WENO3's (1/3 on the outer one, :data:`OUTER`); where a second difference straddles a
  jump of u'' (a source's edge) the other one takes the weight, and the difference stays
  second order there (a limiter of the two, as minmod or van Leer, gives 0 where they
  differ in sign: measured, V first order at the source's edges);
* the **transport** keeps the flux :math:`q = -\beta v_{face} s` of the upwind scheme,
  with :math:`v_{face}` reconstructed from the upwind node (:func:`face_values`):
  :math:`v^L = v_a + \tfrac12 W(v_a - v_{a-1}, v_b - v_a)`,
  :math:`v^R = v_b - \tfrac12 W(v_{b+1} - v_b, v_b - v_a)`, W the mean of the outer
  difference and the face's own weighted by the smoothness of v (equal weights where v
  is smooth: Fromm's slope; the face's own where the outer one crosses a corner of v,
  which every source edge makes), the indicators raised by :math:`(\epsilon v)^2`,
  ε = :data:`SMOOTH_V` h/L (L the grid box's larger side), and the value clipped to
  :math:`[0, 2v_{node}]`. With van Leer's limiter instead (``van_leer``, ``minmod``:
  :func:`limiter`) v is flattened at its corners (measured: V first order at the
  source's edges, 3.8e-5 at h = 0.01 but only 9.9e-6 at 0.005); without ε the weights
  make the similarity state linearly unstable (measured: σ = +2.38 at h = 0.01, a grid
  mode, and the run never settles); with ε = h/L the Jacobian's leading eigenvalue is
  the first-order scheme's within 4 % (−0.151 against −0.156 at h = 0.01) and the run
  settles.

**Positivity and mass.** :math:`0 \le v_{face} \le 2v_{node}` (the clip, active only where v
varies by its own size over a cell): a node's outflow is at most twice the first-order
one, and the step reports the outflow rate β Σ_out |s|(v_face/v_node)/|cell| (+ the
erosion rate) of both stages, so that Δt times it ≤ 1 keeps each stage's v ≥ 0 as in
the first-order scheme (docs/method.md §5.4); the fluxes are conservative, so each
stage, and their convex combination, conserves Σ|cell|(u + v) + poured mass to
round-off.

**Walls.** The differences beyond a wall are mirror images, as the Neumann condition
makes them: a node on the wall (half a control volume along the direction, the
vertex-centred grid) mirrors the slopes about itself, :math:`s_{-1/2} = -s_{1/2}`,
:math:`s_{-3/2} = -s_{3/2}`; a node whose wall is a face (a whole control volume, the
cell-centred grid and the staircase) mirrors them about that face,
:math:`s_{-1/2} = 0`, :math:`s_{-3/2} = -s_{1/2}`. v satisfies no condition at a wall: its
reconstruction has no neighbour beyond it and is first order there, where the flux
:math:`-\beta v s` is O(h) small because s is (no flux crosses the wall, ∂U/∂n = 0).

**Open edges** (docs/open-edges.md §8). At an open node u = 0 is held and the heap meets the
edge at slope α, a kink that the walled mirror (u even about the node) would make a jump of
2u₁/h in the second difference there. Beside an open node the ENO2 difference takes the
stencil without it (``cut_prev``, ``cut_next`` of :class:`Stencil`: W = the node's own d).
Measured: on the straight α d the smoothness weights alone already give the kink weight 0
(the same e, the same steady errors on the interval and the bay), but with the mirror the
open square (the pyramid) at h = 0.1 never settles — at t = 40 and 80 still
max|u_t|/c = 0.010 and 0.072 and the outflow 0.8 % and 4.8 % off the pouring, a chatter of
the nodes beside the corners — while with the cut it settles (the errors of §6).

**The time step** is Heun's SSP Runge–Kutta 2 scheme built on the first-order scheme's
stage, the semi-implicit update S (:func:`.scheme.semi_implicit_update`: explicit in the
transport, pointwise implicit in the exchange) with the second-order rate:

.. math::

    x^{(1)} = S(x^n), \qquad x^{(2)} = S(x^{(1)}), \qquad x^{n+1} = \tfrac12\,(x^n + x^{(2)}).

A convex combination of stages that each keep v ≥ 0 (under the reported rate) and
each conserve Σ|cell|(u + v) + poured mass: the step keeps both, and it is stable
wherever S is (its amplification ½(1 + A²) has modulus ≤ 1 when |A| ≤ 1), so the
damped wave of flat regions that forbids forward Euler in the exchange stays damped.
The implicit exchange makes S differ from forward Euler by Δt² e R_v, which is
zero at every similarity state (R_v = 0 there): the steady states in the rising frame
are exactly those of the second-order rate, and the settled profile is second order
in h whatever Δt; in transients the time error is O(Δt).

:class:`SecondOrder` is the rate with its Jacobian (a :class:`.scheme.SemiDiscrete`, so
that Newton's method and the stability analysis take it as they take the first-order
one), assembled by the chain rule from the partials each piece returns; the pieces and
the Jacobian act through sparse stencil operators on the active nodes (:class:`Stencil`),
built once per grid. :func:`step_second_numpy` is the evolution's step, with the
first-order step's signature and statistics.

References
----------
Osher & Shu, SIAM J. Numer. Anal. 28 (1991) (ENO2 for Hamilton–Jacobi); van Leer,
J. Comput. Phys. 32 (1979) (MUSCL); Gottlieb, Shu & Tadmor, SIAM Rev. 43 (2001) (SSP
Runge–Kutta); docs/method.md §5 and §5.7.
"""

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from ...discretisations.grid import Grid
from .scheme import (
    SemiDiscrete, exchange_rate, open_faces, semi_implicit_update, source_rates,
)  # fmt: skip
from ..stats import record_step

__all__ = [
    "LIMITERS", "WALL_HALF", "OUTER", "SMOOTH_V", "Stencil", "stencils", "limiter", "smoothness", "weighted",
    "eno2_differences", "godunov_nodes", "face_values", "muscl_transport", "second_rate", "box_length", "stage",
    "step_second_numpy", "SecondOrder",
]  # fmt: skip

#: The reconstructions of v on the faces: smoothness-weighted (default), or limited by
#: van Leer's limiter or minmod (for comparison: first order at v's corners).
LIMITERS = ("weighted", "van_leer", "minmod")
#: A node whose control volume along a direction is shorter than WALL_HALF · h lies on
#: the wall (half a cell: the vertex-centred grid); otherwise its wall is a face.
WALL_HALF = 0.75
#: The weight of the upwind-biased (outer) stencil of the ENO2 difference where both
#: stencils are smooth: 1/3, so that the difference is third order there (WENO3's).
OUTER = 1.0 / 3.0
#: The smoothness indicators of v's reconstruction are raised by (ε v)², ε = SMOOTH_V h/L,
#: so that second differences of v below ε v leave the weights at Fromm's. Measured: 0
#: makes the 1D similarity state unstable (σ = +2.38 at h = 0.01); 0.5 keeps 1D stable
#: but not the square with a central ball (σ = +0.77 at h = 0.05, +1.40 at 0.025, runs
#: end unstable); 1 keeps both stable (σ = −0.131 on the square at h = 0.05) with V at
#: fitted order 1.59 in 1D; 3 makes V first order at the source's edges.
SMOOTH_V = 1.0


# ---------------------------------------------------------------------------------------
# Stencils: the sparse operators of one grid direction
# ---------------------------------------------------------------------------------------


class Stencil(NamedTuple):
    """The sparse operators of one direction on the n active nodes (F open faces).

    ``slope`` maps u to the face slopes; ``m1``, ``p1`` map face slopes to the slopes
    of the faces at −1/2 and +1/2 from each node (the mirror image beyond a wall, with
    its sign); ``prev``, ``next`` map a node array that the mirror leaves even (a
    second difference) to its values at the nodes at −1 and +1 (the mirrored node
    beyond a wall); ``va``, ``vb``, ``va_left``,
    ``vb_right`` map v to its values at each face's nodes and at the nodes beyond them
    (zero rows where there is none: ``has_left``, ``has_right``); ``div`` maps face
    fluxes to the nodes' rates (−1/|cell_a| at a, +1/|cell_b| at b).
    """

    h: float
    a: np.ndarray  #: lower node of each face, shape (F,)
    b: np.ndarray  #: upper node of each face, shape (F,)
    inv: np.ndarray  #: 1 / extent of each node's control volume along the direction, shape (n,)
    slope: sp.csr_matrix  #: (F, n)
    m1: sp.csr_matrix  #: (n, F)
    p1: sp.csr_matrix  #: (n, F)
    prev: sp.csr_matrix  #: (n, n)
    next: sp.csr_matrix  #: (n, n)
    va: sp.csr_matrix  #: (F, n)
    vb: sp.csr_matrix  #: (F, n)
    va_left: sp.csr_matrix  #: (F, n)
    vb_right: sp.csr_matrix  #: (F, n)
    has_left: np.ndarray  #: (F,) whether node a has a neighbour below it
    has_right: np.ndarray  #: (F,) whether node b has a neighbour above it
    div: sp.csr_matrix  #: (n, F)
    smooth: float  #: SMOOTH_V · h / length: v's second differences below smooth · v count as smooth
    cut_prev: np.ndarray  #: (n,) whether the node at −1 is an open node (the ENO2 stencil cut there)
    cut_next: np.ndarray  #: (n,) whether the node at +1 is an open node


def _select(rows, cols, shape, values=None):
    values = np.ones(len(rows)) if values is None else values
    return sp.csr_matrix((values, (rows, cols)), shape=shape)


def stencils(directions, n, length, open_nodes=None):
    """The :class:`Stencil` of each direction of :func:`.scheme.open_faces`; ``length`` the silo's size,
    ``open_nodes`` the positions of the open nodes (docs/open-edges.md §8), if any."""
    out = []
    nodes = np.arange(n)
    is_open = np.zeros(n, dtype=bool)
    if open_nodes is not None:
        is_open[np.asarray(open_nodes, dtype=int)] = True
    for d in directions:
        F = len(d.a)
        faces = np.arange(F)
        left = np.full(n, -1)
        right = np.full(n, -1)
        face_left = np.full(n, -1)
        face_right = np.full(n, -1)
        left[d.b], right[d.a] = d.a, d.b
        face_left[d.b], face_right[d.a] = faces, faces
        has_l, has_r = left >= 0, right >= 0
        on_wall = d.inv * d.h > 1.0 / WALL_HALF
        sm = _select(nodes[has_l], face_left[has_l], (n, F))  # the real face at −1/2
        sp_ = _select(nodes[has_r], face_right[has_r], (n, F))  # the real face at +1/2
        L = _select(nodes[has_l], left[has_l], (n, n))
        R = _select(nodes[has_r], right[has_r], (n, n))

        def diag(x):
            return sp.diags(x.astype(float))

        vl, vr = ~has_l & on_wall, ~has_r & on_wall
        fl, fr = ~has_l & ~on_wall, ~has_r & ~on_wall
        m1 = diag(has_l) @ sm - diag(vl) @ sp_
        p1 = diag(has_r) @ sp_ - diag(vr) @ sm
        # Beyond a wall node the mirror is the node on its other side; beyond a wall face, the node itself.
        prev = L + diag(vl) @ R + diag(fl)
        next_ = R + diag(vr) @ L + diag(fr)
        slope = sp.csr_matrix(
            (np.concatenate([np.full(F, 1.0 / d.h), np.full(F, -1.0 / d.h)]),
             (np.concatenate([faces, faces]), np.concatenate([d.b, d.a]))), shape=(F, n),
        )  # fmt: skip
        a_left, b_right = left[d.a], right[d.b]
        hl, hr = a_left >= 0, b_right >= 0
        div = sp.csr_matrix(
            (np.concatenate([-d.inv[d.a], d.inv[d.b]]), (np.concatenate([d.a, d.b]), np.concatenate([faces, faces]))),
            shape=(n, F),
        )
        out.append(
            Stencil(
                h=d.h, a=d.a, b=d.b, inv=d.inv, slope=slope,
                m1=m1.tocsr(), p1=p1.tocsr(), prev=prev.tocsr(), next=next_.tocsr(),
                va=_select(faces, d.a, (F, n)), vb=_select(faces, d.b, (F, n)),
                va_left=_select(faces[hl], a_left[hl], (F, n)), vb_right=_select(faces[hr], b_right[hr], (F, n)),
                has_left=hl, has_right=hr, div=div, smooth=SMOOTH_V * d.h / length,
                cut_prev=has_l & is_open[np.maximum(left, 0)], cut_next=has_r & is_open[np.maximum(right, 0)],
            )  # fmt: skip
        )
    return out


# ---------------------------------------------------------------------------------------
# The pieces, each with its partial derivatives
# ---------------------------------------------------------------------------------------


def limiter(a, b, derivative=False, kind="van_leer"):
    """The limited mean ψ(a, b) of two differences, elementwise.

    van Leer: 2ab/(a + b) where ab > 0, else 0; minmod: the one of smaller modulus
    where ab > 0, else 0. With ``derivative`` also ∂ψ/∂a and ∂ψ/∂b (0 where ab ≤ 0;
    minmod's at |a| = |b| the mean of the two branches).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    same = a * b > 0
    if kind == "van_leer":
        total = np.where(same, a + b, 1.0)
        psi = np.where(same, 2.0 * a * b / total, 0.0)
        if not derivative:
            return psi
        t2 = total * total
        return psi, np.where(same, 2.0 * b * b / t2, 0.0), np.where(same, 2.0 * a * a / t2, 0.0)
    if kind != "minmod":
        raise ValueError(f"limiter must be one of {LIMITERS} (got {kind!r})")
    smaller_a = np.abs(a) < np.abs(b)
    tie = np.abs(a) == np.abs(b)
    psi = np.where(same, np.where(smaller_a, a, b), 0.0)
    if not derivative:
        return psi
    da = np.where(same, np.where(tie, 0.5, smaller_a.astype(float)), 0.0)
    db = np.where(same, np.where(tie, 0.5, (~smaller_a & ~tie).astype(float)), 0.0)
    return psi, da, db


def smoothness(left, right, derivative=False):
    """The smoothness indicator B = l²r²/(l² + r²) ≈ min(l², r²) of a second difference, elementwise.

    ``left``, ``right``: its differences from the second differences beside it (third
    differences). B is small where one of them is (the second difference lies on a
    smooth stretch on one side) and O(jump²) where the second difference straddles a
    jump of u''. With ``derivative`` also ∂B/∂left and ∂B/∂right (0 at 0).
    """
    l2, r2 = left * left, right * right
    total = l2 + r2
    safe = np.where(total > 0, total, 1.0)
    B = np.where(total > 0, l2 * r2 / safe, 0.0)
    if not derivative:
        return B
    t2 = safe * safe
    return B, np.where(total > 0, 2.0 * left * r2 * r2 / t2, 0.0), np.where(total > 0, 2.0 * right * l2 * l2 / t2, 0.0)


def weighted(d_a, d_b, B_a, B_b, c_a=0.5, derivative=False):
    """The mean of two second differences weighted by the other's indicator.

    W = (c_a B_b d_a + c_b B_a d_b)/(c_a B_b + c_b B_a), c_b = 1 − c_a: the one on a
    smooth stretch (small B) gets nearly all the weight; the weights c_a, c_b where the
    indicators are equal (and where both vanish). With ``derivative`` also the
    partials with respect to d_a, d_b, B_a, B_b.
    """
    c_b = 1.0 - c_a
    wa, wb = c_a * B_b, c_b * B_a
    total = wa + wb
    pos = total > 0
    safe = np.where(pos, total, 1.0)
    w = np.where(pos, (wa * d_a + wb * d_b) / safe, c_a * d_a + c_b * d_b)
    if not derivative:
        return w
    return (
        w, np.where(pos, wa / safe, c_a), np.where(pos, wb / safe, c_b),
        np.where(pos, c_b * (d_b - w) / safe, 0.0), np.where(pos, c_a * (d_a - w) / safe, 0.0),
    )  # fmt: skip


def eno2_differences(st, s, derivative=False):
    r"""The second-order one-sided differences D⁻₂u and D⁺₂u at the nodes, from the face slopes s.

    .. math::

        D^-_2u_i = s_{i-1/2} + \tfrac12\,W(d_{i-1}, d_i), \qquad
        D^+_2u_i = s_{i+1/2} - \tfrac12\,W(d_i, d_{i+1}),

    d_i = s_{i+1/2} − s_{i−1/2} (h times the second difference) and W the mean of two
    of them weighted by their smoothness (:func:`weighted`, :func:`smoothness`): the
    ENO2 choice between the stencil {i−2, i−1, i} and the central one made smoothly
    (no switch, so nothing chatters), and picking the one that does not straddle a jump
    of u'' (a source's edge).

    Returns Dm, Dp, each shape (n,), and with ``derivative`` also their partials with
    respect to u, each a sparse (n × n) matrix.
    """
    m1, p1 = st.m1 @ s, st.p1 @ s
    d = p1 - m1
    dl, dr = st.prev @ d, st.next @ d
    cm, cp = st.cut_prev, st.cut_next
    if not derivative:
        B = smoothness(d - dl, dr - d)
        Bl, Br = st.prev @ B, st.next @ B
        wm = np.where(cm, d, weighted(dl, d, Bl, B, OUTER))
        wp = np.where(cp, d, weighted(d, dr, B, Br, 1.0 - OUTER))
        return m1 + 0.5 * wm, p1 - 0.5 * wp
    B, Bx, By = smoothness(d - dl, dr - d, derivative=True)
    Bl, Br = st.prev @ B, st.next @ B
    wm, wm_a, wm_b, wm_Ba, wm_Bb = weighted(dl, d, Bl, B, OUTER, derivative=True)
    wp, wp_a, wp_b, wp_Ba, wp_Bb = weighted(d, dr, B, Br, 1.0 - OUTER, derivative=True)
    # Next to an open node the stencil without it: W = d, the partials of the own difference alone.
    wm, wm_a, wm_b, wm_Ba, wm_Bb = (np.where(cm, a, b) for a, b in zip((d, 0.0, 1.0, 0.0, 0.0),
                                                                       (wm, wm_a, wm_b, wm_Ba, wm_Bb)))  # fmt: skip
    wp, wp_a, wp_b, wp_Ba, wp_Bb = (np.where(cp, a, b) for a, b in zip((d, 1.0, 0.0, 0.0, 0.0),
                                                                       (wp, wp_a, wp_b, wp_Ba, wp_Bb)))  # fmt: skip
    diag = sp.diags
    M1, P1 = st.m1 @ st.slope, st.p1 @ st.slope
    dd = P1 - M1
    ddl, ddr = st.prev @ dd, st.next @ dd
    dB = diag(Bx) @ (dd - ddl) + diag(By) @ (ddr - dd)
    dBl, dBr = st.prev @ dB, st.next @ dB
    dm = M1 + 0.5 * (diag(wm_a) @ ddl + diag(wm_b) @ dd + diag(wm_Ba) @ dBl + diag(wm_Bb) @ dB)
    dp = P1 - 0.5 * (diag(wp_a) @ dd + diag(wp_b) @ ddr + diag(wp_Ba) @ dB + diag(wp_Bb) @ dBr)
    return m1 + 0.5 * wm, p1 - 0.5 * wp, dm.tocsr(), dp.tocsr()


def godunov_nodes(minus, plus, derivative=False, tol=0.0):
    """The Godunov slope g = max(D⁻u, −D⁺u, 0) from node arrays of the one-sided differences.

    With ``derivative`` also wm, wp: ∂g/∂D⁻u = wm, ∂g/∂D⁺u = −wp, the weights of the
    branches tied within ``tol`` (as :func:`.scheme.godunov_slope`).
    """
    g = np.maximum(np.maximum(minus, -plus), 0.0)
    if not derivative:
        return g
    tm = np.abs(minus - g) <= tol
    tp = np.abs(-plus - g) <= tol
    tz = np.abs(g) <= tol
    count = tm.astype(float) + tp + tz
    return g, tm / count, tp / count


def _clip(value, up, d_value=None, d_up=None):
    """value clipped to [0, 2 up] (the face value's bounds), and its derivative rows."""
    hi = np.maximum(2.0 * up, 0.0)
    low, high = value < 0.0, value > hi
    out = np.minimum(np.maximum(value, 0.0), hi)
    if d_value is None:
        return out
    keep = (~low & ~high).astype(float)
    return out, sp.diags(keep) @ d_value + sp.diags(2.0 * high) @ d_up


def face_values(st, v, derivative=False, kind="weighted"):
    """The reconstructions v^L (from node a) and v^R (from node b) of v on each face.

    ``weighted`` (default): v^L = v_a + ½W(v_a − v_{a−1}, v_b − v_a), v^R = v_b −
    ½W(v_{b+1} − v_b, v_b − v_a), W the smoothness-weighted mean of the outer
    difference and the face's own (:func:`weighted`, equal weights where v is smooth:
    Fromm's slope; the face's own difference alone where the second difference beside
    it straddles a corner of v, a source's edge), clipped to [0, 2 v_node];
    ``van_leer`` and ``minmod``: MUSCL with the limiter ψ (:func:`limiter`). Beyond a wall
    there is no neighbour: the face's own difference alone (``weighted``) or the node's
    value (the limiters).

    Returns v_left, v_right, shape (F,), and with ``derivative`` also their partials
    with respect to v, each sparse (F × n).
    """
    diag = sp.diags
    va, vb = st.va @ v, st.vb @ v
    hl, hr = st.has_left.astype(float), st.has_right.astype(float)
    dl, dm, dr = (va - st.va_left @ v) * hl, vb - va, (st.vb_right @ v - vb) * hr
    Dl = diag(hl) @ (st.va - st.va_left)
    Dm = st.vb - st.va
    Dr = diag(hr) @ (st.vb_right - st.vb)
    if kind == "weighted":
        dda, ddb = (dm - dl) * hl, (dr - dm) * hr
        if not derivative:
            eps = (st.smooth * 0.5 * (va + vb)) ** 2
            Xc = smoothness(dda, ddb) + eps
            wl = np.where(st.has_left, weighted(dl, dm, dda * dda + eps, Xc, 0.5), dm)
            wr = np.where(st.has_right, weighted(dr, dm, ddb * ddb + eps, Xc, 0.5), dm)
            return _clip(va + 0.5 * wl, va), _clip(vb - 0.5 * wr, vb)
        eps = (st.smooth * 0.5 * (va + vb)) ** 2
        deps = diag(st.smooth**2 * 0.5 * (va + vb)) @ (st.va + st.vb)
        Xc, Xa, Xb = smoothness(dda, ddb, derivative=True)
        Xc = Xc + eps
        dDa, dDb = diag(hl) @ (Dm - Dl), diag(hr) @ (Dr - Dm)
        dXc = diag(Xa) @ dDa + diag(Xb) @ dDb + deps
        wl, la, lb, lBa, lBb = weighted(dl, dm, dda * dda + eps, Xc, 0.5, derivative=True)
        wr, ra, rb, rBa, rBb = weighted(dr, dm, ddb * ddb + eps, Xc, 0.5, derivative=True)
        dWl = diag(la) @ Dl + diag(lb) @ Dm + diag(lBa) @ (diag(2.0 * dda) @ dDa + deps) + diag(lBb) @ dXc
        dWr = diag(ra) @ Dr + diag(rb) @ Dm + diag(rBa) @ (diag(2.0 * ddb) @ dDb + deps) + diag(rBb) @ dXc
        wl = np.where(st.has_left, wl, dm)
        wr = np.where(st.has_right, wr, dm)
        dWl = diag(hl) @ dWl + diag(1.0 - hl) @ Dm
        dWr = diag(hr) @ dWr + diag(1.0 - hr) @ Dm
        v_left, d_left = _clip(va + 0.5 * wl, va, st.va + 0.5 * dWl, st.va)
        v_right, d_right = _clip(vb - 0.5 * wr, vb, st.vb - 0.5 * dWr, st.vb)
        return v_left, v_right, d_left.tocsr(), d_right.tocsr()
    out_l = limiter(dl, dm, derivative, kind)
    out_r = limiter(dm, dr, derivative, kind)
    psi_l, psi_r = (out_l[0], out_r[0]) if derivative else (out_l, out_r)
    v_left = va + 0.5 * psi_l * hl
    v_right = vb - 0.5 * psi_r * hr
    if not derivative:
        return v_left, v_right
    (_, la, lb), (_, ra, rb) = out_l, out_r
    # v^L = v_a + ½ψ(dl, dm), v^R = v_b − ½ψ(dm, dr) (dl, dr zero rows beyond a wall).
    d_left = st.va + diag(0.5 * la * hl) @ Dl + diag(0.5 * lb * hl) @ Dm
    d_right = st.vb - diag(0.5 * ra * hr) @ Dm - diag(0.5 * rb * hr) @ Dr
    return v_left, v_right, d_left.tocsr(), d_right.tocsr()


def muscl_transport(st, s, v, beta, derivative=False, tol=0.0, kind="weighted"):
    """The transport G of one direction with reconstructed face values of v, and its outflow rate.

    q = −β v_face s on each face, v_face = v^R if s > 0 else v^L (the upwind side's
    reconstruction, :func:`face_values`); G_a −= q/|cell_a|, G_b += q/|cell_b|.

    Returns
    -------
    G : ndarray, shape (n,)
    outflow : ndarray, shape (n,)
        β Σ_out |s| (v_face/v_node)/|cell|: the rate at which the transport empties
        each node (v_face ≤ 2 v_node; 0/0 is 0).
    partials : (sparse, sparse), with ``derivative``
        ∂G/∂u and ∂G/∂v, each (n × n) (where |s| ≤ tol the face value is the mean
        of v^L and v^R).
    """
    faces = face_values(st, v, derivative, kind)
    v_left, v_right = faces[:2]
    va, vb = st.va @ v, st.vb @ v
    up = s > 0
    v_face = np.where(up, v_right, v_left)
    q = -beta * v_face * s
    G = st.div @ q
    v_up = np.where(up, vb, va)
    ratio = np.divide(v_face, v_up, out=np.where(v_face > 0, 2.0, 0.0), where=v_up > 0)
    rate = beta * np.abs(s) * ratio
    n = len(v)
    outflow = np.bincount(st.b, np.where(up, rate, 0.0) * st.inv[st.b], minlength=n)
    outflow += np.bincount(st.a, np.where(up, 0.0, rate) * st.inv[st.a], minlength=n)
    if not derivative:
        return G, outflow
    d_left, d_right = faces[2:]
    theta = np.where(s > tol, 1.0, np.where(s < -tol, 0.0, 0.5))
    v_mean = theta * v_right + (1 - theta) * v_left
    dG_du = st.div @ sp.diags(-beta * v_mean) @ st.slope
    dG_dv = st.div @ sp.diags(-beta * s) @ (sp.diags(theta) @ d_right + sp.diags(1 - theta) @ d_left)
    return G, outflow, (dG_du.tocsr(), dG_dv.tocsr())


def second_rate(sts, u, v, f, alpha, beta, gamma, kind="weighted"):
    """The second-order rate's pieces at the nodes: e, G + f, and the outflow-and-erosion rate.

    Parameters
    ----------
    sts : list of Stencil
    u, v, f : ndarray, shape (n,)
    alpha, beta, gamma : float

    Returns
    -------
    e, supply, outflow : ndarray, shape (n,)
    """
    n = len(u)
    gs = []
    supply = np.array(f, dtype=float)
    outflow = np.zeros(n)
    for st in sts:
        s = st.slope @ u
        gs.append(godunov_nodes(*eno2_differences(st, s)))
        G, out = muscl_transport(st, s, v, beta, kind=kind)
        supply += G
        outflow += out
    e = exchange_rate(gs, alpha, gamma)
    return e, supply, outflow + np.maximum(-e, 0.0)


def stage(sts, u, v, f, alpha, beta, gamma, dt, kind="weighted", outlets=None):
    """One semi-implicit stage S: (u + δu, v_new) and the outflow-and-erosion rate of (u, v).

    With ``outlets`` (:class:`.outlets.Outlets`) the open nodes take the open update: the
    outflow rate o of (u) in the exchange's place and δu = 0 (u held), the stage's outflow
    per open part left in ``outlets.rate`` (docs/open-edges.md §8). The outflow-and-erosion
    rate returned is the walled one (it bounds the transport's, which alone limits Δt at an
    open node: its update is implicit in o).
    """
    e, supply, outflow = second_rate(sts, u, v, f, alpha, beta, gamma, kind)
    if outlets is not None:
        e = outlets.exchange(e, u, alpha, beta)
    du, v_new = semi_implicit_update(v, e, supply, dt)
    if outlets is not None:
        du = outlets.drain(du, v_new, dt)
    return u + du, v_new, outflow


# ---------------------------------------------------------------------------------------
# The evolution's step: Heun's SSP Runge–Kutta 2 on the semi-implicit stage
# ---------------------------------------------------------------------------------------

_CACHE = {}


def box_length(mask, inv_ext_x, inv_ext_y):
    """The larger side of the grid's box: the sum of its control volumes' extents along x (and y)."""
    length = float(np.sum(1.0 / np.asarray(inv_ext_x)))
    if mask.shape[0] > 1:
        length = max(length, float(np.sum(1.0 / np.asarray(inv_ext_y))))
    return length


def _grid_stencils(mask, inv_ext_x, inv_ext_y, spacing, open_nodes=None):
    key = (mask.shape, mask.tobytes(), np.asarray(inv_ext_x).tobytes(), np.asarray(inv_ext_y).tobytes(), spacing,
           None if open_nodes is None else np.asarray(open_nodes).tobytes())  # fmt: skip
    if key not in _CACHE:
        if len(_CACHE) > 8:
            _CACHE.clear()
        index, directions = open_faces(mask, inv_ext_x, inv_ext_y, spacing)
        _CACHE[key] = index, stencils(directions, len(index), box_length(mask, inv_ext_x, inv_ext_y), open_nodes)
    return _CACHE[key]


def step_second_numpy(u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats, outlets=None):
    """One step of the second-order scheme in numpy, with the first-order step's signature.

    x¹ = S(xⁿ), x² = S(x¹), xⁿ⁺¹ = (xⁿ + x²)/2 with the semi-implicit stage S of the
    second-order rate. The statistics are those of
    :func:`.scheme.step_numpy` (:data:`.kernels.STATS`), the outflow-and-erosion rate
    the larger of the two stages' (each stage keeps v ≥ 0 when Δt times its rate is
    ≤ 1); the transport and slope flags of ``params`` are not read.

    With ``outlets`` each stage gives the open nodes the open update (:func:`stage`), and
    ``outlets.rate`` is the mean of the two stages' outflow per open part: the mass that
    leaves in the step is ½Δt(r¹ + r²), since xⁿ⁺¹ = ½(xⁿ + x²) and each stage loses Δt
    times its own.

    Parameters
    ----------
    u, v, f, mask, inv_ext_x, inv_ext_y, params, u_out, v_out, stats
        As :func:`.scheme.step_numpy`.
    outlets : siloheap.evolution.grid.outlets.Outlets, optional
        Open faces (docs/open-edges.md §2 and §6).
    """
    inv_hx, inv_hy, alpha, beta, gamma, dt = params[:6]
    m = mask.astype(bool)
    index, sts = _grid_stencils(m, inv_ext_x, inv_ext_y, (1.0 / inv_hx, 1.0 / inv_hy),
                                None if outlets is None else outlets.nodes)  # fmt: skip
    un, vn, fn = (np.asarray(a, dtype=float).reshape(-1)[index] for a in (u, v, f))
    u1, v1, out0 = stage(sts, un, vn, fn, alpha, beta, gamma, dt, outlets=outlets)
    rate = None if outlets is None else outlets.rate
    u2, v2, out1 = stage(sts, u1, v1, fn, alpha, beta, gamma, dt, outlets=outlets)
    if outlets is not None:
        outlets.rate = 0.5 * (rate + outlets.rate)
    u_new_n = 0.5 * (un + u2)
    v_new_n = 0.5 * (vn + v2)
    v_new = np.array(v, dtype=float)
    du = np.zeros(u.shape)
    out = np.zeros(u.shape)
    v_new.reshape(-1)[index] = v_new_n
    du.reshape(-1)[index] = u_new_n - un
    out.reshape(-1)[index] = np.maximum(out0, out1)
    u_out[...] = u + du
    v_out[...] = v_new
    record_step(stats, m, u, du, v_new, out, inv_ext_x, inv_ext_y)


# ---------------------------------------------------------------------------------------
# The second-order rate and its Jacobian
# ---------------------------------------------------------------------------------------


class SecondOrder(SemiDiscrete):
    """The second-order scheme's rate R(u, v) on the active nodes of a grid, and its Jacobian.

    A :class:`.scheme.SemiDiscrete` (same plumbing, weights, null vectors, Newton
    polish) whose exchange and transport are the second-order pieces of this module
    and whose Jacobian is assembled from their partials:
    ∂R_u/∂u = diag(v) D, ∂R_u/∂v = diag(e), ∂R_v/∂u = T_u − diag(v) D,
    ∂R_v/∂v = T_v − diag(e), D = ∂e/∂u through the weighted ENO2 differences,
    T = ∂G/∂(u, v) through the reconstructed face values.

    Parameters
    ----------
    grid, material, f
        As :class:`.scheme.SemiDiscrete`.
    limiter : {"weighted", "van_leer", "minmod"}
        The reconstruction of v on the faces (:func:`face_values`, :data:`LIMITERS`).
    open_nodes : ndarray of int, optional
        The open nodes of a silo with open edges (:attr:`.outlets.Outlets.nodes`): the ENO2
        differences beside them take the stencil without them (docs/open-edges.md §8); the
        open update itself is :class:`.outlets.OpenSemiDiscrete`'s.
    """

    def __init__(self, grid, material, f, tie="mean", limiter="weighted", open_nodes=None):
        super().__init__(grid, material, f, tie=tie)
        if limiter not in LIMITERS:
            raise ValueError(f"limiter must be one of {LIMITERS} (got {limiter!r})")
        self.limiter = limiter
        self.open_nodes = open_nodes
        length = box_length(grid.mask, 1.0 / grid.extents[0], 1.0 / grid.extents[1])
        self.stencils = stencils(self.directions, self.n, length, open_nodes)

    @classmethod
    def from_case(cls, case, h=None, scale=1.0, tie="mean", limiter="weighted"):
        """The second-order rate of a case on its grid (spacing ``h``, default the case's)."""
        grid = Grid(case.silo, case.h if h is None else h)
        return cls(grid, case.material, scale * source_rates(case, grid), tie=tie, limiter=limiter)

    def scaled(self, factor):
        """The same system with the source factor · f."""
        return SecondOrder(self.grid, self.material, factor * self.f, tie=self.tie, limiter=self.limiter,
                           open_nodes=self.open_nodes)  # fmt: skip

    @property
    def linearised(self):
        """The second-order rate has its Jacobian."""
        return True

    def exchange(self, u):
        """e(u) = γ(α − |D₂u|) at the active nodes, shape (n,)."""
        gs = [godunov_nodes(*eno2_differences(st, st.slope @ u)) for st in self.stencils]
        return exchange_rate(gs, self.alpha, self.gamma)

    def transport(self, u, v):
        """G(u, v) with the MUSCL face values at the active nodes, shape (n,)."""
        out = np.zeros(self.n)
        for st in self.stencils:
            out += muscl_transport(st, st.slope @ u, v, self.beta, kind=self.limiter)[0]
        return out

    def _exchange_derivative(self, u):
        gs, parts = [], []
        for st in self.stencils:
            dm, dp, ddm, ddp = eno2_differences(st, st.slope @ u, derivative=True)
            g, wm, wp = godunov_nodes(dm, dp, derivative=True, tol=self.tol)
            gs.append(g)
            parts.append(sp.diags(wm) @ ddm - sp.diags(wp) @ ddp)
        e, de_dg = exchange_rate(gs, self.alpha, self.gamma, derivative=True)
        D = sp.csr_matrix((self.n, self.n))
        for dg, part in zip(de_dg, parts):
            D = D + sp.diags(dg) @ part
        return e, D.tocsr()

    def _transport_derivative(self, u, v):
        Tu = sp.csr_matrix((self.n, self.n))
        Tv = sp.csr_matrix((self.n, self.n))
        for st in self.stencils:
            _, _, (du, dv) = muscl_transport(
                st, st.slope @ u, v, self.beta, derivative=True, tol=self.tol, kind=self.limiter
            )
            Tu, Tv = Tu + du, Tv + dv
        return Tu, Tv

