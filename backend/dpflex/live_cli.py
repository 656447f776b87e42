"""``dpflex live``: live sessions (docs/live.md) from the command line, as a client of the
REST API (``/api/live``); it never opens the database.

``--url`` (``DPFLEX_URL``, default ``http://127.0.0.1:8000``) names the server, ``--key``
(``DPFLEX_KEY``) an API key (``dpflex keys create``). Every command prints the API's JSON
answer on stdout. A request the server refuses (4xx) or bad options exit 2 with the
server's error on stderr; a server that cannot be reached or fails (5xx) exits 1.

Only the standard library is imported (``urllib``), so the command starts at once.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Any

LIVE_COMMANDS = ("live",)
EXIT_BAD_INPUT = 2
EXIT_UNAVAILABLE = 1
DEFAULT_URL = "http://127.0.0.1:8000"
TIMEOUT_S = 60.0
"""How long a request may take before the command gives up [s]."""


class LiveCliError(Exception):
    """A refusal to report: its message and the exit code."""

    def __init__(self, message: str, code: int) -> None:
        self.code = code
        super().__init__(message)


def add_live_commands(sub: Any) -> None:
    """Add ``live create|list|show|mode|start|stop|delete|telemetry|commands`` to the
    ``dpflex`` subparsers ``sub``."""
    live = sub.add_parser(
        "live", help="live sessions: create, follow, feed and stop them (via the API)",
        description="Live sessions (docs/live.md) through the REST API: --url (DPFLEX_URL, "
        f"default {DEFAULT_URL}) and --key (DPFLEX_KEY) name the server and an API key. "
        "Prints the API's JSON; a refused request exits 2.")
    _add_server_options(live)
    # the same options after the command too (``dpflex live list --url ...``); given
    # there, they win over the ones before it
    server = argparse.ArgumentParser(add_help=False, argument_default=argparse.SUPPRESS)
    _add_server_options(server)
    lsub = live.add_subparsers(dest="live_command", required=True)

    def command(name: str, **kwargs: Any) -> argparse.ArgumentParser:
        parser: argparse.ArgumentParser = lsub.add_parser(name, parents=[server], **kwargs)
        return parser

    create = command("create", help="start a live session on a stored fleet",
                             description="POST /api/live. Without --start-at the session "
                             "starts at the next step boundary.")
    create.add_argument("--fleet-id", type=int, required=True, help="a stored fleet")
    create.add_argument("--pv-source-id", type=int, required=True,
                        help="the PV source whose meter the session reads and releases")
    create.add_argument("--epsilon-per-day", type=float, required=True,
                        help="daily privacy target: epsilon per any 24-hour window")
    create.add_argument("--delta", type=float, help="the daily target's delta, (0, 1e-3]")
    create.add_argument("--seed", type=int,
                        help="reproducible noise: for tests and demos, NOT private")
    create.add_argument("--step-minutes", type=int, help="step length [min], 1-60, "
                        "dividing a day (default 10)")
    create.add_argument("--start-at", help="t_0, ISO 8601 with an offset (aligned to a step)")
    create.add_argument("--steps", type=int, help="planned length K (default one day)")
    create.add_argument("--speed", type=float, help="a simulated clock running this many "
                        "times the wall clock (demos, tests); default the wall clock")
    create.add_argument("--mode", choices=("shadow", "dispatch"), default="shadow",
                        help="shadow: compute and record, send no command (default)")
    create.add_argument("--deadline-s", type=float, help="decision deadline per step [s]")
    create.add_argument("--cutoff-offset-s", type=float,
                        help="cut-off of step k = t_k + this [s] (default 30)")
    create.add_argument("--stale-after-steps", type=int, help="default 2")
    create.add_argument("--offline-after-steps", type=int, help="default 6")
    create.add_argument("--command-ttl-s", type=float,
                        help="a command stays valid this long past its step [s] (default Δ)")
    create.add_argument("--control", help="controller settings as a JSON object, as for "
                        "runs (e.g. '{\"controller\": \"greedy\"}')")

    command("list", help="the organisation's live sessions")
    show = command("show", help="one session (or its status, or its steps)")
    show.add_argument("session_id", type=int)
    what = show.add_mutually_exclusive_group()
    what.add_argument("--status", action="store_true",
                      help="GET /api/live/{id}/status: now, next step, units, budget, alarms")
    what.add_argument("--steps", action="store_true",
                      help="GET /api/live/{id}/steps: every step decided so far")
    mode = command("mode", help="switch between shadow and dispatch")
    mode.add_argument("session_id", type=int)
    mode.add_argument("mode", choices=("shadow", "dispatch"))
    start = command("start", help="start a scheduled session now",
                    description="PATCH /api/live/{id} {\"start\": true}: a session on the "
                    "wall clock whose t_0 is still ahead starts now (t_0 moves to the step "
                    "under way when its cut-off is still ahead, else to the next boundary; "
                    "its noise is drawn again over the new calendar). A session that has "
                    "started is refused (exit 2).")
    start.add_argument("session_id", type=int)
    stop = command("stop", help="stop a session (it decides nothing more)")
    stop.add_argument("session_id", type=int)
    delete = command("delete", help="delete a session and its records (admin)")
    delete.add_argument("session_id", type=int)
    tel = command("telemetry", help="post telemetry: a JSON, meter CSV or building "
                          "CSV file", description="POST /api/live/{id}/telemetry. A .csv "
                          "file is sent as text/csv, anything else as JSON; '-' reads stdin "
                          "(with --format).")
    tel.add_argument("session_id", type=int)
    tel.add_argument("file", help="the file ('-': stdin)")
    tel.add_argument("--format", choices=("json", "csv"),
                     help="the file's format (default: from its suffix)")
    cmds = command("commands", help="the commands published after --since")
    cmds.add_argument("session_id", type=int)
    cmds.add_argument("--since", type=int, default=0,
                      help="the last sequence number seen (default 0: from the start)")
    cmds.add_argument("--limit", type=int, help="at most this many commands")


def _add_server_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--url", help=f"the server (DPFLEX_URL, default {DEFAULT_URL})")
    parser.add_argument("--key", help="an API key (DPFLEX_KEY)")


def _create_body(args: argparse.Namespace) -> dict[str, Any]:
    body: dict[str, Any] = {
        "fleet_id": args.fleet_id, "pv_source_id": args.pv_source_id, "mode": args.mode,
        "privacy": {"epsilon_per_day": args.epsilon_per_day,
                    **({} if args.delta is None else {"delta": args.delta}),
                    **({} if args.seed is None else {"seed": args.seed})}}
    for name in ("step_minutes", "start_at", "steps", "deadline_s", "cutoff_offset_s",
                 "stale_after_steps", "offline_after_steps", "command_ttl_s"):
        value = getattr(args, name)
        if value is not None:
            body[name] = value
    if args.speed is not None:
        body["clock"] = {"speed": args.speed}
    if args.control is not None:
        try:
            control = json.loads(args.control)
        except json.JSONDecodeError as err:
            raise LiveCliError(f"--control: not JSON ({err})", EXIT_BAD_INPUT) from err
        if not isinstance(control, dict):
            raise LiveCliError("--control: must be a JSON object", EXIT_BAD_INPUT)
        body["control"] = control
    return body


def _telemetry(args: argparse.Namespace) -> tuple[bytes, str]:
    """The file's bytes and its content type."""
    fmt = args.format
    if args.file == "-":
        if fmt is None:
            raise LiveCliError("telemetry: reading stdin ('-') needs --format json or csv",
                               EXIT_BAD_INPUT)
        data = sys.stdin.buffer.read()
    else:
        path = Path(args.file)
        try:
            data = path.read_bytes()
        except OSError as err:
            raise LiveCliError(f"telemetry: cannot read {path} ({err.strerror or err})",
                               EXIT_BAD_INPUT) from err
        fmt = fmt or ("csv" if path.suffix.lower() == ".csv" else "json")
    return data, "text/csv" if fmt == "csv" else "application/json"


