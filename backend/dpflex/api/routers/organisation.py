"""/api/organisation: the organisation's privacy budget and compressor defaults (read
them; admins set them)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from dpflex.services import compressor_defaults as compressor_service
from dpflex.services import releases as service

from ..audit import actor_of
from ..auth.dependencies import Admin, Reader
from ..deps import DbDep
from ..release_schemas import (
    CompressorDefaultsOut,
    CompressorDefaultsPatch,
    OrganisationPatch,
    PrivacyBudgetOut,
)
from ..schemas import ERROR_RESPONSES

router = APIRouter(prefix="/api/organisation", tags=["organisation"])


def _budget(db: DbDep, organisation_id: int) -> PrivacyBudgetOut:
    org, ledgers = service.ledger_summaries(db, organisation_id)
    body = service.budget_out(org)
    return PrivacyBudgetOut(
        organisation_id=org.id,
        organisation=org.name,
        epsilon_per_day=body["epsilon_per_day"],
        delta=body["delta"],
        set=body["set"],
        window_h=body["window_h"],
        explanation=body["explanation"],
        ledgers=ledgers,
    )


@router.get(
    "/privacy-budget",
    response_model=PrivacyBudgetOut,
    responses=ERROR_RESPONSES,
    summary="The organisation's privacy budget per 24-hour window, and its ledgers",
)
def get_privacy_budget(principal: Reader, db: DbDep) -> PrivacyBudgetOut:
    return _budget(db, principal.organisation_id)


@router.patch(
    "",
    response_model=PrivacyBudgetOut,
    responses=ERROR_RESPONSES,
    summary="Set the organisation's privacy budget (epsilon per any 24-hour window "
    "of one PV source, at delta) and delta",
)
def patch_organisation(
    body: OrganisationPatch, principal: Admin, request: Request, db: DbDep
) -> PrivacyBudgetOut:
    org_id = principal.organisation_id
    service.set_budget(
        db,
        org_id,
        epsilon_per_day=body.privacy_budget_epsilon_per_day,
        delta=body.privacy_delta,
        actor=actor_of(principal, request),
        keep_epsilon="privacy_budget_epsilon_per_day" not in body.model_fields_set,
    )
    return _budget(db, org_id)


COMPRESSOR_EXPLANATION = (
    "Used for every unit whose fleet row gives no minimum on/off time (or maximum starts "
    "per hour) in a run whose control gives none; a fleet row or the run's control wins. "
    "Hard limits every controller keeps; comfort stays soft "
    "(docs/model.md, Compressor protection). The run's manifest says which applied "
    "(compressor.defaults).")


def _compressor_out(organisation_id: int, d: compressor_service.CompressorDefaults
                    ) -> CompressorDefaultsOut:
    return CompressorDefaultsOut(organisation_id=organisation_id, **d.record(),
                                 explanation=COMPRESSOR_EXPLANATION)


@router.get(
    "/compressor-defaults",
    response_model=CompressorDefaultsOut,
    responses=ERROR_RESPONSES,
    summary="The organisation's compressor defaults (minimum on/off time, maximum starts "
    "per hour)",
)
def get_compressor_defaults(principal: Reader, db: DbDep) -> CompressorDefaultsOut:
    org_id = principal.organisation_id
    return _compressor_out(org_id, compressor_service.get_defaults(db, org_id))


@router.patch(
    "/compressor-defaults",
    response_model=CompressorDefaultsOut,
    responses=ERROR_RESPONSES,
    summary="Set the organisation's compressor defaults (admins); a field left out is kept, "
    "null unsets it",
)
def patch_compressor_defaults(
    body: CompressorDefaultsPatch, principal: Admin, request: Request, db: DbDep
) -> CompressorDefaultsOut:
    org_id = principal.organisation_id
    given = {name: getattr(body, name) for name in body.model_fields_set}
    new = compressor_service.set_defaults(db, org_id, actor=actor_of(principal, request),
                                          **given)
    return _compressor_out(org_id, new)
