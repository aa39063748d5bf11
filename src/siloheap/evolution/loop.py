r"""The time evolution of the two-layer model: the main loop.

.. math::

    v_t = \beta\nabla\cdot(v\nabla u) - \gamma(\alpha - |\nabla u|)v + f, \qquad
    u_t = \gamma(\alpha - |\nabla u|)v, \qquad u(\cdot, 0) = 0,\; v(\cdot, 0) = 0.

The loop is made of parts a reader can name:

* a **stepper** (:mod:`siloheap.evolution.stepper`) — one step of the scheme on its
  discretisation, with named statistics;
* a **time-step controller** (:mod:`siloheap.evolution.control`) — Δt from the
  stability rate, rejected steps, landing on snapshot times and t_max;
* **trackers** (:mod:`siloheap.evolution.trackers`) — stop rules (the similarity
  criterion) and observers (snapshots, progress, checkpoints), called after every
  accepted step;
* the loop's own **stop conditions**: t ≥ ``t_max``, ``max_steps``, a wall-clock
  limit;
* **blocks** — where every tracker gives a horizon (:meth:`Tracker.horizon
  <siloheap.evolution.trackers.Tracker.horizon>`) and the stepper has them, the steps up
  to it are taken in one compiled call with the same rule for Δt: the same states bit
  for bit, without the Python side of each step (docs/performance.md §5);
* **failure** — a non-finite value, a clearly negative v or a time step that
  collapses raises :class:`~siloheap.errors.EvolutionError` carrying the last good
  state.

The run is deterministic: a run resumed from a checkpointed :class:`State` takes the
same steps and gives the same numbers as an uninterrupted one.

References
----------
Finzi Vita, MASCOT 2015, §4; docs/method.md §5.
"""

import math
import time

import numpy as np

from .. import interrupts
from ..errors import CaseError, EvolutionError
from ..outputs import EvolutionMeta
from ..results import EvolutionResult
from .control import ACCEPTED, FAILED, TimeStepController, rate_for_step, settled_rate
from ..problem.options import SAFETY, EvolutionOptions
from .state import State
from .grid.stepper import GridStepper
from ..problem.openings import is_open
from .mesh.stepper import MeshStepper
from .stats import step_measures
from .trackers import Horizon, OscillationWatch, SimilarityStop, Snapshots, StabilityCheck, Steps, Tracker

__all__ = ["EvolutionOptions", "State", "Evolution", "evolve", "make_stepper", "STEPPERS", "SAFETY", "NEGATIVE_RTOL"]

#: The stop reasons of a run that did not settle into a similarity state.
UNSETTLED = ("unstable",)
#: A new v below −NEGATIVE_RTOL · max v is a failure, not round-off.
NEGATIVE_RTOL = 1e-12


#: The discretisations, in the order ``discretisation = "auto"`` asks them whether they suit a case.
STEPPERS = (GridStepper, MeshStepper)


def make_stepper(case, options):
    """The stepper of the discretisation the options ask for (docs/mesh-evolution.md).

    ``options.discretisation`` names it (a stepper's ``name``); ``auto`` takes the first
    of :data:`STEPPERS` that suits the case (:meth:`~siloheap.evolution.stepper.Stepper.suits`):
    the Cartesian grid where the silo's walls lie on grid lines (interval, rectangle,
    L-shape), finite volumes on the silo's triangulation elsewhere — a curved wall is
    then a wall, not a staircase. On a silo with open parts each takes its outlets
    (:class:`~siloheap.evolution.grid.outlets.OpenGridStepper`,
    :class:`~siloheap.evolution.mesh.outlets.OpenMeshStepper`). Each stepper refuses what
    it cannot do.
    """
    kind = options.discretisation
    if kind == "auto":
        chosen = next((cls for cls in STEPPERS if cls.suits(case)), None)
    else:
        chosen = next((cls for cls in STEPPERS if cls.name == kind), None)
    if chosen is None:
        raise CaseError("evolution.discretisation", f"no discretisation {kind!r} for this silo")
    if is_open(case.silo):
        from .grid.outlets import OpenGridStepper
        from .mesh.outlets import OpenMeshStepper

        chosen = {GridStepper: OpenGridStepper, MeshStepper: OpenMeshStepper}.get(chosen, chosen)
    stepper = chosen(case, options)
    from ..problem.validate import check_time_scales

    check_time_scales(case.material, stepper.mass_rate(0.0) / stepper.area, case.silo.span, options.max_steps)
    return stepper


