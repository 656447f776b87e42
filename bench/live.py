"""``dpflex bench live``: how fast a live session decides (docs/live.md), measured end to end
on this machine. Not a test: a measurement, written to bench/results/live.json.

For each fleet size: a real ``dpflex serve`` (embedded worker and live ticker) on a fresh
database, a generated fleet and a measured July profile uploaded through the API, a live
session in dispatch mode on a simulated clock (default 60x, a day), and a real
``dpflex plant`` process posting telemetry and applying the commands. Reported:

- decision latency: from the step's cut-off to its commands being available, as the plant
  heard them (the first poll, every 0.05 s, that returned the step's commands, minus the
  wall instant of the cut-off), median and p95; it holds the live ticker's period (<= 1 s),
  reading the inputs, the decision and its one transaction; and the decision alone as the
  worker timed it (``solve_wall_s``);
- the share of steps whose MIQP met the deadline, the paths that decided them, missed
  steps;
- ingestion throughput: building readings per second of the plant's telemetry posts (one
  post per step holds every building's reading).

Each size also records its own run (``run``: the settings it ran with, when, and the
machine's 1-minute load average sampled every 15 s while it ran: other processes share
the cores). ``--merge`` keeps the sizes already in ``--out`` that this run does not
measure (a size measured again replaces its entry, which moves to ``replaced``), so sizes
measured in separate runs live in one file; ``--merge-from FILE`` merges the sizes of an
earlier run's file into ``--out`` without measuring.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np

RESULTS = Path(__file__).parent / "results" / "live.json"
EMAIL = "bench@example.org"


def _dpflex() -> list[str]:
    script = Path(sys.executable).with_name("dpflex")
    return [str(script)] if script.exists() else [sys.executable, "-m", "dpflex.cli"]


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _pct(values: list[float], q: float) -> float | None:
    arr = np.array([v for v in values if v is not None and np.isfinite(v)])
    return float(np.percentile(arr, q)) if arr.size else None


class BenchServer:
    """``dpflex serve`` on a fresh SQLite database in ``folder`` (or the PostgreSQL of
    ``database_url``), with a user of scope operate and its key."""

    def __init__(self, folder: Path, database_url: str | None = None) -> None:
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {k: v for k, v in os.environ.items() if not k.startswith("DPFLEX_")}
        env.update({
            "DPFLEX_DATABASE_URL": database_url or f"sqlite:///{folder / 'dpflex.sqlite3'}",
            "DPFLEX_HUEY_SQLITE_PATH": str(folder / "huey.sqlite3"),
            "DPFLEX_HOST": "127.0.0.1", "DPFLEX_PORT": str(self.port),
        })
        self.env = env
        subprocess.run([*_dpflex(), "migrate"], env=env, check=True, capture_output=True)
        subprocess.run([*_dpflex(), "users", "create", "--org", "Bench", "--email", EMAIL,
                        "--role", "operator", "--password-stdin"], env=env, check=True,
                       capture_output=True, input="a long enough bench password\n", text=True)
        made = subprocess.run([*_dpflex(), "keys", "create", "--email", EMAIL, "--scope",
                               "operate"], env=env, check=True, capture_output=True, text=True)
        self.key = made.stdout.strip().splitlines()[-1]
        self.log = open(folder / "server.log", "wb")  # noqa: SIM115 - closed in stop()
        self.process = subprocess.Popen([*_dpflex(), "serve", "--log-level", "warning"],
                                        env=env, stdout=self.log, stderr=subprocess.STDOUT)
        self.client = httpx.Client(base_url=self.url, timeout=120,
                                   headers={"Authorization": f"Bearer {self.key}"})
        deadline = time.monotonic() + 300
        while True:
            try:
                if self.client.get("/api/health").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"dpflex serve did not start (see {folder / 'server.log'})")
            time.sleep(0.1)

    def dpflex(self, *argv: str) -> None:
        """Run a ``dpflex`` command on the server's database."""
        subprocess.run([*_dpflex(), *argv], env=self.env, check=True, capture_output=True)

    def stop(self) -> None:
        self.client.close()
        self.process.terminate()
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.process.kill()
        self.log.close()


def _inputs(n: int, step_minutes: int, days: int, folder: Path) -> tuple[Path, Path]:
    from dpflex.core.fleet_gen import generate_fleet
    from dpflex.io.fleet_csv import fleet_to_csv
    from dpflex.io.profile_csv import profile_to_csv
    from dpflex.scenarios.measured import measured_profile

    fleet = folder / "fleet.csv"
    profile = folder / "profile.csv"
    fleet.write_text(fleet_to_csv(generate_fleet(n, seed=11)), encoding="utf-8")
    mp = measured_profile(days=days, t_step_min=step_minutes, n_buildings=n, start="07-11")
    profile.write_text(profile_to_csv(mp.profile), encoding="utf-8")
    return fleet, profile


