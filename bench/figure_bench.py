"""Figure benchmark: the profile figure of a very long profile, before and after
the min/max envelope and the per-object cache, side by side in one run.

Stores three profiles of ``--steps`` one-minute steps (572,080 by default: a
profile at the size limit) in one temporary SQLite database, then for each code tree
(``--before-src``, a copy of the code to compare with, e.g. ``git archive main backend
frontend | tar -x -C /tmp/dpflex-main``, and this tree) starts ``dpflex serve`` on that
database and measures:

- ``GET /api/profiles/{id}/figure`` of each profile once (uncached; median of three) and
  the first one again ``--repeats`` times (cached when the tree caches), size of the JSON
  without compression;
- after a restart (empty cache), the three figures requested at once: wall time, the
  server's peak memory (VmHWM) and ``/api/health`` latency sampled every 50 ms meanwhile
  (median and p95).

Prints one JSON document::

    .venv/bin/python -m bench.figure_bench [--steps 572080] [--before-src /tmp/dpflex-main]

Everything it starts is stopped and its temporary folder removed; requests go to
127.0.0.1 only.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import httpx

from bench.accounts import create_admin

REPO = Path(__file__).resolve().parents[1]
TIMEOUT_S = 900.0
PROFILES = 3


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def profile_csv(steps: int) -> bytes:
    """``steps`` one-minute steps: a daily PV and GHI bell, outdoor temperature swinging
    between 20 and 32 °C, a little noise so that no two days are alike."""
    t0 = datetime(2024, 1, 1, tzinfo=UTC)
    lines = ["timestamp,pv_kw,temp_outdoor_c,ghi_w_m2"]
    for k in range(steps):
        hour = (k % 1440) / 60.0
        sun = max(0.0, math.sin(math.pi * (hour - 6.0) / 12.0))
        wiggle = ((k * 7919) % 101) / 100.0
        lines.append(
            f"{(t0 + timedelta(minutes=k)).isoformat()},{300 * sun * (0.8 + 0.2 * wiggle):.3f},"
            f"{26 + 6 * math.sin(math.pi * (hour - 9) / 12):.2f},{900 * sun:.1f}"
        )
    return ("\n".join(lines) + "\n").encode()


def _env(folder: Path, port: int, src: Path | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DPFLEX_")}
    env.update(
        {
            "DPFLEX_DATABASE_URL": f"sqlite:///{folder / 'dpflex.sqlite3'}",
            "DPFLEX_HUEY_SQLITE_PATH": str(folder / "huey.sqlite3"),
            "DPFLEX_FRONTEND_DIR": str((src or REPO) / "frontend"),
            "DPFLEX_HOST": "127.0.0.1",
            "DPFLEX_PORT": str(port),
            "DPFLEX_UPLOAD_LIMIT_MB": "200",
            "DPFLEX_EMBEDDED_WORKER": "false",
            "DPFLEX_REQUEST_TIMEOUT_S": str(TIMEOUT_S),
        }
    )
    if src is not None:
        env["PYTHONPATH"] = str(src / "backend")
    return env


def _command() -> list[str]:
    return [sys.executable, "-m", "dpflex.cli"]


class Server:
    def __init__(self, folder: Path, src: Path | None, key: str) -> None:
        self.port = _free_port()
        self.env = _env(folder, self.port, src)
        self.log = open(folder / "server.log", "ab")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [*_command(), "serve", "--log-level", "warning"],
            env=self.env,
            cwd=folder,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        self.client = httpx.Client(
            base_url=f"http://127.0.0.1:{self.port}",
            timeout=TIMEOUT_S,
            headers={"Authorization": f"Bearer {key}", "accept-encoding": "identity"},
        )
        deadline = time.monotonic() + 300
        while True:
            try:
                if self.client.get("/api/health").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise RuntimeError(
                    "dpflex serve did not start: " + (folder / "server.log").read_text()[-2000:]
                )
            time.sleep(0.2)

    def code(self) -> str:
        out = subprocess.run(
            [sys.executable, "-c", "import dpflex; print(dpflex.__file__)"],
            env=self.env,
            capture_output=True,
            text=True,
            check=True,
        )
        return out.stdout.strip()

    def peak_rss_mb(self) -> float | None:
        try:
            for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    return round(int(line.split()[1]) / 1024, 1)
        except OSError:
            return None
        return None

    def figure(self, profile_id: int) -> tuple[float, int]:
        t0 = time.monotonic()
        r = self.client.get(f"/api/profiles/{profile_id}/figure")
        r.raise_for_status()
        return time.monotonic() - t0, len(r.content)

    def stop(self) -> None:
        self.client.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


def _r(x: float, digits: int = 3) -> float:
    return round(x, digits)


def measure(
    folder: Path, src: Path | None, key: str, ids: list[int], repeats: int
) -> dict[str, Any]:
    server = Server(folder, src, key)
    try:
        out: dict[str, Any] = {"code": server.code()}
        firsts = [server.figure(pid) for pid in ids]
        out["uncached_s"] = {
            "median": _r(statistics.median(t for t, _ in firsts)),
            "all": [_r(t) for t, _ in firsts],
        }
        out["figure_bytes"] = firsts[0][1]
        again = [server.figure(ids[0])[0] for _ in range(repeats)]
        out["repeat_s"] = {"median": _r(statistics.median(again)), "all": [_r(t) for t in again]}
    finally:
        server.stop()
    server = Server(folder, src, key)  # an empty cache
    try:
        idle = []
        for _ in range(20):
            t0 = time.monotonic()
            server.client.get("/api/health")
            idle.append(time.monotonic() - t0)
        health: list[float] = []
        stop = threading.Event()

        def sample() -> None:
            with httpx.Client(base_url=f"http://127.0.0.1:{server.port}", timeout=60) as c:
                while not stop.is_set():
                    t0 = time.monotonic()
                    c.get("/api/health")
                    health.append(time.monotonic() - t0)
                    time.sleep(0.05)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        t0 = time.monotonic()
        with ThreadPoolExecutor(max_workers=len(ids)) as pool:
            list(pool.map(server.figure, ids))
        out["three_at_once_s"] = _r(time.monotonic() - t0)
        stop.set()
        sampler.join()
        ms = sorted(h * 1000 for h in health)
        out["health_ms_during_three"] = {
            "median": _r(statistics.median(ms), 1),
            "p95": _r(ms[min(len(ms) - 1, math.ceil(0.95 * len(ms)) - 1)], 1),
            "n": len(ms),
        }
        out["health_ms_idle_median"] = _r(statistics.median(idle) * 1000, 1)
        out["peak_rss_mb"] = server.peak_rss_mb()
    finally:
        server.stop()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=572_080)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--before-src",
        type=Path,
        default=None,
        help="a copy of the code to compare with (holds backend/, frontend/)",
    )
    args = parser.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="dpflex-figure-bench-"))
    result: dict[str, Any] = {
        "benchmark": "profile figure of a long profile",
        "steps": args.steps,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "load_1min": os.getloadavg()[0],
        },
    }
    try:
        env = _env(folder, 0, None)
        subprocess.run(
            [*_command(), "migrate"], env=env, cwd=folder, check=True, stdout=subprocess.DEVNULL
        )
        _, key = create_admin(_command(), env, cwd=folder)
        data = profile_csv(args.steps)
        result["csv_mb"] = _r(len(data) / 1e6, 1)
        server = Server(folder, None, key)
        try:
            ids = []
            for k in range(PROFILES):
                t0 = time.monotonic()
                r = server.client.post(
                    "/api/profiles",
                    data={"name": f"long {k}"},
                    files={"file": ("long.csv", data, "text/csv")},
                )
                r.raise_for_status()
                ids.append(int(r.json()["id"]))
                result.setdefault("upload_s", []).append(_r(time.monotonic() - t0, 1))
        finally:
            server.stop()
        trees: list[tuple[str, Path | None]] = [("after", None)]
        if args.before_src is not None:
            trees.insert(0, ("before", args.before_src.resolve()))
        for label, src in trees:
            result[label] = measure(folder, src, key, ids, args.repeats)
            print(f"{label}: {json.dumps(result[label])}", file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
