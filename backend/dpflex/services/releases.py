"""Releases of a run's reference and the organisation's privacy budget (docs/privacy.md).

A release publishes a succeeded, unseeded run's ``reference_kw`` (and its timestamps)
behind a link whose token is the capability. It spends epsilon on every step it covers,
on the ledger of its profile's data (keyed by :func:`dpflex.core.ledger.data_fingerprint`,
so a re-upload of the same data shares it). The check against the organisation's budget
per 24-hour window and the spend are one write transaction with the organisation's row
locked (:func:`dpflex.storage.releases.lock_organisation`): concurrent releases are
checked one after the other, each seeing the spends of those before it.

The API's release, organisation and privacy routers call these services with plain
values (the organisation id, an :class:`~dpflex.services.audit.Actor`, the base URL the
public link is made of); so does ``dpflex orgs set-budget``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy.orm import Session

from dpflex.core.budget_figures import epsilon_left
from dpflex.core.errors import (
    ConflictError,
    InvalidParameterError,
    NotFoundError,
    PrivacyBudgetNotSetError,
    PrivacyParameterError,
)
from dpflex.core.ledger import (
    LedgerWindows,
    ReleaseSteps,
    StepSpend,
    WindowSpend,
    check_release,
    data_fingerprint,
    ledger_windows,
    step_spend,
    worst_window,
)
from dpflex.core.privacy import PrivacySpec, privacy_accounting
from dpflex.core.realised_noise import RealisedNoiseAudit, realised_noise_audit
from dpflex.storage import profiles as profile_repo
from dpflex.storage import releases as release_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import OrganisationRow, ReleaseRow, RunRow, RunStatus

from .audit import Actor, record
from .tokens import new_token, token_hash

PUBLIC_PREFIX = "/public/releases"

MAX_EPSILON_PER_DAY = 1e6
"""Largest budget per 24-hour window an admin may set [-]."""

BUDGET_EXPLANATION = (
    "The privacy budget is the most epsilon that all releases of one profile's data may "
    "spend together in any 24-hour window (releases of the same data compose: their "
    "epsilons add up on the steps they share; a re-upload of the same data shares its "
    "budget). Until it is set nothing can be released. To choose it: one release spends "
    "its epsilon per step times the steps it has in 24 hours (for example 144 ten-minute "
    "steps at epsilon 0.1 per step spend 14.4 per day), so the budget is that figure times "
    "the number of releases of the same days you want to allow. Smaller is stronger: over "
    "24 hours an observer's odds about one household's contribution change by at most "
    "e^budget. Revoking a release ends its link but not its spend: what was published "
    "cannot be taken back."
)


def check_budget_values(epsilon_per_day: float | None, delta: float) -> None:
    """Raise PrivacyParameterError unless the budget is None or finite in (0, 1e6] and
    delta in (0, 1)."""
    if epsilon_per_day is not None and not (
        math.isfinite(epsilon_per_day) and 0 < epsilon_per_day <= MAX_EPSILON_PER_DAY
    ):
        raise PrivacyParameterError(
            "privacy_budget_epsilon_per_day",
            f"must be a finite number in (0, {MAX_EPSILON_PER_DAY:g}], got {epsilon_per_day!r}",
        )
    if not (math.isfinite(delta) and 0 < delta < 1):
        raise PrivacyParameterError(
            "privacy_delta", f"must lie strictly between 0 and 1, got {delta!r}"
        )


def budget_out(org: OrganisationRow) -> dict[str, Any]:
    cap = org.privacy_budget_epsilon_per_day
    return {
        "epsilon_per_day": cap,
        "delta": float(org.privacy_delta),
        "set": cap is not None,
        "window_h": 24.0,
        "explanation": BUDGET_EXPLANATION,
    }


def set_budget(
    db: Database,
    organisation_id: int,
    *,
    epsilon_per_day: float | None,
    delta: float | None = None,
    actor: Actor,
) -> OrganisationRow:
    """Set the organisation's budget (and delta, when given); audited as
    ``budget_changed`` by ``actor``."""
    with db.write() as session:
        org = release_repo.lock_organisation(session=session, organisation_id=organisation_id)
        if org is None:
            raise NotFoundError("organisation", organisation_id)
        new_delta = float(org.privacy_delta) if delta is None else float(delta)
        check_budget_values(epsilon_per_day, new_delta)
        detail = {
            "epsilon_per_day_before": org.privacy_budget_epsilon_per_day,
            "epsilon_per_day": epsilon_per_day,
            "delta_before": float(org.privacy_delta),
            "delta": new_delta,
        }
        release_repo.set_budget(
            session=session,
            organisation_id=organisation_id,
            epsilon_per_day=epsilon_per_day,
            delta=new_delta,
        )
        record(session, actor, "budget_changed", f"organisation {org.id}", detail)
        session.refresh(org)
        return org


def _utc_iso(t: datetime) -> str:
    return t.astimezone(UTC).isoformat()


def steps_of(row: ReleaseRow) -> ReleaseSteps:
    """What a stored release spends, for the ledger functions."""
    return ReleaseSteps(
        step_starts=[datetime.fromisoformat(s) for s in row.step_starts],
        epsilon_per_step=float(row.epsilon_per_step),
        delta_per_step=float(row.delta_per_step or 0.0),
    )


def spec_of_run(run: RunRow) -> PrivacySpec:
    p = run.privacy
    return PrivacySpec(
        mechanism=str(p.get("mechanism", "laplace")),
        epsilon=float(p["epsilon"]),
        sensitivity_kw=float(p["sensitivity_kw"]),
        delta=p.get("delta"),
    )


def unreleasable_reason(run: RunRow) -> str | None:
    """Why this run cannot be released (None: it can, budget permitting)."""
    if run.status != RunStatus.SUCCEEDED.value:
        return f"run {run.id} is {run.status}: only a succeeded run can be released"
    seed = run.privacy.get("seed")
    if seed is not None or run.privacy.get("seeded"):
        return (
            f"run {run.id} drew its noise with seed {seed} (reproducible numpy noise): a "
            "seeded run is not private, so it cannot be released"
        )
    if run.profile_id is None:
        return (
            f"run {run.id}'s profile was deleted: the privacy ledger follows the "
            "profile's data, so it cannot be released"
        )
    return None


@dataclass(frozen=True)
class ReleaseInput:
    """What a release of one run would publish and spend."""

    run: RunRow
    fingerprint: str
    timestamps: list[str]
    reference_kw: list[float]
    steps: ReleaseSteps
    spec: PrivacySpec
    t_step_h: float


def release_input(session: Session, run_id: int, organisation_id: int) -> ReleaseInput:
    """The release of the organisation's run (404 / 409 naming why it cannot be made)."""
    run = run_repo.get_run(session=session, run_id=run_id, organisation_id=organisation_id)
    if run is None:
        raise NotFoundError("run", run_id)
    reason = unreleasable_reason(run)
    if reason is not None:
        raise ConflictError(reason)
    return release_input_unchecked(session, run)


