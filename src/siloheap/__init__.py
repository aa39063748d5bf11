"""siloheap — heaps of granular matter growing in a silo.

The Hadeler–Kuttler two-layer model in a silo: similarity solutions (exact formulas
and finite elements) and the time evolution (an explicit upwind finite-difference
scheme), compared with each other. See ``siloheap.case`` for case files.
"""

from .version import __version__
from .errors import CaseError, EvolutionError
from .problem.case import Case, load_case
from .problem.domains import Annulus, Disk, Ellipse, Interval, LShape, Polygon, Rectangle
from .problem.material import Material
from .problem.sources import Ball, Box, Function, Point, Source, Uniform
from .results import EvolutionResult, SimilarityResult, load_result
from .evolution.loop import Evolution, EvolutionOptions, State, evolve
from .solutions.solve import similarity

__all__ = [
    "__version__",
    "Case",
    "load_case",
    "Interval",
    "Rectangle",
    "Disk",
    "Ellipse",
    "Annulus",
    "LShape",
    "Polygon",
    "Material",
    "Source",
    "Box",
    "Ball",
    "Point",
    "Uniform",
    "Function",
    "similarity",
    "Evolution",
    "EvolutionOptions",
    "State",
    "evolve",
    "SimilarityResult",
    "EvolutionResult",
    "load_result",
    "CaseError",
    "EvolutionError",
]
