"""Helpers shared by the test modules (test files do not import from each other)."""

import numpy as np


def smooth_state(grid, seed):
    """A random smooth state on the grid: a few low cosine modes in u, a positive v, a source f.

    Returns
    -------
    u, v : ndarray, shape (n,)
        At the grid's active nodes.
    f : ndarray
        A random source rate on the grid's array.
    """
    rng = np.random.default_rng(seed)
    lower, upper = grid.points.min(axis=0), grid.points.max(axis=0)
    x = (grid.points - lower) / (upper - lower)
    u = np.zeros(len(x))
    for kx in range(4):
        for ky in range(4 if grid.dim == 2 else 1):
            mode = np.cos(np.pi * kx * x[:, 0]) * (np.cos(np.pi * ky * x[:, 1]) if grid.dim == 2 else 1.0)
            u += rng.normal() / (1 + kx + ky) ** 2 * mode
    v = 0.2 + 0.1 * np.cos(np.pi * x[:, 0] * rng.uniform(1, 2)) ** 2
    f = grid.from_nodes(rng.random(len(x)), fill=0.0)
    return u, v, f


def assert_jacobian_is_the_rate_derivative(semi, x, eps=1e-6):
    """The assembled Jacobian of ``semi`` at x equals central differences of its rate.

    Taylor: O(ε²) where no branch ties; required to 1e-6 of the largest entry. The exact
    identities wᵀJ = 0 (mass balance) and J(1, 0) = 0 (translation) to round-off (1e-12).
    """
    J = semi.jacobian(x).toarray()
    columns = [(semi.rate_vector(x + eps * e) - semi.rate_vector(x - eps * e)) / (2 * eps) for e in np.eye(len(x))]
    scale = np.abs(J).max()
    assert np.abs(J - np.column_stack(columns)).max() < 1e-6 * scale
    right, left = semi.null_vectors()
    assert np.abs(left @ J).max() < 1e-12 * scale
    assert np.abs(J @ right).max() < 1e-12 * scale
