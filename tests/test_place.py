"""Placing inlets (siloheap.analyses.place): the layouts the silo's symmetry predicts, and no grid point beats them.

The objective is the filled silo's height range max U − min U (or its effective capacity),
computed from the true finite-element similarity shape (docs/method.md §4a). A silo's
symmetry maps optimal layouts to optimal layouts: one inlet in a disk goes to the centre
(the height range grows steadily with the inlet's offset: 0.378, 0.386, 0.390, 0.405 at
offsets 0, 0.02, 0.04, 0.06 on h = 0.1); two in a 2:1 rectangle take a layout the
rectangle's symmetries map onto itself.
"""

import itertools

import numpy as np
import pytest

import siloheap as sh
from siloheap.analyses.place import layout_objective, place
from siloheap.errors import CaseError


def _disk(h=0.1):
    """The unit disk; the inlet f = 1 on a ball of radius 0.2 (placed anywhere to start)."""
    return sh.Case(silo=sh.Disk(1.0), source=[sh.Ball([0.3, 0.0], 0.2, 1.0)], h=h)


def _rectangle():
    """The 2:1 rectangle (0, 2) × (0, 1), inlets f = 1 on balls of radius 0.1, h = 0.1."""
    return sh.Case(silo=sh.Rectangle((2.0, 1.0)), source=[sh.Ball([0.5, 0.5], 0.1, 1.0)], h=0.1)


def _grid_best(case, layouts, objective):
    values = [layout_objective(case, layout, objective) for layout in layouts]
    return min(v for v in values if v < 1e5)


def test_one_inlet_in_a_disk_goes_to_the_centre_and_beats_a_coarse_grid():
    """Height range: the optimum is the centre (within h/10) and no point of a 0.2-spaced grid does better."""
    case = _disk()
    result = place(case, 1, objective="height-range", starts=2)
    assert np.linalg.norm(result.centers[0]) < 0.1 * case.h
    coarse = [[[x, y]] for x in np.arange(-0.8, 0.81, 0.2) for y in np.arange(-0.8, 0.81, 0.2)]
    assert result.value <= _grid_best(case, coarse, "height-range")
    assert result.height_range == result.value


def _symmetry_defect(centers, size):
    """The least distance between a layout and its image (as sets) under the rectangle's symmetries.

    The symmetries: the mirror lines x = lx/2 and y = ly/2, and the half turn about the centre.
    """
    lx, ly = size
    images = (
        lambda p: np.column_stack([lx - p[:, 0], p[:, 1]]),
        lambda p: np.column_stack([p[:, 0], ly - p[:, 1]]),
        lambda p: np.column_stack([lx - p[:, 0], ly - p[:, 1]]),
    )
    best = np.inf
    for image in images:
        mapped = image(centers)
        for order in itertools.permutations(range(len(centers))):
            best = min(best, float(np.max(np.linalg.norm(mapped[list(order)] - centers, axis=1))))
    return best


def test_two_inlets_in_a_2_by_1_rectangle_are_symmetric_and_beat_a_coarse_grid():
    """Height range: one inlet in each half, a layout a symmetry of the rectangle maps onto itself
    (within h/4), better than every pair of a coarse lattice."""
    case = _rectangle()
    result = place(case, 2, objective="height-range", starts=2)
    centers = result.centers[np.argsort(result.centers[:, 0])]
    assert centers[0, 0] < 1.0 < centers[1, 0]
    assert _symmetry_defect(centers, (2.0, 1.0)) < 0.25 * case.h
    lattice = [(x, y) for x in (0.25, 0.75, 1.25, 1.75) for y in (0.3, 0.7)]
    pairs = [[a, b] for a, b in itertools.combinations(lattice, 2)]
    assert result.value <= _grid_best(case, pairs, "height-range")


@pytest.mark.slow
def test_the_capacity_of_a_disk_is_largest_with_the_inlet_at_the_centre():
    """Capacity at h = 0.025, flat within 1e-4 near the centre and falling beyond (0.893938, 0.893996,
    0.892657 at offsets 0, 0.05, 0.1, the free surface u + v deciding the touch): the optimum is the
    centre within 2h."""
    case = _disk(0.025)
    result = place(case, 1, objective="capacity", starts=1)
    assert np.linalg.norm(result.centers[0]) < 2 * case.h
    assert result.value >= 0.879


def test_bad_requests_are_refused():
    """No inlets, an unknown objective, a minimum distance that lets the inlet leave the silo."""
    case = _disk()
    with pytest.raises(CaseError, match="--inlets"):
        place(case, 0)
    with pytest.raises(CaseError, match="--objective"):
        place(case, 1, objective="volume")
    with pytest.raises(CaseError, match="--min-distance"):
        place(case, 1, min_distance=0.1)
