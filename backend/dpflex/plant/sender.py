"""The plant's telemetry outbox: posts wait in a queue until they are due (the fault
injector's delay) and are sent by one thread, so a slow or delayed post never holds up the
plant's clock. What the server answered is summed in ``totals``."""

from __future__ import annotations

import heapq
import itertools
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

from .client import LiveApiError, LiveClient

#: A post the server refused as valid later than its now is tried again this many times,
#: this far apart [s, wall clock] (the plant's and the server's clocks agree only to a few
#: milliseconds).
EARLY_RETRIES = 20
EARLY_RETRY_S = 0.1
#: A post that found no server (or one answering 502-504: restarting, behind a proxy) is
#: tried again after a pause that starts at UNREACHABLE_RETRY_S and doubles up to
#: UNREACHABLE_MAX_RETRY_S, until it has been tried for UNREACHABLE_GIVE_UP_S [s, wall
#: clock]: a server restart loses no reading (those that arrive after their step's
#: cut-off are stored late).
UNREACHABLE_RETRY_S = 0.25
UNREACHABLE_MAX_RETRY_S = 5.0
UNREACHABLE_GIVE_UP_S = 300.0
#: Answers that mean "the server is not there right now" (tried again like no answer).
UNAVAILABLE = frozenset({0, 502, 503, 504})


@dataclass
class PostTotals:
    """What the server answered to every post so far."""

    posts: int = 0
    accepted: int = 0
    duplicates: int = 0
    late: int = 0
    refused: int = 0
    unreachable: int = 0
    retried: int = 0  # posts that found the server unavailable at first, then retried
    retries: int = 0  # tries of those posts that found it still unavailable
    readings: int = 0  # building rows in the posts answered
    post_wall_s: float = 0.0  # time the answered posts took [s, wall]
    last_error: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(order=True)
class _Post:
    due_wall_s: float
    order: int
    meter: list[dict[str, Any]] = field(compare=False)
    buildings: list[dict[str, Any]] = field(compare=False)


class TelemetrySender:
    """Posts telemetry of session ``session_id`` through ``client`` when each is due."""

    def __init__(self, client: LiveClient, session_id: int, *, stop: threading.Event,
                 errors: TextIO = sys.stderr, wall: Callable[[], float] = time.time) -> None:
        self.client = client
        self.session_id = session_id
        self.stop = stop
        self.errors = errors
        self.wall = wall
        self.totals = PostTotals()
        self._queue: list[_Post] = []
        self._order = itertools.count()
        self._cv = threading.Condition()
        self._closing = False
        self._close_by = float("inf")  # closing: posts due later are not sent
        self._thread = threading.Thread(target=self._loop, name="dpflex-plant-sender",
                                        daemon=True)

    def start(self) -> None:
        self._thread.start()

    def send(self, due_wall_s: float, meter: list[dict[str, Any]],
             buildings: list[dict[str, Any]]) -> None:
        """Post ``meter`` and ``buildings`` at wall instant ``due_wall_s`` (epoch s)."""
        with self._cv:
            heapq.heappush(self._queue, _Post(due_wall_s, next(self._order), meter, buildings))
            self._cv.notify()

    def close(self, timeout_s: float = 10.0) -> None:
        """Send what falls due within ``timeout_s``, then stop the thread."""
        with self._cv:
            self._closing = True
            self._close_by = self.wall() + timeout_s
            self._cv.notify()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout_s + 5.0)

    def _next(self) -> _Post | None:
        with self._cv:
            while not self.stop.is_set():
                if self._queue:
                    wait_s = self._queue[0].due_wall_s - self.wall()
                    if wait_s <= 0:
                        return heapq.heappop(self._queue)
                    if self._closing and self._queue[0].due_wall_s > self._close_by:
                        return None  # a delayed post the plant will not wait for
                    self._cv.wait(timeout=min(wait_s, 0.5))
                elif self._closing:
                    return None
                else:
                    self._cv.wait(timeout=0.5)
        return None

    def _loop(self) -> None:
        while (post := self._next()) is not None:
            self._post(post)

    def _post(self, post: _Post) -> None:
        early = 0
        away_since: float | None = None  # wall instant of the first failure [epoch s]
        pause_s = UNREACHABLE_RETRY_S
        while not self.stop.is_set():
            began = time.perf_counter()
            try:
                answer = self.client.post_telemetry(self.session_id, post.meter,
                                                    post.buildings)
            except LiveApiError as err:
                if err.status == 422 and "later than" in err.detail and early < EARLY_RETRIES:
                    early += 1
                    self.stop.wait(EARLY_RETRY_S)
                    continue
                if err.status in UNAVAILABLE:
                    now = self.wall()
                    if away_since is None:
                        away_since = now
                        self.totals.retried += 1
                        print(f"dpflex plant: server unavailable, retrying with backoff: "
                              f"{err}", file=self.errors, flush=True)
                    if now - away_since < UNREACHABLE_GIVE_UP_S:
                        self.totals.retries += 1
                        self.stop.wait(pause_s)
                        pause_s = min(2 * pause_s, UNREACHABLE_MAX_RETRY_S)
                        continue
                self._failed(err)
                return
            if away_since is not None:
                print(f"dpflex plant: server back after {self.wall() - away_since:.1f} s: "
                      "post delivered", file=self.errors, flush=True)
            t = self.totals
            t.posts += 1
            t.readings += len(post.buildings)
            t.post_wall_s += time.perf_counter() - began
            t.accepted += int(answer.get("accepted", 0))
            t.duplicates += int(answer.get("duplicates", 0))
            t.late += int(answer.get("late", 0))
            return

    def _failed(self, err: LiveApiError) -> None:
        if err.status == 0:
            self.totals.unreachable += 1
        else:
            self.totals.refused += 1
        self.totals.last_error = str(err)[:300]
        print(f"dpflex plant: telemetry not accepted: {err}", file=self.errors, flush=True)
