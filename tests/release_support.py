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
#: the sensitivity of the organisation's default PV source [kW] (runs claim the same)
SENSITIVITY_KW = 3.0
#: the organisation's delta (the default) [-]
DELTA = 1e-6
#: the noise scale of a run at EPSILON [kW]
SCALE_KW = SENSITIVITY_KW / EPSILON
#: what one release of a whole-profile run at EPSILON spends in its 24 hours, by basic
#: composition (the sum of its epsilons)
EPSILON_PER_DAY_BASIC = PROFILE_STEPS * EPSILON


def composed(draws: int, steps: int = PROFILE_STEPS, scale_kw: float = SCALE_KW) -> float:
    """PLD epsilon (at DELTA) of ``draws`` releases of ``steps`` steps each at ``scale_kw``
    on the same instants of a source of SENSITIVITY_KW: what the ledger composes."""
    from dpflex.core.accounting import StepMechanism, composed_epsilon

    mech = StepMechanism(mechanism="laplace", noise_scale_kw=scale_kw,
                         sensitivity_kw=SENSITIVITY_KW)
    return composed_epsilon([(mech, draws * steps)], DELTA)


#: what one release of a whole-profile run at EPSILON spends in its 24 hours (PLD)
EPSILON_PER_DAY = composed(1)


def secret_fleet_csv() -> str:
    fleet = small_fleet(len(SECRET_BUILDINGS))
    return fleet_to_csv(dataclasses.replace(fleet, building_id=SECRET_BUILDINGS))


def default_source_id(client: Any) -> int:
    r = client.get("/api/pv-sources")
    assert r.status_code == 200, r.text
    return int(next(s["id"] for s in r.json() if s["is_default"]))


def set_source_sensitivity(client: Any, kw: float | None, source_id: int | None = None
                           ) -> Any:
    """Set a source's Delta Q (default: the organisation's default source) as its admin."""
    sid = default_source_id(client) if source_id is None else source_id
    r = client.patch(f"/api/pv-sources/{sid}", json={"sensitivity_kw": kw})
    assert r.status_code == 200, r.text
    return r.json()


def upload_inputs(client: Any, profile_text: str | None = None, *,
                  sensitivity_kw: float | None = SENSITIVITY_KW) -> tuple[int, int]:
    """(fleet id, profile id) of a fresh upload; the default source's Delta Q is set to
    ``sensitivity_kw`` first unless that is None."""
    if sensitivity_kw is not None:
        set_source_sensitivity(client, sensitivity_kw)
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
    sensitivity_kw: float | None = SENSITIVITY_KW,
    **extra: Any,
) -> int:
    """A run of the greedy controller that has succeeded (the client's embedded worker
    runs it); ``sensitivity_kw`` None: the source's default."""
    body = run_body(fleet_id, profile_id, **extra)
    body["privacy"] = {
        "mechanism": "laplace",
        "epsilon": epsilon,
        "seed": seed,
    }
    if sensitivity_kw is not None:
        body["privacy"]["sensitivity_kw"] = sensitivity_kw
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
