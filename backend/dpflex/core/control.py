"""What every controller receives and returns at one control step."""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from .compressor import CompressorState
from .envelope import UnitFreedom
from .thermal import DiscreteThermalModel

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class SolveStatus(enum.StrEnum):
    """Outcome of one step's decision."""

    OPTIMAL = "optimal"  # proven optimal (within the gap tolerance)
    TIME_LIMIT = "time_limit"  # best incumbent at the time limit, gap recorded
    WORK_LIMIT = "work_limit"  # best incumbent when the step's work budget ran out, gap recorded
    HEURISTIC = "heuristic"  # a heuristic rule, no optimality claim (greedy)


@dataclass(frozen=True, eq=False)
class StepContext:
    """Everything known when deciding step ``step``.

    Attributes
    ----------
    step : index of the step being decided
    temp_c : (N,) indoor temperatures at its start [°C]
    drive_c : (H, N) free-response inputs over the horizon [°C] (see DiscreteThermalModel)
    reference_kw : (H,) reference over the horizon [kW]; H >= 1 (shorter at the end)
    freedom : must-ON / must-OFF classification of the first step
    should_stop : the caller's cancel check; a controller that works long calls it
        between its phases and raises RunCancelledError when it returns True (None: never)
    planning_model : the model to plan with when it differs from the run's (a comfort
        band tightened against forecast error); None: the run's model
    compressor : the minimum on/off times and the spell every unit is in at the start of
        the step (hard limits; ``freedom`` already holds the locked units); None: no limits

    With forecasts, ``drive_c`` and ``reference_kw`` are what the controller believes at
    the start of the step (docs/forecasts.md), not the actuals.
    """

    step: int
    temp_c: FloatArray
    drive_c: FloatArray
    reference_kw: FloatArray
    freedom: UnitFreedom
    should_stop: Callable[[], bool] | None = None
    planning_model: DiscreteThermalModel | None = None
    compressor: CompressorState | None = None


@dataclass(frozen=True)
class DeadlineRecord:
    """How one step met its deadline.

    decided_by : "miqp", "previous_plan" or "greedy"
    reason : why (empty when the MIQP decided in time)
    used_s : time from the start of the step to its decision, on the injected clock [s]
    deadline_s : the step's deadline [s]
    """

    decided_by: str
    reason: str
    used_s: float
    deadline_s: float

    def as_dict(self) -> dict[str, object]:
        return {"decided_by": self.decided_by, "reason": self.reason, "used_s": self.used_s,
                "deadline_s": self.deadline_s}


@dataclass(frozen=True)
class StepStats:
    """Solver record of one step (docs/model.md, Control problem).

    Attributes
    ----------
    status : SolveStatus value
    wall_s : wall time of the decision [s]
    objective : objective of the applied plan over the horizon [kW² weighted units]
    best_bound : proven lower bound on the horizon objective (nan: none)
    gap : (objective - best_bound) / (objective - unavoidable comfort cost) [-] (nan: none)
    deadline : which path decided the step under a deadline (:mod:`.deadline`); None:
        the step had no deadline
    """

    status: SolveStatus
    wall_s: float
    objective: float
    best_bound: float = float("nan")
    gap: float = float("nan")
    extra: dict[str, float] = field(default_factory=dict)
    deadline: DeadlineRecord | None = None


@dataclass(frozen=True, eq=False)
class StepDecision:
    hvac_on: BoolArray
    stats: StepStats


class Controller(Protocol):
    """A receding-horizon policy: called once per step, applies only the first decision."""

    name: str
    horizon_steps: int

    def reset(self, model: DiscreteThermalModel) -> None:
        """Prepare for a new run on ``model`` (fleet and step length)."""

    def decide(self, ctx: StepContext) -> StepDecision:
        """Decide the on/off state of every unit for step ``ctx.step``."""
        ...
