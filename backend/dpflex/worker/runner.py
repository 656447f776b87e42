"""Process one run id: claim, run the closed loop, store the result.

The run row is the record of truth. A worker claims a queued run (a conditional update,
so a message delivered twice is a no-op) and holds a lease on it. A heartbeat thread of
the worker process renews the lease every ``heartbeat_s`` while the run computes, inside
a step as between steps, so only a dead or frozen worker process loses its run; the
progress callback writes the step reached (at most every ``heartbeat_s``). The run's
cancel flag is read at most every ``cancel_poll_s`` from the cancel callback, which the
closed loop calls before each step and the solver inside it. The result and the final
status are written in one transaction guarded by the lease, replacing any earlier result
row of the run. A worker that is stopping gives its run back to the queue.

Every way a run ends is recorded with its cause: anything that goes wrong after the claim
(inputs, the closed loop, metrics, manifest, result encoding, storage) ends the run
``failed`` at once with the error's class and message; it is not retried, because it
would happen again. Only a database that cannot be reached is left to the reaper (the
lease expires and the run is retried).
"""

from __future__ import annotations

import logging
import os
import threading
import time
import uuid
from typing import Any

import numpy as np
from sqlalchemy.exc import SQLAlchemyError

from dpflex.config import Settings
from dpflex.core.closed_loop import StepRecord
from dpflex.core.errors import DpflexError, RunCancelledError
from dpflex.core.run_output import RunOutput
from dpflex.io.run_export import forecast_columns, manifest_json, timeseries_columns
from dpflex.services.compressor_defaults import defaults_of
from dpflex.services.run_execution import execute_run
from dpflex.storage import accounts as account_repo
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import forecasts as forecast_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import RunStatus
from dpflex.storage.records import CONTROL, PRIVACY

from .queue import RunQueue

log = logging.getLogger(__name__)

class WorkerStopping(Exception):
    """The worker is shutting down: give the run back to the queue."""


class LeaseLost(Exception):
    """Another worker took the run over (this one was presumed dead): write nothing."""


class InputsGoneError(DpflexError):
    """The run's fleet or profile was deleted before the run started."""



def new_owner_id() -> str:
    """``host:pid:token``; the reaper uses host and pid to spot dead local workers."""
    return f"{os.uname().nodename}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


def _error(err: BaseException) -> dict[str, str]:
    """The error recorded on a failed run: its class and its message."""
    return {"error": type(err).__name__, "detail": str(err) or repr(err)}


def _finite_or_none(values: Any) -> list[Any]:
    return [None if isinstance(v, float) and not np.isfinite(v) else v for v in values]


SCIP_RECORD = ("scip_ran", "scip_improved", "scip_certified")
"""Per-step flags of the MIQP's SCIP stage kept in the stored solver record."""


def result_data(output: RunOutput) -> run_repo.ResultData:
    """The stored form of a run's output (see :class:`~dpflex.storage.models.RunResultRow`)."""
    columns = timeseries_columns(output)
    timeseries = {
        name: (list(values) if name == "timestamp"
               else _finite_or_none(np.asarray(values).tolist()))
        for name, values in columns.items()
    }
    stats = output.result.step_stats
    solver = {
        "status": [str(s.status) for s in stats],
        "wall_s": _finite_or_none([float(s.wall_s) for s in stats]),
        "objective": _finite_or_none([float(s.objective) for s in stats]),
        "best_bound": _finite_or_none([float(s.best_bound) for s in stats]),
        "gap": _finite_or_none([float(s.gap) for s in stats]),
        # what the controller was told: (K, H) per variable, None where k + h > K - 1
        "forecasts": {name: [_finite_or_none(row) for row in np.asarray(v).tolist()]
                      for name, v in forecast_columns(output).items()},
        # what SCIP did at each step (None: the controller has no SCIP stage)
        **{key: [None if key not in s.extra else bool(s.extra[key]) for s in stats]
           for key in SCIP_RECORD},
        # which path decided each step under a deadline (None: no deadline; core/deadline.py)
        "decided_by": [None if s.deadline is None else s.deadline.decided_by for s in stats],
        "deadline_reason": [None if s.deadline is None else s.deadline.reason for s in stats],
    }
    r = output.result
    steps = r.steps
    return run_repo.ResultData.from_arrays(
        steps=steps,
        n_buildings=output.fleet.size,
        timeseries=timeseries,
        solver=solver,
        building_ids=output.fleet.building_id,
        hvac_on=r.hvac_on,
        temp_indoor_c=r.temp_indoor_c[:steps],
        manifest_json=manifest_json(output),
        metrics=output.metrics.as_dict(),
    )


MIN_HEARTBEAT_S = 0.05
"""The heartbeat thread renews the lease at most this often [s] (``heartbeat_s`` may be 0
in tests, where the progress callback then writes at every step)."""


