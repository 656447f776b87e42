"""The ``dpflex`` command."""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from .account_cli import ACCOUNT_COMMANDS, add_account_commands, run_account_command
from .core.errors import DpflexError
from .live_cli import LIVE_COMMANDS, add_live_commands, run_live_command
from .plant_cli import PLANT_COMMANDS, add_plant_command, run_plant_command
from .privacy_cli import PRIVACY_COMMANDS, add_privacy_commands, run_privacy_command
from .service_cli import SERVICE_COMMANDS, add_service_commands, run_service_command
from .storage.errors import DatabaseUnreachableError, SchemaOutdatedError

if TYPE_CHECKING:
    from .core.privacy import PrivacySpec

# Each command imports what it needs when it runs: ``dpflex --help`` and the account
# commands start without numpy, OpenDP (which pulls in scikit-learn) or SCIP; only
# ``simulate`` (and ``simulate --help``, whose choices come from the core) imports them.

EXIT_BAD_INPUT = 2


class ProgressBar:
    """Step k of K on the terminal, with elapsed and estimated remaining time."""

    def __init__(self, stream: TextIO, label: str) -> None:
        self.stream = stream
        self.label = label
        self.t0 = time.perf_counter()
        self.tty = stream.isatty()
        self._last_decile = -1

    def __call__(self, step: int, steps: int) -> None:
        elapsed = time.perf_counter() - self.t0
        remaining = elapsed / step * (steps - step) if step else float("nan")
        text = (f"{self.label} step {step}/{steps} ({100 * step / steps:3.0f} %) "
                f"elapsed {elapsed:5.1f} s, remaining ~{remaining:5.1f} s")
        if self.tty:
            filled = int(30 * step / steps)
            self.stream.write(f"\r[{'#' * filled}{'.' * (30 - filled)}] {text}")
            if step == steps:
                self.stream.write("\n")
        else:
            decile = int(10 * step / steps)
            if decile != self._last_decile:
                self._last_decile = decile
                self.stream.write(text + "\n")
        self.stream.flush()


