"""Result objects: what the solvers return, saved to ``.npz`` (and VTK for meshes).

Compute writes data, plotting reads data: a result holds plain arrays and numbers,
saves them, and loads them back; nothing here computes the physics.

Arrays in every file: ``points`` (n, d) node coordinates. A similarity result adds
``U``, ``V`` (nodal, n values), ``c``, and for meshes ``cells`` (m, d + 1) and
``V_cells`` (m,). An evolution result adds ``u``, ``v``, ``t``, ``steps``, ``mass``
(∫(u + v) on the control volumes), ``poured`` (∫∫ f), and the grid layout
(``grid_shape``, ``grid_index``, ``axis_x``, ``axis_y``) so that fields can be put
back on the grid. ``meta`` is a JSON string with the case and the settings.
"""

import json
import os
import tempfile
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

__all__ = ["SimilarityResult", "EvolutionResult", "load_result", "write_atomic", "TEMPORARY_NAME_BYTES", "TEMPORARY_KEPT_BYTES"]


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: A target name longer than this (in bytes) is shortened in its temporary's name: the
#: temporary adds about 30 bytes to the name, and a file name may have 255 at most.
TEMPORARY_NAME_BYTES = 128
#: ... to its first characters that fit in this many bytes and a digest of the whole name.
TEMPORARY_KEPT_BYTES = 64


def _temporary_prefix(path):
    """The start of a temporary's name for writes to ``path``: ``.NAME.siloheap-``.

    A long NAME (more than TEMPORARY_NAME_BYTES bytes) becomes its first characters
    and a digest of the whole name, so that a temporary of a target whose own name is
    close to the file system's limit still fits under it, and stays unique to the target.
    """
    import hashlib

    name = path.name
    raw = os.fsencode(name)
    if len(raw) > TEMPORARY_NAME_BYTES:
        kept = ""
        for char in name:
            if len(os.fsencode(kept + char)) > TEMPORARY_KEPT_BYTES:
                break
            kept += char
        name = f"{kept}~{hashlib.sha1(raw).hexdigest()[:12]}"
    return f".{name}.siloheap-"


def _temporary_suffix(path):
    """The target's suffix, kept on the temporary (writers choose a format by it) unless unusually long."""
    return path.suffix if len(os.fsencode(path.suffix)) <= 16 else ""