class LoadSampler:
    """The machine's 1-minute load average every ``every_s`` while running (a thread)."""

    def __init__(self, every_s: float = 15.0) -> None:
        self.every_s = every_s
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while True:
            self.samples.append(os.getloadavg()[0])
            if self._stop.wait(self.every_s):
                return

    def __enter__(self) -> LoadSampler:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join()
        self.samples.append(os.getloadavg()[0])

    def summary(self) -> dict[str, Any]:
        return {"median": _pct(self.samples, 50), "max": max(self.samples, default=None),
                "min": min(self.samples, default=None), "n": len(self.samples),
                "every_s": self.every_s}


def run_settings(args: argparse.Namespace) -> dict[str, Any]:
    """What a run measured with (its JSON form)."""
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
            if k not in ("keep", "database_url", "merge", "merge_from")}


def measure(n: int, args: argparse.Namespace, log: Any) -> dict[str, Any]:
    """One size's figures, with its run (settings, when, the load while it ran)."""
    started = datetime.now(UTC)
    t0 = time.perf_counter()
    with LoadSampler() as load:
        entry = measure_size(n, args, log)
    entry["run"] = {"settings": {**run_settings(args), "sizes": [n]},
                    "started_at": started.isoformat(), "wall_s": time.perf_counter() - t0,
                    "database": "postgresql" if args.database_url else "sqlite",
                    "load_1min": load.summary()}
    return entry


