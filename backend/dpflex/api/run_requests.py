"""Request bodies into the core's specs, for every router that takes them: a run's
privacy and control (``POST /api/runs``, ``POST /api/privacy/...``). Errors name the
body's field (``privacy.epsilon``, ``control.horizon_steps``)."""

from __future__ import annotations

from dpflex.core.controllers import ControlSpec
from dpflex.core.errors import InvalidParameterError, PrivacyParameterError
from dpflex.core.privacy import DailyTargetRequest, PrivacySpec

from .schemas import ControlIn, PrivacyIn


def privacy_from_request(body: PrivacyIn, default_sensitivity_kw: float | None = None
                         ) -> PrivacySpec | DailyTargetRequest:
    """A per-step spec, or a daily target the run service calibrates (exactly one of
    ``epsilon`` and ``epsilon_per_day``; errors name ``privacy.<field>``);
    ``sensitivity_kw`` defaults to ``default_sensitivity_kw`` (the profile's PV source's
    Delta Q)."""
    if (body.epsilon is None) == (body.epsilon_per_day is None):
        raise InvalidParameterError(
            "privacy.epsilon" if body.epsilon is None else "privacy.epsilon_per_day",
            "give exactly one of epsilon (per step) and epsilon_per_day (daily target, "
            "with delta)")
    sensitivity = body.sensitivity_kw if body.sensitivity_kw is not None \
        else default_sensitivity_kw
    if sensitivity is None:
        raise PrivacyParameterError(
            "privacy.sensitivity_kw", "is required while the profile's PV source has no "
            "sensitivity set (an admin sets it: PATCH /api/pv-sources/{id})")
    try:
        if body.epsilon_per_day is not None:
            if body.delta is None:
                raise InvalidParameterError(
                    "delta", "a daily target needs its delta, in (0, 1e-3]")
            return DailyTargetRequest(epsilon_per_day=body.epsilon_per_day, delta=body.delta,
                                      sensitivity_kw=sensitivity,
                                      mechanism=body.mechanism, seed=body.seed)
        assert body.epsilon is not None  # exactly one of the two, checked above
        return PrivacySpec(mechanism=body.mechanism, epsilon=body.epsilon,
                           sensitivity_kw=sensitivity, delta=body.delta, seed=body.seed)
    except InvalidParameterError as err:
        raise type(err)(f"privacy.{err.parameter}", err.detail) from err


def control_from_request(body: ControlIn) -> ControlSpec:
    try:
        return ControlSpec(**body.model_dump())
    except InvalidParameterError as err:
        raise type(err)(f"control.{err.parameter}", err.detail) from err