def _spend(inp: ReleaseInput, delta: float) -> tuple[StepSpend, ReleaseSteps]:
    spend = step_spend(inp.spec, delta)
    return spend, ReleaseSteps(
        step_starts=inp.steps.step_starts,
        epsilon_per_step=spend.epsilon_per_step,
        delta_per_step=spend.delta_per_step or 0.0,
    )


def spend_out(spend: StepSpend, steps: ReleaseSteps) -> dict[str, Any]:
    return {
        "mechanism": spend.mechanism,
        "epsilon_per_step": spend.epsilon_per_step,
        "rho_per_step": spend.rho_per_step,
        "delta_per_step": spend.delta_per_step,
        "steps": len(steps.step_starts),
        "epsilon_per_day": ledger_windows([steps]).epsilon_max,
    }


def _budget_body(org: OrganisationRow, window: WindowSpend) -> dict[str, Any]:
    return {
        "epsilon_per_day_cap": org.privacy_budget_epsilon_per_day,
        "delta": float(org.privacy_delta),
        "window_h": 24.0,
        "worst_window": window.as_dict(),
        "epsilon_remaining_after": window.epsilon_remaining_after,
        "fits": window.fits,
    }


def preview_steps(
    session: Session,
    organisation_id: int,
    fingerprint: str,
    spec: PrivacySpec,
    step_starts: list[datetime],
) -> dict[str, Any]:
    """What releasing these steps of this data would spend and leave (nothing is
    written)."""
    org = session.get(OrganisationRow, organisation_id)
    assert org is not None
    spend = step_spend(spec, float(org.privacy_delta))
    steps = ReleaseSteps(
        step_starts=step_starts,
        epsilon_per_step=spend.epsilon_per_step,
        delta_per_step=spend.delta_per_step or 0.0,
    )
    ledger = release_repo.find_ledger(
        session=session, organisation_id=organisation_id, data_fingerprint=fingerprint
    )
    existing = (
        []
        if ledger is None
        else [
            steps_of(r) for r in release_repo.ledger_releases(session=session, ledger_id=ledger.id)
        ]
    )
    window = worst_window(existing, steps, org.privacy_budget_epsilon_per_day)
    return {
        "spend": spend_out(spend, steps),
        "budget": _budget_body(org, window),
        "releases_on_ledger": len(existing),
    }


