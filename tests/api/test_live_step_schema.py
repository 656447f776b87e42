"""A step of ``GET /api/live/{id}/steps`` (LiveStepOut) is made from the service's
StepView: the same fields in the same order, each required, and what the service answers
validates against it unchanged."""

from __future__ import annotations

import dataclasses
import typing
from datetime import UTC, datetime

from dpflex.api.live_schemas import STEP_DESCRIPTIONS, STEP_OUT_TYPES, LiveStepOut
from dpflex.services.live_sessions import StepView
from dpflex.storage.models import LiveStepStatus


def _step() -> StepView:
    return StepView(
        k=3, valid_from=datetime(2024, 7, 1, 12, 30, tzinfo=UTC), status="decided",
        decided_by="miqp", deadline_met=True, attempts=1, worker_id="w1", solve_wall_s=0.2,
        units_fresh=9, units_stale=1, units_offline=0, meter_silent=False,
        fleet_power_kw=41.5, reference_planned_kw=40.0, reference_kw=40.5,
        tracking_error_kw=1.0, error=None)


def test_the_step_schema_has_the_service_fields_in_order_all_required():
    names = [f.name for f in dataclasses.fields(StepView)]
    assert list(LiveStepOut.model_fields) == names
    assert all(f.is_required() for f in LiveStepOut.model_fields.values())
    assert set(STEP_OUT_TYPES) <= set(names) and set(STEP_DESCRIPTIONS) <= set(names)


def test_the_step_statuses_are_the_stored_ones():
    assert typing.get_args(STEP_OUT_TYPES["status"]) == tuple(s.value for s in LiveStepStatus)


def test_what_the_service_answers_is_a_valid_step_and_reads_back_unchanged():
    body = _step().as_dict()
    assert LiveStepOut.model_validate(body).model_dump() == body
    assert body["valid_from"] == "2024-07-01T12:30:00+00:00"
