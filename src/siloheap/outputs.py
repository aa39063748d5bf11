"""The names of what the package writes: one definition per output.

Every JSON summary of the command line, and every record that one module writes into a
result's ``meta`` for another module to read, is a dataclass here: its fields are the
keys, in the order they are written, and docs/outputs.md gives the meaning of each (a
test compares the two). A key misspelt where an output is built or read is then an
error at once, not a field that is silently always ``None``.

The naming scheme
-----------------
* Fields of the model keep their mathematical names: ``U``, ``V`` for a similarity
  solution, ``u``, ``v`` for the evolution's layers.
* A difference names the field, the method and its reference: ``U_fe`` is
  ‖U_fe − U‖∞ against the exact solution (the reference is exact when none is named),
  ``U_fd_vs_fe`` is ‖u^d − U_fe‖∞ between the stopped evolution and the finite elements.
  The methods: ``exact``, ``fe`` (the true similarity solution), ``paper`` (the paper's
  construction), ``fd`` (the evolution, on the grid or on the triangulation).
* A quantity measured by one method carries it as a suffix: ``c_fe``, ``c_fd``,
  ``seconds_fe``.
* Rates say what rises or grows: ``rise_rate`` is the standing layer's rate of rise (it
  tends to c), ``instability_rate`` the growth rate σ of an oscillation.
* A case given in physical units (docs/units.md) writes its values in SI and a ``units``
  map beside them: the unit of each key its output's ``QUANTITIES`` names (a quantity of
  :meth:`siloheap.problem.units.Units.of`), of those the output has.
"""

from dataclasses import dataclass, field, fields
from typing import ClassVar

__all__ = [
    "Output",
    "SimilaritySummary",
    "EvolutionSummary",
    "CheckSummary",
    "Comparison",
    "Table1Row",
    "Residuals",
    "EvolutionMeta",
    "SteadySummary",
    "SteadyOrders",
    "FillResult",
    "SweepSummary",
    "FitSummary",
    "PlaceSummary",
    "OUTPUTS",
    "with_units",
]


def optional(default=None):
    """A field that is written only when it has a value."""
    return field(default=default, metadata={"optional": True})


def with_units(summary, case, **quantities):
    """The summary with its ``units`` map for a case in units (unchanged for a dimensionless case).

    The keys of ``type(summary).QUANTITIES`` (``quantities`` overriding them) that the
    summary writes with a value, each with its unit in the case's units (docs/outputs.md).
    """
    if case.units is None:
        return summary
    written = summary.to_dict()
    named = {**type(summary).QUANTITIES, **quantities}
    summary.units = case.units.labels(
        {key: quantity for key, quantity in named.items() if written.get(key) is not None}, case.dim
    )
    return summary


@dataclass
class Output:
    """A record whose fields are its keys; :meth:`to_dict` writes them in order."""

    def to_dict(self):
        """The keys and values, leaving out optional fields that have no value."""
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if not (f.metadata.get("optional") and getattr(self, f.name) is None)
        }

    @classmethod
    def keys(cls):
        """Every key this output can have, in order."""
        return tuple(f.name for f in fields(cls))


@dataclass
class SimilaritySummary(Output):
    """``siloheap similarity CASE --json``."""

    method: str
    c: float
    nodes: int
    U_max: float
    V_min: float
    V_max: float
    cells: int | None = optional()
    seconds: float | None = optional()
    newton_iterations: int | None = optional()
    newton_decrement: float | None = optional()
    exchange_residual_max: float | None = optional()
    exchange_residual_l1: float | None = optional()
    out: str | None = optional()
    units: dict | None = optional()

    QUANTITIES: ClassVar[dict] = {
        "c": "speed", "U_max": "length", "V_min": "length", "V_max": "length", "seconds": "time",
        "exchange_residual_max": "fraction", "exchange_residual_l1": "fraction",
    }  # fmt: skip


