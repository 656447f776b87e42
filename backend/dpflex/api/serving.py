"""How ``dpflex serve`` runs uvicorn: which proxies' forwarded headers it trusts, and an
access log that never writes a secret of a URL.

Forwarded headers (``X-Forwarded-For``, ``X-Forwarded-Proto``) are honoured only from the
addresses in ``DPFLEX_TRUSTED_PROXIES`` (none by default): without the list any client could
name its own address and so escape the per-address sign-in throttle and forge the address
the audit log records. With a proxy listed, uvicorn's proxy-header middleware takes the
client address and the scheme (hence HSTS, see :mod:`dpflex.api.security`) from it.

The access log redacts the capability tokens that travel in paths: a public release's
token (``/public/releases/<token>``, ``.json``, ``.csv``), a live session's public link
(``/public/live/<token>``, ``.json``, ``.csv``, ``/events``) and the one-time sign-in
link's (``/api/session/link/<token>``); the rest of the line is unchanged.
"""

from __future__ import annotations

import copy
import logging
import re
from typing import Any

from dpflex.config import Settings

ACCESS_LOGGER = "uvicorn.access"
REDACTED = "[redacted]"
_TOKEN_PATHS = re.compile(r"(/public/releases/|/public/live/|/api/session/link/)[^/?#\s.]+")


def redact_path(text: str) -> str:
    """``text`` with the token of every release, public live or sign-in-link path replaced
    by :data:`REDACTED` (a ``.json`` / ``.csv`` / ``/events`` suffix and any query are
    kept)."""
    return _TOKEN_PATHS.sub(lambda m: m.group(1) + REDACTED, text)


class RedactTokensFilter(logging.Filter):
    """Rewrites an access-log record's arguments (and message) with :func:`redact_path`."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.args, tuple):
            record.args = tuple(redact_path(a) if isinstance(a, str) else a
                                for a in record.args)
        if isinstance(record.msg, str):
            record.msg = redact_path(record.msg)
        return True


def install_access_log_redaction(logger_name: str = ACCESS_LOGGER) -> None:
    """Add :class:`RedactTokensFilter` to the access logger (once)."""
    logger = logging.getLogger(logger_name)
    if not any(isinstance(f, RedactTokensFilter) for f in logger.filters):
        logger.addFilter(RedactTokensFilter())


def uvicorn_log_config() -> dict[str, Any]:
    """uvicorn's default logging configuration with :class:`RedactTokensFilter` on its
    access logger (``dictConfig`` re-creates the loggers when uvicorn starts)."""
    from uvicorn.config import LOGGING_CONFIG

    config = copy.deepcopy(LOGGING_CONFIG)
    config.setdefault("filters", {})["redact_tokens"] = {"()": RedactTokensFilter}
    config["loggers"][ACCESS_LOGGER]["filters"] = ["redact_tokens"]
    return config


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """The keyword arguments ``dpflex serve`` gives ``uvicorn.run`` besides the app, host,
    port and log level: forwarded headers from :attr:`Settings.trusted_proxies` only, and the
    redacting access log."""
    trusted = list(settings.trusted_proxies)
    return {
        "proxy_headers": bool(trusted),
        # uvicorn's own default (FORWARDED_ALLOW_IPS, else 127.0.0.1) is never used
        "forwarded_allow_ips": trusted,
        "log_config": uvicorn_log_config(),
    }