def _step_scale(case, options, stepper):
    """The run's own step scale, against which a Δt is a collapse (DT_MIN_RTOL of it).

    The first stable step safety / first_rate, or, where the pour is fast, the step on the
    similarity state: the rolling layer V ≈ cL/(βα) transported at βV/h² asks
    Δt ≈ safety · α²βh / (cL · first_rate); a step 1e-100 long at intensity 1e100 is that
    run's own scale, not a collapse. The threshold alone moves: accepted steps are the same.
    """
    c = stepper.mass_rate(0.0) / stepper.area
    m = case.material
    fast = c * case.silo.span / (m.alpha**2 * m.beta * case.h) if c > 0 else 0.0
    return options.safety / (stepper.first_rate * max(1.0, fast)) if math.isfinite(fast) else None


class Evolution:
    """The explicit scheme for one case.

    Parameters
    ----------
    case : siloheap.problem.case.Case
    options : EvolutionOptions, optional
        Defaults to ``case.evolution``.
    """

    def __init__(self, case, options=None):
        self.case = case
        self.options = case.evolution if options is None else options
        self.material = case.material
        self.stepper = make_stepper(case, self.options)
        self.watch = self.check = self.steady = self.ripples = None
        self.previous = None

    def initial_state(self):
        """The empty silo: u = v = 0."""
        return State(*self.stepper.initial_state())

    def mass(self, state):
        """Σ |cell| (u + v): the mass the scheme conserves."""
        return self.stepper.mass(state.u, state.v)

    def stop_rules(self):
        """The trackers that decide how a run ends once its source is constant.

        The similarity criterion, the stability check of the state it stops at, and the
        watch that ends an unstable or stalled run (docs/method.md §5.5), armed from the
        stepper's ``constant_after`` on: at once for a static source, at the end of a
        moving inlet's path (§5.6). A source that may change at any time (a function of
        t) has no similarity state: its runs end at their limits.
        """
        since = self.stepper.constant_after
        if not math.isfinite(since) and self.stepper.outlets is None:
            return []
        if self.stepper.outlets is not None:  # open edges: the steady state (docs/open-edges.md §3)
            from .steady import SteadyStop

            self.steady = SteadyStop(self.options.tol)
            return [self.steady]
        self.watch, self.check = OscillationWatch(), StabilityCheck()
        rules = [SimilarityStop(self.options.tol), self.check, self.watch]
        if self.options.unsettled == "statistics":  # "unstable" starts a measurement (docs/stability.md §7)
            from .ripples import RipplingStatistics

            self.ripples = RipplingStatistics(rules)
            rules = [self.ripples]
        return rules if since <= 0 else [_ArmedFrom(rule, since) for rule in rules]

    def resume(self, path):
        """The state saved in a checkpoint, after checking that it belongs to this run.

        Only what changes the numbers must match: the case's silo, material, source
        and h, and the scheme, slope and safety. The title, the stop conditions
        (``t_max``, ``max_steps``, ``tol``), the snapshots and the backend may
        differ, so that a run can be continued further.

        Raises
        ------
        CaseError
            If the file is not a readable checkpoint, or was written for another
            case or with other numerical options (the message names them).
        """
        from .trackers import check_resumable, check_state, load_checkpoint

        saved_case, saved_options, state = load_checkpoint(path)
        check_resumable(path, saved_case, saved_options, self.case, self.options)
        check_state(path, state, self.stepper)
        return state

    def run(self, state=None, trackers=(), wall_time=None):
        """Advance until a stop condition holds.

        Parameters
        ----------
        state : State, optional
            Start (or resume) from this state; the empty silo by default.
        trackers : sequence of siloheap.evolution.trackers.Tracker
            Observers (and further stop rules), after the default ones
            (:meth:`stop_rules`, the snapshots).
        wall_time : float, optional
            Stop after this many seconds of wall-clock time.

        Returns
        -------
        EvolutionResult

        Raises
        ------
        EvolutionError
            On a non-finite value or a negative rolling layer; ``error.state`` is the
            last good state.
        """
        opts, stepper = self.options, self.stepper
        state = self.initial_state() if state is None else state
        if state.u.shape != stepper.shape:
            raise CaseError("resume", f"the state has grid shape {state.u.shape}, the case {stepper.shape}")
        trackers = [*self.stop_rules(), Snapshots(opts.snapshots), *trackers]
        # A step lands on the time the source becomes constant: every step after it is a static source's.
        since = [stepper.constant_after] if 0 < stepper.constant_after < opts.t_max else []
        control = TimeStepController(
            opts.safety, [*opts.snapshots, opts.t_max, *since], opts.t_max, step=_step_scale(self.case, opts, stepper)
        )
        u_new, v_new = np.empty_like(state.u), np.empty_like(state.v)
        start = time.monotonic()
        reason = None
        for tracker in trackers:
            reason = tracker.initialize(self, state) or reason
        try:
            with interrupts.deferred():
                while reason is None:
                    interrupts.check()  # a signal ends the run here, between two steps
                    reason = self._limit_reached(state, control, start, wall_time)
                    if reason is not None:
                        break
                    steps = self._block(state, control, u_new, v_new, trackers)
                    if steps is not None:
                        u_new, v_new = self.previous
                        for tracker in trackers:
                            reason = tracker.handle_steps(self, state, steps) or reason
                        continue
                    dt, landing, target, stats, rate, poured = self._advance(state, control, u_new, v_new)
                    state.u, u_new = u_new, state.u
                    state.v, v_new = v_new, state.v
                    # The buffers now hold the state before the step, until the next one.
                    self.previous = (u_new, v_new)
                    state.dt = dt
                    state.t = target if landing else state.t + dt
                    state.steps += 1
                    state.poured = poured
                    state.rate = rate
                    state.growth, state.spread = step_measures(
                        stats.du_sum, stats.du_min, stats.du_max, stats.du_volume, dt, stepper.n_active, stepper.area
                    )
                    for tracker in trackers:
                        reason = tracker.handle(self, state) or reason
        finally:
            for tracker in trackers:
                tracker.finalize(self, state, reason)
        return self.result(state, reason)

    def _horizon(self, trackers, state):
        """The trackers' common horizon: the earliest time, the largest spread; None if one needs every step."""
        t, spread, v_change = math.inf, -math.inf, -math.inf
        for tracker in trackers:
            horizon = tracker.horizon(self, state)
            if horizon is None:
                return None
            t, spread, v_change = min(t, horizon.t), max(spread, horizon.spread), max(v_change, horizon.v_change_below)
        return Horizon(t, spread, v_change)

    def _block(self, state, control, u_new, v_new, trackers):
        """Steps from state in one compiled block, up to the trackers' horizon (docs/performance.md §5).

        The state and the buffers are left as the per-step loop leaves them: the last
        state in ``state``, the one before it in :attr:`previous`. Returns the
        :class:`~siloheap.evolution.trackers.Steps` taken, or None when no block can
        be taken: the stepper has none, a tracker needs every step, or the next step is
        one the loop must take itself (its failure is then reported by
        :meth:`_advance`).
        """
        stepper, opts = self.stepper, self.options
        limit = stepper.block_steps
        if opts.max_steps is not None:
            limit = min(limit, opts.max_steps - state.steps)
        if limit < 2 or state.t < stepper.constant_after:
            return None
        horizon = self._horizon(trackers, state)
        if horizon is None:
            return None
        target = control.next_target(state.t)
        n, steps = stepper.block(
            state.u, state.v, u_new, v_new, state.t, state.rate, state.poured, target, control, horizon, limit
        )
        if n == 0:
            return None
        if n % 2:
            state.u, u_new = u_new, state.u
            state.v, v_new = v_new, state.v
        self.previous = (u_new, v_new)
        state.steps += n
        for name in ("t", "dt", "poured", "growth", "spread"):
            setattr(state, name, float(steps[name][-1]))
        state.rate = float(steps["state_rate"][-1])
        return Steps(*(steps[name] for name in Steps._fields))

    def _limit_reached(self, state, control, start, wall_time):
        opts = self.options
        if control.reached(state.t, opts.t_max):
            return "t_max"
        if opts.max_steps is not None and state.steps >= opts.max_steps:
            return "max_steps"
        if wall_time is not None and time.monotonic() - start >= wall_time:
            return "wall_time"
        return None

    def _advance(self, state, control, u_new, v_new):
        """One accepted step from state into (u_new, v_new), rejecting unstable tries.

        The rule of :mod:`siloheap.evolution.control` (the one a block of steps compiles):
        Δt from the rate, the verdict on each try, the state's rate after the step.

        Returns
        -------
        dt, landing, target, stats, rate, poured
            The step, whether it landed on the target, its statistics, the state's
            stability rate after it and the mass poured up to its end.
        """
        stepper = self.stepper
        rate = rate_for_step(state.rate, stepper.first_rate)
        target = control.next_target(state.t)
        while True:
            dt, landing = control.propose(state.t, rate, target)
            if math.isnan(dt):
                raise EvolutionError(
                    f"the time step fell to {control.safety / rate:.3g} at t = {state.t:.6g} "
                    f"(step {state.steps}): the layers are blowing up; {_last_good(state)}",
                    state,
                )
            stats, mass_rate = stepper.step(state.u, state.v, state.t, dt, u_new, v_new)
            rate_now = stepper.stability_rate(stats)
            poured = state.poured + dt * mass_rate
            verdict = control.judge(dt, rate_now, stats.not_finite, poured)
            if verdict == FAILED:
                raise EvolutionError(
                    f"non-finite values at t = {state.t + dt:.6g} (step {state.steps + 1}); {_last_good(state)}",
                    state,
                )
            if verdict == ACCEPTED:
                break
            rate = rate_now
        v_scale = float(np.max(v_new)) if stats.v_min < 0 else 0.0
        if stats.v_min < -NEGATIVE_RTOL * v_scale:
            raise EvolutionError(
                f"negative rolling layer v = {stats.v_min:.3g} at t = {state.t + dt:.6g} (step {state.steps + 1}); "
                f"{_last_good(state)}",
                state,
            )
        return dt, landing, target, stats, settled_rate(rate, rate_now, state.rate), poured

    def result(self, state, reason=None):
        """The :class:`EvolutionResult` of a state."""
        stepper = self.stepper
        snaps = {}
        if state.snapshot_t:
            snaps = {
                "snapshot_t": np.array(state.snapshot_t),
                "snapshot_u": np.array(state.snapshot_u),
                "snapshot_v": np.array(state.snapshot_v),
            }
        return EvolutionResult(
            points=stepper.points,
            u=stepper.to_nodes(state.u).copy(),
            v=stepper.to_nodes(state.v).copy(),
            t=float(state.t),
            steps=int(state.steps),
            mass=self.mass(state),
            poured=float(state.poured),
            converged=bool(state.converged),
            spread=float(state.spread),
            rise_rate=float(state.growth),
            c=stepper.mass_rate(state.t) / stepper.area,
            **stepper.layout(),
            v_residual=float(state.v_residual),
            meta=EvolutionMeta(
                method="fd",
                discretisation=stepper.name,
                stop=reason,
                instability=self._instability(reason),
                stability=None if self.check is None else self.check.summary,
                case=self.case.to_dict(),
                options=self.options.to_dict(),
                area=stepper.area,
                steady=None if self.steady is None else self.steady.summary,
                regime=None if self.ripples is None or self.ripples.statistics is None else "oscillating",
                statistics=None if self.ripples is None else self.ripples.statistics,
            ).to_dict(),
            **snaps,
            **({} if self.ripples is None else self.ripples.arrays),
        )


    def _instability(self, reason):
        if self.ripples is not None and self.ripples.trigger:
            return self.ripples.trigger
        if reason not in UNSETTLED:
            return None
        return next((t.measured for t in (self.check, self.watch) if t is not None and t.measured), None)


