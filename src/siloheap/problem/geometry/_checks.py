"""Argument checks shared by the geometry modules: points, a point, a positive number, the 2D cross product."""

import numpy as np

#: Helpers of the geometry modules only: nothing here is part of the package's interface.
__all__ = []


def _as_points(points, name="points"):
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name}: must have shape (n, 2) (got shape {pts.shape})")
    return pts


def _as_point(point, name):
    p = np.asarray(point, dtype=float)
    if p.shape != (2,):
        raise ValueError(f"{name}: must have shape (2,) (got shape {p.shape})")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: must be finite (got {p})")
    return p


def _positive(value, name):
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name}: must be a positive finite number (got {value!r})")
    return v


def _cross(u, v):
    """z-component of u x v for arrays of shape (..., 2)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
