"""``dpflex privacy calibrate``: the noise scale that meets a daily (epsilon, delta) target.

Prints one JSON object. Bad input exits 2 with a message naming the option. The heavy
imports (dp-accounting, pvlib) happen inside the command, not at ``dpflex --help``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from datetime import UTC, datetime
from typing import Any

from .text import parse_location

PRIVACY_COMMANDS = ("privacy",)
EXIT_BAD_INPUT = 2

OPTION_OF = {
    "epsilon_per_day": "--epsilon-per-day", "delta": "--delta",
    "sensitivity_kw": "--sensitivity-kw", "t_step_h": "--step-minutes",
    "latitude": "--location", "longitude": "--location", "location": "--location",
    "mechanism": "--mechanism", "steps_per_day_private": "--step-minutes",
}
"""The option that carries each validated parameter (error messages name the option)."""


def add_privacy_commands(sub: Any) -> None:
    """Add ``privacy calibrate`` to the ``dpflex`` subparsers ``sub``."""
    privacy = sub.add_parser("privacy", help="privacy accounting tools (calibrate)",
                             description="Privacy accounting tools (docs/privacy.md).")
    psub = privacy.add_subparsers(dest="privacy_command", required=True)
    cal = psub.add_parser(
        "calibrate", help="the smallest noise scale that meets a daily (epsilon, delta)",
        description="Print, as one JSON object, the smallest Laplace scale b (or Gaussian "
        "sigma) whose 24-hour composition, by the privacy loss distribution (dp-accounting), "
        "meets the target (epsilon, delta) per any 24-hour window; with --location and "
        "--date only the private steps of that day count (the sun at most 6 degrees below "
        "the horizon; the others are public: released as 0 without noise).")
    cal.add_argument("--epsilon-per-day", type=float, required=True,
                     help="target epsilon per any 24-hour window, in (0, 1e6]")
    cal.add_argument("--delta", type=float, required=True,
                     help="target delta per any 24-hour window, in (0, 1e-3]")
    cal.add_argument("--sensitivity-kw", type=float, required=True,
                     help="the PV source's sensitivity Delta Q [kW]")
    cal.add_argument("--step-minutes", type=float, required=True,
                     help="step length [min], in (0, 1440]")
    cal.add_argument("--mechanism", choices=("laplace", "gaussian"), default="laplace")
    cal.add_argument("--location", help="LAT,LON of the PV source [deg] (with --date)")
    cal.add_argument("--date", help="YYYY-MM-DD (UTC) whose private steps count "
                     "(with --location)")


def _fail(option: str, detail: str) -> int:
    print(f"dpflex: error: {option}: {detail}", file=sys.stderr)
    return EXIT_BAD_INPUT


def run_privacy_command(args: argparse.Namespace) -> int:
    """Run ``dpflex privacy calibrate``; 0, or 2 on bad input (message names the option)."""
    from .core.accounting import calibrate_daily, guarantee_figures
    from .core.errors import InvalidParameterError
    from .core.public_instants import steps_per_day_private, steps_per_day_private_on

    minutes = args.step_minutes
    if not (math.isfinite(minutes) and 0.0 < minutes <= 1440.0):
        return _fail("--step-minutes", f"must lie in (0, 1440], got {minutes!r}")
    t_step_h = minutes / 60.0
    if (args.location is None) != (args.date is None):
        return _fail("--date" if args.date is None else "--location",
                     "--location and --date go together")
    try:
        if args.location is None:
            location = None
            steps = steps_per_day_private([], t_step_h)
        else:
            try:
                location = parse_location(args.location)
            except ValueError as err:
                return _fail("--location", str(err))
            try:
                day = datetime.strptime(args.date, "%Y-%m-%d").replace(tzinfo=UTC)
            except ValueError:
                return _fail("--date", f"must be YYYY-MM-DD, got {args.date!r}")
            steps = steps_per_day_private_on(day, t_step_h, *location)
        if steps == 0:
            return _fail("--date", "every step of that day is public (the sun stays more "
                         "than 6 degrees below the horizon): nothing to calibrate")
        cal = calibrate_daily(args.epsilon_per_day, args.delta, args.sensitivity_kw, steps,
                              args.mechanism)
    except InvalidParameterError as err:
        return _fail(OPTION_OF.get(err.parameter, err.parameter), err.detail)
    from .core.accounting import StepMechanism

    figures = guarantee_figures(StepMechanism(cal.mechanism, cal.noise_scale_kw,
                                              cal.sensitivity_kw), steps, cal.delta)
    out = {
        "mechanism": cal.mechanism,
        "noise_scale_kw": cal.noise_scale_kw,
        "epsilon_per_step": cal.epsilon_per_step,
        "steps_per_day_private": steps,
        "steps_per_day": steps_per_day_private([], t_step_h),
        "step_minutes": minutes,
        "sensitivity_kw": cal.sensitivity_kw,
        "target": {"epsilon_per_day": cal.epsilon_per_day, "delta": cal.delta},
        "per_24h": {"epsilon_pld": cal.achieved_epsilon_per_day,
                    "epsilon_basic": cal.basic_epsilon_per_day, "delta": cal.delta},
        "guarantee": figures,
        "basic_calibrated_noise_scale_kw": None if cal.mechanism != "laplace"
        else cal.sensitivity_kw * steps / cal.epsilon_per_day,
        "location": None if location is None else {"latitude": location[0],
                                                    "longitude": location[1],
                                                    "date": args.date},
        "method": "smallest scale whose 24-hour composition by the privacy loss "
        "distribution (Google dp-accounting, pessimistic) meets the target, rounded up to "
        "4 significant digits",
    }
    print(json.dumps(out, indent=2))
    return 0


__all__ = ["PRIVACY_COMMANDS", "add_privacy_commands", "run_privacy_command"]
