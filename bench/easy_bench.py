"""``dpflex bench`` easy-step section: steps whose reference lies beyond the fleet's range.

The demo fleet (100 buildings) replicated to 1,000 and 10,000, from noon of the demo's
first day (PV and heat), perfect forecasts, 10-minute steps. Three references: ``below``
(0 kW, far below the envelope's minimum at every step: the answer is the lowest plan the
comfort allows), ``above`` (ten times the fleet's rated power) and ``reachable`` (the
seeded noisy release of the replicated PV, as the scale section). Each is run with the
easy-step path off (``before``: the general search on every step) and on (``after``,
the product's default), side by side in one process: per-step solve time (median, max)
over the first ``steps`` steps (the run goes on ``horizon`` steps more so that every
timed step plans over the full horizon), the steps the edge path decided, the largest
proven gap, and the ratio of the first step's objectives (after / before; both runs start
from the same state, at most 1 / (1 - mip_gap) when both are within the gap).
Run alone with ``python -m bench.easy_bench [--sizes 1000 10000] [--steps K]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.forecast import PerfectForecaster
from dpflex.core.mpc import MiqpController, MiqpSettings
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.profile import Profile
from dpflex.scenarios.demo import demo_scenario

NOON_STEP = 72  # 12:00 of the demo's first day at 10-minute steps
NOISE_SEED = 20180  # as bench.run_bench
RESULTS = Path(__file__).parent / "results" / "easy.json"


def _window(profile: Profile, start: int, steps: int, scale: float) -> Profile:
    sl = slice(start, start + steps)
    return Profile(profile.timestamp[sl], profile.pv_kw[sl] * scale, profile.temp_outdoor_c[sl],
                   profile.ghi_w_m2[sl], profile.t_step_h)


def _stats(values: list[float]) -> dict[str, float]:
    return {"median": float(np.median(values)), "max": float(np.max(values))}


def easy_section(log: Any, sizes: tuple[int, ...] = (1000, 10000),
                 steps: int = 6) -> dict[str, Any]:
    demo = demo_scenario()
    settings = MiqpSettings()
    out: dict[str, Any] = {"steps_timed": steps, "start_step": NOON_STEP}
    for n in sizes:
        reps = n // demo.fleet.size
        fleet = demo.fleet.subset(np.tile(np.arange(demo.fleet.size), reps))
        fleet = dataclasses.replace(fleet, building_id=tuple(f"b{i:05d}" for i in range(n)))
        window = _window(demo.profile, NOON_STEP, steps + settings.horizon_steps, reps)
        k = window.steps
        refs = {
            "below": np.zeros(k),
            "above": np.full(k, 10.0 * float(fleet.hvac_power_kw.sum())),
            "reachable": release_reference_kw(
                PrivacySpec(epsilon=demo.epsilon, sensitivity_kw=demo.sensitivity_kw,
                            seed=NOISE_SEED), window.pv_kw).reference_kw,
        }
        per_size: dict[str, Any] = {}
        for name, ref in refs.items():
            runs: dict[str, Any] = {}
            for label, easy in (("before", False), ("after", True)):
                log(f"easy steps {n} {name} {label}")
                ctrl = MiqpController(dataclasses.replace(settings, easy_steps=easy))
                t0 = time.perf_counter()
                r = simulate_closed_loop(
                    fleet, window, ref, ctrl,
                    forecaster=PerfectForecaster(window.pv_kw, window.temp_outdoor_c,
                                                 window.ghi_w_m2))
                st = r.step_stats[:steps]
                runs[label] = {
                    "solve_time_s": _stats([s.wall_s for s in st]),
                    "steps_edge_path": sum(bool(s.extra.get("easy_step", 0.0)) for s in st),
                    "gap_max": float(np.max([s.gap for s in st])),
                    "objective": [float(s.objective) for s in st],
                    "wall_s": time.perf_counter() - t0,
                    "envelope_min_kw": float(r.envelope_min_kw[0]),
                    "envelope_max_kw": float(r.envelope_max_kw[0]),
                }
            # the first step only: from there on the two runs are in different states
            runs["first_step_objective_after_over_before"] = (
                runs["after"].pop("objective")[0] / runs["before"].pop("objective")[0])
            runs["speedup_median"] = (runs["before"]["solve_time_s"]["median"]
                                      / runs["after"]["solve_time_s"]["median"])
            per_size[name] = runs
        out[str(n)] = per_size
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.easy_bench", description=__doc__)
    p.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    p.add_argument("--steps", type=int, default=6)
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    t0 = time.perf_counter()

    def log(what: str) -> None:
        print(f"[{time.perf_counter() - t0:7.1f} s] {what}", flush=True, file=sys.stderr)

    doc = easy_section(log, tuple(args.sizes), args.steps)
    text = json.dumps(doc, indent=2)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
