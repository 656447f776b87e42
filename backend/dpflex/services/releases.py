"""Releases of a run's reference and the organisation's privacy budget (docs/privacy.md,
"Ledger").

A release publishes a succeeded, unseeded run's ``reference_kw`` (and its timestamps)
behind a link whose token is the capability. It spends on every instant (step start,
UTC) it covers, on the ledger of its profile's PV source: one spend per (instant, run),
whatever profile or upload the run came from, so appending a step, changing a value,
another UTC offset or another file of the same instants cannot open a fresh ledger. A run
is one draw of noise: releasing it again spends nothing more. What a spend costs is
computed from the run's actual noise scale b against the source's Delta Q at check time
(Laplace: epsilon = Delta Q / b per step), so nothing of a source without Delta Q can be
released. Every 24-hour window of the source's instants the release touches is composed
(PLD, :mod:`dpflex.core.ledger`) at the organisation's delta and checked against its
budget. The check and the spend are one write transaction with the organisation's row
locked (:func:`dpflex.storage.releases.lock_organisation`): concurrent releases are
checked one after the other, each seeing the spends of those before it.

The API's release, organisation and privacy routers call these services with plain
values (the organisation id, an :class:`~dpflex.services.audit.Actor`) and get values
back (a new release's token, of which the router makes the public link); so does
``dpflex orgs set-budget``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from datetime import UTC, datetime, timedelta
from typing import Any, TypeAlias

from sqlalchemy.orm import Session

from dpflex.core.accounting import StepMechanism, guarantee_figures
from dpflex.core.budget_figures import epsilon_left
from dpflex.core.errors import (
    ConflictError,
    InvalidParameterError,
    NotFoundError,
    PrivacyBudgetNotSetError,
    PrivacyParameterError,
)
from dpflex.core.ledger import (
    WINDOW_H,
    LedgerWindows,
    Spend,
    WindowSpend,
    check_release,
    ledger_windows,
    per_step_epsilon,
    release_alone,
    worst_window,
)
from dpflex.core.privacy import PrivacySpec, privacy_accounting
from dpflex.core.realised_noise import RealisedNoiseAudit, realised_noise_audit
from dpflex.storage import profiles as profile_repo
from dpflex.storage import pv_sources as source_repo
from dpflex.storage import releases as release_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import (
    OrganisationRow,
    PrivacySpendRow,
    PvSourceRow,
    ReleaseRow,
    RunRow,
    RunStatus,
)
from dpflex.storage.records import PRIVACY

from .audit import Actor, record
from .tokens import new_token, token_hash

ReleaseRecord: TypeAlias = ReleaseRow
"""A stored release as the service answers it (its organisation's view)."""

MAX_EPSILON_PER_DAY = 1e6
"""Largest budget per 24-hour window an admin may set [-]."""

MAX_DELTA = 1e-3
"""Largest delta of the budget an admin may set [-]."""

SAME_DRAW_MESSAGE = (
    "this run's noise was released before: releasing the same draw again reveals nothing "
    "new, so this release spends nothing"
)

BUDGET_EXPLANATION = (
    "The privacy budget is the most epsilon, at the organisation's delta, that all "
    "releases of one PV source may spend together in any 24-hour window of its instants. "
    "Every release spends on each instant (step start, UTC) it covers, on its source's "
    "ledger, whichever profile, upload or run it came from; a second release of the same "
    "run (the same draw of noise) spends nothing more. A window's spends are composed with "
    "the privacy loss distribution (PLD); basic composition (the sum of epsilons) is shown "
    "beside it as an upper bound. What a spend costs follows its noise: epsilon = "
    "sensitivity / noise scale per step (Laplace), against the sensitivity an admin "
    "declared for the source. Until the budget is set nothing can be released. For "
    "example 144 ten-minute steps at noise scale 10 kW on a source of sensitivity 1 kW "
    "spend about 5.8 per day at delta 1e-6 (14.4 by basic composition). Smaller is "
    "stronger: over 24 hours an observer's odds about one household's contribution change "
    "by at most e^budget (except with probability delta). Revoking a release ends its link "
    "but not its spend: what was published cannot be taken back."
)


def check_budget_values(epsilon_per_day: float | None, delta: float) -> None:
    """Raise PrivacyParameterError unless the budget is None or finite in (0, 1e6] and
    delta in (0, 1e-3]."""
    if epsilon_per_day is not None and not (
        math.isfinite(epsilon_per_day) and 0 < epsilon_per_day <= MAX_EPSILON_PER_DAY
    ):
        raise PrivacyParameterError(
            "privacy_budget_epsilon_per_day",
            f"must be a finite number in (0, {MAX_EPSILON_PER_DAY:g}], got {epsilon_per_day!r}",
        )
    if not (math.isfinite(delta) and 0 < delta <= MAX_DELTA):
        raise PrivacyParameterError(
            "privacy_delta", f"must lie in (0, {MAX_DELTA:g}], got {delta!r}"
        )


def budget_out(org: OrganisationRow) -> dict[str, Any]:
    cap = org.privacy_budget_epsilon_per_day
    return {
        "epsilon_per_day": cap,
        "delta": float(org.privacy_delta),
        "set": cap is not None,
        "window_h": WINDOW_H,
        "explanation": BUDGET_EXPLANATION,
    }


def set_budget(
    db: Database,
    organisation_id: int,
    *,
    epsilon_per_day: float | None,
    delta: float | None = None,
    actor: Actor,
    keep_epsilon: bool = False,
) -> OrganisationRow:
    """Set the organisation's budget (and delta, when given); ``keep_epsilon``: keep the
    budget it has (``epsilon_per_day`` is not used), change only delta. Audited as
    ``budget_changed`` by ``actor``."""
    with db.write() as session:
        org = release_repo.lock_organisation(session=session, organisation_id=organisation_id)
        if org is None:
            raise NotFoundError("organisation", organisation_id)
        if keep_epsilon:
            epsilon_per_day = org.privacy_budget_epsilon_per_day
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


def _utc(t: datetime) -> datetime:
    """The instant in UTC (a timestamp without an offset is taken as UTC)."""
    return (t if t.tzinfo is not None else t.replace(tzinfo=UTC)).astimezone(UTC)


def no_sensitivity_reason(source: PvSourceRow) -> str:
    return (
        f"PV source {source.name!r} (id {source.id}) has no sensitivity_kw (Delta Q): "
        "nothing of it can be released until an admin sets its sensitivity_kw"
    )


def run_noise(run: RunRow) -> tuple[str, float]:
    """(mechanism, noise scale b or sigma [kW]) the run actually drew its noise with."""
    p = PRIVACY.decode(run.privacy)
    return p.mechanism, p.drawn_scale_kw()


def public_steps(run: RunRow, manifest_json: str | None = None) -> set[int]:
    """Steps of the run released without noise (PV 0 by definition at night where the
    source has a location); they spend nothing. Read from the run's privacy record, else
    from its manifest's ``privacy.public_steps`` (a list of step indices, or an object
    holding one as ``steps``)."""
    steps = PRIVACY.decode(run.privacy).public_steps
    if steps is None and manifest_json:
        manifest = json.loads(manifest_json).get("privacy") or {}
        steps = PRIVACY.decode({"public_steps": manifest.get("public_steps")}).public_steps
    return set() if steps is None else set(steps)


def unreleasable_reason(run: RunRow) -> str | None:
    """Why this run cannot be released (None: it can, source and budget permitting)."""
    if run.status != RunStatus.SUCCEEDED.value:
        return f"run {run.id} is {run.status}: only a succeeded run can be released"
    privacy = PRIVACY.decode(run.privacy)
    if privacy.is_seeded:
        return (
            f"run {run.id} drew its noise with seed {privacy.seed} (reproducible numpy noise): a "
            "seeded run is not private, so it cannot be released"
        )
    if run.profile_id is None:
        return (
            f"run {run.id}'s profile was deleted: the privacy ledger follows the "
            "profile's PV source, so it cannot be released"
        )
    return None


@dataclass(frozen=True)
class ReleaseInput:
    """What a release of one run would publish and spend.

    Attributes
    ----------
    instants : the private steps' starts, UTC (public steps spend nothing)
    """

    run: RunRow
    source_id: int
    timestamps: list[str]
    reference_kw: list[float]
    instants: list[datetime]
    mechanism: str
    noise_scale_kw: float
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


def release_input_unchecked(session: Session, run: RunRow) -> ReleaseInput:
    """:func:`release_input` of a succeeded run with a profile, seeded or not (the
    preview shows what a seeded run would spend, and that it cannot be released)."""
    assert run.profile_id is not None
    profile_row = profile_repo.get_profile(session=session, profile_id=run.profile_id)
    result = run_repo.get_result(session=session, run_id=run.id,
                                 columns=["timeseries", "manifest_json"])
    if profile_row is None or result is None:  # pragma: no cover
        raise ConflictError(f"run {run.id} has no stored result or profile")
    timestamps = [str(t) for t in result.timeseries["timestamp"]]
    public = public_steps(run, result.manifest_json)
    mechanism, scale = run_noise(run)
    return ReleaseInput(
        run=run,
        source_id=profile_row.pv_source_id,
        timestamps=timestamps,
        reference_kw=[float(v) for v in result.timeseries["reference_kw"]],
        instants=[_utc(datetime.fromisoformat(t)) for k, t in enumerate(timestamps)
                  if k not in public],
        mechanism=mechanism,
        noise_scale_kw=scale,
        t_step_h=float(profile_row.t_step_h),
    )


def _spend_of(row: PrivacySpendRow) -> Spend:
    return Spend(row.instant_utc, row.mechanism, float(row.noise_scale_kw))


@dataclass(frozen=True)
class PlannedSpend:
    """What a release would add to its source's ledger, and its fullest window.

    Attributes
    ----------
    new : the spends it adds (empty: the run's draw is spent already)
    window : the fullest 24-hour window it touches after it (None: it adds nothing)
    """

    new: list[Spend]
    window: WindowSpend | None


def _plan(session: Session, inp: ReleaseInput, source: PvSourceRow, org: OrganisationRow,
          *, check: bool) -> PlannedSpend:
    """The spends of ``inp`` on its source not yet spent by its run, and the fullest
    window they touch (``check``: raise when it exceeds the budget)."""
    assert source.sensitivity_kw is not None
    if not inp.instants:
        return PlannedSpend(new=[], window=None)
    span = timedelta(hours=WINDOW_H)
    rows = release_repo.source_spends(session=session, source_id=source.id,
                                      start=min(inp.instants) - span,
                                      end=max(inp.instants) + span)
    spent_by_run = {r.instant_utc for r in rows if r.run_id == inp.run.id}
    existing = [_spend_of(r) for r in rows]
    new = [Spend(t, inp.mechanism, inp.noise_scale_kw) for t in inp.instants
           if t not in spent_by_run]
    if not new:
        return PlannedSpend(new=[], window=None)
    cap = org.privacy_budget_epsilon_per_day
    delta = float(org.privacy_delta)
    if check:
        assert cap is not None
        window = check_release(existing, new, sensitivity_kw=float(source.sensitivity_kw),
                               delta=delta, epsilon_cap=float(cap))
    else:
        window = worst_window(existing, new, sensitivity_kw=float(source.sensitivity_kw),
                              delta=delta, epsilon_cap=cap)
    return PlannedSpend(new=new, window=window)


def spend_out(inp: ReleaseInput, source: PvSourceRow, org: OrganisationRow,
              plan: PlannedSpend) -> dict[str, Any]:
    """The per-instant spend of a release (public settings only)."""
    assert source.sensitivity_kw is not None
    delta = float(org.privacy_delta)
    dq = float(source.sensitivity_kw)
    pld, basic, steps_day = release_alone(inp.mechanism, inp.noise_scale_kw, inp.instants,
                                          sensitivity_kw=dq, delta=delta)
    out: dict[str, Any] = {
        "pv_source": source.name,
        "mechanism": inp.mechanism,
        "noise_scale_kw": inp.noise_scale_kw,
        "sensitivity_kw": dq,
        "epsilon_per_step": per_step_epsilon(inp.mechanism, inp.noise_scale_kw, dq, delta),
        "delta": delta,
        "instants": len(inp.instants),
        "public_steps": len(inp.timestamps) - len(inp.instants),
        "new_instants": len(plan.new),
        "steps_per_day": steps_day,
        "epsilon_per_day_pld": pld,
        "epsilon_per_day_basic": basic,
    }
    if not plan.new:
        out["message"] = SAME_DRAW_MESSAGE if inp.instants else (
            "every step of this run is public (released without noise): it spends nothing")
    return out


def _budget_body(org: OrganisationRow, window: WindowSpend | None) -> dict[str, Any]:
    remaining = None if window is None else window.epsilon_remaining_after
    return {
        "epsilon_per_day_cap": org.privacy_budget_epsilon_per_day,
        "delta": float(org.privacy_delta),
        "window_h": WINDOW_H,
        "worst_window": None if window is None else window.as_dict(),
        "epsilon_remaining_after": remaining,
        "none_remains": remaining is not None and remaining <= 0.0,
        "fits": True if window is None else window.fits,
    }


def _locked_source(session: Session, source_id: int) -> PvSourceRow:
    source = source_repo.get_source(session=session, source_id=source_id)
    assert source is not None
    return source


def preview_run(db: Database, run_id: int, organisation_id: int) -> dict[str, Any]:
    """What releasing the run would spend and leave (nothing is written)."""
    with db.read() as session:
        run = run_repo.get_run(session=session, run_id=run_id, organisation_id=organisation_id)
        if run is None:
            raise NotFoundError("run", run_id)
        reason = unreleasable_reason(run)
        org = session.get(OrganisationRow, organisation_id)
        assert org is not None
        body: dict[str, Any] = {
            "run_id": run_id,
            "releasable": False,
            "reason": reason,
            "spend": None,
            "budget": budget_out(org),
            "pv_source": None,
        }
        if run.status != RunStatus.SUCCEEDED.value or run.profile_id is None:
            return body
        inp = release_input_unchecked(session, run)
        source = _locked_source(session, inp.source_id)
        body["pv_source"] = {"id": source.id, "name": source.name,
                             "sensitivity_kw": source.sensitivity_kw}
        if source.sensitivity_kw is None:
            body["reason"] = reason or no_sensitivity_reason(source)
            return body
        if reason is None and org.privacy_budget_epsilon_per_day is None:
            reason = (
                "no privacy budget is set for your organisation: nothing can be "
                "released until an admin sets one"
            )
        plan = _plan(session, inp, source, org, check=False)
        spend = spend_out(inp, source, org, plan)
    budget = _budget_body(org, plan.window)
    if reason is None and not budget["fits"] and plan.window is not None:
        reason = _refusal(plan.window)
    return {**body, "releasable": reason is None, "reason": reason, "spend": spend,
            "budget": {**body["budget"], **budget}}


def _refusal(w: WindowSpend) -> str:
    remaining = w.epsilon_remaining or 0.0
    left = "none remains" if remaining <= 0 else f"{remaining:.6g} remains"
    return (
        f"this release would bring the 24-hour window {w.start.isoformat()} to "
        f"{w.end.isoformat()} to epsilon {w.epsilon_after:.6g} (PLD at delta {w.delta:g}; "
        f"{w.epsilon_spent:.6g} is spent there already) against the budget "
        f"{w.epsilon_cap:.6g}: {left}"
    )


def public_privacy(inp: ReleaseInput, spend: dict[str, Any], window: WindowSpend | None
                   ) -> dict[str, Any]:
    """The privacy figures a release states (all from public settings: the mechanism,
    its noise scale, the source's Delta Q and name)."""
    dq = float(spend["sensitivity_kw"])
    steps = len(inp.timestamps)
    legacy: dict[str, Any] = {}
    spec: PrivacySpec | None = None
    stored = PRIVACY.decode(inp.run.privacy)
    if inp.mechanism == "laplace":
        spec = PrivacySpec(mechanism="laplace", epsilon=dq / inp.noise_scale_kw,
                           sensitivity_kw=dq)
    elif stored.sensitivity_kw is not None and float(stored.sensitivity_kw) >= dq:
        spec = replace(stored.spec(), seed=None, noise_scale_kw=None, daily_target=None)
    if spec is not None:
        acc = privacy_accounting(spec, steps, inp.t_step_h).as_dict()
        legacy = {k: acc.get(k) for k in (
            "epsilon_per_hour", "epsilon_run_pure", "epsilon_run_approx", "delta_run_approx",
            "delta_per_step", "rho_per_step", "rho_run", "steps_per_hour", "method",
            "protection", "protection_note")}
    return {
        **legacy,
        "mechanism": inp.mechanism,
        "pv_source": spend["pv_source"],
        "sensitivity_kw": dq,
        "noise_scale_kw": inp.noise_scale_kw,
        "epsilon_per_step": spend["epsilon_per_step"],
        "epsilon_per_day": spend["epsilon_per_day_pld"],
        "epsilon_per_day_basic": spend["epsilon_per_day_basic"],
        "steps_per_day": spend["steps_per_day"],
        "delta": spend["delta"],
        "public_steps": spend["public_steps"],
        "window_start": None if window is None else window.start.isoformat(),
        "window_end": None if window is None else window.end.isoformat(),
        "window_epsilon_pld": None if window is None else window.epsilon_after,
        "window_epsilon_basic": None if window is None else window.epsilon_basic_after,
        # the same noise kept up day after day at this release's private steps per day:
        # PLD and basic figures per step, 24 hours, 30 and 365 days
        "guarantee": guarantee_figures(
            StepMechanism(inp.mechanism, inp.noise_scale_kw, dq), int(spend["steps_per_day"]),
            float(spend["delta"])),
    }


@dataclass(frozen=True)
class NewRelease:
    """A release just made: its row, its token (shown once: the public link's capability), the
    fullest 24-hour window of its source's ledger it touched (None: it spent nothing),
    and the organisation (its budget)."""

    row: ReleaseRow
    token: str
    window: WindowSpend | None
    org: OrganisationRow

    @property
    def budget(self) -> dict[str, Any]:
        """The budget the release was checked against, and what is left of it."""
        return _budget_body(self.org, self.window)


def create_release(db: Database, run_id: int, actor: Actor) -> NewRelease:
    """Release the reference of the actor's organisation's run: check the budget and spend
    it, in one transaction with the organisation locked.

    Raises
    ------
    NotFoundError, ConflictError
        no such run, it cannot be released, or its source has no Delta Q (naming why)
    PrivacyBudgetNotSetError
        the organisation has no budget
    PrivacyBudgetExceededError
        a 24-hour window of the source's ledger would exceed the budget; nothing released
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
                "an admin sets the organisation's privacy_budget_epsilon_per_day"
            )
        # the run or its profile may have been deleted since they were read
        run = run_repo.get_run(session=session, run_id=run_id, organisation_id=org_id)
        if run is None:
            raise NotFoundError("run", run_id)
        if run.profile_id is None or run.profile_id != inp.run.profile_id:
            raise ConflictError(unreleasable_reason(run) or f"run {run_id} changed; try again")
        source = _locked_source(session, inp.source_id)  # Delta Q as of now
        if source.sensitivity_kw is None:
            raise ConflictError(no_sensitivity_reason(source), field="pv_source_id")
        plan = _plan(session, inp, source, org, check=True)
        spend = spend_out(inp, source, org, plan)
        if plan.window is not None:
            spend["window"] = plan.window.as_dict()
        row = release_repo.create_release(
            session=session,
            values={
                "organisation_id": org_id,
                "pv_source_id": source.id,
                "run_id": inp.run.id,
                "profile_id": inp.run.profile_id,
                "token_hash": token_hash(token),
                "created_by": actor.user_id,
                "created_by_actor": actor.name[:400],
                "created_at": now,
                "revoked_at": None,
                "mechanism": inp.mechanism,
                "steps": len(inp.timestamps),
                "t_step_h": inp.t_step_h,
                "epsilon_per_step": spend["epsilon_per_step"],
                "rho_per_step": (spend["epsilon_per_step"] ** 2 / 2.0
                                 if inp.mechanism == "laplace"
                                 else float(source.sensitivity_kw) ** 2
                                 / (2.0 * inp.noise_scale_kw ** 2)),
                "delta_per_step": None if inp.mechanism == "laplace" else float(org.privacy_delta),
                "epsilon_per_day": spend["epsilon_per_day_pld"],
                "new_instants": len(plan.new),
                "spend": spend,
                "step_starts": [_utc_iso(t) for t in inp.instants],
                "timestamps": inp.timestamps,
                "reference_kw": inp.reference_kw,
                "privacy": public_privacy(inp, spend, plan.window),
            },
        )
        release_repo.add_spends(session=session, rows=[
            {"organisation_id": org_id, "source_id": source.id, "instant_utc": s.instant,
             "run_id": inp.run.id, "release_id": row.id, "mechanism": s.mechanism,
             "noise_scale_kw": s.noise_scale_kw, "created_at": now} for s in plan.new])
        record(
            session,
            actor,
            "release",
            f"release {row.id}",
            {
                "run_id": inp.run.id,
                "profile_id": inp.run.profile_id,
                "pv_source_id": source.id,
                "sensitivity_kw": float(source.sensitivity_kw),
                "noise_scale_kw": inp.noise_scale_kw,
                "epsilon_per_step": spend["epsilon_per_step"],
                "new_instants": len(plan.new),
                "steps": row.steps,
                "window": None if plan.window is None else plan.window.as_dict(),
            },
        )
        return NewRelease(row=row, token=token,
                          window=plan.window, org=org)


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
                {"run_id": row.run_id, "epsilon_stays_spent": row.epsilon_per_day,
                 "instants_stay_spent": row.new_instants},
            )
        session.refresh(row)
        return row


def _source_windows(session: Session, source: PvSourceRow, org: OrganisationRow
                    ) -> LedgerWindows:
    spends = [_spend_of(r) for r in release_repo.all_source_spends(session=session,
                                                                   source_id=source.id)]
    return ledger_windows(spends, sensitivity_kw=source.sensitivity_kw,
                          delta=float(org.privacy_delta))


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def ledger_summaries(db: Database, organisation_id: int
                     ) -> tuple[OrganisationRow, list[dict[str, Any]]]:
    """The organisation and, per PV source with releases, their count, the profiles
    they came from and the most epsilon any 24-hour window holds (PLD and basic)."""
    with db.read() as session:
        org = session.get(OrganisationRow, organisation_id)
        assert org is not None
        ledgers = []
        for source in source_repo.list_sources(session=session, organisation_id=organisation_id):
            rows = release_repo.source_releases(session=session, source_id=source.id)
            if not rows:
                continue
            windows = _source_windows(session, source, org)
            ledgers.append(
                {
                    "pv_source_id": source.id,
                    "pv_source": source.name,
                    "releases": len(rows),
                    "profile_ids": sorted({r.profile_id for r in rows if r.profile_id is not None}),
                    "epsilon_max_window": _finite(windows.epsilon_max),
                    "epsilon_basic_max_window": _finite(windows.epsilon_basic_max),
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
        org = session.get(OrganisationRow, organisation_id)
        assert org is not None
        source = _locked_source(session, row.pv_source_id)
        budget = budget_out(org)
        pv_source = {"id": source.id, "name": source.name,
                     "sensitivity_kw": source.sensitivity_kw}
        if source.sensitivity_kw is None:
            return {"profile_id": profile_id, "releasable": False,
                    "reason": no_sensitivity_reason(source), "spend": None, "budget": budget,
                    "pv_source": pv_source}
        draft = RunRow(id=0, privacy={"mechanism": spec.mechanism, "epsilon": spec.epsilon,
                                      "sensitivity_kw": spec.sensitivity_kw,
                                      "delta": spec.delta, "scale_kw": spec.scale_kw})
        stamps = [t.isoformat() for t in profile.timestamp[:steps]]
        inp = ReleaseInput(run=draft, source_id=source.id, timestamps=stamps,
                           reference_kw=[],
                           instants=[_utc(t) for t in profile.timestamp[:steps]],
                           mechanism=spec.mechanism, noise_scale_kw=spec.scale_kw,
                           t_step_h=float(row.t_step_h))
        plan = _plan(session, inp, source, org, check=False)
        spend = spend_out(inp, source, org, plan)
    body = _budget_body(org, plan.window)
    reason = None
    if spec.seeded:
        reason = "a seeded run is not private, so it cannot be released"
    elif spec.sensitivity_kw < float(source.sensitivity_kw):
        reason = (f"privacy.sensitivity_kw must be at least the PV source's "
                  f"{source.sensitivity_kw:g} kW: such a run would be refused")
    elif not budget["set"]:
        reason = ("no privacy budget is set for your organisation: nothing can be released "
                  "until an admin sets one")
    elif not body["fits"] and plan.window is not None:
        reason = _refusal(plan.window)
    return {"profile_id": profile_id, "releasable": reason is None, "reason": reason,
            "spend": spend, "budget": {**budget, **body}, "pv_source": pv_source}


def list_releases(db: Database, organisation_id: int, *, limit: int, offset: int,
                  run_id: int | None = None) -> list[tuple[ReleaseRow, str]]:
    """The organisation's releases (of ``run_id``, when given), newest first, each with
    its source's name."""
    with db.read() as session:
        rows = release_repo.list_releases(session=session, organisation_id=organisation_id,
                                          limit=limit, offset=offset, run_id=run_id)
        names = {s.id: s.name for s in source_repo.list_sources(
            session=session, organisation_id=organisation_id)}
        return [(r, names.get(r.pv_source_id, "")) for r in rows]


def get_release(db: Database, release_id: int, organisation_id: int) -> tuple[ReleaseRow, str]:
    """The organisation's release and its source's name (NotFoundError when it has none
    of that id)."""
    with db.read() as session:
        row = release_repo.get_release(
            session=session, release_id=release_id, organisation_id=organisation_id
        )
        if row is None:
            raise NotFoundError("release", release_id)
        source = source_repo.get_source(session=session, source_id=row.pv_source_id)
        return row, "" if source is None else source.name


@dataclass(frozen=True)
class ReleaseAudit:
    """The realised-noise audit of a release, and the step timestamps it is drawn on."""

    row: ReleaseRow
    timestamps: list[str]
    audit: RealisedNoiseAudit


def release_audit(db: Database, release_id: int, organisation_id: int) -> ReleaseAudit:
    """What the grid saw of the release's run against the noise that was released (its
    private results: ConflictError once the run is deleted)."""
    row, _ = get_release(db, release_id, organisation_id)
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
class SourceLedger:
    """The privacy ledger of a PV source: the source, the organisation (its budget), the
    releases on it and the composed epsilon of each 24-hour window."""

    source: PvSourceRow
    org: OrganisationRow
    releases: list[ReleaseRow]
    windows: LedgerWindows

    @property
    def epsilon_remaining_min(self) -> float | None:
        """The least budget left in any window, never negative (None: no budget set or
        no Delta Q)."""
        cap = self.org.privacy_budget_epsilon_per_day
        most = self.windows.epsilon_max
        if cap is None or not math.isfinite(most):
            return None
        return epsilon_left(cap, most)


def source_ledger(db: Database, source_id: int, organisation_id: int) -> SourceLedger:
    with db.read() as session:
        source = source_repo.get_source(session=session, source_id=source_id,
                                        organisation_id=organisation_id)
        if source is None:
            raise NotFoundError("pv_source", source_id)
        org = session.get(OrganisationRow, organisation_id)
        assert org is not None
        rows = release_repo.source_releases(session=session, source_id=source.id)
        windows = _source_windows(session, source, org)
    return SourceLedger(source=source, org=org, releases=rows, windows=windows)


def profile_ledger(db: Database, profile_id: int, organisation_id: int) -> SourceLedger:
    """The ledger of the organisation's profile's PV source (NotFoundError when it has no
    such profile); empty when nothing of the source was released."""
    with db.read() as session:
        row = profile_repo.get_profile(session=session, profile_id=profile_id,
                                       organisation_id=organisation_id)
        if row is None:
            raise NotFoundError("profile", profile_id)
        source_id = row.pv_source_id
    return source_ledger(db, source_id, organisation_id)
