"""The deadline fallback chain (dpflex.core.deadline): MIQP, previous plan, greedy.

The clock is a fake one the test drives, so which path decides never depends on the
machine's speed. Claims: the MIQP decides when it returns in time, with the same decision
as without a deadline; a step that misses is decided by the previous plan shifted one
step, never when that plan would switch a unit a compressor lock holds or leave a must-ON
unit OFF; otherwise by the greedy stack, which keeps the locks; each step records which
path decided and why; the caller's cancel is not mistaken for a missed deadline.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.compressor import CompressorLimits, CompressorState, SpellState, spell_summary
from dpflex.core.control import StepContext
from dpflex.core.controllers import ControlSpec
from dpflex.core.deadline import DeadlineController, deadline_summary, plan_step_admissible
from dpflex.core.envelope import unit_freedom
from dpflex.core.errors import InvalidParameterError, RunCancelledError
from dpflex.core.greedy import priority_stack_on
from dpflex.core.metrics import run_metrics
from dpflex.core.mpc import MiqpController, MiqpSettings
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.profile import Profile
from dpflex.core.thermal import DiscreteThermalModel
from dpflex.scenarios.demo import demo_scenario
from factories import perfect

SETTINGS = MiqpSettings(horizon_steps=4)


class FakeClock:
    """A clock that advances by ``tick_s`` at every reading [s]."""

    def __init__(self, tick_s: float = 0.0) -> None:
        self.now_s, self.tick_s = 0.0, tick_s

    def __call__(self) -> float:
        self.now_s += self.tick_s
        return self.now_s


def _window(profile: Profile, start: int, steps: int) -> Profile:
    sl = slice(start, start + steps)
    return Profile(profile.timestamp[sl], profile.pv_kw[sl], profile.temp_outdoor_c[sl],
                   profile.ghi_w_m2[sl], profile.t_step_h)


def _case(steps: int = 12):
    demo = demo_scenario()
    fleet = demo.fleet.subset(np.arange(20))
    profile = _window(demo.profile, 66, steps)
    profile = replace(profile, pv_kw=profile.pv_kw / 5.0)
    ref = release_reference_kw(PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=7),
                               profile.pv_kw).reference_kw
    return fleet, profile, ref


def _first_ctx(fleet, profile, ref, state=None, temp_c=None, step=0, should_stop=None):
    model = DiscreteThermalModel.for_fleet(fleet, profile.t_step_h)
    drive = model.drive_c(profile.temp_outdoor_c, profile.ghi_w_m2)[step:step + 4]
    temp = fleet.temp_initial_c if temp_c is None else temp_c
    lock_on = None if state is None else state.locked_on
    lock_off = None if state is None else state.locked_off
    freedom = unit_freedom(model, temp, drive[0], lock_on, lock_off)
    return model, StepContext(step, temp, drive, ref[step:step + 4], freedom, should_stop,
                              None, state)


def test_in_time_the_miqp_decides_as_without_a_deadline():
    fleet, profile, ref = _case()
    model, ctx = _first_ctx(fleet, profile, ref)
    bare = MiqpController(SETTINGS)
    bare.reset(model)
    wrapped = DeadlineController(MiqpController(SETTINGS), 1.0, clock=FakeClock(0.0))
    wrapped.reset(model)
    a, b = bare.decide(ctx), wrapped.decide(ctx)
    np.testing.assert_array_equal(a.hvac_on, b.hvac_on)
    assert b.stats.deadline is not None
    assert (b.stats.deadline.decided_by, b.stats.deadline.reason) == ("miqp", "")
    assert b.stats.deadline.used_s == 0.0
    assert a.stats.objective == b.stats.objective


def test_a_deadline_of_zero_decides_by_greedy_when_no_plan_exists():
    fleet, profile, ref = _case()
    model, ctx = _first_ctx(fleet, profile, ref)
    ctrl = DeadlineController(MiqpController(SETTINGS), 0.0, clock=FakeClock(0.0))
    ctrl.reset(model)
    d = ctrl.decide(ctx)
    f = ctx.freedom
    expected = priority_stack_on(fleet.hvac_power_kw, ctx.temp_c, f.must_on, f.free,
                                 float(ctx.reference_kw[0]))
    np.testing.assert_array_equal(d.hvac_on, expected)
    assert d.stats.deadline.decided_by == "greedy"
    assert "no time for the MIQP" in d.stats.deadline.reason
    assert "no previous plan" in d.stats.deadline.reason


def _two_steps(state_at_step_1=None):
    """Step 0 in time (frozen clock), step 1 past the deadline (the clock jumps 10 s per
    reading): returns the step-0 plan, the step-1 context and decision."""
    fleet, profile, ref = _case()
    model, ctx0 = _first_ctx(fleet, profile, ref)
    clock = FakeClock(0.0)
    ctrl = DeadlineController(MiqpController(SETTINGS), 2.0, clock=clock)
    ctrl.reset(model)
    d0 = ctrl.decide(ctx0)
    assert d0.stats.deadline.decided_by == "miqp"
    plan = ctrl.inner.plan.copy()
    temp1 = model.step_c(ctx0.temp_c, d0.hvac_on, ctx0.drive_c[0])
    _, ctx1 = _first_ctx(fleet, profile, ref, state_at_step_1, temp1, step=1)
    clock.tick_s = 10.0
    return plan, ctx1, ctrl.decide(ctx1)


def test_a_missed_deadline_applies_the_previous_plan_shifted_one_step():
    plan, ctx1, d1 = _two_steps()
    assert plan_step_admissible(plan[:, 1] > 0.5, ctx1) == ""
    assert d1.stats.deadline.decided_by == "previous_plan"
    assert "stopped" in d1.stats.deadline.reason
    np.testing.assert_array_equal(d1.hvac_on, plan[:, 1] > 0.5)
    assert d1.stats.deadline.used_s > 2.0  # on the fake clock


def test_a_shifted_plan_that_would_break_a_lock_is_never_applied():
    plan, _, _ = _two_steps()
    # unit 0 is held (locked) in the state opposite to what the plan gives it next
    n = plan.shape[0]
    held = np.zeros(n, dtype=bool)
    held[0] = plan[0, 1] < 0.5
    limits = CompressorLimits(np.full(n, 30.0), np.full(n, 30.0))
    spell = SpellState(np.where(np.arange(n) == 0, held, plan[:, 0] > 0.5),
                       np.where(np.arange(n) == 0, 10.0, np.inf))
    state = CompressorState(limits, spell, 10.0 / 60.0)
    assert state.locked[0] and not state.locked[1:].any()
    _, ctx1, d1 = _two_steps(state)
    assert "lock" in plan_step_admissible(plan[:, 1] > 0.5, ctx1)
    assert d1.stats.deadline.decided_by == "greedy"
    assert "compressor lock" in d1.stats.deadline.reason
    assert d1.hvac_on[0] == held[0]  # greedy keeps the lock


def test_a_shifted_plan_that_leaves_a_must_on_unit_off_is_not_applied():
    plan, ctx1, _ = _two_steps()
    off = plan[:, 1] < 0.5
    assert off.any()
    forced = replace(ctx1.freedom, must_on=ctx1.freedom.must_on | off,
                     must_off=ctx1.freedom.must_off & ~off)
    assert "must-ON" in plan_step_admissible(plan[:, 1] > 0.5, replace(ctx1, freedom=forced))


def test_the_callers_cancel_is_raised_not_taken_for_a_missed_deadline():
    fleet, profile, ref = _case()
    model, ctx = _first_ctx(fleet, profile, ref, should_stop=lambda: True)
    ctrl = DeadlineController(MiqpController(SETTINGS), 5.0, clock=FakeClock(0.0))
    ctrl.reset(model)
    with pytest.raises(RunCancelledError):
        ctrl.decide(ctx)


class _FailingMiqp(MiqpController):
    def decide(self, ctx):
        raise ValueError("solver broke")


def test_a_failing_miqp_falls_back_and_says_why():
    fleet, profile, ref = _case()
    model, ctx = _first_ctx(fleet, profile, ref)
    ctrl = DeadlineController(_FailingMiqp(SETTINGS), 5.0, clock=FakeClock(0.0))
    ctrl.reset(model)
    d = ctrl.decide(ctx)
    assert d.stats.deadline.decided_by == "greedy"
    assert "ValueError: solver broke" in d.stats.deadline.reason


class _MissEveryOtherStep(FakeClock):
    """Frozen on even steps, 10 s per reading on odd ones (set by the loop's observer)."""

    def observe(self, record) -> None:
        self.tick_s = 10.0 if record.step % 2 == 0 else 0.0


def test_in_a_closed_loop_with_locks_the_fallbacks_keep_every_minimum():
    fleet, profile, ref = _case(18)
    limits = CompressorLimits(np.full(fleet.size, 30.0), np.full(fleet.size, 20.0))
    clock = _MissEveryOtherStep(0.0)
    ctrl = DeadlineController(MiqpController(SETTINGS), 3.0, clock=clock)
    result = simulate_closed_loop(fleet, profile, ref, ctrl, forecaster=perfect(profile),
                                  compressor=limits, on_step=clock.observe)
    by = [s.deadline.decided_by for s in result.step_stats]
    assert by[0::2] == ["miqp"] * len(by[0::2])
    assert set(by[1::2]) <= {"previous_plan", "greedy"}
    assert "previous_plan" in by
    assert spell_summary(result.hvac_on, profile.t_step_h, limits).spells_shorter_than_minimum == 0
    # the locks held at every step, fallbacks included
    held = result.hvac_locked.astype(bool)
    prev = np.vstack([SpellState.initial(fleet).hvac_on[None, :], result.hvac_on[:-1] > 0])
    assert np.array_equal((result.hvac_on > 0)[held], prev[held])
    m = run_metrics(fleet, profile, result)
    assert m.steps_deadline_previous_plan == by.count("previous_plan")
    assert m.steps_deadline_greedy == by.count("greedy")
    summary = deadline_summary(result.step_stats)
    assert summary["steps_decided_by"]["miqp"] == by.count("miqp")


def test_without_a_deadline_the_spec_builds_the_bare_miqp_and_with_one_the_same_decisions():
    fleet, profile, ref = _case(6)
    spec = ControlSpec(horizon_steps=4)
    assert isinstance(spec.build(), MiqpController)
    bare = simulate_closed_loop(fleet, profile, ref, spec.build(), forecaster=perfect(profile))
    assert all(s.deadline is None for s in bare.step_stats)
    built = ControlSpec(horizon_steps=4, deadline_s=60.0).build()
    assert isinstance(built, DeadlineController)
    built.clock = FakeClock(0.0)
    timed = simulate_closed_loop(fleet, profile, ref, built, forecaster=perfect(profile))
    np.testing.assert_array_equal(bare.hvac_on, timed.hvac_on)
    assert [s.deadline.decided_by for s in timed.step_stats] == ["miqp"] * profile.steps


@pytest.mark.parametrize("bad", [-1.0, float("nan"), 1e9, True, "5"])
def test_a_bad_deadline_is_refused_by_name(bad):
    with pytest.raises(InvalidParameterError, match="deadline_s"):
        ControlSpec(deadline_s=bad)


class _SlowMiqp(MiqpController):
    """Decides, then the (fake) clock moves past the deadline before it returns."""

    clock: FakeClock

    def decide(self, ctx):
        decision = super().decide(ctx)
        self.clock.now_s += 100.0
        return decision


def test_a_decision_that_returns_after_the_deadline_is_not_applied():
    fleet, profile, ref = _case()
    model, ctx = _first_ctx(fleet, profile, ref)
    clock = FakeClock(0.0)
    slow = _SlowMiqp(SETTINGS)
    slow.clock = clock
    ctrl = DeadlineController(slow, 5.0, clock=clock)
    ctrl.reset(model)
    d = ctrl.decide(ctx)
    assert d.stats.deadline.decided_by == "greedy"
    assert "past the deadline" in d.stats.deadline.reason