def preview_run(db: Database, run_id: int, organisation_id: int) -> dict[str, Any]:
    with db.read() as session:
        run = run_repo.get_run(session=session, run_id=run_id, organisation_id=organisation_id)
        if run is None:
            raise NotFoundError("run", run_id)
        reason = unreleasable_reason(run)
        org = session.get(OrganisationRow, organisation_id)
        assert org is not None
        if reason is None and org.privacy_budget_epsilon_per_day is None:
            reason = (
                "no privacy budget is set for your organisation: nothing can be "
                "released until an admin sets one"
            )
        body: dict[str, Any] = {
            "run_id": run_id,
            "releasable": False,
            "reason": reason,
            "spend": None,
            "budget": budget_out(org),
        }
        if run.status != RunStatus.SUCCEEDED.value or run.profile_id is None:
            return body
        inp = release_input_unchecked(session, run)
        preview = preview_steps(
            session, organisation_id, inp.fingerprint, inp.spec, list(inp.steps.step_starts)
        )
    fits = bool(preview["budget"]["fits"])
    if reason is None and not fits:
        w = preview["budget"]["worst_window"]
        reason = (
            f"this release would spend epsilon {w['epsilon_release']:.6g} in the "
            f"24-hour window {w['window_start']} to {w['window_end']}, where "
            f"{w['epsilon_spent']:.6g} of the budget {w['epsilon_cap']:.6g} is already "
            f"spent and {w['epsilon_remaining']:.6g} remains"
        )
    return {
        **body,
        "releasable": reason is None,
        "reason": reason,
        "spend": preview["spend"],
        "budget": {**body["budget"], **preview["budget"]},
        "releases_on_ledger": preview["releases_on_ledger"],
    }


def release_input_unchecked(session: Session, run: RunRow) -> ReleaseInput:
    """:func:`release_input` of a succeeded run with a profile, seeded or not (the
    preview shows what a seeded run would spend, and that it cannot be released)."""
    assert run.profile_id is not None
    profile_row = profile_repo.get_profile(session=session, profile_id=run.profile_id)
    result = run_repo.get_result(session=session, run_id=run.id, columns=["timeseries"])
    if profile_row is None or result is None:  # pragma: no cover
        raise ConflictError(f"run {run.id} has no stored result or profile")
    profile = profile_repo.load_profile(session=session, profile_id=profile_row.id)
    timestamps = [str(t) for t in result.timeseries["timestamp"]]
    return ReleaseInput(
        run=run,
        fingerprint=data_fingerprint(profile.timestamp, profile.pv_kw),
        timestamps=timestamps,
        reference_kw=[float(v) for v in result.timeseries["reference_kw"]],
        steps=ReleaseSteps(
            step_starts=[datetime.fromisoformat(t) for t in timestamps], epsilon_per_step=1.0
        ),
        spec=spec_of_run(run),
        t_step_h=float(profile_row.t_step_h),
    )