class _Monitor:
    """The progress and cancel callbacks of one run, and its heartbeat thread."""

    def __init__(self, worker: RunWorker, run_id: int) -> None:
        self.worker = worker
        self.run_id = run_id
        self.step = 0
        self._lock = threading.Lock()
        self._last_beat = time.monotonic()
        self._last_poll = float("-inf")
        self._lost = threading.Event()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._heartbeat_loop, daemon=True,
                                        name=f"dpflex-heartbeat-{run_id}")
        # the tracking of the finished steps, written with each heartbeat (live charts)
        self.timestamps: list[str] = []
        self._live: dict[str, list[float]] = {"reference_kw": [], "fleet_power_kw": [],
                                              "pv_kw": []}

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._done.set()
        self._thread.join(timeout=self.worker.settings.lease_s)

    def record_step(self, record: StepRecord) -> None:
        """Keep what step ``record.step`` did (the closed loop's ``on_step``)."""
        with self._lock:
            self._live["reference_kw"].append(record.reference_kw)
            self._live["fleet_power_kw"].append(record.fleet_power_kw)
            self._live["pv_kw"].append(record.pv_kw)

    def live(self) -> dict[str, Any] | None:
        """The tracking so far (see :data:`dpflex.storage.records.LIVE_KEY`), or None before
        the first step."""
        with self._lock:
            done = len(self._live["reference_kw"])
            if done == 0:
                return None
            return {"steps_done": done, "timestamp": self.timestamps[:done],
                    "run_end": self.timestamps[-1] if self.timestamps else None,
                    **{k: _finite_or_none(list(v)) for k, v in self._live.items()}}

    def _beat(self, step: int) -> bool:
        """Renew the lease and write ``step`` and the tracking so far; False when the
        lease is gone."""
        with self.worker.db.write() as session:
            ok = run_repo.heartbeat(session=session, run_id=self.run_id,
                                    owner=self.worker.owner, step=step, now=utcnow(),
                                    lease_s=self.worker.settings.lease_s, live=self.live())
        if not ok:
            self._lost.set()
        return ok

    def _heartbeat_loop(self) -> None:
        interval = max(self.worker.settings.heartbeat_s, MIN_HEARTBEAT_S)
        while not self._done.wait(interval):
            with self._lock:
                due = time.monotonic() - self._last_beat >= interval
            if not due:
                continue
            try:
                ok = self._beat(self.step)
            except Exception:  # a database outage: keep trying; the lease may expire
                log.warning("run %s: heartbeat failed; retrying in %s s", self.run_id,
                            interval, exc_info=True)
                continue
            with self._lock:
                self._last_beat = time.monotonic()
            if not ok:
                log.warning("run %s: lease lost (heartbeat)", self.run_id)
                return

    def _check_lease(self) -> None:
        if self._lost.is_set():
            raise LeaseLost(f"run {self.run_id}: lease lost at step {self.step}")

    def progress(self, step: int, steps: int) -> None:
        self.step = step
        self._check_lease()
        now = time.monotonic()
        with self._lock:
            if now - self._last_beat < self.worker.settings.heartbeat_s and step < steps:
                return
            self._last_beat = now
        if not self._beat(step):
            raise LeaseLost(f"run {self.run_id}: lease lost at step {step}")

    def should_cancel(self) -> bool:
        if self.worker.stop_event.is_set():
            raise WorkerStopping(f"run {self.run_id}: worker stopping at step {self.step}")
        self._check_lease()
        now = time.monotonic()
        if now - self._last_poll < self.worker.settings.cancel_poll_s:
            return False
        self._last_poll = now
        with self.worker.db.read() as session:
            return run_repo.cancel_requested(session=session, run_id=self.run_id)


