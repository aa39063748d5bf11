"""Exact and accurate planar geometry primitives for sources and silo shapes.

The package's one job is planar geometry, vectorised with numpy over the first
axis, one concern per module:

* :mod:`.areas` — exact areas of disks and ellipses cut by axis-aligned rectangles;
* :mod:`.clipping` — P1 load moments of triangles clipped by a level-set region
  (level sets and classifiers of balls and boxes), triangle areas and distances;
* :mod:`.polygons` — polygon predicates and distances;
* :mod:`.ellipses` — distances to an ellipse.

Every public name is importable from here (``from siloheap.problem import geometry``).

Conventions
-----------
Points are arrays of shape ``(n, 2)``. Level sets are negative inside their
region. Regions and polygons are closed where a predicate says so (a point on
the boundary counts as inside).
"""

from .areas import disk_rectangle_area, ellipse_rectangle_area
from .clipping import (
    CLIP_ZERO_RTOL,
    CUT,
    INSIDE,
    OUTSIDE,
    ball_classify,
    ball_level_set,
    box_classify,
    box_level_set,
    clipped_triangle_moments,
    point_triangle_distance,
    triangle_areas,
)
from .ellipses import ELLIPSE_MAX_ITERATIONS, ellipse_closest_point, ellipse_distance, ellipse_signed_distance
from .polygons import (
    BOUNDARY_RTOL,
    ball_in_polygon,
    box_in_polygon,
    distance_to_polygon_boundary,
    points_in_polygon,
    polygon_area,
    polygon_is_simple,
    polygon_signed_distance,
)

__all__ = [
    "disk_rectangle_area",
    "ellipse_rectangle_area",
    "clipped_triangle_moments",
    "ball_level_set",
    "box_level_set",
    "ball_classify",
    "box_classify",
    "triangle_areas",
    "point_triangle_distance",
    "polygon_area",
    "polygon_is_simple",
    "points_in_polygon",
    "distance_to_polygon_boundary",
    "polygon_signed_distance",
    "box_in_polygon",
    "ball_in_polygon",
    "ellipse_closest_point",
    "ellipse_distance",
    "ellipse_signed_distance",
    "BOUNDARY_RTOL",
    "INSIDE",
    "OUTSIDE",
    "CUT",
    "CLIP_ZERO_RTOL",
    "ELLIPSE_MAX_ITERATIONS",
]
