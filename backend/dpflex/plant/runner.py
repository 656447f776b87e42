"""The loop of ``dpflex plant`` (docs/live.md): at each step boundary t_k of the session's
clock the plant

1. moves every building over step k-1 with the state it held (the command valid over that
   step, else its thermostat) and the profile's measured weather of step k-1;
2. posts the readings valid at t_k (indoor temperature, and the state held until then) and
   the meter's row of step k-1 (its means, known once the step ended);
3. hears the session's commands until t_{k+1};

and writes one JSON line per finished step. Step k of the session is row k of the
profile. It ends when the session ends (stopped, budget exhausted, failed, deleted), when
the profile or the session has no step left, or when ``stop`` is set (SIGTERM).
"""

from __future__ import annotations

import json
import math
import sys
import threading
from datetime import UTC, datetime, timedelta
from typing import Any, TextIO

import numpy as np

from dpflex.core.live.clock import SessionClock

from .client import LiveApiError, LiveClient
from .commands import Command, CommandBook, parse_instant
from .faults import FaultInjector
from .model import PlantModel
from .sender import TelemetrySender
from .thermostat import thermostat_on

#: Session states after which nothing more happens (docs/live.md, The session).
ENDED = frozenset({"stopped", "budget_exhausted", "failed"})
SCHEDULED = "scheduled"
"""A session before its t_0, which may still move."""


def iso(instant: datetime) -> str:
    """``2024-07-01T12:00:00Z``: an instant in UTC as the API takes it."""
    text = instant.astimezone(UTC).isoformat()
    return text.removesuffix("+00:00") + "Z"


def session_clock(doc: dict[str, Any], wall: datetime | None = None) -> SessionClock | None:
    """The clock of a session document; None while a simulated clock has not started.

    A simulated clock's wall origin is the document's ``clock.wall_origin`` (a server
    that says it: None there is a clock not started yet). Only a document without it
    (an older server) has it worked out from the session's ``now`` and the wall instant
    ``wall`` at which the server answered (the middle of the request: off by at most
    half its round trip)."""
    clock = doc.get("clock") or {}
    speed = clock.get("speed", doc.get("speed"))
    told = "wall_origin" in clock or "wall_origin" in doc
    origin = clock.get("wall_origin", doc.get("wall_origin"))
    start_at = parse_instant(str(doc["start_at"]))
    wall_origin = None if origin is None else parse_instant(str(origin))
    if speed is not None and wall_origin is None:
        if told or doc.get("now") is None or wall is None:
            return None
        wall_origin = wall - (parse_instant(str(doc["now"])) - start_at) / float(speed)
    return SessionClock(start_at, int(doc["step_minutes"]), int(doc["steps"]),
                        None if speed is None else float(speed), wall_origin)


