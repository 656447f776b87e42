"""The worker process: a Huey consumer whose tasks call :class:`RunWorker`, plus the
reaper and the live ticker (the due steps of live sessions, :mod:`.live_ticker`).

``dpflex serve`` embeds it in the API process (threads, Huey's signal handlers off so
uvicorn keeps SIGINT/SIGTERM and shuts the worker down from its lifespan);
``dpflex worker`` runs it alone with Huey's handlers (SIGTERM and SIGINT stop it
gracefully: the running run is given back to the queue before its next step).
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from huey.consumer import Consumer

from dpflex.config import Settings
from dpflex.storage.database import Database

from .live_ticker import LiveTicker
from .queue import RunQueue
from .reaper import Reaper
from .runner import RunWorker

log = logging.getLogger(__name__)


class DpflexConsumer(Consumer):  # type: ignore[misc]
    """Huey's consumer; sets the worker's stop event first when it stops, and installs
    signal handlers only when asked to."""

    def __init__(self, huey: Any, *, stop_event: threading.Event, signal_handlers: bool,
                 **kwargs: Any) -> None:
        self._dpflex_stop = stop_event
        self._dpflex_signals = signal_handlers
        super().__init__(huey, **kwargs)

    def _set_signal_handlers(self) -> None:
        if self._dpflex_signals:
            super()._set_signal_handlers()

    def stop(self, graceful: bool = False) -> None:
        self._dpflex_stop.set()
        super().stop(graceful=graceful)


class WorkerService:
    """Consumer threads and the reaper of one worker process."""

    def __init__(self, *, db: Database, queue: RunQueue, settings: Settings,
                 signal_handlers: bool) -> None:
        self.db = db
        self.queue = queue
        self.settings = settings
        self.stop_event = threading.Event()
        self.worker = RunWorker(db=db, queue=queue, settings=settings,
                                stop_event=self.stop_event)
        queue.handler = self.worker.process
        queue.fit_handler = self._fit
        self.consumer = DpflexConsumer(
            queue.huey, stop_event=self.stop_event, signal_handlers=signal_handlers,
            workers=settings.worker_threads, worker_type="thread", periodic=False,
            initial_delay=0.05, backoff=1.5, max_delay=settings.queue_poll_max_s,
            check_worker_health=True, health_check_interval=5,
            shutdown_timeout=settings.shutdown_timeout_s, graceful_signal="TERM",
        )
        self.reaper = Reaper(db=db, queue=queue, settings=settings, stop_event=self.stop_event)
        self.live_ticker = LiveTicker(db=db, worker_id=self.worker.owner,
                                      stop_event=self.stop_event, lease_s=settings.lease_s)

    def _fit(self, fit_id: int) -> None:
        from dpflex.services.fleet_fits import process_fit

        process_fit(db=self.db, fit_id=fit_id, owner=self.worker.owner,
                    lease_s=self.settings.lease_s, heartbeat_s=self.settings.heartbeat_s)

    def start(self) -> None:
        """Start consumer threads, the reaper and the live ticker; return at once
        (embedded worker)."""
        self.reaper.start()
        self.live_ticker.start()
        self.consumer.start()
        log.info("worker %s started (%s queue)", self.worker.owner, self.queue.backend)

    def stop(self) -> None:
        """Stop: running runs are given back to the queue; waits up to
        ``shutdown_timeout_s``."""
        self.consumer.stop(graceful=True)
        self.stop_event.set()
        self.reaper.join(timeout=self.settings.shutdown_timeout_s)
        self.live_ticker.join(timeout=self.settings.shutdown_timeout_s)
        log.info("worker %s stopped", self.worker.owner)

    def run_forever(self) -> None:
        """Run in the foreground until SIGINT/SIGTERM (``dpflex worker``)."""
        self.reaper.start()
        self.live_ticker.start()
        log.info("worker %s starting (%s queue)", self.worker.owner, self.queue.backend)
        self.consumer.run()
        self.stop_event.set()
        self.reaper.join(timeout=self.settings.shutdown_timeout_s)
        self.live_ticker.join(timeout=self.settings.shutdown_timeout_s)
        log.info("worker %s stopped", self.worker.owner)
