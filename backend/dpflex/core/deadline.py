"""One step decided within a deadline: the MIQP, else the previous plan, else greedy.

A live step must have its commands before it starts, whatever the solver does. The
:class:`DeadlineController` wraps the MIQP controller and decides each step by the first
of (docs/solver.md, Deadline fallback):

1. ``miqp``: the MIQP, its SCIP time limit cut to the time left before the deadline less
   a reserve for the fallbacks, interrupted (through the step's stop check) once the clock
   passes that point; taken when it returns in time and without error.
2. ``previous_plan``: the plan of the last decided step shifted one step, taken only when
   its next step keeps every compressor lock (a locked unit stays in its state) and the
   current states (no must-ON unit OFF, no must-OFF unit ON: ``StepContext.freedom``).
3. ``greedy``: the priority stack (:func:`.greedy.priority_stack_on`) on the current
   states, which keeps the locks and the must-ON / must-OFF units by construction.

Every step records which path decided it, why, and the time used
(:class:`DeadlineRecord` in ``StepStats.deadline``). The clock is injected: a test
passes a fake one (and a deadline of 0 s forces the fallback without running the MIQP),
so which path decides never depends on the machine's speed under test.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from .control import DeadlineRecord, SolveStatus, StepContext, StepDecision, StepStats
from .errors import RunCancelledError
from .greedy import priority_stack_on
from .mpc import MiqpController
from .thermal import DiscreteThermalModel

Clock = Callable[[], float]
BoolArray = npt.NDArray[np.bool_]

DECIDED_BY = ("miqp", "previous_plan", "greedy")

#: Share of the deadline kept back from the MIQP for the fallbacks [-].
FALLBACK_RESERVE_SHARE = 0.1


def shifted_plan(plan: npt.NDArray[np.float64]) -> npt.NDArray[np.float64] | None:
    """The (N, H) plan one step on, (N, H - 1); None when nothing of it is left."""
    return None if plan.shape[1] < 2 else plan[:, 1:]


def plan_step_admissible(hvac_on: BoolArray, ctx: StepContext) -> str:
    """Why the on/off decision ``hvac_on`` (N,) may not be applied at ``ctx``'s step
    (empty: it may): a locked unit switched, a must-ON unit OFF, a must-OFF unit ON."""
    if ctx.compressor is not None and ctx.compressor.limits.active:
        locked = ctx.compressor.locked
        broken = locked & (hvac_on != ctx.compressor.spell.hvac_on)
        if broken.any():
            return f"it would switch {int(broken.sum())} unit(s) a compressor lock holds"
    off = int((ctx.freedom.must_on & ~hvac_on).sum())
    on = int((ctx.freedom.must_off & hvac_on).sum())
    if off or on:
        return (f"it leaves {off} must-ON unit(s) OFF and {on} must-OFF unit(s) ON "
                "for the current states")
    return ""


class DeadlineController:
    """The MIQP under a per-step deadline, with the previous plan and greedy as fallbacks.

    Parameters
    ----------
    inner : the MIQP controller
    deadline_s : time a step may take from its start to its decision [s], >= 0
    clock : monotonic clock [s]; default time.perf_counter (inject a fake one in tests)
    """

    def __init__(self, inner: MiqpController, deadline_s: float,
                 clock: Clock = time.perf_counter) -> None:
        if not deadline_s >= 0:
            raise ValueError("deadline_s must be >= 0")
        self.inner = inner
        self.deadline_s = float(deadline_s)
        self.clock = clock
        self.name = inner.name
        self.horizon_steps = inner.horizon_steps
        self._base_time_limit_s = inner.settings.solve_time_limit_s
        self._plan: npt.NDArray[np.float64] | None = None
        self._power_kw = np.zeros(0)

    @property
    def plan(self) -> npt.NDArray[np.float64] | None:
        """The (N, H) plan the next step's MIQP starts from (the inner controller's)."""
        return self.inner.plan

    def restore_plan(self, plan: npt.NDArray[np.float64] | None,
                     decided_by: str | None) -> None:
        """The state after a step decided elsewhere with ``plan`` by the path
        ``decided_by`` (None: the MIQP): as :meth:`decide` leaves it, the previous plan
        kept for the fallback unless greedy decided."""
        self.inner.plan = plan
        self._plan = (None if plan is None or decided_by == "greedy"
                      else np.array(plan, dtype=np.float64))

    def reset(self, model: DiscreteThermalModel) -> None:
        self.inner.reset(model)
        self._plan = None
        self._power_kw = model.fleet.hvac_power_kw

    def _run_miqp(self, ctx: StepContext, t0: float) -> tuple[StepDecision | None, str]:
        """The MIQP's decision and "" if it came in time, else None and why not."""
        budget_s = self.deadline_s * (1.0 - FALLBACK_RESERVE_SHARE)
        if budget_s <= 0:
            return None, f"deadline {self.deadline_s:g} s leaves no time for the MIQP"
        missed = [False]
        caller = ctx.should_stop

        def should_stop() -> bool:
            if caller is not None and caller():
                return True
            if self.clock() - t0 > budget_s:
                missed[0] = True
                return True
            return False

        self.inner.settings = replace(self.inner.settings,
                                      solve_time_limit_s=min(self._base_time_limit_s, budget_s))
        try:
            decision = self.inner.decide(replace(ctx, should_stop=should_stop))
        except RunCancelledError as err:
            if not missed[0]:
                raise  # the caller's cancel, not the deadline
            return None, f"the MIQP was stopped at {budget_s:g} s ({err})"
        except (ArithmeticError, ValueError, RuntimeError, MemoryError) as err:
            return None, f"the MIQP failed: {type(err).__name__}: {err}"
        used = self.clock() - t0
        if used > self.deadline_s:
            return None, f"the MIQP returned after {used:g} s, past the deadline"
        return decision, ""

    def decide(self, ctx: StepContext) -> StepDecision:
        t0 = self.clock()
        decision, reason = self._run_miqp(ctx, t0)
        if decision is not None:
            plan = self.inner.plan
            self._plan = None if plan is None else plan.copy()
            return self._recorded(decision, "miqp", "", t0)
        previous = None if self._plan is None else shifted_plan(self._plan)
        if previous is None:
            why_not = "no previous plan covers this step"
        else:
            why_not = plan_step_admissible(previous[:, 0] > 0.5, ctx)
        if previous is not None and not why_not:
            self._plan = previous
            self.inner.plan = previous
            on = previous[:, 0] > 0.5
            return self._recorded(self._heuristic(on, ctx, t0), "previous_plan", reason, t0)
        self._plan = None
        f = ctx.freedom
        on = priority_stack_on(self._power_kw, ctx.temp_c, f.must_on, f.free,
                               float(ctx.reference_kw[0]))
        self.inner.plan = np.repeat(on[:, None].astype(np.float64), ctx.reference_kw.shape[0],
                                    axis=1)
        return self._recorded(self._heuristic(on, ctx, t0), "greedy",
                              f"{reason}; previous plan not used: {why_not}", t0)

    def _heuristic(self, on: BoolArray, ctx: StepContext, t0: float) -> StepDecision:
        err = float(self._power_kw[on].sum() - ctx.reference_kw[0])
        return StepDecision(on, StepStats(SolveStatus.HEURISTIC, self.clock() - t0, err * err))

    def _recorded(self, decision: StepDecision, decided_by: str, reason: str,
                  t0: float) -> StepDecision:
        used = self.clock() - t0
        record = DeadlineRecord(decided_by, reason, used, self.deadline_s)
        return StepDecision(decision.hvac_on, replace(decision.stats, deadline=record))


def deadline_summary(stats: Sequence[StepStats]) -> dict[str, object] | None:
    """Steps decided by each path and the time used (median, max) [s]; None when the run
    had no deadline."""
    records = [s.deadline for s in stats if s.deadline is not None]
    if not records:
        return None
    used = np.array([r.used_s for r in records])
    return {
        "deadline_s": records[0].deadline_s,
        "steps_decided_by": {k: sum(r.decided_by == k for r in records) for k in DECIDED_BY},
        "used_s_median": float(np.median(used)),
        "used_s_max": float(used.max()),
    }
