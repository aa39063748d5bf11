"""Settings of the time evolution: the ``[evolution]`` table of a case file.

Plain data, checked when made; the loop (:mod:`siloheap.evolution.loop`) reads
them. The meaning and measured defaults of each are in docs/method.md §5.
"""

from dataclasses import asdict, dataclass

from .. import schema
from ..errors import CaseError

__all__ = [
    "EvolutionOptions",
    "TRANSPORTS",
    "SECOND",
    "SCHEMES",
    "SLOPES",
    "BACKENDS",
    "DISCRETISATIONS",
    "UNSETTLED",
    "SAFETY",
    "NUMERICAL_OPTIONS",
]

#: Transport formulas and slope choices: the integer flag a kernel takes is the
#: position of the name here.
TRANSPORTS = ("conservative", "node")
SLOPES = ("godunov", "maxabs")
#: The second-order grid scheme (docs/method.md §5.7): weighted ENO2 slopes, reconstructed
#: face values and SSP Runge–Kutta 2; the ``scheme`` option is a transport or this.
SECOND = "second"
SCHEMES = (*TRANSPORTS, SECOND)
BACKENDS = ("numba", "numpy")
#: Where the evolution runs: "auto" takes the Cartesian grid on silos whose walls lie
#: on grid lines (interval, rectangle, L-shape) and the silo's triangulation elsewhere.
DISCRETISATIONS = ("auto", "grid", "mesh")
#: What a run that does not settle does: stop (exit 4), or run on and measure the
#: rippling state's statistics (docs/stability.md §7).
UNSETTLED = ("stop", "statistics")
#: Default Δt as a fraction of the stability bound (docs/method.md §5.4).
SAFETY = 0.4
#: The options that change the numbers a run computes: a checkpoint resumes only
#: under the same values. The others (when to stop, what to record, which of two
#: twin kernels) may change between a run and its continuation.
NUMERICAL_OPTIONS = ("scheme", "slope", "safety", "discretisation")


@dataclass(frozen=True)
class EvolutionOptions(schema.Table):
    """Settings of the evolution (the ``[evolution]`` table of a case file).

    Parameters
    ----------
    scheme : {"conservative", "node", "second"}
        Transport formula: conservative upwind fluxes (default) or the paper's
        node-based formula (not conservative; for comparison), both first order; or
        the second-order scheme on the grid (with the Godunov slope; docs/method.md §5.7).
    slope : {"godunov", "maxabs"}
        |Du| in the exchange term: Godunov/Rouy–Tourin (default) or the paper's
        one-sided difference of larger absolute value.
    tol : float
        Similarity criterion: stop when (max δu − min δu)/mean δu < tol. Default 1e-3.
    safety : float
        Δt as a fraction of the stability bound (:func:`siloheap.evolution.grid.kernels.stability_rate`),
        in (0, 1]. Default 0.4 (:data:`SAFETY`): measured, every 1D and 2D test case
        stops at 0.7; at 1.0 the strong 1D sources oscillate forever.
    t_max : float
        Stop at this time at the latest. Default 1000.
    max_steps : int, optional
        Stop after this many steps.
    snapshots : list of float
        Times at which to record u and v (the steps land on them exactly).
    backend : {"numba", "numpy"}
        The compiled kernel (default) or its numpy twin.
    discretisation : {"auto", "grid", "mesh"}
        The Cartesian grid (masked to a staircase on curved silos) or finite volumes on
        the silo's triangulation; "auto" (default) takes the grid where the walls lie on
        grid lines and the triangulation elsewhere (docs/mesh-evolution.md).
    threads : int, optional
        Threads of the compiled kernel; default automatic (docs/performance.md).
    unsettled : {"stop", "statistics"}
        When the run does not settle (the oscillation watch or the stability check says
        "unstable"): stop there (default), or run on and measure the time-mean heap, its
        ripples and their spectrum until the mean has converged (docs/stability.md §7).

    References
    ----------
    docs/method.md §5.
    """

    scheme: str = "conservative"
    slope: str = "godunov"
    tol: float = 1e-3
    safety: float = SAFETY
    t_max: float = 1000.0
    max_steps: int | None = None
    snapshots: tuple = ()
    backend: str = "numba"
    discretisation: str = "auto"
    threads: int | None = None
    unsettled: str = "stop"

    def __post_init__(self):
        named = {
            "scheme": SCHEMES,
            "slope": SLOPES,
            "backend": BACKENDS,
            "discretisation": DISCRETISATIONS,
            "unsettled": UNSETTLED,
        }
        for key, choices in named.items():
            schema.name(getattr(self, key), f"evolution.{key}", choices)
        if self.scheme == SECOND and self.slope != "godunov":
            raise CaseError("evolution.slope", f"the second-order scheme has its own Godunov slope (got {self.slope!r})")
        for key in ("tol", "t_max"):
            object.__setattr__(self, key, schema.number(getattr(self, key), f"evolution.{key}"))
        if not self.tol < 1:  # a relative spread: at 1 or more every state "is similar"
            raise CaseError("evolution.tol", f"must be in (0, 1): a spread of δu relative to its mean (got {self.tol!r})")
        safety = schema.number(self.safety, "evolution.safety")
        if safety > 1:
            raise CaseError("evolution.safety", f"must be in (0, 1]: beyond 1 v can turn negative (got {safety!r})")
        object.__setattr__(self, "safety", safety)
        if self.threads is not None:
            object.__setattr__(self, "threads", schema.integer(self.threads, "evolution.threads"))
        if self.max_steps is not None:
            object.__setattr__(self, "max_steps", schema.integer(self.max_steps, "evolution.max_steps"))
        snaps = self.snapshots
        if not isinstance(snaps, (list, tuple)):
            raise CaseError("evolution.snapshots", f"must be a list of times (got {snaps!r})")
        snaps = tuple(schema.number(s, f"evolution.snapshots[{k}]") for k, s in enumerate(snaps))
        if list(snaps) != sorted(set(snaps)):
            raise CaseError("evolution.snapshots", f"must be increasing positive times (got {list(snaps)})")
        if snaps and snaps[-1] > self.t_max:
            raise CaseError(
                "evolution.snapshots", f"{snaps[-1]:g} is after t_max = {self.t_max:g}: it would never be taken"
            )
        object.__setattr__(self, "snapshots", snaps)

    def to_dict(self):
        """The options as an ``[evolution]`` table (unset values left out)."""
        out = asdict(self)
        out["snapshots"] = list(self.snapshots)
        return {k: v for k, v in out.items() if v is not None}

    def replace(self, **changes):
        """A copy with some options changed; None values leave an option as it is."""
        data = asdict(self)
        data.update({k: v for k, v in changes.items() if v is not None})
        return EvolutionOptions(**data)
