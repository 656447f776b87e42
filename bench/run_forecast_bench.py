"""Run only the forecast section of the benchmark: ``python -m bench.run_forecast_bench``
[--baseline-src DIR] [--out FILE]; prints one JSON document and keeps it in
bench/results/forecast.json."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from dpflex.run import software_versions

from .forecast_bench import forecast_section

RESULTS = Path(__file__).parent / "results" / "forecast.json"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.run_forecast_bench", description=__doc__)
    p.add_argument("--baseline-src", help="an older checkout to time side by side")
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    t0 = time.perf_counter()

    def log(what: str) -> None:
        print(f"[{time.perf_counter() - t0:7.1f} s] {what}", flush=True, file=sys.stderr)

    doc = {"versions": software_versions(),
           "forecast": forecast_section(log, baseline_src=args.baseline_src)}
    doc["total_wall_s"] = time.perf_counter() - t0
    text = json.dumps(doc, indent=2, default=float)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
