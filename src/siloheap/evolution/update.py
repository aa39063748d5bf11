r"""The time update of the two-layer scheme, shared by every discretisation's step.

.. math::

    v^{n+1}_i = \frac{v^n_i + \Delta t\,(G_i + f_i)}{1 + \Delta t\,e_i}, \qquad
    u^{n+1}_i = u^n_i + \Delta t\, e_i\, v^{n+1}_i, \qquad e_i = \gamma(\alpha - |Du|_i):

explicit in the transport G and the source f, pointwise implicit in the exchange
e v (no system to solve). Σ|C_i|(u + v) changes by exactly Δt Σ|C_i| f, whatever e,
and the steady states — e_i v_i = G_i + f_i — are those of forward Euler; implicit,
the exchange stays stable where the heap is flat (docs/method.md §5).

:func:`semi_implicit` is the one definition: plain Python on floats or numpy arrays.
Every compiled kernel — the grid's rows and the paper's node-based variant, the blocks
of steps built on them, the mesh's nodes — inlines it (``numba.njit(inline="always")``
in :mod:`siloheap.evolution.grid.kernels` and :mod:`siloheap.evolution.mesh.kernels`),
so that the compiled code is the loop it was, with no call left.

References
----------
Finzi Vita, MASCOT 2015, §4; docs/method.md §5.
"""

__all__ = ["semi_implicit"]


def semi_implicit(v, supply, dt, dt_exchange):
    """The semi-implicit update of one node (or of arrays of nodes, elementwise).

    Parameters
    ----------
    v : float or ndarray
        The rolling layer v^n.
    supply : float or ndarray
        G + f: the transport and the source rate.
    dt : float
        The time step Δt.
    dt_exchange : float or ndarray
        Δt e, the time step times the exchange rate e = γ(α − |Du|), computed by the
        caller (whose rounding it keeps).

    Returns
    -------
    v_new : float or ndarray
        v^{n+1} = (v + Δt (G + f)) / (1 + Δt e).
    du : float or ndarray
        The growth δu = u^{n+1} − u^n = Δt e v^{n+1} of the standing layer.
    """
    v_new = (v + dt * supply) / (1.0 + dt_exchange)
    return v_new, dt_exchange * v_new