def _request(args: argparse.Namespace) -> tuple[str, str, bytes | None, str | None]:
    """(method, path, body, content type) of the command."""
    base = "/api/live"
    command = args.live_command
    sid = getattr(args, "session_id", None)
    if command == "create":
        return "POST", base, json.dumps(_create_body(args)).encode(), "application/json"
    if command == "list":
        return "GET", base, None, None
    if command == "show":
        tail = "/status" if args.status else "/steps" if args.steps else ""
        return "GET", f"{base}/{sid}{tail}", None, None
    if command in ("mode", "start", "stop"):
        patch = {"mode": args.mode} if command == "mode" else {command: True}
        return "PATCH", f"{base}/{sid}", json.dumps(patch).encode(), "application/json"
    if command == "delete":
        return "DELETE", f"{base}/{sid}", None, None
    if command == "telemetry":
        data, content_type = _telemetry(args)
        return "POST", f"{base}/{sid}/telemetry", data, content_type
    assert command == "commands"
    query = {"since": args.since, **({} if args.limit is None else {"limit": args.limit})}
    return "GET", f"{base}/{sid}/commands?{urllib.parse.urlencode(query)}", None, None


def _refusal(status: int, raw: bytes) -> str:
    """The server's error body in one line: ``HTTP 422 InvalidParameterError (field
    privacy.delta): ...``."""
    try:
        body = json.loads(raw)
    except ValueError:
        return f"HTTP {status}: {raw.decode('utf-8', 'replace')[:500]}"
    if not isinstance(body, dict):
        return f"HTTP {status}: {body!r}"
    where = [f"{k} {body[k]}" for k in ("field", "file", "row", "column") if body.get(k)
             is not None]
    return (f"HTTP {status} {body.get('error', '')}" + (f" ({', '.join(where)})" if where
                                                        else "") + f": {body.get('detail')}")