def public_privacy(
    spec: PrivacySpec, spend: StepSpend, steps: int, t_step_h: float
) -> dict[str, Any]:
    """The privacy figures a release states (all from public settings)."""
    acc = privacy_accounting(spec, steps, t_step_h).as_dict()
    return {
        **{
            k: acc.get(k)
            for k in (
                "epsilon_per_step",
                "epsilon_per_hour",
                "epsilon_per_day",
                "epsilon_run_pure",
                "epsilon_run_approx",
                "delta_run_approx",
                "delta_per_step",
                "rho_per_step",
                "rho_run",
                "steps_per_hour",
                "steps_per_day",
                "method",
                "protection",
                "protection_note",
            )
        },
        "mechanism": spec.mechanism,
        "sensitivity_kw": spec.sensitivity_kw,
        "noise_scale_kw": spec.scale_kw,
        "ledger_epsilon_per_step": spend.epsilon_per_step,
        "ledger_delta_per_step": spend.delta_per_step,
    }


def public_url(base_url: str, token: str) -> str:
    """The public link of a release: ``base_url`` (where the API is served) and the
    token."""
    return f"{base_url.rstrip('/')}{PUBLIC_PREFIX}/{token}"


@dataclass(frozen=True)
class NewRelease:
    """A release just made: its row, its token and public ``url`` (shown once), the
    worst 24-hour window of its ledger with it, and the organisation (its budget)."""

    row: ReleaseRow
    token: str
    url: str
    window: WindowSpend
    org: OrganisationRow

    @property
    def budget(self) -> dict[str, Any]:
        """The budget the release was checked against, and what is left of it."""
        return {
            "epsilon_per_day_cap": self.org.privacy_budget_epsilon_per_day,
            "delta": float(self.org.privacy_delta),
            "window_h": 24.0,
            "worst_window": self.window.as_dict(),
            "epsilon_remaining_after": self.window.epsilon_remaining_after,
        }


def create_release(db: Database, run_id: int, actor: Actor, base_url: str) -> NewRelease:
    """Release the reference of the actor's organisation's run: check the budget and spend
    it, in one transaction with the organisation locked; the public link is made of
    ``base_url``.

    Raises
    ------
    NotFoundError, ConflictError
        no such run, or it cannot be released (naming why)
    PrivacyBudgetNotSetError
        the organisation has no budget
    PrivacyBudgetExceededError
        a 24-hour window of the data's ledger would exceed the budget; nothing released
    """
    org_id = actor.organisation_id
    with db.read() as session:  # the heavy reads (result, profile) before the lock
        inp = release_input(session, run_id, org_id)
    token = new_token()
    now = utcnow()
    with db.write() as session:
        org = release_repo.lock_organisation(session=session, organisation_id=org_id)
        assert org is not None
        cap = org.privacy_budget_epsilon_per_day
        if cap is None:
            raise PrivacyBudgetNotSetError(
                "no privacy budget is set for your organisation, so nothing can be released: "
                "an admin sets one (PATCH /api/organisation, privacy_budget_epsilon_per_day, "
                "or dpflex orgs set-budget)"
            )
        # the run or its profile may have been deleted since they were read
        run = run_repo.get_run(session=session, run_id=run_id, organisation_id=org_id)
        if run is None:
            raise NotFoundError("run", run_id)
        if run.profile_id is None or run.profile_id != inp.run.profile_id:
            raise ConflictError(unreleasable_reason(run) or f"run {run_id} changed; try again")
        spend, steps = _spend(inp, float(org.privacy_delta))
        ledger = release_repo.get_or_create_ledger(
            session=session, organisation_id=org_id, data_fingerprint=inp.fingerprint, now=now
        )
        existing = [
            steps_of(r) for r in release_repo.ledger_releases(session=session, ledger_id=ledger.id)
        ]
        window = check_release(existing, steps, float(cap))
        row = release_repo.create_release(
            session=session,
            values={
                "organisation_id": org_id,
                "ledger_id": ledger.id,
                "run_id": inp.run.id,
                "profile_id": inp.run.profile_id,
                "data_fingerprint": inp.fingerprint,
                "token_hash": token_hash(token),
                "created_by": actor.user_id,
                "created_by_actor": actor.name[:400],
                "created_at": now,
                "revoked_at": None,
                "mechanism": spend.mechanism,
                "steps": len(inp.timestamps),
                "t_step_h": inp.t_step_h,
                "epsilon_per_step": spend.epsilon_per_step,
                "rho_per_step": spend.rho_per_step,
                "delta_per_step": spend.delta_per_step,
                "epsilon_per_day": ledger_windows([steps]).epsilon_max,
                "step_starts": [_utc_iso(t) for t in steps.step_starts],
                "timestamps": inp.timestamps,
                "reference_kw": inp.reference_kw,
                "privacy": public_privacy(inp.spec, spend, len(inp.timestamps), inp.t_step_h),
            },
        )
        record(
            session,
            actor,
            "release",
            f"release {row.id}",
            {
                "run_id": inp.run.id,
                "profile_id": inp.run.profile_id,
                "epsilon_per_step": spend.epsilon_per_step,
                "steps": row.steps,
                "window": window.as_dict(),
            },
        )
        return NewRelease(row=row, token=token, url=public_url(base_url, token),
                          window=window, org=org)