def _remove_stale_temporaries(path):
    """Remove the temporary files of writes to ``path`` whose process no longer runs.

    A write killed outright (kill -9) cannot clean up; its temporary file carries the
    writer's process id, and the next write to the same file removes it.
    """
    prefix = _temporary_prefix(path)
    for stale in path.parent.glob(prefix + "*"):
        pid = stale.name[len(prefix) :].split(".", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            stale.unlink(missing_ok=True)
        except OSError:
            pass


def write_atomic(path, save):
    """Write a file through ``save(tmp_path)`` and move it into place atomically.

    The temporary file sits beside the target (so the move is atomic) and is removed
    on every failure; its permissions follow the umask, like any new file.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    _remove_stale_temporaries(path)
    fd, tmp = tempfile.mkstemp(dir=parent, prefix=f"{_temporary_prefix(path)}{os.getpid()}.", suffix=_temporary_suffix(path))
    os.close(fd)
    try:
        save(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class _Result:
    """Shared save/load logic: array fields go to the npz, the rest into ``meta``."""

    kind = ""

    def _arrays(self):
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name != "meta" and getattr(self, f.name) is not None
        }

    def save(self, path):
        """Save to ``path``: ``.npz`` (all arrays), or ``.vtu`` (a VTK mesh file)."""
        path = Path(path)
        if path.suffix == ".vtu":
            write_atomic(path, lambda tmp: self._write_vtu(tmp))
            return
        if path.suffix != ".npz":
            raise ValueError(f"unknown result file type {path.suffix!r} (expected .npz or .vtu)")
        arrays = {k: np.asarray(v) for k, v in self._arrays().items()}
        arrays["meta"] = np.array(json.dumps({"kind": self.kind, **self.meta}))

        def save(tmp):
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)

        write_atomic(path, save)

    @classmethod
    def _from_npz(cls, data, meta):
        kwargs = {}
        for f in fields(cls):
            if f.name == "meta":
                continue
            if f.name in data:
                value = data[f.name]
                kwargs[f.name] = value.item() if value.ndim == 0 else value
        return cls(meta=meta, **kwargs)

    def _vtu_mesh(self):
        raise ValueError("this result has no mesh to write as VTK")

    def _write_vtu(self, path):
        import meshio

        points, cells, point_data, cell_data = self._vtu_mesh()
        pts = np.zeros((len(points), 3))
        pts[:, : points.shape[1]] = points
        cell_type = {2: "line", 3: "triangle"}[cells.shape[1]]
        mesh = meshio.Mesh(
            pts, [(cell_type, cells)], point_data=point_data, cell_data={k: [v] for k, v in cell_data.items()}
        )
        mesh.write(path, file_format="vtu")


@dataclass
class SimilarityResult(_Result):
    """A similarity solution u = U(x) + c t, v = V(x).

    Attributes
    ----------
    points : ndarray, shape (n, d)
    U : ndarray, shape (n,)
        Standing-layer profile, normalised so that min U = 0 over the nodes.
    V : ndarray, shape (n,)
        Rolling layer at the nodes (for finite elements, the area-weighted mean of
        the cell values around each node).
    c : float
        Growth speed (mean pouring intensity; c_h for finite elements).
    cells : ndarray of int, shape (m, d + 1), optional
        Mesh elements (finite elements).
    V_cells : ndarray, shape (m,), optional
        Rolling layer on each element (P0, finite elements).
    meta : dict
        Method, case and solver information.
    """

    points: np.ndarray
    U: np.ndarray
    V: np.ndarray
    c: float
    cells: np.ndarray | None = None
    V_cells: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    kind = "similarity"

    @property
    def method(self):
        return self.meta.get("method", "")

    def _vtu_mesh(self):
        if self.cells is None:
            raise ValueError("only a finite-element similarity result has a mesh for VTK; save .npz")
        cell_data = {"V_cells": self.V_cells} if self.V_cells is not None else {}
        return self.points, self.cells, {"U": self.U, "V": self.V}, cell_data


@dataclass
class EvolutionResult(_Result):
    """The state of an evolution when it stopped.

    Attributes
    ----------
    points : ndarray, shape (n, d)
        Active grid nodes (inside the silo).
    u, v : ndarray, shape (n,)
        Standing and rolling layers at those nodes.
    t : float
    steps : int
    mass : float
        Σ |cell_i| (u_i + v_i), the mass in the silo as the scheme measures it.
    poured : float
        Σ_n Δt_n Σ_i |cell_i| f_i(t_n), the mass poured in.
    converged : bool
        True when the similarity criterion stopped the run.
    spread : float
        (max δu − min δu) / mean δu at the last step.
    v_residual : float
        max |v^{n+1} − v^n| / (Δt c) at the last step where the growth was uniform (inf
        if it never was): how far the rolling layer is from stationary.
    rise_rate : float
        Rate of rise of the standing layer, Σ |cell| δu / (Δt |Ω_h|), at the last step:
        it tends to c as the rolling layer settles.
    c : float
        Mean pouring intensity on the discrete silo at the last step.
    grid_shape : ndarray of int, shape (2,), optional
        (Ny, Nx), for an evolution on the Cartesian grid.
    grid_index : ndarray of int, shape (n,), optional
        Flat indices of the active nodes in the (Ny, Nx) grid.
    axis_x, axis_y : ndarray, optional
        Node coordinates along each axis (axis_y has one entry in 1D).
    cells : ndarray of int, shape (m, 3), optional
        The triangles, for an evolution on a triangulation (no grid layout then).
    snapshot_t : ndarray, shape (k,), optional
    snapshot_u, snapshot_v : ndarray, shape (k, n), optional
    u_mean, v_mean : ndarray, shape (n,), optional
        A run that measured its rippling state (``unsettled = "statistics"``): the
        time-mean heap (u − ct, minimum 0) and rolling layer (docs/stability.md §7).
    u_rms, v_rms, u_low, u_high : ndarray, shape (n,), optional
        The envelope: rms deviations from the means, and the range of u − ct − ū.
    meta : dict
    """

    points: np.ndarray
    u: np.ndarray
    v: np.ndarray
    t: float
    steps: int
    mass: float
    poured: float
    converged: bool
    spread: float
    v_residual: float
    rise_rate: float
    c: float
    grid_shape: np.ndarray | None = None
    grid_index: np.ndarray | None = None
    axis_x: np.ndarray | None = None
    axis_y: np.ndarray | None = None
    cells: np.ndarray | None = None
    snapshot_t: np.ndarray | None = None
    snapshot_u: np.ndarray | None = None
    snapshot_v: np.ndarray | None = None
    u_mean: np.ndarray | None = None
    v_mean: np.ndarray | None = None
    u_rms: np.ndarray | None = None
    v_rms: np.ndarray | None = None
    u_low: np.ndarray | None = None
    u_high: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    kind = "evolution"

    @property
    def profile(self):
        """u − min u: the shape of the heap, to compare with a similarity profile U."""
        return self.u - self.u.min()

    def on_grid(self, values, fill=np.nan):
        """Values at the active nodes (n,) as a grid array (Ny, Nx), `fill` outside."""
        if self.grid_shape is None:
            raise ValueError("this evolution ran on a triangulation: it has no grid layout")
        out = np.full(int(np.prod(self.grid_shape)), fill, dtype=float)
        out[self.grid_index] = values
        return out.reshape(tuple(self.grid_shape))

    def _vtu_mesh(self):
        if self.cells is None:
            raise ValueError("an evolution on the grid is saved as .npz")
        return self.points, self.cells, {"u": self.u, "v": self.v}, {}


def load_result(path):
    """Load a result saved by :meth:`SimilarityResult.save` or :meth:`EvolutionResult.save`."""
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        kind = meta.pop("kind")
        cls = {"similarity": SimilarityResult, "evolution": EvolutionResult}[kind]
        return cls._from_npz(data, meta)