class RunWorker:
    """Processes run ids delivered by the queue (one instance per worker process)."""

    def __init__(self, *, db: Database, queue: RunQueue, settings: Settings,
                 stop_event: threading.Event | None = None) -> None:
        self.db = db
        self.queue = queue
        self.settings = settings
        self.stop_event = stop_event or threading.Event()
        self.owner = new_owner_id()

    def process(self, run_id: int) -> str:
        """Run ``run_id`` if it is queued. Returns what happened: ``skipped`` (not
        queued), ``succeeded``, ``failed``, ``cancelled``, ``released`` (worker stopping)
        or ``lost`` (another worker took over)."""
        with self.db.write() as session:
            claimed = run_repo.claim_run(session=session, run_id=run_id, owner=self.owner,
                                         now=utcnow(), lease_s=self.settings.lease_s)
        if not claimed:
            log.info("run %s is not queued: skipped", run_id)
            return "skipped"
        log.info("run %s claimed by %s", run_id, self.owner)
        monitor = _Monitor(self, run_id)
        monitor.start()
        try:
            return self._run_claimed(run_id, monitor)
        finally:
            monitor.stop()

    def _run_claimed(self, run_id: int, monitor: _Monitor) -> str:
        try:
            output = self._execute(run_id, monitor)
            data = result_data(output)
            with self.db.write() as session:
                stored = run_repo.store_result(session=session, run_id=run_id,
                                               owner=self.owner, data=data, now=utcnow())
        except RunCancelledError:
            return self._finish(run_id, RunStatus.CANCELLED.value, None, monitor)
        except WorkerStopping:
            with self.db.write() as session:
                released = run_repo.release_run(session=session, run_id=run_id,
                                                owner=self.owner, now=utcnow())
            if released:
                self._enqueue_quietly(run_id)
            log.info("run %s given back to the queue (worker stopping)", run_id)
            return "released"
        except LeaseLost:
            log.warning("run %s: lease lost; another worker owns it now", run_id)
            return "lost"
        except DpflexError as err:
            return self._finish(run_id, RunStatus.FAILED.value, _error(err), monitor)
        except Exception as err:  # the job boundary: record any failure on the run row
            log.exception("run %s failed", run_id)
            return self._finish(run_id, RunStatus.FAILED.value, _error(err), monitor)
        if not stored:
            log.warning("run %s: lease lost before the result was written", run_id)
            return "lost"
        log.info("run %s succeeded", run_id)
        return RunStatus.SUCCEEDED.value

    def _execute(self, run_id: int, monitor: _Monitor) -> RunOutput:
        with self.db.read() as session:
            run = run_repo.get_run(session=session, run_id=run_id)
            if run is None:  # pragma: no cover - claimed a moment ago
                raise InputsGoneError(f"run {run_id} vanished")
            if run.fleet_id is None or run.profile_id is None:
                raise InputsGoneError("the run's fleet or profile was deleted before it started")
            fleet_row = fleet_repo.get_fleet(session=session, fleet_id=run.fleet_id)
            profile_row = profile_repo.get_profile(session=session, profile_id=run.profile_id)
            if fleet_row is None or profile_row is None:
                raise InputsGoneError("the run's fleet or profile was deleted before it started")
            fleet = fleet_repo.load_fleet(session=session, fleet_id=fleet_row.id)
            profile = profile_repo.load_profile(session=session, profile_id=profile_row.id)
            privacy, control = PRIVACY.decode(run.privacy), CONTROL.decode(run.control)
            steps = run.steps
            org = account_repo.get_organisation(session=session,
                                                organisation_id=run.organisation_id)
            org_compressor = defaults_of(org) if org is not None else None
            uploaded, uploaded_source = None, None
            if control.forecast in ("uploaded", "auto"):
                # 'auto' takes the uploaded forecast as one more candidate when there is one
                fc_row = forecast_repo.get_forecast(session=session, profile_id=profile_row.id)
                if fc_row is None and control.forecast == "uploaded":
                    raise InputsGoneError("the run uses the profile's uploaded forecast, which "
                                          "was deleted before it started")
                if fc_row is not None:
                    uploaded = forecast_repo.decode_forecast(fc_row)
                    uploaded_source = {"file": fc_row.file_name, "sha256": fc_row.sha256,
                                       "rows": fc_row.rows}
            data: dict[str, Any] = {
                "run_id": run.id,
                "fleet": {"id": fleet_row.id, "name": fleet_row.name,
                          "file": fleet_row.file_name, "sha256": fleet_row.sha256,
                          **({"provenance": fleet_row.provenance} if fleet_row.provenance
                             else {})},
                "profile": {"id": profile_row.id, "name": profile_row.name,
                            "file": profile_row.file_name, "sha256": profile_row.sha256,
                            **({"provenance": profile_row.provenance}
                               if profile_row.provenance else {})},
            }
        if steps < profile.steps:
            profile = profile.head(steps)
            data["truncated_to_steps"] = steps
        if uploaded_source is not None:
            data["forecast_file"] = uploaded_source
        monitor.timestamps = [t.isoformat() for t in profile.timestamp]
        return execute_run(fleet, profile, privacy.spec(), control,
                           data=data, progress=monitor.progress,
                           should_cancel=monitor.should_cancel, on_step=monitor.record_step,
                           uploaded=uploaded,
                           uploaded_source=uploaded_source,
                           public_location=privacy.location,
                           organisation_compressor=org_compressor)

    def _finish(self, run_id: int, status: str, error: dict[str, Any] | None,
                monitor: _Monitor) -> str:
        try:
            with self.db.write() as session:
                ok = run_repo.finish_run(session=session, run_id=run_id, owner=self.owner,
                                         status=status, now=utcnow(), error=error,
                                         progress_step=monitor.step, live=monitor.live())
        except SQLAlchemyError:
            # the database cannot record it now: the lease expires and the reaper retries
            # the run (or cancels it) once the database answers again
            log.exception("run %s: could not be marked %s; left to the reaper", run_id,
                          status)
            return "lost"
        if not ok:
            log.warning("run %s: lease lost before it could be marked %s", run_id, status)
            return "lost"
        log.info("run %s %s", run_id, status)
        return status

    def _enqueue_quietly(self, run_id: int) -> None:
        try:
            self.queue.enqueue(run_id)
        except Exception:  # the reaper re-enqueues queued runs whose message was lost
            log.exception("could not enqueue run %s; the reaper will", run_id)