@dataclass
class EvolutionSummary(Output):
    """``siloheap evolve CASE --json``."""

    t: float
    steps: int
    stop: str
    converged: bool
    spread: float | None
    rise_rate: float
    c: float
    mass: float
    poured: float
    mass_error: float
    nodes: int
    discretisation: str
    out: str | None = optional()
    instability_rate: float | None = optional()
    instability_period: float | None = optional()
    stability: str | None = optional()
    regime: str | None = optional()
    mean_converged: bool | None = optional()
    mean_change: float | None = optional()
    ripple_rms: float | None = optional()
    ripple_max: float | None = optional()
    ripple_orders: list | None = optional()
    ripple_frequencies: list | None = optional()
    units: dict | None = optional()

    QUANTITIES: ClassVar[dict] = {
        "t": "time", "spread": "fraction", "rise_rate": "speed", "c": "speed", "mass": "volume", "poured": "volume",
        "mass_error": "fraction", "instability_rate": "rate", "instability_period": "time", "mean_change": "fraction",
        "ripple_rms": "length", "ripple_max": "length", "ripple_frequencies": "angular_frequency",
    }  # fmt: skip


@dataclass
class CheckSummary(Output):
    """``siloheap check CASE --json``."""

    silo: str
    dim: int
    area: float
    terms: int
    h: float
    grid: list
    active_nodes: int
    grid_area: float
    discretisation: str | None = None
    nodes: int | None = None
    discrete_area: float | None = None
    c: float | None = None
    material: dict | None = None
    scheme: str | None = None
    slope: str | None = None
    fe_nodes: int | None = None


@dataclass
class Comparison(Output):
    """``siloheap compare CASE --json``: the stopped evolution, the true and the paper's similarity solutions."""

    U_fd_vs_fe: float
    V_fd_vs_fe: float
    U_paper_vs_fe: float
    V_paper_vs_fe: float
    exchange_residual_fe: float | None
    exchange_residual_paper: float | None
    compared_nodes: int
    stop: str
    t_stop: float
    steps: int
    converged: bool
    c_fe: float
    c_fd: float
    rise_rate: float
    mass_error: float
    seconds_fe: float
    seconds_fd: float
    comparison: str
    U_fe: float | None = optional()
    V_fe: float | None = optional()
    U_fd: float | None = optional()
    V_fd: float | None = optional()
    units: dict | None = optional()

    QUANTITIES: ClassVar[dict] = {
        "U_fd_vs_fe": "length", "V_fd_vs_fe": "length", "U_paper_vs_fe": "length", "V_paper_vs_fe": "length",
        "exchange_residual_fe": "fraction", "exchange_residual_paper": "fraction", "t_stop": "time", "c_fe": "speed",
        "c_fd": "speed", "rise_rate": "speed", "mass_error": "fraction", "seconds_fe": "time", "seconds_fd": "time",
        "U_fe": "length", "V_fe": "length", "U_fd": "length", "V_fd": "length",
    }  # fmt: skip


@dataclass
class Table1Row(Output):
    """A row of ``siloheap table1 --json``: the errors against the exact solution at one h."""

    h: float
    U_fe: float
    U_fd: float
    V_fe: float
    V_fd: float
    t_stop: float
    steps: int
    converged: bool
    seconds: float


@dataclass
class Residuals(Output):
    """``meta["residuals"]`` of a true finite-element similarity solution.

    Each is a dict with ``max`` and ``l1``: the exchange residual |γ(α − |∇U|)V − c|/c per
    cell (``exchange`` of the true solution, ``paper_exchange`` of the paper's pair that
    started Newton's method, when it did), and the weak residual (``weak``).
    """

    exchange: dict
    weak: dict
    paper_exchange: dict | None = optional()

    @classmethod
    def from_meta(cls, meta):
        """The residuals recorded in a result's ``meta``, or None where there are none."""
        record = meta.get("residuals")
        return None if record is None else cls(**record)


@dataclass
class EvolutionMeta(Output):
    """``meta`` of an evolution result (saved in its ``.npz``)."""

    method: str
    discretisation: str
    stop: str
    instability: dict | None
    stability: dict | None
    case: dict
    options: dict
    area: float
    steady: dict | None = optional()
    regime: str | None = None
    statistics: dict | None = None


@dataclass
class SweepSummary(Output):
    """``siloheap sweep SWEEP.toml --json``: what one call did to the sweep's store."""

    points: int
    skipped: int
    run: int
    failed: int
    store: str
    scheduler: str
    workers: int
    plot: str | None = optional()