class PlantRunner:
    """One plant process: the buildings of ``plant`` as session ``session_id``'s fleet."""

    def __init__(self, client: LiveClient, session_id: int, plant: PlantModel,  # noqa: PLR0913
                 faults: FaultInjector, *, stop: threading.Event, out: TextIO = sys.stdout,
                 errors: TextIO = sys.stderr, poll_s: float | None = None,
                 post_guard_s: float = 0.02) -> None:
        self.client = client
        self.session_id = session_id
        self.plant = plant
        self.faults = faults
        self.stop = stop
        self.out = out
        self.errors = errors
        self.poll_s = 0.5 if poll_s is None else poll_s
        self.auto_poll = poll_s is None
        self.post_guard_s = post_guard_s
        self.book = CommandBook(plant.fleet.building_id)
        self.since = 0
        self.sender = TelemetrySender(client, session_id, stop=stop, errors=errors)
        self.status = "unknown"
        self.cutoff_offset_s = 0.0
        self.answered_wall = datetime.now(UTC)  # when the last session document was read
        self.heard_wall: dict[datetime, datetime] = {}  # valid_from -> first heard [wall]
        self.last_buildings: list[dict[str, Any]] = []  # the readings posted last step

    # -- talking to the server -------------------------------------------------------
    def _session(self) -> dict[str, Any] | None:
        began = datetime.now(UTC)
        try:
            doc = self.client.session(self.session_id)
        except LiveApiError as err:
            if err.status == 404:
                self.status = "deleted"
                return None
            self._warn(f"session not read: {err}")
            return None
        self.status = str(doc.get("status", "unknown"))
        self.cutoff_offset_s = float(doc.get("cutoff_offset_s") or 0.0)
        self.answered_wall = began + (datetime.now(UTC) - began) / 2
        return doc

    def _poll_commands(self) -> None:
        while not self.stop.is_set():
            try:
                page = self.client.commands_since(self.session_id, self.since)
            except LiveApiError as err:
                self._warn(f"commands not read: {err}")
                return
            items = page.get("commands", [])
            heard = datetime.now(UTC)
            commands = [Command.from_json(c) for c in items]
            for c in commands:
                self.heard_wall.setdefault(c.valid_from, heard)
            self.book.add(commands)
            self.since = int(page.get("next_since", self.since))
            if not items:
                return

    def _warn(self, text: str) -> None:
        print(f"dpflex plant: {text}", file=self.errors, flush=True)

    # -- time ------------------------------------------------------------------------
    def _sleep_until(self, wall: datetime, *, poll: bool = False) -> bool:
        """Wait until the wall instant ``wall`` (hearing commands every ``poll_s`` when
        ``poll``); True when ``stop`` was set meanwhile."""
        while True:
            left_s = (wall - datetime.now(UTC)).total_seconds()
            if left_s <= 0:
                return self.stop.is_set()
            if self.stop.wait(min(left_s, self.poll_s)):
                return True
            if poll:
                self._poll_commands()

    def _wait_for_clock(self) -> SessionClock | None:
        """The session's clock once it runs: while it is scheduled its t_0 may still move
        (an operator starts it now: docs/live.md, Starting a session), so the plant reads
        the session again every ``poll_s`` until it runs (or ends)."""
        while not self.stop.is_set():
            doc = self._session()
            if self.status in ENDED or self.status == "deleted":
                return None
            if doc is not None and self.status != SCHEDULED and (
                    clock := session_clock(doc, self.answered_wall)) is not None:
                return clock
            self.stop.wait(self.poll_s)
        return None

    # -- one step --------------------------------------------------------------------
    def _applied(self, clock: SessionClock, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The states held over step k and which units held a command (the others ran
        their thermostat)."""
        commanded_on, commanded = self.book.valid_over(clock.t(k), clock.t(k + 1))
        p = self.plant
        own = thermostat_on(p.temp_c, p.hvac_on, p.fleet.temp_min_c, p.fleet.temp_max_c)
        return np.where(commanded, commanded_on, own).astype(np.int8), commanded

    def _post(self, clock: SessionClock, k: int) -> dict[str, Any]:
        """Queue the readings valid at t_k and the meter row of step k-1."""
        p = self.plant
        at = iso(clock.t(k))
        dropped = self.faults.dropped(p.fleet.size)
        buildings = [{"building_id": b, "valid_at": at, "temp_indoor_c": float(p.temp_c[i]),
                      "hvac_on": int(p.hvac_on[i])}
                     for i, b in enumerate(p.fleet.building_id) if not dropped[i]]
        meter = []
        if k >= 1 and self.faults.spec.meter_sent(k - 1):
            pv_kw, temp_outdoor_c, ghi_w_m2 = p.meter_row(k - 1)
            meter.append({"valid_at": iso(clock.t(k - 1)), "pv_kw": pv_kw,
                          "temp_outdoor_c": temp_outdoor_c, "ghi_w_m2": ghi_w_m2})
        due = clock.wall_of(clock.t(k)).timestamp() + self.post_guard_s + \
            self.faults.spec.delay_s
        duplicated = self.faults.duplicated()
        posts = self._posts(meter, buildings)
        for _ in range(2 if duplicated else 1):
            for i in self.faults.order(len(posts)):
                self.sender.send(due, *posts[i])
            if self.faults.spec.shuffle and self.last_buildings:
                self.sender.send(due, [], self.last_buildings)  # older, sent after
        self.last_buildings = buildings
        return {"readings_sent": len(buildings), "readings_dropped": int(dropped.sum()),
                "meter_sent": bool(meter), "duplicated": duplicated}

    def _posts(self, meter: list[dict[str, Any]], buildings: list[dict[str, Any]]
               ) -> list[tuple[list[dict[str, Any]], list[dict[str, Any]]]]:
        """The posts of one step: one (shuffling: the meter's row alone and the readings
        in up to three chunks)."""
        if not self.faults.spec.shuffle:
            return [(meter, buildings)]
        chunk = max(1, math.ceil(len(buildings) / 3))
        none: list[dict[str, Any]] = []
        posts = [(none, buildings[i:i + chunk]) for i in range(0, len(buildings), chunk)]
        return [(meter, none), *posts] if meter else posts

    def _log(self, record: dict[str, Any]) -> None:
        self.out.write(json.dumps(record) + "\n")
        self.out.flush()

    # -- the loop --------------------------------------------------------------------
    def run(self) -> int:
        """Run until the session or the profile ends or ``stop`` is set; 0 on a clean end."""
        clock = self._wait_for_clock()
        if clock is None:
            self._log({"event": "end", "reason": self.status if not self.stop.is_set()
                       else "signal", "status": self.status})
            return 0
        if self.auto_poll:  # twenty polls a step, 0.2 to 5 s apart
            step_wall_s = clock.step_minutes * 60.0 / (clock.speed or 1.0)
            self.poll_s = min(5.0, max(0.2, step_wall_s / 20.0))
        last = min(clock.steps, self.plant.steps)  # the plant reports up to t_last
        # the first step whose cut-off is still ahead: its readings (the fleet's initial
        # state) can still be used for its decision
        now = clock.now()
        k0 = max(0, math.floor((now - clock.start_at) / timedelta(minutes=clock.step_minutes)))
        if now >= clock.t(k0) + timedelta(seconds=max(self.cutoff_offset_s, 0.0)):
            k0 += 1
        self.plant.k = min(k0, self.plant.steps)
        self.sender.start()
        sent: dict[str, Any] = {}
        reason = "signal"
        k = k0
        while k <= last:
            if self._sleep_until(clock.wall_of(clock.t(k)), poll=k > k0):
                break
            if k > k0:
                self._poll_commands()
                self._finish_step(clock, k - 1, sent)
            if k == clock.steps:  # the session's end: no step is left to use a reading
                reason = "no step left"
                break
            sent = self._post(clock, k)
            self._session()
            if self.status in ENDED or self.status == "deleted":
                reason = f"session {self.status}"
                break
            if k == last:
                reason = "profile ended"
                break
            self.book.forget_before(clock.t(k))
            k += 1
        self.sender.close()
        self._log({"event": "end", "reason": reason, "status": self.status,
                   "telemetry": self.sender.totals.as_dict()})
        return 0

    def _finish_step(self, clock: SessionClock, k: int, sent: dict[str, Any]) -> None:
        hvac_on, commanded = self._applied(clock, k)
        temp_start = self.plant.temp_c
        self.plant.advance(hvac_on)
        power = self.plant.fleet.hvac_power_kw
        heard = self.heard_wall.pop(clock.t(k), None)
        cutoff = clock.wall_of(clock.t(k) + timedelta(seconds=self.cutoff_offset_s))
        self._log({
            "step": k, "t": iso(clock.t(k)),
            "commanded": int(commanded.sum()), "thermostat": int((~commanded).sum()),
            "units_on": int(hvac_on.sum()), "fleet_power_kw": float(power @ hvac_on),
            "temp_mean_c": float(np.mean(temp_start)),
            "commands_heard": len(self.book.seen), "since": self.since,
            # when the step's own commands were first heard, after its cut-off [s, wall]
            "heard_after_cutoff_s": None if heard is None
            else (heard - cutoff).total_seconds(),
            **sent, "telemetry": self.sender.totals.as_dict(),
        })

