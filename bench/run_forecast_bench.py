"""Run only the forecast section of the benchmark: ``python -m bench.run_forecast_bench``
[--baseline-src DIR] [--scenario NAME ...] [--forecaster NAME ...] [--out FILE]; prints
one JSON document and keeps it in bench/results/forecast.json. With ``--scenario`` the
named scenarios replace theirs in an existing --out file and the others are kept; each
scenario records the commit it was measured at."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from dpflex.services.run_execution import software_versions

from .forecast_bench import BENCH_FORECASTERS, SCENARIOS, forecast_section

RESULTS = Path(__file__).parent / "results" / "forecast.json"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.run_forecast_bench", description=__doc__)
    p.add_argument("--baseline-src", help="an older checkout to time side by side")
    p.add_argument("--timing-rounds", type=int, default=3,
                   help="interleaved rounds of the side-by-side timing (default 3)")
    p.add_argument("--out", type=Path, default=RESULTS)
    p.add_argument("--scenario", action="append", choices=SCENARIOS,
                   help="run only this scenario (repeatable); others are kept from --out")
    p.add_argument("--forecaster", action="append", choices=BENCH_FORECASTERS,
                   help="run only this forecaster (repeatable; default: all)")
    args = p.parse_args(argv)
    t0 = time.perf_counter()

    def log(what: str) -> None:
        print(f"[{time.perf_counter() - t0:7.1f} s] {what}", flush=True, file=sys.stderr)

    commit = _commit()  # the code this process loaded
    only = tuple(args.scenario or SCENARIOS)
    section = forecast_section(log, baseline_src=args.baseline_src, only=only,
                               forecasters=tuple(args.forecaster or BENCH_FORECASTERS),
                               timing_rounds=args.timing_rounds)
    for entry in section["scenarios"].values():
        entry["measured_at_commit"] = commit
    if args.scenario and args.out.exists():
        kept = json.loads(args.out.read_text())
        old = kept.get("forecast", {})
        merged = dict(old)
        merged["scenarios"] = {**old.get("scenarios", {}), **section["scenarios"]}
        merged.update({k: v for k, v in section.items() if k != "scenarios"})
        for stale in ("baseline_before", "baseline_after", "paper_case_wall_ratio_vs_baseline"):
            merged.pop(stale, None)  # the sequential timing this bench no longer does
        section = merged
    doc = {"versions": software_versions(), "forecast": section}
    doc["total_wall_s"] = time.perf_counter() - t0
    text = json.dumps(doc, indent=2, default=float)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    print(text)
    return 0


def _commit() -> str:
    """The checkout's commit (and "+dirty" with uncommitted changes to the code, results
    aside), or "unknown"."""
    import subprocess

    here = Path(__file__).parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, text=True,
                              capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                "backend", "bench", ":!bench/results"],
                               cwd=here.parent, text=True, capture_output=True,
                               check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty.strip() else "")


if __name__ == "__main__":
    raise SystemExit(main())