def merged(into: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """``into`` with the sizes of ``new``: a size in both takes ``new``'s entry and the old
    one moves to ``replaced``; an entry without its own ``run`` gets its file's settings
    (the format before sizes kept their runs)."""
    out = {**into, "sizes": dict(into.get("sizes", {})),
           "replaced": list(into.get("replaced", []))}
    out.pop("total_wall_s", None)  # each size's run has its own wall_s
    for doc in (into, new):
        for entry in doc.get("sizes", {}).values():
            entry.setdefault("run", {"settings": doc.get("settings"),
                                     "database": doc.get("database"),
                                     "wall_s_of_the_whole_run": doc.get("total_wall_s")})
    for size, entry in new.get("sizes", {}).items():
        if size in out["sizes"]:
            out["replaced"].append(out["sizes"][size])
        out["sizes"][size] = entry
    out["sizes"] = dict(sorted(out["sizes"].items(), key=lambda kv: int(kv[0])))
    out["machine"] = new.get("machine", into.get("machine"))
    out["settings"] = new.get("settings", into.get("settings"))
    if not out["replaced"]:
        del out["replaced"]
    out["note"] = ("each size comes from its own run (sizes.N.run: its settings, start and "
                   "the machine's 1-minute load average while it ran, other processes "
                   "sharing the cores); settings is the latest run's; replaced holds "
                   "entries measured again since")
    return out


def measure_size(n: int, args: argparse.Namespace, log: Any) -> dict[str, Any]:
    folder = Path(tempfile.mkdtemp(prefix=f"dpflex-bench-live-{n}-"))
    server = BenchServer(folder, args.database_url)
    try:
        c = server.client
        fleet_csv, profile_csv = _inputs(n, args.step_minutes, max(1, -(-args.hours // 24)),
                                          folder)
        fleet = c.post("/api/fleets", data={"name": f"bench {n}"},
                       files={"file": ("fleet.csv", fleet_csv.read_bytes(), "text/csv")})
        fleet.raise_for_status()
        profile = c.post("/api/profiles", data={"name": f"bench {n}"},
                         files={"file": ("profile.csv", profile_csv.read_bytes(), "text/csv")})
        profile.raise_for_status()
        source = next(x for x in c.get("/api/pv-sources").json()
                      if x["id"] == profile.json()["pv_source_id"])
        server.dpflex("orgs", "set-budget", "--org", "Bench", "--epsilon-per-day", "1000",
                      "--delta", "1e-5")
        server.dpflex("sources", "set", "--org", "Bench", "--name", source["name"],
                      "--sensitivity-kw", "3")
        steps = int(args.hours * 60 // args.step_minutes)
        body = {
            "fleet_id": fleet.json()["id"], "pv_source_id": profile.json()["pv_source_id"],
            "mode": "dispatch", "privacy": {"epsilon_per_day": 10.0, "delta": 1e-5, "seed": 3},
            "step_minutes": args.step_minutes, "start_at": profile.json()["start"],
            "steps": steps, "clock": {"speed": args.speed}, "deadline_s": args.deadline_s,
            "cutoff_offset_s": args.cutoff_offset_s, "control": {"controller": args.controller},
        }
        env = {**server.env, "DPFLEX_PLANT_KEY": server.key}
        plant_log = folder / "plant.jsonl"
        # the plant starts first and waits for the first session of the fresh database, so its
        # first readings are on time whatever Python's start-up takes
        with plant_log.open("wb") as out:
            plant = subprocess.Popen(
                [*_dpflex(), "plant", "--url", server.url, "--session", "1", "--fleet",
                 str(fleet_csv), "--profile", str(profile_csv), "--poll-s", "0.05",
                 "--wait-s", "600"], env=env, stdout=out, stderr=subprocess.PIPE, text=True)
            while b"waiting" not in plant_log.read_bytes():
                if plant.poll() is not None:
                    raise RuntimeError(f"dpflex plant exited {plant.returncode}")
                time.sleep(0.1)
            made = c.post("/api/live", json=body)
            if made.status_code >= 300:
                plant.kill()
                raise RuntimeError(f"POST /api/live: {made.status_code} {made.text}")
            sid = made.json()["id"]
            log(f"{n} buildings: session {sid}, {steps} steps at {args.speed:g}x "
                f"(~{steps * args.step_minutes * 60 / args.speed / 60:.1f} min wall)")
            _, stderr = plant.communicate()
        if plant.returncode != 0:
            raise RuntimeError(f"dpflex plant exited {plant.returncode}: {stderr[-2000:]}")
        records = [json.loads(line) for line in plant_log.read_text().splitlines() if line]
        step_rows = c.get(f"/api/live/{sid}/steps").json()
        return summarise(n, steps, args, records, step_rows)
    finally:
        server.stop()
        if not args.keep:
            shutil.rmtree(folder, ignore_errors=True)


def _rows(step_rows: Any) -> list[dict[str, Any]]:
    return list(step_rows["steps"] if isinstance(step_rows, dict) else step_rows)


def summarise(n: int, steps: int, args: argparse.Namespace, records: list[dict[str, Any]],
              step_rows: Any) -> dict[str, Any]:
    rows = _rows(step_rows)
    decided = [r for r in rows if r.get("status") == "decided"]
    solve = [float(r["solve_wall_s"]) for r in decided if r.get("solve_wall_s") is not None]
    plant_steps = [r for r in records if "step" in r]
    heard = [r["heard_after_cutoff_s"] for r in plant_steps
             if r.get("heard_after_cutoff_s") is not None]
    end = next((r for r in records if r.get("event") == "end"), {})
    telemetry = end.get("telemetry", {})
    paths: dict[str, int] = {}
    for r in decided:
        paths[str(r.get("decided_by"))] = paths.get(str(r.get("decided_by")), 0) + 1
    met = [r for r in decided if r.get("deadline_met") is not None]
    post_s = float(telemetry.get("post_wall_s") or 0.0)
    return {
        "buildings": n, "steps_planned": steps, "steps_recorded": len(rows),
        "steps_decided": len(decided),
        "steps_missed": sum(1 for r in rows if r.get("status") == "missed"),
        "decided_by": paths,
        "deadline_met_share": (sum(1 for r in met if r["deadline_met"]) / len(met)
                               if met else None),
        "decision_wall_s": {"median": _pct(solve, 50), "p95": _pct(solve, 95),
                            "max": max(solve, default=None), "n": len(solve)},
        "latency_cutoff_to_commands_heard_s": {"median": _pct(heard, 50), "p95": _pct(heard, 95),
                                               "max": max(heard, default=None),
                                               "n": len(heard)},
        "steps_commanded_fully": sum(1 for r in plant_steps if r.get("thermostat") == 0),
        "ingestion": {"posts": telemetry.get("posts"), "readings": telemetry.get("readings"),
                      "post_wall_s": post_s,
                      "readings_per_s": (telemetry.get("readings", 0) / post_s) if post_s else None,
                      "refused": telemetry.get("refused"), "late": telemetry.get("late")},
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="dpflex bench live", description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[100, 1000])
    p.add_argument("--hours", type=int, default=24, help="simulated hours per size")
    p.add_argument("--speed", type=float, default=60.0)
    p.add_argument("--step-minutes", type=int, default=10)
    p.add_argument("--deadline-s", type=float, default=5.0,
                   help="the sessions' decision deadline [s, wall]")
    p.add_argument("--cutoff-offset-s", type=float, default=30.0,
                   help="cut-off after each step boundary [s, session time]")
    p.add_argument("--controller", default="miqp")
    p.add_argument("--database-url", help="PostgreSQL URL (default: a fresh SQLite file)")
    p.add_argument("--keep", action="store_true", help="keep the temporary folders")
    p.add_argument("--out", type=Path, default=RESULTS)
    p.add_argument("--merge", action="store_true",
                   help="keep the sizes already in --out that this run does not measure")
    p.add_argument("--merge-from", type=Path, metavar="FILE",
                   help="measure nothing: merge the sizes of FILE (an earlier run's) into "
                        "--out")
    args = p.parse_args(argv)
    t0 = time.perf_counter()

    def log(what: str) -> None:
        print(f"[{time.perf_counter() - t0:7.1f} s] {what}", flush=True, file=sys.stderr)

    before = (json.loads(args.out.read_text()) if (args.merge or args.merge_from)
              and args.out.exists() else {})
    if args.merge_from is not None:
        doc = merged(before, json.loads(args.merge_from.read_text()))
    else:
        doc = {
            "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
            "settings": run_settings(args),
            "database": "postgresql" if args.database_url else "sqlite",
            "sizes": {},
        }
        for n in args.sizes:
            doc["sizes"][str(n)] = measure(n, args, log)
            log(f"{n} buildings: {json.dumps(doc['sizes'][str(n)])}")
        doc["total_wall_s"] = time.perf_counter() - t0
        if args.merge:
            doc = merged(before, doc)
    text = json.dumps(doc, indent=2, default=float)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
