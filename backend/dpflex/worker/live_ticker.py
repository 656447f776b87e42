"""The live ticker: a thread of every worker process (``dpflex worker``, and the embedded
worker of ``dpflex serve``) that decides the due steps of running live sessions
(:class:`dpflex.services.live_steps.LiveStepWorker`) every tick, at most ``tick_s``
(default 0.5 s, never above 1 s) of wall time apart, and stops when the worker's stop
event is set (it finishes the step it is deciding; a step it claimed and could not
commit is taken over by another worker once its lease expires)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from datetime import datetime

from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database

log = logging.getLogger(__name__)

LEASE_S = 30.0
"""How long a claimed step stays this worker's [s wall]
(:data:`dpflex.services.live_steps.DEFAULT_LEASE_S`)."""
TICK_S = 0.5
"""Wall time between two looks at the live sessions [s]."""
MAX_TICK_S = 1.0


class LiveTicker(threading.Thread):
    """Calls :meth:`LiveStepWorker.decide_due` every ``tick_s`` until ``stop_event``."""

    def __init__(self, *, db: Database, worker_id: str, stop_event: threading.Event,
                 tick_s: float = TICK_S, lease_s: float = LEASE_S,
                 wall_clock: Callable[[], datetime] = utcnow) -> None:
        super().__init__(name="dpflex-live-ticker", daemon=True)
        if not 0 < tick_s <= MAX_TICK_S:
            raise ValueError(f"tick_s must be in (0, {MAX_TICK_S:g}] s, got {tick_s!r}")
        self.db = db
        self.worker_id = worker_id
        self.stop_event = stop_event
        self.tick_s = float(tick_s)
        self.lease_s = float(lease_s)
        self.wall_clock = wall_clock
        self.ticks = 0
        """ticks done so far (for tests and logs)"""

    def run(self) -> None:
        # imported here: the stepper, forecasters and controllers load only in the
        # thread, not with every import of the worker package (``dpflex serve`` start-up)
        from dpflex.services.live_steps import LiveStepWorker

        steps = LiveStepWorker(self.db, self.worker_id, lease_s=self.lease_s,
                               wall_clock=self.wall_clock)
        log.info("live ticker of %s started", self.worker_id)
        while not self.stop_event.is_set():
            started = time.monotonic()
            try:
                decided = steps.decide_due()
                if decided:
                    log.info("live steps decided: %s", decided)
            except Exception:  # the database may be away for a while: try next tick
                log.exception("live ticker: a tick failed")
            self.ticks += 1
            self.stop_event.wait(max(0.0, self.tick_s - (time.monotonic() - started)))
        log.info("live ticker of %s stopped", self.worker_id)