def call(url: str, key: str | None, method: str, path: str, body: bytes | None = None,
         content_type: str | None = None) -> Any:
    """One request to the API; its JSON answer (None for 204). Raises
    :class:`LiveCliError` with exit 2 for a 4xx, 1 for a 5xx or an unreachable server."""
    headers = {"accept": "application/json"}
    if key:
        headers["authorization"] = f"Bearer {key}"
    if content_type:
        headers["content-type"] = content_type
    request = urllib.request.Request(url.rstrip("/") + path, data=body, method=method,
                                     headers=headers)
    try:
        with urllib.request.urlopen(request, timeout=TIMEOUT_S) as answer:
            raw = answer.read()
    except urllib.error.HTTPError as err:
        code = EXIT_BAD_INPUT if 400 <= err.code < 500 else EXIT_UNAVAILABLE
        raise LiveCliError(_refusal(err.code, err.read()), code) from None
    except (urllib.error.URLError, OSError) as err:
        reason = getattr(err, "reason", err)
        raise LiveCliError(f"cannot reach {url} ({reason})", EXIT_UNAVAILABLE) from None
    return json.loads(raw) if raw else None


def run_live_command(args: argparse.Namespace) -> int:
    """Run ``dpflex live ...``; the exit code."""
    url = args.url or os.environ.get("DPFLEX_URL") or DEFAULT_URL
    key = args.key or os.environ.get("DPFLEX_KEY")
    try:
        if urllib.parse.urlsplit(url).scheme not in ("http", "https"):
            raise LiveCliError(f"--url: must be an http(s) URL, got {url!r}", EXIT_BAD_INPUT)
        method, path, body, content_type = _request(args)
        answer = call(url, key, method, path, body, content_type)
    except LiveCliError as err:
        print(f"dpflex: error: {err}", file=sys.stderr)
        return err.code
    if answer is None:
        answer = {"deleted": args.session_id} if args.live_command == "delete" else {}
    print(json.dumps(answer, indent=2))
    return 0