@dataclass
class FitSummary(Output):
    """``siloheap fit CASE SCAN.csv --json``: the material fitted to a scanned heap."""

    alpha: float
    alpha_interval: list
    angle: float
    angle_interval: list
    rolling_length: float
    rolling_length_interval: list
    offset: float
    offset_interval: list
    confidence: float
    residual_rms: float
    points: int
    method: str
    evaluations: int
    success: bool


@dataclass
class FillResult(Output):
    """``siloheap fill CASE --json``: the silo filled until the heap first touches the top.

    Values in the case's units (SI for a case in units); ``units`` maps each key to its
    unit (a case in units only).
    """

    method: str
    height: float
    roof_angle: float
    time_to_full: float
    stored_volume: float
    stored_mass: float | None
    effective_capacity: float
    geometric_volume: float
    air_volume: float
    rolling_volume: float
    wall_height_min: float
    wall_height_max: float
    height_range: float
    touch_point: list
    rise_speed: float
    volume_rate: float
    units: dict | None = optional()
    steps: int | None = optional()
    spill_time: float | None = optional()
    spill_part: str | None = optional()
    stored_volume_at_spill: float | None = optional()
    stored_mass_at_spill: float | None = optional()
    outflow_at_spill: float | None = optional()
    mass_error_at_spill: float | None = optional()
    stored_volume_steady: float | None = optional()
    stored_mass_steady: float | None = optional()
    outflow_steady: float | None = optional()
    mass_error_steady: float | None = optional()
    steady_time: float | None = optional()
    steady_converged: bool | None = optional()
    first_event: str | None = optional()

    QUANTITIES: ClassVar[dict] = {
        "height": "length", "roof_angle": "angle", "time_to_full": "time", "stored_volume": "volume",
        "stored_mass": "mass", "effective_capacity": "fraction", "geometric_volume": "volume", "air_volume": "volume",
        "rolling_volume": "volume", "wall_height_min": "length", "wall_height_max": "length", "height_range": "length",
        "touch_point": "length", "rise_speed": "speed", "volume_rate": "volume_rate", "spill_time": "time",
        "stored_volume_at_spill": "volume", "stored_mass_at_spill": "mass", "outflow_at_spill": "volume",
        "mass_error_at_spill": "fraction", "stored_volume_steady": "volume", "stored_mass_steady": "mass",
        "outflow_steady": "volume", "mass_error_steady": "fraction", "steady_time": "time",
    }  # fmt: skip


@dataclass
class SteadySummary(Output):
    """``siloheap steady CASE --json``: the steady state of a silo with open edges (docs/open-edges.md)."""

    method: str
    converged: bool
    verdict: str
    poured: float
    stored: float
    outflow: float
    outflow_parts: dict
    max_height: float
    mass_error: float
    t: float | None
    steps: int | None
    u_rate: float | None = optional()
    imbalance: float | None = optional()
    formula: str | None = optional()
    out: str | None = optional()
    plot: str | None = optional()
    units: dict | None = optional()

    #: With ``method`` = ``exact`` poured, outflow and outflow_parts are rates (volume_rate).
    QUANTITIES: ClassVar[dict] = {
        "poured": "volume", "stored": "volume", "outflow": "volume", "outflow_parts": "volume",
        "max_height": "length", "mass_error": "fraction", "t": "time", "u_rate": "fraction", "imbalance": "fraction",
    }  # fmt: skip


@dataclass
class SteadyOrders(Output):
    """``siloheap compare CASE --json`` on a silo with open edges: the evolution against the exact steady state."""

    h: list
    errors: list
    orders: dict


@dataclass
class PlaceSummary(Output):
    """``siloheap place CASE --inlets N --json``: the best inlet layout found."""

    centers: list
    objective: str
    value: float
    effective_capacity: float
    height_range: float
    evaluations: int
    starts: int


#: Every output documented in docs/outputs.md, by its heading there.
OUTPUTS = {
    "similarity --json": SimilaritySummary,
    "evolve --json": EvolutionSummary,
    "check --json": CheckSummary,
    "compare --json": Comparison,
    "table1 --json rows": Table1Row,
    "similarity meta residuals": Residuals,
    "evolution meta": EvolutionMeta,
    "steady --json": SteadySummary,
    "compare --json, open edges": SteadyOrders,
    "fill --json": FillResult,
    "sweep --json": SweepSummary,
    "fit --json": FitSummary,
    "place --json": PlaceSummary,
}

