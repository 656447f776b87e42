"""The product's enumerations in one answer, for whoever shows or checks them outside the
backend (``GET /api/meta``: the dashboard's selects and filters). Each is defined once, in
its own core module; this only collects them."""

from __future__ import annotations

from typing import Any

from .accounting import MECHANISMS
from .audit_actions import ACTIONS
from .controllers import CONTROLLERS
from .forecast.spec import DEFAULT_FORECAST, FORECASTERS, REALISTIC_FORECASTERS
from .roles import ROLE_SCOPE, Role, Scope, key_scopes
from .run_lifecycle import ACTIVE_STATUSES, FINAL_STATUSES, RunStatus


def enumerations() -> dict[str, Any]:
    """Every enumeration by name, in its defining order (plain lists and dicts)."""
    return {
        "controllers": list(CONTROLLERS),
        "forecasters": list(FORECASTERS),
        "realistic_forecasters": list(REALISTIC_FORECASTERS),
        "default_forecaster": DEFAULT_FORECAST,
        "mechanisms": list(MECHANISMS),
        "run_statuses": [s.value for s in RunStatus],
        "active_run_statuses": list(ACTIVE_STATUSES),
        "final_run_statuses": list(FINAL_STATUSES),
        "roles": [r.value for r in Role],
        "scopes": [s.value for s in Scope],
        "role_scope": dict(ROLE_SCOPE),
        "key_scopes": {r.value: list(key_scopes(r.value)) for r in Role},
        "audit_actions": list(ACTIONS),
    }
