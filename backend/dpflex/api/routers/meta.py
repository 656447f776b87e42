"""/api/meta: the product's enumerations (controllers, forecasters, mechanisms, run
statuses, roles, scopes, audit actions), defined once in the core
(:mod:`dpflex.core.enumerations`), for the dashboard's selects and filters."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from dpflex.core.enumerations import enumerations

from ..auth.dependencies import Reader

router = APIRouter(prefix="/api", tags=["meta"])


@router.get("/meta", summary="The enumerations the API accepts and answers with")
def get_meta(_principal: Reader) -> dict[str, Any]:
    return enumerations()
