"""A saved result in the formats of other tools: VTK (ParaView), a VTK time series, CSV, STL (CAD).

``siloheap evolve|similarity --out F`` picks the writer by F's suffix:

* ``.vtu``: the result's triangulation (a finite-element mesh, a mesh evolution's, or a
  grid evolution's nodes cut into triangles, two per cell: ``courant_cells``) with the
  layers as point data (``u``, ``v`` or ``U``, ``V``), z = 0; needs meshio;
* ``.pvd``: an evolution's snapshots as a ParaView time series: ``F.pvd`` lists one
  ``F_k.vtu`` per snapshot (and the final state), each with its time;
* ``.csv``: one row per node: the coordinates, the layers, and for an evolution one
  column of u and of v per snapshot (``u@t=…``); 1D rows sorted by x;
* ``.stl``: the heap's surface z = u (or U) over the triangulation, as ASCII STL.

``.npz`` (everything, to load back) and a finite-element similarity's ``.vtu`` stay
:meth:`siloheap.results.SimilarityResult.save`'s. docs/interface.md describes the files.
"""

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..results import write_atomic
from .view import triangles_of

__all__ = ["EXPORT_SUFFIXES", "export", "write_vtu", "write_pvd", "write_csv", "write_stl", "surface_facets"]

#: The suffixes this module writes.
EXPORT_SUFFIXES = (".vtu", ".pvd", ".csv", ".stl")


def _cells(result):
    """The cells of a result: triangles in 2D, segments between neighbours in x in 1D."""
    if result.points.shape[1] == 1:
        order = np.argsort(result.points[:, 0])
        return np.column_stack([order[:-1], order[1:]])
    return np.asarray(triangles_of(result))


def _layers(result):
    """(name, values) of the result's two layers at its nodes."""
    if result.kind == "similarity":
        return (("U", result.U), ("V", result.V))
    return (("u", result.u), ("v", result.v))


def _mesh(result, layers):
    import meshio

    points = np.zeros((len(result.points), 3))
    points[:, : result.points.shape[1]] = result.points
    cells = _cells(result)
    kind = "line" if cells.shape[1] == 2 else "triangle"
    data = {name: np.where(np.isfinite(values), values, np.nan) for name, values in layers}
    return meshio.Mesh(points, [(kind, cells)], point_data=data)


def write_vtu(result, path, layers=None):
    """The result (or the given layers) on its triangulation as a VTK unstructured grid."""
    mesh = _mesh(result, layers or _layers(result))
    write_atomic(Path(path), lambda tmp: mesh.write(tmp, file_format="vtu"))
    return Path(path)


def _frames(result):
    """(t, u, v) of an evolution's snapshots, the final state last (unless a snapshot is at its time)."""
    frames = []
    if result.snapshot_t is not None:
        frames = list(zip(result.snapshot_t, result.snapshot_u, result.snapshot_v))
    if not frames or result.t > frames[-1][0]:
        frames.append((result.t, result.u, result.v))
    return frames


def write_pvd(result, path):
    """An evolution as a ParaView time series: ``path`` (.pvd) and one .vtu per snapshot beside it.

    Returns
    -------
    list of Path
        The .pvd first, then the .vtu files it lists.
    """
    if result.kind != "evolution":
        raise ValueError("a time series needs an evolution (similarity: save .vtu)")
    path = Path(path)
    written, entries = [], []
    for k, (t, u, v) in enumerate(_frames(result)):
        piece = path.with_name(f"{path.stem}_{k:04d}.vtu")
        written.append(write_vtu(result, piece, layers=(("u", u), ("v", v))))
        entries.append(f'    <DataSet timestep="{float(t)!r}" part="0" file={quoteattr(piece.name)}/>')
    text = "\n".join(
        ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1">', "  <Collection>"]
        + entries
        + ["  </Collection>", "</VTKFile>", ""]
    )
    write_atomic(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    return [path, *written]


def write_csv(result, path):
    """One row per node: x (, y), the two layers, and an evolution's snapshots, column by column."""
    names = ["x", "y"][: result.points.shape[1]]
    columns = [result.points[:, k] for k in range(len(names))]
    for name, values in _layers(result):
        names.append(name)
        columns.append(values)
    if result.kind == "evolution" and result.snapshot_t is not None:
        for t, u, v in zip(result.snapshot_t, result.snapshot_u, result.snapshot_v):
            names += [f"u@t={t:g}", f"v@t={t:g}"]
            columns += [u, v]
    table = np.column_stack(columns)
    if result.points.shape[1] == 1:
        table = table[np.argsort(result.points[:, 0])]

    def save(tmp):
        np.savetxt(tmp, table, delimiter=",", header=",".join(names), comments="", fmt="%.17g")

    write_atomic(Path(path), save)
    return Path(path)


def surface_facets(result):
    """The triangles of the surface z = u (or U): vertices (m, 3, 3) and unit normals (m, 3), pointing up."""
    if result.points.shape[1] != 2:
        raise ValueError("a surface needs a 2D result")
    z = result.U if result.kind == "similarity" else result.u
    vertices = np.column_stack([result.points, z])[_cells(result)]
    normals = np.cross(vertices[:, 1] - vertices[:, 0], vertices[:, 2] - vertices[:, 0])
    flip = normals[:, 2] < 0
    vertices[flip] = vertices[flip][:, ::-1]
    normals[flip] *= -1
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return vertices, normals


def write_stl(result, path):
    """The heap's surface z = u (or U) as ASCII STL, facets oriented upwards."""
    vertices, normals = surface_facets(result)
    lines = ["solid siloheap"]
    for (a, b, c), n in zip(vertices, normals):
        lines += [
            f"  facet normal {n[0]:.9e} {n[1]:.9e} {n[2]:.9e}",
            "    outer loop",
            *(f"      vertex {p[0]:.9e} {p[1]:.9e} {p[2]:.9e}" for p in (a, b, c)),
            "    endloop",
            "  endfacet",
        ]
    lines += ["endsolid siloheap", ""]
    write_atomic(Path(path), lambda tmp: Path(tmp).write_text("\n".join(lines), encoding="ascii"))
    return Path(path)


def export(result, path):
    """Write ``result`` to ``path`` by its suffix (:data:`EXPORT_SUFFIXES`); return the files written."""
    suffix = Path(path).suffix
    if suffix == ".pvd":
        return write_pvd(result, path)
    writers = {".vtu": write_vtu, ".csv": write_csv, ".stl": write_stl}
    if suffix not in writers:
        raise ValueError(f"unknown export type {suffix!r} (expected one of {', '.join(EXPORT_SUFFIXES)})")
    return [writers[suffix](result, path)]
