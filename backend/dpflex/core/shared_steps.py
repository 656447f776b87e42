"""Tracking of several runs judged on the steps they all share.

Runs of different lengths (or of different days) are not comparable on their own RMSE: a
432-step run's figure averages over nights and days that a 144-step run never saw. A fair
comparison uses only the step instants every run covers, and says how many those are.
Instants are compared as UTC instants, so runs of the same days whose profiles were written
with other UTC offsets line up.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
import numpy.typing as npt

from .errors import DpflexError

FloatArray = npt.NDArray[np.float64]


class NoSharedStepsError(DpflexError):
    """The runs have no step instant in common, so they cannot be compared."""


@dataclass(frozen=True)
class TrackingSeries:
    """One run's tracking, step by step.

    Attributes
    ----------
    step_starts : start of each step, timezone-aware
    reference_kw : the reference the fleet was asked to follow [kW]
    fleet_power_kw : the fleet's consumption [kW]
    envelope_min_kw, envelope_max_kw : the flexibility envelope [kW]
    """

    step_starts: Sequence[datetime]
    reference_kw: npt.ArrayLike
    fleet_power_kw: npt.ArrayLike
    envelope_min_kw: npt.ArrayLike
    envelope_max_kw: npt.ArrayLike


@dataclass(frozen=True)
class SharedTracking:
    """Tracking of each run over the steps all runs share.

    Attributes
    ----------
    steps : number of shared step instants
    first_step, last_step : the first and last shared step start (UTC)
    steps_of_run : each run's own number of steps
    rmse_all_kw : per run, tracking RMSE over the shared steps [kW]
    rmse_inside_envelope_kw : per run, RMSE over the shared steps whose reference lies
        inside that run's envelope [kW]; None where there is none
    steps_inside_envelope : per run, how many shared steps those are
    """

    steps: int
    first_step: datetime
    last_step: datetime
    steps_of_run: list[int]
    rmse_all_kw: list[float]
    rmse_inside_envelope_kw: list[float | None]
    steps_inside_envelope: list[int]

    @property
    def all_steps_shared(self) -> bool:
        """True when every run covers exactly the shared steps (nothing was left out)."""
        return all(n == self.steps for n in self.steps_of_run)


def _utc(t: datetime) -> datetime:
    if t.tzinfo is None or t.utcoffset() is None:
        raise ValueError(f"step start {t.isoformat()} carries no UTC offset")
    return t.astimezone(UTC)


def shared_step_tracking(runs: Sequence[TrackingSeries]) -> SharedTracking:
    """RMSE of each run over the step instants every run covers.

    Raises
    ------
    NoSharedStepsError
        the runs have no step instant in common (or there are none)
    """
    if not runs:
        raise NoSharedStepsError("no runs to compare")
    starts = [[_utc(t) for t in r.step_starts] for r in runs]
    shared = set(starts[0])
    for s in starts[1:]:
        shared &= set(s)
    if not shared:
        raise NoSharedStepsError("the runs share no step")
    rmse_all: list[float] = []
    rmse_inside: list[float | None] = []
    inside_counts: list[int] = []
    for run, own in zip(runs, starts, strict=True):
        keep = np.array([t in shared for t in own], dtype=bool)
        ref = np.asarray(run.reference_kw, dtype=np.float64)[keep]
        err = np.asarray(run.fleet_power_kw, dtype=np.float64)[keep] - ref
        inside = ((ref >= np.asarray(run.envelope_min_kw, dtype=np.float64)[keep])
                  & (ref <= np.asarray(run.envelope_max_kw, dtype=np.float64)[keep]))
        rmse_all.append(float(np.sqrt(np.mean(err**2))))
        rmse_inside.append(float(np.sqrt(np.mean(err[inside] ** 2))) if inside.any() else None)
        inside_counts.append(int(inside.sum()))
    return SharedTracking(
        steps=len(shared), first_step=min(shared), last_step=max(shared),
        steps_of_run=[len(s) for s in starts], rmse_all_kw=rmse_all,
        rmse_inside_envelope_kw=rmse_inside, steps_inside_envelope=inside_counts)