def _file_record(path: Path) -> dict[str, Any]:
    return {"file": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def _add_fit_fleet(sub: Any) -> None:
    fit = sub.add_parser(
        "fit-fleet",
        help="fit each building's thermal model from thermostat telemetry",
        description="Fit the 1R1C model (docs/model.md) of every building in a thermostat "
        "telemetry CSV (docs/formats.md) with the weather of a profile CSV, and write a "
        "fleet CSV that 'dpflex simulate --fleet' accepts plus the fit report (JSON).",
    )
    fit.add_argument("--telemetry", type=Path, required=True, help="thermostat telemetry CSV")
    fit.add_argument("--profile", type=Path, required=True,
                     help="profile CSV whose temp_outdoor_c and ghi_w_m2 cover the telemetry")
    fit.add_argument("--hvac-power-kw", type=float,
                     help="rated electric power when ON of every unit [kW] (else the "
                     "telemetry's hvac_power_kw column)")
    fit.add_argument("--cop", type=float,
                     help="nameplate cop of every unit (else the telemetry's cop column; "
                     "without either, R assumes cop 2.5 and the report says so)")
    fit.add_argument("--out", type=Path, required=True, help="fleet CSV to write")
    fit.add_argument("--report", type=Path, help="fit report JSON to write")
    fit.add_argument("--include-all", action="store_true",
                     help="keep poorly identified buildings in the fleet too")
    fit.add_argument("--quiet", action="store_true", help="no progress")


def _parser(*, simulate: bool = True) -> argparse.ArgumentParser:
    """The whole parser; with ``simulate=False`` the ``simulate`` command is listed but
    its options (whose choices and defaults come from the core) are left out."""
    parser = argparse.ArgumentParser(prog="dpflex", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser(
        "simulate",
        help="run the privacy-preserving PV-following closed loop and export it",
        description="Run the closed loop on the demo (--demo) or on your fleet and profile "
        "CSV files, and write fleet.csv, profile.csv, timeseries.csv, buildings.csv and "
        "forecasts.csv and manifest.json into --out.",
    )
    if simulate:
        _add_simulate_options(sim)
    _add_fit_fleet(sub)
    sub.add_parser("bench", add_help=False,
                   help="benchmark the controllers side by side (dpflex bench --help); "
                   "dpflex bench live: a live session's decision latency")
    add_service_commands(sub)
    add_account_commands(sub)
    add_privacy_commands(sub)
    add_live_commands(sub)
    add_plant_command(sub)
    return parser


def _add_simulate_options(sim: argparse.ArgumentParser) -> None:
    from .core.controllers import CONTROLLERS, ControlSpec
    from .core.forecast import FORECASTERS

    src = sim.add_argument_group("inputs")
    src.add_argument("--demo", action="store_true",
                     help="the paper's case: 100 buildings, 432 ten-minute steps of July")
    src.add_argument("--fleet", type=Path, help="fleet CSV (docs/formats.md)")
    src.add_argument("--profile", type=Path, help="PV and weather profile CSV")
    prv = sim.add_argument_group("privacy")
    prv.add_argument("--epsilon", type=float, help="per-step epsilon (demo: 0.1)")
    prv.add_argument("--epsilon-per-day", type=float,
                     help="instead of --epsilon: a daily target epsilon per any 24-hour "
                     "window (with --delta); the smallest noise meeting it by the privacy "
                     "loss distribution is used (docs/privacy.md)")
    prv.add_argument("--sensitivity-kw", type=float,
                     help="most one household can change the aggregate PV in one step [kW]")
    prv.add_argument("--mechanism", choices=("laplace", "gaussian"), default="laplace")
    prv.add_argument("--delta", type=float,
                     help="per-step delta (gaussian only); with --epsilon-per-day the "
                     "daily target's delta, in (0, 1e-3]")
    prv.add_argument("--location", help="LAT,LON of the PV [deg]: steps with the sun more "
                     "than 6 degrees below the horizon are public (released as 0 without "
                     "noise, nothing spent)")
    prv.add_argument("--seed", type=int,
                     help="reproducible numpy noise: for research and tests, NOT private")
    ctl = sim.add_argument_group("control")
    defaults = ControlSpec()
    ctl.add_argument("--controller", choices=CONTROLLERS, default=defaults.controller)
    ctl.add_argument("--horizon-steps", type=int, default=defaults.horizon_steps)
    ctl.add_argument("--first-step-weight", type=float, default=defaults.first_step_weight,
                     help="multiplier of the tracking weight on the applied step")
    ctl.add_argument("--comfort-weight", type=float, default=defaults.comfort_weight_per_c2,
                     help="R_w on (T - setpoint)^2 [1/°C²]")
    ctl.add_argument("--time-limit-s", type=float, default=defaults.solve_time_limit_s,
                     help="SCIP wall-clock safety cap per step [s] (work limits end a solve)")
    ctl.add_argument("--min-on-minutes", type=float, default=defaults.min_on_minutes_default,
                     help="minimum on time of every compressor whose fleet row gives none "
                     "[min, 0-240] (default and 0: no limit)")
    ctl.add_argument("--min-off-minutes", type=float, default=defaults.min_off_minutes_default,
                     help="minimum off time of every compressor whose fleet row gives none "
                     "[min, 0-240] (default and 0: no limit)")
    ctl.add_argument("--steps", type=int, help="run only the first N steps of the profile")
    fc = sim.add_argument_group("forecasts (docs/forecasts.md)")
    fc.add_argument("--forecast", choices=FORECASTERS, default=defaults.forecast,
                    help="what the controller knows of the future (default: "
                    f"{defaults.forecast}); 'perfect' is the paper's oracle, not achievable")
    fc.add_argument("--forecast-file", type=Path,
                    help="forecast CSV (issued_at, timestamp, pv_kw[, temp_outdoor_c, "
                    "ghi_w_m2]) for --forecast uploaded; with auto, one more candidate")
    fc.add_argument("--value-of-information", action="store_true",
                    help="also run the same noise with 'perfect' (one more closed loop)")
    fc.add_argument("--no-robust-margin", action="store_true",
                    help="plan on the plain comfort band (no margin against forecast error)")
    sim.add_argument("--out", type=Path, required=True, help="output folder")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")


def _check_forecast_file(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    """--forecast-file is needed by --forecast uploaded and allowed with auto (one of its
    candidates); it must exist."""
    if args.forecast == "uploaded" and args.forecast_file is None:
        parser.error("--forecast uploaded needs --forecast-file")
    if args.forecast_file is not None and args.forecast not in ("uploaded", "auto"):
        parser.error("--forecast-file goes with --forecast uploaded or auto (a candidate)")
    if args.forecast_file is not None and not args.forecast_file.is_file():
        parser.error(f"--forecast-file: no such file: {args.forecast_file}")


def _checked_privacy_options(args: argparse.Namespace, parser: argparse.ArgumentParser
                             ) -> tuple[float, float] | None:
    """--epsilon or --epsilon-per-day (with --delta); the parsed --location, if any."""
    if args.epsilon is not None and args.epsilon_per_day is not None:
        parser.error("--epsilon and --epsilon-per-day exclude each other: give one")
    if args.epsilon_per_day is not None and args.delta is None:
        parser.error("--epsilon-per-day needs --delta (the daily target's delta)")
    location = None
    if args.location is not None:
        try:
            from .text import parse_location

            location = parse_location(args.location)
        except ValueError as err:
            parser.error(f"--location: {err}")
    return location


def _simulate(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from .core.controllers import ControlSpec
    from .io.fleet_csv import read_fleet_csv
    from .io.profile_csv import read_profile_csv
    from .io.run_export import write_run_dir
    from .services.run_execution import execute_run

    control = ControlSpec(
        controller=args.controller,
        horizon_steps=args.horizon_steps,
        first_step_weight=args.first_step_weight,
        comfort_weight_per_c2=args.comfort_weight,
        solve_time_limit_s=args.time_limit_s,
        forecast=args.forecast,
        robust_margin=not args.no_robust_margin,
        value_of_information=args.value_of_information,
        min_on_minutes_default=args.min_on_minutes,
        min_off_minutes_default=args.min_off_minutes,
    )
    _check_forecast_file(args, parser)
    location = _checked_privacy_options(args, parser)
    data: dict[str, Any]
    if args.demo:
        if args.fleet or args.profile:
            parser.error("--demo cannot be combined with --fleet/--profile")
        from .scenarios.demo import demo_scenario

        demo = demo_scenario()
        fleet, profile = demo.fleet, demo.profile
        epsilon = demo.epsilon if args.epsilon is None else args.epsilon
        sensitivity = demo.sensitivity_kw if args.sensitivity_kw is None else args.sensitivity_kw
        data = dict(demo.manifest)
    else:
        per_step = args.epsilon if args.epsilon_per_day is None else 1.0
        missing = [o for o, v in (("--fleet", args.fleet), ("--profile", args.profile),
                                  ("--epsilon (or --epsilon-per-day)", per_step),
                                  ("--sensitivity-kw", args.sensitivity_kw)) if v is None]
        if missing:
            parser.error("without --demo these are required: " + ", ".join(missing))
        for option, path in (("--fleet", args.fleet), ("--profile", args.profile)):
            if not path.is_file():
                parser.error(f"{option}: no such file: {path}")
        epsilon, sensitivity = args.epsilon, args.sensitivity_kw
        _privacy_request(args, epsilon, sensitivity)  # validate options before reading files
        fleet = read_fleet_csv(args.fleet)
        profile = read_profile_csv(args.profile)
        data = {"fleet": _file_record(args.fleet), "profile": _file_record(args.profile)}
    request = _privacy_request(args, epsilon, sensitivity)
    uploaded = None
    if args.forecast_file is not None:
        from .io.forecast_csv import read_forecast_csv

        uploaded = read_forecast_csv(args.forecast_file, profile=profile)
        data["forecast_file"] = _file_record(args.forecast_file)
    if args.steps is not None:
        if not 2 <= args.steps <= profile.steps:
            parser.error(f"--steps: must be in [2, {profile.steps}], got {args.steps}")
        profile = profile.head(args.steps)
        data["truncated_to_steps"] = args.steps
    privacy = _calibrated(request, profile, location)
    out = args.out
    if out.exists() and (not out.is_dir() or (any(out.iterdir())
                                              and not (out / "manifest.json").exists())):
        parser.error(f"--out: {out} exists and holds something other than a dpflex run")
    progress = None if args.quiet else ProgressBar(sys.stderr, "simulate")
    print(f"dpflex: {fleet.size} buildings, {profile.steps} steps of {profile.t_step_min:g} min, "
          f"{privacy.mechanism} epsilon={privacy.epsilon:g} b={privacy.scale_kw:.4g} kW"
          f"{_target_words(privacy)}"
          f"{' (seeded: NOT private)' if privacy.seeded else ''}, controller "
          f"{control.controller} horizon {control.horizon_steps}, forecast {control.forecast}"
          f"{' (the paper oracle: not achievable)' if control.forecast == 'perfect' else ''}",
          file=sys.stderr)
    output = execute_run(fleet, profile, privacy, control, data=data, progress=progress,
                         uploaded=uploaded, uploaded_source=data.get("forecast_file"),
                         public_location=location)
    write_run_dir(output, out)
    m = output.metrics
    acc = output.accounting
    summary = {
        "out": str(out),
        "wall_s": round(output.manifest["wall_s"], 2),
        "rmse_all_kw": round(m.rmse_all_kw, 3),
        "rmse_inside_envelope_kw": round(m.rmse_inside_envelope_kw, 3),
        "fraction_inside_envelope": round(m.fraction_inside_envelope, 3),
        "control_caused_violation_degh": round(m.control_caused_violation_degh, 4),
        "below_band_drift_off_degh": round(m.below_band_drift_off_degh, 3),
        "pv_absorbed_kwh": round(m.pv_absorbed_kwh, 1),
        "gap_median": m.gap_median,
        "forecast": control.forecast,
        "forecast_caused_violation_degh": round(m.forecast_caused_violation_degh, 4),
        "epsilon_per_step": acc.epsilon_per_step,
        "epsilon_per_day": acc.epsilon_per_day,
        "epsilon_per_day_pld": acc.epsilon_per_day_pld,
        "steps_per_day_private": acc.steps_per_day_private,
        "public_steps": acc.public_steps,
        "noise_scale_kw": privacy.scale_kw,
        "epsilon_run_pure": acc.epsilon_run_pure,
        "epsilon_run_approx": acc.epsilon_run_approx,
        "delta_run_approx": acc.delta_run_approx,
    }
    print(json.dumps(summary, indent=2))
    print(f"dpflex: results written to {out.resolve()}", file=sys.stderr)
    return 0


def _privacy_request(args: argparse.Namespace, epsilon: float | None,
                     sensitivity: float) -> Any:
    """The validated privacy options: a PrivacySpec, or a daily target to calibrate."""
    if args.epsilon_per_day is not None:
        from .core.privacy import DailyTargetRequest

        return DailyTargetRequest(epsilon_per_day=args.epsilon_per_day, delta=args.delta,
                                  sensitivity_kw=sensitivity, mechanism=args.mechanism,
                                  seed=args.seed)
    from .core.privacy import PrivacySpec

    assert epsilon is not None  # the caller asked for --epsilon without a daily target
    return PrivacySpec(mechanism=args.mechanism, epsilon=epsilon, sensitivity_kw=sensitivity,
                       delta=args.delta, seed=args.seed)


def _calibrated(request: Any, profile: Any, location: tuple[float, float] | None
                ) -> PrivacySpec:
    """``request`` as a spec: a daily target calibrated over the profile's private steps
    per 24 hours (at ``location``, when given)."""
    from .core.privacy import PrivacySpec

    if isinstance(request, PrivacySpec):
        return request
    from .core.public_instants import steps_per_day_private

    lat, lon = (None, None) if location is None else location
    steps = steps_per_day_private(profile.timestamp, profile.t_step_h, lat, lon)
    spec: PrivacySpec = request.calibrate(steps)
    return spec


def _target_words(privacy: PrivacySpec) -> str:
    target = privacy.daily_target
    if target is None:
        return ""
    return (f" (calibrated: epsilon {target.epsilon_per_day:g} per 24 h at delta "
            f"{target.delta:g} over {target.steps_per_day_private} private steps; PLD "
            f"{target.achieved_epsilon_per_day:.4g}, basic {target.basic_epsilon_per_day:.4g})")


def _fit_fleet(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from .core.errors import InvalidParameterError
    from .core.fit.thermal_fit import FitOptions, fit_fleet
    from .core.physical_ranges import FLEET_RANGES
    from .io.fleet_csv import fleet_to_csv
    from .io.profile_csv import read_profile_csv
    from .io.telemetry_csv import read_telemetry_csv

    for option, path in (("--telemetry", args.telemetry), ("--profile", args.profile)):
        if not path.is_file():
            parser.error(f"{option}: no such file: {path}")
    for option, value, column in (("hvac_power_kw", args.hvac_power_kw, "hvac_power_kw"),
                                  ("cop", args.cop, "cop")):
        if value is not None and not FLEET_RANGES[column].contains(value):
            raise InvalidParameterError(option, f"must be {FLEET_RANGES[column].words()},"
                                        f" got {value:g}")
    buildings = read_telemetry_csv(args.telemetry)
    profile = read_profile_csv(args.profile)
    options = FitOptions(hvac_power_kw=args.hvac_power_kw, cop=args.cop,
                         include_all=args.include_all)

    def progress(done: int, total: int) -> None:
        if not args.quiet and (done == total or done % max(1, total // 10) == 0):
            print(f"fit-fleet: {done}/{total} buildings fitted", file=sys.stderr)

    result = fit_fleet(buildings, profile, options, progress)
    report = result.report()
    report["telemetry"] = _file_record(args.telemetry)
    report["profile"] = _file_record(args.profile)
    if args.report is not None:
        args.report.write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    counts = report["counts"]
    if result.fleet is None:
        print(f"dpflex: error: no building is usable ({counts}); nothing written to "
              f"{args.out}{'' if args.report is None else '; see the report ' + str(args.report)}",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    args.out.write_text(fleet_to_csv(result.fleet), encoding="utf-8")
    for b in result.buildings:
        if b.verdict != "usable":
            print(f"fit-fleet: {b.building_id}: {b.verdict}: {'; '.join(b.reasons)}",
                  file=sys.stderr)
    print(json.dumps({"out": str(args.out), "report": None if args.report is None
                      else str(args.report), "counts": counts,
                      "kept": len(result.kept)}, indent=2))
    return 0


REPOSITORY = Path(__file__).resolve().parents[2]
"""The source checkout this package runs from (``backend/dpflex/cli.py``): its ``bench/``
directory holds the benchmark, which is not installed with the product."""


def _bench(argv: list[str]) -> int:
    """``dpflex bench``: run ``bench/run_bench.py`` of the source checkout (``make bench``);
    ``dpflex bench live``: ``bench/live.py`` (a live session's decision latency)."""
    import importlib

    if not (REPOSITORY / "bench" / "run_bench.py").is_file():
        print("dpflex: error: the benchmark is part of the source repository (bench/), not "
              "of the installed package: run `make bench` in a checkout", file=sys.stderr)
        return EXIT_BAD_INPUT
    if str(REPOSITORY) not in sys.path:
        sys.path.insert(0, str(REPOSITORY))
    if argv[:1] == ["live"]:
        live: int = importlib.import_module("bench.live").main(argv[1:])
        return live
    try:
        run_bench = importlib.import_module("bench.run_bench")
    except ModuleNotFoundError as err:
        if err.name != "cvxpy":
            raise
        print("dpflex: error: the benchmark needs the 'bench' extra (cvxpy): "
              "pip install -c constraints.txt -e '.[bench]'", file=sys.stderr)
        return EXIT_BAD_INPUT
    code: int = run_bench.main(argv)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser(simulate=argv[:1] == ["simulate"])
    if argv[:1] == ["bench"]:
        return _bench(argv[1:])
    args = parser.parse_args(argv)
    try:
        if args.command == "simulate":
            return _simulate(args, parser)
        if args.command == "fit-fleet":
            return _fit_fleet(args, parser)
        if args.command in SERVICE_COMMANDS:
            return run_service_command(args)
        if args.command in ACCOUNT_COMMANDS:
            return run_account_command(args)
        if args.command in PRIVACY_COMMANDS:
            return run_privacy_command(args)
        if args.command in LIVE_COMMANDS:
            return run_live_command(args)
        if args.command in PLANT_COMMANDS:
            return run_plant_command(args)
    except DpflexError as err:
        print(f"dpflex: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (DatabaseUnreachableError, SchemaOutdatedError) as err:
        print(f"dpflex: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("dpflex: interrupted; nothing written", file=sys.stderr)
        return 130
    parser.error(f"unknown command {args.command}")
    return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
