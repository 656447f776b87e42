"""``dpflex plant``: a simulated fleet for a live session (docs/live.md). The buildings of
a fleet CSV under the measured weather of a profile CSV (step k of the session is row k of
the profile) post their readings at every step boundary, the meter posts the row of the
step that ended, and each unit holds the command valid over the step, or runs its own
deadband thermostat. One JSON line per step on stdout; SIGTERM or Ctrl-C ends it cleanly.

Faults can be injected, seeded: dropped building readings, delayed and duplicated posts.
numpy and the core are imported when the command runs, not at ``dpflex --help``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

PLANT_COMMANDS = ("plant",)
DESCRIPTION = (
    "A simulated fleet for a live session (docs/live.md): the buildings of --fleet under the "
    "measured weather of --profile (session step k is profile row k) post their readings at "
    "every step boundary, the meter posts the row of the step that ended, and each unit "
    "holds the command valid over the step or runs its own deadband thermostat. One JSON "
    "line per step on stdout; SIGTERM or Ctrl-C ends it cleanly.")
EXIT_BAD_INPUT = 2
KEY_ENV = "DPFLEX_PLANT_KEY"


def add_plant_command(sub: Any) -> None:
    """Add ``plant`` to the ``dpflex`` subparsers ``sub``."""
    plant = sub.add_parser(
        "plant", help="simulate a fleet for a live session (telemetry in, commands out)",
        description=DESCRIPTION)
    plant.add_argument("--url", required=True, help="the dpflex server, e.g. http://127.0.0.1:8000")
    plant.add_argument("--key", help=f"API key of scope operate (else ${KEY_ENV})")
    plant.add_argument("--session", type=int, required=True, help="live session id")
    plant.add_argument("--fleet", type=Path, required=True,
                       help="fleet CSV of the session's buildings (docs/formats.md)")
    plant.add_argument("--profile", type=Path, required=True,
                       help="profile CSV whose rows are the measured weather and PV of the "
                       "session's steps")
    plant.add_argument("--speed", type=float,
                       help="the simulated clock speed the session must run at (checked "
                       "against the session; the plant always follows the session's clock)")
    faults = plant.add_argument_group("faults (seeded)")
    faults.add_argument("--drop-rate", type=float, default=0.0,
                        help="probability that a building's reading of a step is lost [0-1]")
    faults.add_argument("--delay-s", type=float, default=0.0,
                        help="every post waits this long after its instant [s, wall clock]")
    faults.add_argument("--duplicate-rate", type=float, default=0.0,
                        help="probability that a post is sent twice [0-1]")
    faults.add_argument("--shuffle", action="store_true",
                        help="send each step's telemetry as several posts in a random order, "
                        "then the step before's readings again (out of order)")
    faults.add_argument("--meter-silent-from", type=int, metavar="M",
                        help="never send the meter's rows valid at t_k for k >= M [step]")
    faults.add_argument("--seed", type=int, help="seed of the faults' draws")
    plant.add_argument("--wait-s", type=float,
                       help="wait up to this long for the session to be created [s] (start "
                       "the plant first: its first readings are then on time)")
    plant.add_argument("--poll-s", type=float,
                       help="how often commands are read [s, wall clock] (default: 20 "
                       "times a step, 0.2-5 s)")


def run_plant_command(args: argparse.Namespace) -> int:
    """Run ``dpflex plant``; 0 when the session, the profile or a signal ended it."""
    from .io.fleet_csv import read_fleet_csv
    from .io.profile_csv import read_profile_csv
    from .plant.client import LiveApiError, LiveClient
    from .plant.faults import FaultInjector, FaultSpec
    from .plant.model import PlantModel
    from .plant.runner import PlantRunner, session_clock

    key: str = args.key or os.environ.get(KEY_ENV) or ""
    problem = _option_problem(args, key)
    if problem is not None or key is None:
        return _bad(problem or "no key")
    try:
        spec = FaultSpec(args.drop_rate, args.delay_s, args.duplicate_rate, args.seed,
                         shuffle=args.shuffle, meter_silent_from=args.meter_silent_from)
    except ValueError as err:
        return _bad(str(err))
    plant = PlantModel(read_fleet_csv(args.fleet), read_profile_csv(args.profile))
    client = LiveClient(args.url, key)
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        doc = _first_read(client, args.session, args.wait_s or 0.0, stop)
    except LiveApiError as err:
        print(f"dpflex plant: error: session {args.session}: {err}", file=sys.stderr)
        return 1
    if doc is None:  # a signal while waiting
        return 0
    if args.speed is not None:
        clock = doc.get("clock") or {}
        speed = clock.get("speed", doc.get("speed"))
        if speed is None or abs(float(speed) - args.speed) > 1e-9 * args.speed:
            return _bad(f"--speed {args.speed:g}: session {args.session} runs at "
                        f"{'the wall clock' if speed is None else f'speed {speed:g}'}")
    clock = session_clock(doc, datetime.now(UTC))
    if clock is not None and abs(clock.step_minutes - plant.profile.t_step_min) > 1e-9:
        return _bad(f"--profile: its step is {plant.profile.t_step_min:g} min, the session's "
                    f"{clock.step_minutes:g} min")
    runner = PlantRunner(client, args.session, plant, FaultInjector(spec), stop=stop,
                         poll_s=args.poll_s)
    return runner.run()


def _option_problem(args: argparse.Namespace, key: str) -> str | None:
    """What is wrong with the options (the faults are checked by FaultSpec)."""
    if not key:
        return f"--key (or ${KEY_ENV}) is required"
    for option, path in (("--fleet", args.fleet), ("--profile", args.profile)):
        if not path.is_file():
            return f"{option}: no such file: {path}"
    if args.poll_s is not None and not args.poll_s > 0:
        return "--poll-s must be > 0"
    if args.wait_s is not None and not args.wait_s >= 0:
        return "--wait-s must be >= 0"
    return None


def _first_read(client: Any, session_id: int, wait_s: float, stop: threading.Event
                ) -> dict[str, Any] | None:
    """The session's document; with ``wait_s`` > 0 a session not found yet is asked for
    again every 0.1 s for that long (the plant is started first, then the session is
    created: its first readings are then on time). None when ``stop`` was set."""
    import json
    import time

    from .plant.client import LiveApiError

    deadline = time.monotonic() + wait_s
    if wait_s > 0:
        print(json.dumps({"event": "waiting", "session": session_id}), flush=True)
    while not stop.is_set():
        try:
            doc: dict[str, Any] = client.session(session_id)
            return doc
        except LiveApiError as err:
            if err.status != 404 or time.monotonic() >= deadline:
                raise
        stop.wait(0.1)
    return None


def _bad(text: str) -> int:
    print(f"dpflex plant: error: {text}", file=sys.stderr)
    return EXIT_BAD_INPUT
