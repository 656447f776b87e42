"""Request and response bodies of releases, the privacy ledger and the organisation's
budget."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

PUBLIC_RELEASES_PATH = "/public/releases"
"""Where a release's public page, CSV and JSON are served (``{path}/{token}``)."""


class ReleaseOut(BaseModel):
    """A release as its organisation sees it (the public link's token is not kept, so it
    is shown only in the answer that made it)."""

    id: int
    run_id: int | None = Field(description="None once the run was deleted")
    profile_id: int | None = Field(description="None once the profile was deleted")
    pv_source_id: int = Field(description="the PV source whose ledger it spent on")
    pv_source: str = Field(description="that source's name")
    created_at: datetime
    created_by: str
    revoked_at: datetime | None
    active: bool = Field(description="its public link answers (not revoked)")
    mechanism: str
    steps: int
    t_step_h: float
    start: str
    end: str
    epsilon_per_step: float = Field(
        description="epsilon of one step against the source's sensitivity [-] (Laplace: "
        "sensitivity / noise scale; Gaussian: PLD at delta_per_step)"
    )
    rho_per_step: float = Field(description="zCDP budget of one step [-]")
    delta_per_step: float | None = Field(description="delta of epsilon_per_step (Gaussian)")
    epsilon_per_day_spent: float = Field(
        description="PLD epsilon of this release alone over its fullest 24-hour window [-]")
    new_instants: int = Field(description="instants it spent on; 0: the run's draw was "
                              "released before, so it spent nothing")
    spend: dict[str, Any] = Field(description="its per-instant spend and the fullest 24-hour "
                                  "window of the source's ledger it touched (PLD and basic)")
    privacy: dict[str, Any] = Field(description="the privacy figures its page states")


class ReleaseCreatedOut(ReleaseOut):
    token: str = Field(
        description="the link's capability, shown this once (only its SHA-256 is kept)"
    )
    url: str = Field(description="the public page: anyone with it sees the reference")
    budget: dict[str, Any] = Field(
        description="the source ledger's fullest 24-hour window after this release, against "
        "the budget (worst_window null: it spent nothing)"
    )


class OrganisationPatch(BaseModel):
    model_config = ConfigDict(extra="forbid")
    privacy_budget_epsilon_per_day: float | None = Field(
        default=None,
        description="epsilon (at privacy_delta) per any 24-hour window that the releases "
        "of one PV source may spend together, in (0, 1e6]; null: no releases",
    )
    privacy_delta: float | None = Field(
        default=None,
        description="delta of the budget, in (0, 1e-3]: a window's spends are composed "
        "(PLD) at this delta",
    )


class PrivacyBudgetOut(BaseModel):
    organisation_id: int
    organisation: str
    epsilon_per_day: float | None = Field(
        description="the budget per 24-hour window [-]; None: not set, no releases"
    )
    delta: float
    set: bool
    window_h: float
    explanation: str
    ledgers: list[dict[str, Any]] = Field(
        description="one per PV source with releases: its fullest 24-hour window"
    )


class CompressorDefaultsPatch(BaseModel):
    """The organisation's compressor defaults to change; a field left out is kept, null
    unsets it."""

    model_config = ConfigDict(extra="forbid")
    min_on_minutes: float | None = Field(
        default=None, description="minimum on time of a unit whose fleet row and run give "
        "none [min], 0-240; null: no default (no limit)")
    min_off_minutes: float | None = Field(
        default=None, description="minimum off time of such a unit [min], 0-240; null: no "
        "default")
    max_starts_per_hour: float | None = Field(
        default=None, description="most starts (OFF to ON) of such a unit in any hour "
        "[1/h], in [1, 60]; null: no default (no limit)")


class CompressorDefaultsOut(BaseModel):
    organisation_id: int
    min_on_minutes: float | None = Field(description="[min]; null: none set")
    min_off_minutes: float | None = Field(description="[min]; null: none set")
    max_starts_per_hour: float | None = Field(description="[1/h]; null: none set")
    explanation: str
