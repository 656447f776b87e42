"""Helpers of the release tests: a fleet with recognisable building ids, a succeeded run
(unseeded unless asked) on a profile, and the organisation's budget."""

from __future__ import annotations

import dataclasses
from typing import Any

from dpflex.io.fleet_csv import fleet_to_csv
from service_support import (
    profile_csv,
    run_body,
    small_fleet,
    upload_fleet,
    upload_profile,
    wait_for_status,
)

#: building ids that must never appear in a public answer
SECRET_BUILDINGS = tuple(f"secret-house-{k:02d}" for k in range(4))
FLEET_NAME = "Confidential fleet name"
PROFILE_NAME = "Confidential profile name"
PRIVATE_NAMES = (
    "pv_kw",
    "noise_kw",
    "fleet_power_kw",
    "envelope",
    "tracking_error",
    "building",
    "hvac",
    "temp_indoor",
    "thermal",
    "run_id",
    "profile_id",
    "fleet",
    FLEET_NAME,
    PROFILE_NAME,
    *SECRET_BUILDINGS,
)
"""Column names, field names and names a public answer must not contain."""

#: a 24-step profile (one day of hourly steps)
PROFILE_STEPS = 24
EPSILON = 0.5
#: what one release of a whole-profile run at EPSILON spends in its 24 hours
EPSILON_PER_DAY = PROFILE_STEPS * EPSILON


def secret_fleet_csv() -> str:
    fleet = small_fleet(len(SECRET_BUILDINGS))
    return fleet_to_csv(dataclasses.replace(fleet, building_id=SECRET_BUILDINGS))


def upload_inputs(client: Any, profile_text: str | None = None) -> tuple[int, int]:
    """(fleet id, profile id) of a fresh upload."""
    fleet = upload_fleet(client, secret_fleet_csv(), name=FLEET_NAME)
    assert fleet.status_code == 201, fleet.text
    profile = upload_profile(client, profile_text or profile_csv(4), name=PROFILE_NAME)
    assert profile.status_code == 201, profile.text
    return int(fleet.json()["id"]), int(profile.json()["id"])


def succeeded_run(
    client: Any,
    fleet_id: int,
    profile_id: int,
    *,
    seed: int | None = None,
    epsilon: float = EPSILON,
    **extra: Any,
) -> int:
    """A run of the greedy controller that has succeeded (the client's embedded worker
    runs it)."""
    body = run_body(fleet_id, profile_id, **extra)
    body["privacy"] = {
        "mechanism": "laplace",
        "epsilon": epsilon,
        "sensitivity_kw": 3.0,
        "seed": seed,
    }
    r = client.post("/api/runs", json=body)
    assert r.status_code == 202, r.text
    run_id = int(r.json()["id"])
    done = wait_for_status(client, run_id)
    assert done["status"] == "succeeded", done
    return run_id


def set_budget(client: Any, epsilon_per_day: float | None, **extra: Any) -> Any:
    r = client.patch(
        "/api/organisation", json={"privacy_budget_epsilon_per_day": epsilon_per_day, **extra}
    )
    assert r.status_code == 200, r.text
    return r.json()
