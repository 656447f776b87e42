"""The service commands of ``dpflex``: ``serve``, ``worker``, ``migrate``, ``load-demo``.

``dpflex.cli`` adds them to its parser with :func:`add_service_commands` and hands them
to :func:`run_service_command`.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from typing import Any

SERVICE_COMMANDS = ("serve", "worker", "migrate", "load-demo")
EXIT_REFUSED = 2
MIN_SECRET_KEY_CHARS = 32


def add_service_commands(sub: Any) -> None:
    """Add the service subcommands to the ``dpflex`` subparsers ``sub``."""
    serve = sub.add_parser(
        "serve", help="run the REST API (and, unless --no-worker, a worker in-process)",
        description="Serve the API with uvicorn. Settings come from DPFLEX_* environment "
        "variables (see README); the database must be migrated (dpflex migrate).",
    )
    serve.add_argument("--host", help="listen address (DPFLEX_HOST, default 127.0.0.1)")
    serve.add_argument("--port", type=int, help="listen port (DPFLEX_PORT, default 8000)")
    serve.add_argument("--no-worker", action="store_true",
                       help="do not run runs in this process (run `dpflex worker` instead)")
    serve.add_argument("--threads", type=int, help="embedded worker threads "
                       "(DPFLEX_WORKER_THREADS, default 1)")
    serve.add_argument("--log-level", default="info",
                       choices=("critical", "error", "warning", "info", "debug"))
    worker = sub.add_parser(
        "worker", help="run queued runs (several can run on several hosts)",
        description="Consume the run queue (SqliteHuey, or RedisHuey with DPFLEX_REDIS_URL) "
        "and reap runs whose worker died. SIGTERM or SIGINT stops it gracefully: a run in "
        "progress goes back to the queue.",
    )
    worker.add_argument("--threads", type=int, help="worker threads (DPFLEX_WORKER_THREADS)")
    worker.add_argument("--log-level", default="info",
                        choices=("critical", "error", "warning", "info", "debug"))
    migrate = sub.add_parser("migrate", help="create or upgrade the database schema",
                             description="Run the Alembic migrations on DPFLEX_DATABASE_URL.")
    migrate.add_argument("--revision", default="head", help="target revision (default: head)")
    sub.add_parser("load-demo", help="store the demo fleet and profile in the database "
                   "(idempotent) and print their ids",
                   description="The same as POST /api/demo, without a server.")


def _settings(args: argparse.Namespace) -> Any:
    from .config import get_settings

    updates: dict[str, Any] = {}
    if getattr(args, "host", None):
        updates["host"] = args.host
    if getattr(args, "port", None) is not None:
        updates["port"] = args.port
    if getattr(args, "threads", None) is not None:
        if args.threads < 1:
            raise SystemExit("dpflex: error: --threads must be >= 1")
        updates["worker_threads"] = args.threads
    if getattr(args, "no_worker", False):
        updates["embedded_worker"] = False
    return get_settings().model_copy(update=updates)


def _logging(level: str) -> None:
    logging.basicConfig(level=level.upper(),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def serve_refusal(settings: Any) -> str | None:
    """Why ``dpflex serve`` must not start with ``settings`` (None: it may): on any
    address but loopback it needs a ``DPFLEX_SECRET_KEY`` of at least
    :data:`MIN_SECRET_KEY_CHARS` characters."""
    if settings.serves_loopback_only:
        return None
    key = settings.secret_key.get_secret_value() if settings.secret_key is not None else ""
    if len(key) >= MIN_SECRET_KEY_CHARS:
        return None
    what = "is not set" if not key else f"has {len(key)} characters"
    return (f"dpflex: error: serving on {settings.host} (not loopback) needs DPFLEX_SECRET_KEY "
            f"of at least {MIN_SECRET_KEY_CHARS} characters, and it {what}; create one with "
            "`python -c 'import secrets; print(secrets.token_urlsafe(32))'`, or serve on "
            "127.0.0.1")


def first_run_link(settings: Any) -> str | None:
    """On a database without users: the one-time sign-in link of the admin of Local
    (see :func:`dpflex.services.accounts.first_run_link_token`), else None."""
    from .services.accounts import first_run_link_token
    from .storage.database import Database
    from .storage.schema_version import check_current_within

    db = Database.from_settings(settings)
    try:
        check_current_within(db.engine, settings, settings.startup_timeout_s)
        token = first_run_link_token(db, settings)
    finally:
        db.dispose()
    if token is None:
        return None
    host = "127.0.0.1" if settings.host in ("0.0.0.0", "::", "") else settings.host
    if ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{settings.port}/api/session/link/{token}"


BANNER_RULE = "=" * 72


def first_run_banner(link: str, email: str, valid_h: float) -> str:
    """The first-run sign-in link as ``dpflex serve`` prints it: after uvicorn's start-up
    lines, set apart by blank lines and rules so that it is the last thing on screen."""
    return (f"\n\n{BANNER_RULE}\n"
            f"dpflex: no users yet. Sign in as {email} (admin of Local) with this one-time "
            f"link, valid {valid_h:g} h;\nthe dashboard then asks you to set a password:\n\n"
            f"    {link}\n\n{BANNER_RULE}\n")


def _print_first_run_link(settings: Any, server: Any) -> None:
    """On a database without users, print :func:`first_run_banner` once ``server`` (a
    ``uvicorn.Server``) has started, from a daemon thread."""
    link = first_run_link(settings)
    if link is None:
        return
    from .services.accounts import FIRST_ADMIN_EMAIL

    banner = first_run_banner(link, FIRST_ADMIN_EMAIL, settings.signin_link_ttl_h)

    def print_when_started() -> None:
        while not server.started:
            if server.should_exit:
                return
            time.sleep(0.05)
        print(banner, flush=True)

    threading.Thread(target=print_when_started, name="dpflex-first-run-link",
                     daemon=True).start()


def run_service_command(args: argparse.Namespace) -> int:
    settings = _settings(args)
    if args.command == "migrate":
        from .storage.migrate import upgrade

        upgrade(settings, args.revision)
        print(f"dpflex: database at {args.revision}")
        return 0
    if args.command == "load-demo":
        from .services.demo import load_local_demo
        from .storage.database import Database

        db = Database.from_settings(settings)
        try:
            demo = load_local_demo(db)
        finally:
            db.dispose()
        print(json.dumps({"created": demo.created, "fleet_id": demo.fleet.id,
                          "profile_id": demo.profile.id, "privacy": demo.privacy}))
        return 0
    if args.command == "serve":
        refusal = serve_refusal(settings)
        if refusal is not None:
            print(refusal, file=sys.stderr)
            return EXIT_REFUSED
        import uvicorn

        from .api.app import create_app
        from .api.serving import uvicorn_options

        _logging(args.log_level)
        server = uvicorn.Server(uvicorn.Config(
            create_app(settings), host=settings.host, port=settings.port,
            log_level=args.log_level, **uvicorn_options(settings)))
        _print_first_run_link(settings, server)
        server.run()
        return 0
    if args.command == "worker":
        from .storage.database import Database
        from .storage.schema_version import check_current_within
        from .worker.queue import RunQueue
        from .worker.service import WorkerService

        _logging(args.log_level)
        db = Database.from_settings(settings)
        try:
            check_current_within(db.engine, settings, settings.startup_timeout_s)
            queue = RunQueue.from_settings(settings)
            WorkerService(db=db, queue=queue, settings=settings,
                          signal_handlers=True).run_forever()
            queue.close()
        finally:
            db.dispose()
        return 0
    raise AssertionError(f"not a service command: {args.command}")
