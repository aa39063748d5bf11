"""The boundary faces of a discretisation: each face of a control volume on ∂Ω, with its part.

A grid (:class:`siloheap.discretisations.grid.GridFaces`) and a triangulation's median
dual (:class:`siloheap.discretisations.dual.DualFaces`) both describe the faces of their
control volumes that lie on the silo's boundary in the same terms: the part each face
belongs to (a position in the silo's :meth:`~siloheap.problem.domains.Silo.boundary_parts`),
its kind, midpoint, measure and outward normal. The steppers read the kinds from there
(today every part is a wall).
"""

import numpy as np

from ..problem.boundary import BoundaryPart, require_kinds

__all__ = ["BoundaryFaces", "UNLABELLED"]

#: The one part of a triangulation given without labels (points and triangles only).
UNLABELLED = BoundaryPart("boundary", None)


class BoundaryFaces:
    """Faces of control volumes on the boundary, each with the part of ∂Ω it lies on.

    Parameters
    ----------
    parts : tuple of siloheap.problem.boundary.BoundaryPart
    label : ndarray of int, shape (k,)
        Position of each face's part in ``parts``.
    midpoint : ndarray, shape (k, d)
    length : ndarray, shape (k,)
        Measure of each face (1 for the end point of an interval).
    normal : ndarray, shape (k, d)
        Outward unit normal of each face.

    Attributes
    ----------
    parts, label, midpoint, length, normal
        As given.
    """

    def __init__(self, parts, label, midpoint, length, normal):
        self.parts = tuple(parts)
        self.label = np.asarray(label, dtype=np.int64)
        self.midpoint = np.asarray(midpoint, dtype=float)
        self.length = np.asarray(length, dtype=float)
        self.normal = np.asarray(normal, dtype=float)

    def __len__(self):
        return len(self.label)

    @property
    def kind(self):
        """The kind of each face's part, ndarray of str, shape (k,)."""
        return np.array([part.kind for part in self.parts])[self.label] if len(self) else np.array([], dtype=str)

    @property
    def labels(self):
        """The label of each face's part, ndarray of str, shape (k,)."""
        return np.array([part.label for part in self.parts])[self.label] if len(self) else np.array([], dtype=str)

    def of(self, label):
        """Which faces lie on the part named ``label``, ndarray of bool, shape (k,)."""
        names = [part.label for part in self.parts]
        return self.label == names.index(label)

    def measure(self, label=None):
        """Total measure of the faces (on the part named ``label``, or on all of them)."""
        return float(self.length.sum() if label is None else self.length[self.of(label)].sum())

    def require(self, kinds, where):
        """Raise :class:`~siloheap.errors.CaseError` unless every face's part is of one of ``kinds``.

        Parameters
        ----------
        kinds : sequence of str
            The boundary kinds the caller implements.
        where : str
            The caller, for the message ("the grid evolution").
        """
        require_kinds(self.parts, self.label, kinds, where)
