"""The memory a discretisation will need, checked before anything is allocated.

A grid or a mesh estimates its arrays from its node count; :func:`check` refuses, in one
line naming ``grid.h``, a size above the memory the machine has available now. Setting
the environment variable ``SILOHEAP_NO_MEMORY_CHECK=1`` (the CLI's ``--no-memory-check``)
skips the check, for the brave.
"""

from .. import environment
from ..errors import CaseError

__all__ = ["check", "available", "GRID_BYTES_PER_NODE", "MESH_BYTES_PER_NODE", "SKIP_VARIABLE"]

#: Bytes per node of a Cartesian evolution: about a dozen float arrays (u, v and their
#: next values, the source rates, volumes, mask and the kernel's scratch).
GRID_BYTES_PER_NODE = 112
#: Bytes per node of a finite-element solve: measured peak 0.93 GB at 9.9·10⁵ nodes for the
#: paper's method; the Newton solve keeps a few more vectors. Rounded up.
MESH_BYTES_PER_NODE = 1500
SKIP_VARIABLE = environment.NO_MEMORY_CHECK


def available():
    """Bytes of memory available now (MemAvailable), or None where it cannot be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def check(nodes, bytes_per_node, what):
    """Refuse a discretisation of this many nodes if it would not fit in memory.

    Parameters
    ----------
    nodes : float
        Estimated node count (a float: it may be huge).
    bytes_per_node : int
    what : str
        What is being built, for the message ("the grid", "the mesh").

    Raises
    ------
    CaseError
        ``grid.h: ...`` naming the size needed and the size available.
    """
    if environment.flag(SKIP_VARIABLE):
        return
    need = float(nodes) * bytes_per_node
    have = available()
    if have is not None and need > have:
        raise CaseError(
            "grid.h",
            f"too fine: {what} would have {nodes:.3g} nodes and need about {need / 2**30:.3g} GiB, "
            f"more than the {have / 2**30:.3g} GiB available (--no-memory-check to try anyway)",
        )