class _ArmedFrom(Tracker):
    """A stop rule armed at the first state at or after ``since`` (the source constant from then on).

    Before that state it decides nothing and lets no block run past ``since``. At that
    state the rule is initialised, and it handles the states after it: a run resumed
    from a checkpoint at or after ``since`` initialises its rules at the state it
    resumes from, as a run with a static source does, so both runs take the same steps.

    References
    ----------
    docs/method.md §5.6.
    """

    def __init__(self, rule, since):
        self.rule, self.since, self.armed = rule, since, False

    def _arm(self, evolution, state):
        if self.armed or not state.t >= self.since:
            return None
        self.armed = True
        return self.rule.initialize(evolution, state)

    def initialize(self, evolution, state):
        return self._arm(evolution, state)

    def handle(self, evolution, state):
        return self.rule.handle(evolution, state) if self.armed else self._arm(evolution, state)

    def horizon(self, evolution, state):
        return self.rule.horizon(evolution, state) if self.armed else Horizon(t=self.since)

    def handle_steps(self, evolution, state, steps):
        return self.rule.handle_steps(evolution, state, steps) if self.armed else self._arm(evolution, state)

    def finalize(self, evolution, state, reason):
        if self.armed:
            self.rule.finalize(evolution, state, reason)


def _last_good(state):
    return f"last good state t = {state.t:.6g}, step {state.steps}"


def evolve(case, options=None, trackers=(), state=None, wall_time=None):
    """Run the evolution of a case; see :meth:`Evolution.run`."""
    return Evolution(case, options).run(state=state, trackers=trackers, wall_time=wall_time)
