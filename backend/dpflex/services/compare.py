"""Comparing succeeded runs: each run's row and its tracking over the steps all of them
share (:func:`dpflex.core.shared_steps.shared_step_tracking`), so that runs of other
lengths or days are never ranked on figures averaged over different steps."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from dpflex.core.errors import ConflictError, NotFoundError
from dpflex.core.shared_steps import NoSharedStepsError, SharedTracking, TrackingSeries
from dpflex.core.shared_steps import shared_step_tracking as _shared
from dpflex.storage import runs as run_repo
from dpflex.storage.database import Database
from dpflex.storage.models import RunRow, RunStatus

_COLUMNS = ("timestamp", "reference_kw", "fleet_power_kw", "envelope_min_kw",
            "envelope_max_kw")


@dataclass(frozen=True)
class ComparedRuns:
    """The runs in the order asked (duplicates dropped) and their shared-step tracking."""

    runs: list[RunRow]
    shared: SharedTracking


def _span(run: RunRow, starts: list[str]) -> str:
    return f"run {run.id}: {starts[0]} to {starts[-1]} ({len(starts)} steps)"


def compare_runs(db: Database, organisation_id: int, run_ids: list[int]) -> ComparedRuns:
    """The organisation's succeeded runs ``run_ids`` and their tracking on shared steps.

    Raises
    ------
    NotFoundError
        a run is not the organisation's (field ``run_ids``)
    ConflictError
        a run has not succeeded, or the runs share no step instant (naming each run's
        span), field ``run_ids``
    """
    rows: list[RunRow] = []
    series: list[TrackingSeries] = []
    spans: list[str] = []
    with db.read() as session:
        for run_id in dict.fromkeys(run_ids):
            row = run_repo.get_run(session=session, run_id=run_id,
                                   organisation_id=organisation_id)
            if row is None:
                raise NotFoundError("run", run_id, field="run_ids")
            if row.status != RunStatus.SUCCEEDED.value:
                raise ConflictError(f"run {run_id} is {row.status}: only succeeded runs can "
                                    "be compared", field="run_ids")
            result = run_repo.get_result(session=session, run_id=run_id,
                                         columns=["timeseries"])
            if result is None:  # pragma: no cover - a succeeded run has its result
                raise ConflictError(f"run {run_id} has no stored result", field="run_ids")
            ts = result.timeseries
            starts = [str(t) for t in ts["timestamp"]]
            rows.append(row)
            spans.append(_span(row, starts))
            series.append(TrackingSeries(
                step_starts=[datetime.fromisoformat(t) for t in starts],
                **{k: ts[k] for k in _COLUMNS[1:]}))
    try:
        shared = _shared(series)
    except NoSharedStepsError:
        raise ConflictError("these runs share no step, so their tracking cannot be compared "
                            f"({'; '.join(spans)}): compare runs of the same days",
                            field="run_ids") from None
    return ComparedRuns(runs=rows, shared=shared)
