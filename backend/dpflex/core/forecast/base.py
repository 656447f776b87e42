"""What a forecaster sees and returns (docs/forecasts.md: who knows what, when).

Global step indices run over the history (steps before the run, if any) followed by the
run: index ``n_history + k`` is run step k. At the start of run step k a forecaster is
handed :class:`PastData` holding the actuals of every global step before ``n_history +
k`` and nothing else; it returns forecasts for the steps ``n_history + k`` onwards
(lead 0 is step k itself, whose mean is known only after it ends). The calendar (the
timestamps of every step) is public and known ahead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class StepCalendar:
    """The public time grid of history and run.

    Attributes
    ----------
    t_s : (M,) start of each step, seconds since the Unix epoch [s]
    slot : (M,) slot of the local day (0 .. steps_per_day - 1) from each timestamp's own
        UTC offset
    t_step_h : step length [h]
    steps_per_day : round(24 / t_step_h) [steps]
    n_history : steps before the run's first step [steps]
    """

    t_s: FloatArray
    slot: IntArray
    t_step_h: float
    steps_per_day: int
    n_history: int

    @classmethod
    def of(cls, timestamps: Sequence[datetime], t_step_h: float, n_history: int) -> StepCalendar:
        t_s = np.array([t.timestamp() for t in timestamps], dtype=np.float64)
        spd = max(1, round(24.0 / t_step_h))
        local_s = np.array(
            [t.hour * 3600 + t.minute * 60 + t.second for t in timestamps], dtype=np.float64
        )
        slot = np.round(local_s / (t_step_h * 3600.0)).astype(np.int64) % spd
        return cls(t_s, slot, float(t_step_h), int(spd), int(n_history))

    @property
    def steps(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def steps_per_hour(self) -> int:
        return max(1, round(1.0 / self.t_step_h))


@dataclass(frozen=True, eq=False)
class PastData:
    """Actuals known at the issue time: every step before global index ``n`` (copies).

    Attributes
    ----------
    pv_kw, temp_outdoor_c, ghi_w_m2 : (n,) step means [kW], [°C], [W/m²]
    fallback_temp_outdoor_c : used only when nothing at all is known (n = 0): the mean
        measured indoor temperature, i.e. "no heat exchange assumed" [°C]
    """

    pv_kw: FloatArray
    temp_outdoor_c: FloatArray
    ghi_w_m2: FloatArray
    fallback_temp_outdoor_c: float

    @property
    def n(self) -> int:
        return int(self.pv_kw.shape[0])


@dataclass(frozen=True, eq=False)
class ForecastBlock:
    """Forecasts of the steps n .. n + H - 1 issued at the start of step n.

    Attributes
    ----------
    pv_kw : (H,) [kW]; temp_outdoor_c : (H,) [°C]; ghi_w_m2 : (H,) [W/m²]
    """

    pv_kw: FloatArray
    temp_outdoor_c: FloatArray
    ghi_w_m2: FloatArray


class Forecaster(Protocol):
    """Forecasts from the past only; ``oracle`` is True only for ``perfect``."""

    name: str
    oracle: bool

    def start(self, calendar: StepCalendar) -> None:
        """Prepare for a run on ``calendar`` (called once, before the first step)."""

    def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
        """Forecasts of the ``horizon_steps`` steps from global index ``past.n`` on."""
        ...

    def describe(self) -> dict[str, Any]:
        """Settings, training data, features and validation, for the manifest."""
        ...


class PerfectForecaster:
    """The paper's oracle assumption: the actual future, handed to the controller.

    Not achievable by any operator; kept to measure the value of information.
    """

    name = "perfect"
    oracle = True

    def __init__(
        self, pv_kw: npt.ArrayLike, temp_outdoor_c: npt.ArrayLike, ghi_w_m2: npt.ArrayLike
    ) -> None:
        """The arrays hold the actuals of history and run (global indices)."""
        self._pv = np.asarray(pv_kw, dtype=np.float64)
        self._temp = np.asarray(temp_outdoor_c, dtype=np.float64)
        self._ghi = np.asarray(ghi_w_m2, dtype=np.float64)

    def start(self, calendar: StepCalendar) -> None:
        if self._pv.shape != (calendar.steps,):
            raise ValueError(f"perfect forecaster holds {self._pv.shape} steps, calendar "
                             f"{calendar.steps}")

    def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
        sl = slice(past.n, past.n + horizon_steps)
        return ForecastBlock(self._pv[sl].copy(), self._temp[sl].copy(), self._ghi[sl].copy())

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "oracle": True,
            "meaning": "the paper's assumption: the controller sees the actual PV, outdoor "
            "temperature and GHI of the whole horizon, including the current step. Not "
            "achievable; an upper bound used to measure the value of information.",
        }
