"""Dashboard benchmark: page load time of a 1,000-building run page in real Chromium.

Starts ``dpflex serve`` (embedded worker, fresh temporary SQLite) on loopback, stores a
1,000-building fleet and the paper-length profile (432 ten-minute steps of measured
July data), runs it (greedy controller by default: the page shows the same figures
whichever controller made them, and the greedy one finishes in seconds), then opens
``/runs/{id}`` in Debian's Chromium at 1280x800 and measures, per load, the time from
navigation start until all four charts are drawn (``window.dpflexChartsDrawnAt``, set by
the page after its last ``Plotly.react``), plus DOMContentLoaded. "cold" loads use a
fresh browser context (empty cache, so plotly.min.js is fetched); "warm" loads reload
in the same context. Prints one JSON document::

    .venv/bin/python bench/dashboard_bench.py [--buildings 1000] [--loads 5]

Everything it starts is stopped and its temporary folder removed; requests go to
127.0.0.1 only, bounded in count and time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

from bench.accounts import BENCH_EMAIL, create_admin
from dpflex.core.fleet_gen import generate_fleet
from dpflex.io.fleet_csv import fleet_to_csv
from dpflex.io.profile_csv import profile_to_csv
from dpflex.scenarios.measured import measured_profile

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
VIEWPORT = {"width": 1280, "height": 800}
TIMEOUT_S = 600.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _dpflex() -> list[str]:
    script = Path(sys.executable).with_name("dpflex")
    return [str(script)] if script.exists() else [sys.executable, "-m", "dpflex.cli"]


def _env(folder: Path, port: int) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DPFLEX_")}
    env.update({
        "DPFLEX_DATABASE_URL": f"sqlite:///{folder / 'dpflex.sqlite3'}",
        "DPFLEX_HUEY_SQLITE_PATH": str(folder / "huey.sqlite3"),
        "DPFLEX_FRONTEND_DIR": str(REPO / "frontend"),
        "DPFLEX_HOST": "127.0.0.1", "DPFLEX_PORT": str(port),
        "DPFLEX_UPLOAD_LIMIT_MB": "200",
    })
    return env


def _stats(values: list[float]) -> dict[str, float]:
    return {"median": round(statistics.median(values), 1), "min": round(min(values), 1),
            "max": round(max(values), 1), "n": len(values)}


def _load(page: Any, url: str, *, reload: bool = False) -> dict[str, float]:
    if reload:
        page.reload(wait_until="commit")
    else:
        page.goto(url, wait_until="commit")
    page.wait_for_selector("main[data-charts=drawn]", timeout=120_000)
    timing = page.evaluate("""() => {
        const nav = performance.getEntriesByType("navigation")[0];
        const res = performance.getEntriesByType("resource");
        const end = (part) => Math.max(0, ...res.filter(r => r.name.includes(part))
            .map(r => r.responseEnd));
        return {charts_drawn_ms: window.dpflexChartsDrawnAt,
                plotly_fetched_ms: end("/vendor/plotly.min.js"),
                figures_fetched_ms: end("/figures"),
                dom_content_loaded_ms: nav.domContentLoadedEventEnd,
                traces: [...document.querySelectorAll(".js-plotly-plot")]
                    .reduce((n, el) => n + el.data.length, 0)};
    }""")
    return timing


def main(argv: list[str] | None = None) -> int:  # noqa: C901  a script: one branch per option and per measured page
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--buildings", type=int, default=1000)
    parser.add_argument("--days", type=int, default=3)
    parser.add_argument("--step-min", type=int, default=10)
    parser.add_argument("--controller", choices=("greedy", "miqp"), default="greedy")
    parser.add_argument("--loads", type=int, default=5, help="cold and warm loads each")
    parser.add_argument("--screenshot", type=Path,
                        default=REPO / "test-artifacts" / "dashboard-bench-run-page.png",
                        help="full-page screenshot of the run page (default under the "
                             "git-ignored test-artifacts/)")
    args = parser.parse_args(argv)
    from playwright.sync_api import sync_playwright

    folder = Path(tempfile.mkdtemp(prefix="dpflex-dashboard-bench-"))
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    env = _env(folder, port)
    subprocess.run([*_dpflex(), "migrate"], env=env, cwd=folder, check=True,
                   stdout=subprocess.DEVNULL)
    password, key = create_admin(_dpflex(), env, cwd=folder)
    log = open(folder / "server.log", "wb")  # noqa: SIM115 - closed below
    server = subprocess.Popen([*_dpflex(), "serve", "--log-level", "warning"], env=env,
                              cwd=folder, stdout=log, stderr=subprocess.STDOUT)
    machine = {"cpus": os.cpu_count(), "python": platform.python_version(),
               "platform": platform.platform()}
    result: dict[str, Any] = {"benchmark": "dashboard run page load", "machine": machine}
    try:
        client = httpx.Client(base_url=url, timeout=120,
                              headers={"Authorization": f"Bearer {key}"})
        deadline = time.monotonic() + 60
        while True:
            try:
                if client.get("/api/health").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or server.poll() is not None:
                raise RuntimeError("dpflex serve did not start: "
                                   + (folder / "server.log").read_text()[-2000:])
            time.sleep(0.2)
        fleet = generate_fleet(args.buildings, seed=7)
        profile = measured_profile(days=args.days, t_step_min=args.step_min,
                                   n_buildings=args.buildings, start="07-10").profile
        f = client.post("/api/fleets", data={"name": f"{args.buildings} homes"},
                        files={"file": ("fleet.csv", fleet_to_csv(fleet), "text/csv")})
        p = client.post("/api/profiles", data={"name": "July 10-12"},
                        files={"file": ("profile.csv", profile_to_csv(profile), "text/csv")})
        f.raise_for_status()
        p.raise_for_status()
        t0 = time.perf_counter()
        run = client.post("/api/runs", json={
            "fleet_id": f.json()["id"], "profile_id": p.json()["id"],
            "privacy": {"mechanism": "laplace", "epsilon": 0.1,
                        "sensitivity_kw": 3.0},
            "control": {"controller": args.controller}}).json()
        deadline = time.monotonic() + TIMEOUT_S
        while True:
            body = client.get(f"/api/runs/{run['id']}").json()
            if body["status"] not in ("queued", "running"):
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"run {run['id']} still {body['status']}")
            time.sleep(0.5)
        if body["status"] != "succeeded":
            raise RuntimeError(f"run {run['id']} {body['status']}: {body['error']}")
        result["run"] = {"id": run["id"], "buildings": args.buildings,
                         "steps": body["progress"]["steps"], "controller": args.controller,
                         "run_wall_s": round(time.perf_counter() - t0, 2)}
        api_ms = []
        size = 0
        for _ in range(args.loads):
            t = time.perf_counter()
            r = client.get(f"/api/runs/{run['id']}/figures",
                           headers={"accept-encoding": "identity"})
            api_ms.append(1000 * (time.perf_counter() - t))
            size = len(r.content)
        result["figures_api"] = {"ms": _stats(api_ms), "json_bytes": size}
        page_url = f"{url}/runs/{run['id']}"
        cold: list[dict[str, float]] = []
        warm: list[dict[str, float]] = []
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            for _ in range(args.loads):
                context = browser.new_context(viewport=VIEWPORT)
                signed_in = httpx.post(f"{url}/api/session", timeout=60,
                                       json={"email": BENCH_EMAIL, "password": password})
                signed_in.raise_for_status()
                context.add_cookies([{"name": "dpflex_session", "url": url, "httpOnly": True,
                                      "value": signed_in.cookies["dpflex_session"]}])
                page = context.new_page()
                cold.append(_load(page, page_url))
                warm.append(_load(page, page_url, reload=True))
                if args.screenshot and len(warm) == args.loads:
                    args.screenshot.parent.mkdir(parents=True, exist_ok=True)
                    page.screenshot(path=str(args.screenshot), full_page=True)
                    result["screenshot"] = str(args.screenshot)
                context.close()
            browser.close()
        result["page_load_ms"] = {
            "cold_cache_charts_drawn": _stats([c["charts_drawn_ms"] for c in cold]),
            "warm_cache_charts_drawn": _stats([w["charts_drawn_ms"] for w in warm]),
            "cold_cache_dom_content_loaded": _stats([c["dom_content_loaded_ms"] for c in cold]),
            "cold_cache_plotly_fetched": _stats([c["plotly_fetched_ms"] for c in cold]),
            "cold_cache_figures_fetched": _stats([c["figures_fetched_ms"] for c in cold]),
            "warm_cache_figures_fetched": _stats([w["figures_fetched_ms"] for w in warm]),
            "traces_drawn": cold[0]["traces"],
        }
        client.close()
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
        log.close()
        shutil.rmtree(folder, ignore_errors=True)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
