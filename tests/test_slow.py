"""Longer convergence checks, kept out of the default suite (run with ``pytest -m slow``)."""

import pytest

import siloheap as sh
from siloheap.analyses.compare import observed_orders, table1

from .test_fem_2d import _disk_errors

pytestmark = pytest.mark.slow


def test_table1_orders():
    """The paper's table at h = 0.01 … 0.001: U_fe order 2, V_fe exact at the midpoints, U_fd order ≈ 2
    (nodal superconvergence of the Godunov scheme, measured 1.86) and V_fd order 1."""
    table = table1()
    assert table["orders"]["U_fe"]["fitted"] == pytest.approx(2.0, abs=0.05)
    assert table["orders"]["V_fe"] is None
    assert table["orders"]["U_fd"]["fitted"] > 1.7
    assert table["orders"]["V_fd"]["fitted"] == pytest.approx(1.0, abs=0.05)
    assert all(row["converged"] for row in table["rows"])


def test_disk_fe_orders_on_four_meshes():
    """Central ball on the unit disk down to h = 0.005 (1.5·10⁵ nodes): U order → 2, V order → 1."""
    hs = [0.04, 0.02, 0.01, 0.005]
    errors_u, errors_v = _disk_errors([sh.Ball([0, 0], 0.3, 1.0)], sh.Material(0.8, 1.3, 0.7), hs)
    pairwise_u, order_u = observed_orders(hs, errors_u)
    _, order_v = observed_orders(hs, errors_v)
    assert order_u > 1.7 and pairwise_u[-1] > 1.8
    assert order_v == pytest.approx(1.0, abs=0.15)