def revoke(db: Database, release_id: int, actor: Actor) -> ReleaseRow:
    """End the public link of the actor's organisation's release (its spend stays)."""
    with db.write() as session:
        row = release_repo.get_release(
            session=session, release_id=release_id, organisation_id=actor.organisation_id
        )
        if row is None:
            raise NotFoundError("release", release_id)
        if release_repo.revoke_release(session=session, release_id=release_id, now=utcnow()):
            record(
                session,
                actor,
                "release_revoked",
                f"release {release_id}",
                {"run_id": row.run_id, "epsilon_stays_spent": row.epsilon_per_day},
            )
        session.refresh(row)
        return row


def ledger_summaries(db: Database, organisation_id: int
                     ) -> tuple[OrganisationRow, list[dict[str, Any]]]:
    """The organisation and, per ledger of its data, its releases, their profiles and
    the most epsilon any 24-hour window holds."""
    with db.read() as session:
        org = session.get(OrganisationRow, organisation_id)
        assert org is not None
        ledgers = []
        for ledger in release_repo.list_ledgers(session=session, organisation_id=organisation_id):
            rows = release_repo.ledger_releases(session=session, ledger_id=ledger.id)
            most = ledger_windows([steps_of(r) for r in rows]).epsilon_max
            ledgers.append(
                {
                    "data_fingerprint": ledger.data_fingerprint,
                    "releases": len(rows),
                    "profile_ids": sorted({r.profile_id for r in rows if r.profile_id is not None}),
                    "epsilon_max_window": most,
                }
            )
    return org, ledgers


def preview_profile(db: Database, organisation_id: int, profile_id: int, spec: PrivacySpec,
                    steps: int) -> dict[str, Any]:
    """What a release of a run with ``spec`` of the profile's first ``steps`` steps would
    spend and leave of the budget, and whether it could be made (nothing is written)."""
    with db.read() as session:
        row = profile_repo.get_profile(session=session, profile_id=profile_id,
                                       organisation_id=organisation_id)
        if row is None:
            raise NotFoundError("profile", profile_id, field="profile_id")
        if steps > row.steps:
            raise InvalidParameterError("steps", f"must be at most the profile's {row.steps} "
                                        f"steps, got {steps}")
        profile = profile_repo.load_profile(session=session, profile_id=profile_id)
        preview = preview_steps(
            session, organisation_id, data_fingerprint(profile.timestamp, profile.pv_kw),
            spec, list(profile.timestamp[:steps]))
        org = session.get(OrganisationRow, organisation_id)
        assert org is not None
        budget = budget_out(org)
    reason = None
    if spec.seeded:
        reason = "a seeded run is not private, so it cannot be released"
    elif not budget["set"]:
        reason = ("no privacy budget is set for your organisation: nothing can be released "
                  "until an admin sets one")
    elif not preview["budget"]["fits"]:
        reason = "a release of this run would exceed the budget in a 24-hour window"
    return {"profile_id": profile_id, "releasable": reason is None, "reason": reason,
            "spend": preview["spend"], "budget": {**budget, **preview["budget"]},
            "releases_on_ledger": preview["releases_on_ledger"]}


