"""The work one control step may do, and the caller's request to stop it.

A step's heuristics (local search, pair moves, the Lagrangian dual) count their work in
*sequence evaluations*: one building's objective under one candidate on/off sequence
(about H multiply-adds). The count depends only on the data, never on the clock, so a
step stopped by its budget is reproducible. When the budget is spent the step keeps its
best plan so far and its proven gap (status ``work_limit``).

``should_stop`` is the caller's cancel check (the closed loop's ``should_cancel``); the
solver calls it between its phases and inside long ones (every local-search chunk, every
dual iteration, every SCIP node) and raises :class:`~dpflex.core.errors.RunCancelledError`
when it returns True, so a cancel takes effect inside a step.
"""

from __future__ import annotations

from collections.abc import Callable

from .errors import RunCancelledError

StopCheck = Callable[[], bool]

DEFAULT_STEP_WORK_LIMIT = 200_000_000
"""Default budget of one step [sequence evaluations]; a 10,000-building step of the paper's
case uses a few percent of it, a 136,000-building one about a minute of one core."""

MAX_STEP_WORK_LIMIT = 10_000_000_000
"""Largest budget a run may ask for [sequence evaluations]."""


class StepBudget:
    """Work left to one step and its stop check.

    Parameters
    ----------
    work_limit : sequence evaluations the step may spend [-]
    should_stop : returns True when the step must stop at once (cancel); None: never
    """

    def __init__(self, work_limit: float, should_stop: StopCheck | None = None) -> None:
        self.work_limit = float(work_limit)
        self.should_stop = should_stop
        self.used = 0.0

    def spend(self, evaluations: float) -> None:
        """Count ``evaluations`` sequence evaluations as done."""
        self.used += float(evaluations)

    @property
    def exhausted(self) -> bool:
        """True once the work limit is spent."""
        return self.used >= self.work_limit

    def check_stop(self, where: str) -> None:
        """Raise RunCancelledError when ``should_stop()`` says so (``where``: the phase)."""
        if self.should_stop is not None and self.should_stop():
            raise RunCancelledError(f"cancelled during the step ({where})")