def list_releases(db: Database, organisation_id: int, *, limit: int, offset: int,
                  run_id: int | None = None) -> list[ReleaseRow]:
    """The organisation's releases (of ``run_id``, when given), newest first."""
    with db.read() as session:
        return release_repo.list_releases(session=session, organisation_id=organisation_id,
                                          limit=limit, offset=offset, run_id=run_id)


def get_release(db: Database, release_id: int, organisation_id: int) -> ReleaseRow:
    """The organisation's release (NotFoundError when it has none of that id)."""
    with db.read() as session:
        row = release_repo.get_release(
            session=session, release_id=release_id, organisation_id=organisation_id
        )
    if row is None:
        raise NotFoundError("release", release_id)
    return row


@dataclass(frozen=True)
class ReleaseAudit:
    """The realised-noise audit of a release, and the step timestamps it is drawn on."""

    row: ReleaseRow
    timestamps: list[str]
    audit: RealisedNoiseAudit


def release_audit(db: Database, release_id: int, organisation_id: int) -> ReleaseAudit:
    """What the grid saw of the release's run against the noise that was released (its
    private results: ConflictError once the run is deleted)."""
    row = get_release(db, release_id, organisation_id)
    if row.run_id is None:
        raise ConflictError(
            f"release {release_id}'s run was deleted: its private results, "
            "which the audit needs, are gone"
        )
    with db.read() as session:
        result = run_repo.get_result(session=session, run_id=row.run_id, columns=["timeseries"])
    if result is None:  # pragma: no cover - a released run has succeeded
        raise ConflictError(f"run {row.run_id} has no stored result")
    ts: dict[str, Any] = result.timeseries
    audit = realised_noise_audit(ts["pv_kw"], ts["reference_kw"], ts["fleet_power_kw"])
    return ReleaseAudit(row=row, timestamps=[str(t) for t in ts["timestamp"]], audit=audit)


@dataclass(frozen=True)
class ProfileLedger:
    """The privacy ledger of a profile's data: its fingerprint, the organisation (its
    budget), the releases on it and the epsilon of each 24-hour window."""

    fingerprint: str
    org: OrganisationRow
    releases: list[ReleaseRow]
    windows: LedgerWindows

    @property
    def epsilon_remaining_min(self) -> float | None:
        """The least budget left in any window (None: no budget set)."""
        cap = self.org.privacy_budget_epsilon_per_day
        return None if cap is None else epsilon_left(cap, self.windows.epsilon_max)


def profile_ledger(db: Database, profile_id: int, organisation_id: int) -> ProfileLedger:
    """The ledger of the organisation's profile (NotFoundError when it has no such
    profile); empty when nothing of its data was released."""
    with db.read() as session:
        if (
            profile_repo.get_profile(session=session, profile_id=profile_id,
                                     organisation_id=organisation_id)
            is None
        ):
            raise NotFoundError("profile", profile_id)
        profile = profile_repo.load_profile(session=session, profile_id=profile_id)
        fingerprint = data_fingerprint(profile.timestamp, profile.pv_kw)
        org = session.get(OrganisationRow, organisation_id)
        assert org is not None
        ledger = release_repo.find_ledger(
            session=session, organisation_id=organisation_id, data_fingerprint=fingerprint
        )
        rows = (
            []
            if ledger is None
            else release_repo.ledger_releases(session=session, ledger_id=ledger.id)
        )
    return ProfileLedger(fingerprint=fingerprint, org=org, releases=list(rows),
                         windows=ledger_windows([steps_of(r) for r in rows]))
