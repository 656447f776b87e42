"""Typed records of the JSON columns of runs and live sessions: one codec each for the
stored privacy settings, the control settings, the metrics and the privacy accounting.

Each codec has ``encode(record) -> dict`` (what a row stores) and ``decode(dict) ->
record``. ``decode`` reads every shape stored so far: older rows wrote fewer keys (no
``mechanism`` before the Gaussian mechanism, no ``scale_kw``, ``seeded``, ``location``
or ``daily_target`` before those existed; a ``public_steps`` list, or an object holding
one as ``steps``, in early privacy records), and a missing key takes the default defined
here once, which is the core's (the spec's ``mechanism``, the control settings').
``encode(decode(stored)) == stored`` for every record the current code writes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import MISSING, dataclass, fields, replace
from typing import Any, Final

from dpflex.core.controllers import ControlSpec
from dpflex.core.privacy import DailyTarget, PrivacyAccounting, PrivacySpec, spec_record


def _spec_default(name: str) -> Any:
    default = next(f.default for f in fields(PrivacySpec) if f.name == name)
    assert default is not MISSING
    return default


DEFAULT_MECHANISM: Final[str] = _spec_default("mechanism")
"""The mechanism of a stored privacy record that names none (written before the Gaussian
mechanism existed): the spec's default, ``"laplace"``."""


# --- privacy ------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class StoredPrivacy:
    """A run's or live session's stored privacy settings.

    Attributes
    ----------
    mechanism, epsilon, sensitivity_kw, delta, seed, noise_scale_kw : the spec's
        (:class:`dpflex.core.privacy.PrivacySpec`); ``epsilon`` and ``sensitivity_kw`` are
        None only in records that never held a spec
    seeded, scale_kw, library : what the spec implied when it was stored (``scale_kw``
        None: not stored, see :meth:`drawn_scale_kw`)
    daily_target : the daily target a calibrated spec was calibrated to
    location : the PV source's (latitude, longitude) [deg] (its public instants)
    public_steps : the steps released without noise, in early records only (None: not
        stored; the manifest holds them)
    """

    mechanism: str = DEFAULT_MECHANISM
    epsilon: float | None = None
    sensitivity_kw: float | None = None
    delta: float | None = None
    seed: int | None = None
    seeded: bool = False
    scale_kw: float | None = None
    library: str | None = None
    noise_scale_kw: float | None = None
    daily_target: DailyTarget | None = None
    location: tuple[float, float] | None = None
    public_steps: tuple[int, ...] | None = None

    @classmethod
    def of(cls, spec: PrivacySpec, location: tuple[float, float] | None = None
           ) -> StoredPrivacy:
        """The record of a validated spec (with what it implies) and the PV source's
        location."""
        return replace(PRIVACY.decode(spec_record(spec)), location=None if location is None
                       else (float(location[0]), float(location[1])))

    @property
    def is_seeded(self) -> bool:
        """The noise was drawn from a seed (reproducible, so not private)."""
        return self.seed is not None or self.seeded

    def spec(self) -> PrivacySpec:
        """The spec it was stored from, calibrated or not."""
        epsilon, sensitivity_kw = self.epsilon_sensitivity_kw()
        return PrivacySpec(mechanism=self.mechanism, epsilon=epsilon,
                           sensitivity_kw=sensitivity_kw, delta=self.delta, seed=self.seed,
                           noise_scale_kw=self.noise_scale_kw, daily_target=self.daily_target)

    def drawn_scale_kw(self) -> float:
        """The noise scale b or sigma [kW] the noise was drawn with (recomputed from
        epsilon and the sensitivity when the record does not carry it)."""
        if self.scale_kw is not None:
            return float(self.scale_kw)
        epsilon, sensitivity_kw = self.epsilon_sensitivity_kw()
        return PrivacySpec(mechanism=self.mechanism, epsilon=epsilon,
                           sensitivity_kw=sensitivity_kw, delta=self.delta).scale_kw

    def epsilon_sensitivity_kw(self) -> tuple[float, float]:
        """(epsilon [-], sensitivity [kW]) every record of a spec holds."""
        if self.epsilon is None or self.sensitivity_kw is None:
            raise ValueError("the stored privacy settings hold no epsilon and sensitivity_kw")
        return float(self.epsilon), float(self.sensitivity_kw)


def _public_steps(stored: object) -> tuple[int, ...] | None:
    if isinstance(stored, Mapping):
        stored = stored.get("steps")
    if not isinstance(stored, list):
        return None
    return tuple(int(k) for k in stored)


class PrivacyCodec:
    """``runs.privacy`` and ``live_sessions.privacy``."""

    @staticmethod
    def encode(record: StoredPrivacy) -> dict[str, Any]:
        out: dict[str, Any] = {
            "mechanism": record.mechanism,
            "epsilon": record.epsilon,
            "sensitivity_kw": record.sensitivity_kw,
            "delta": record.delta,
            "seed": record.seed,
            "seeded": record.seeded,
            "scale_kw": record.scale_kw,
            "library": record.library,
            "noise_scale_kw": record.noise_scale_kw,
            "daily_target": (None if record.daily_target is None
                             else record.daily_target.as_dict()),
            "location": None if record.location is None else {
                "latitude": record.location[0], "longitude": record.location[1]},
        }
        if record.public_steps is not None:
            out["public_steps"] = list(record.public_steps)
        return out

    @staticmethod
    def decode(stored: Mapping[str, Any]) -> StoredPrivacy:
        target = stored.get("daily_target")
        location = stored.get("location")
        return StoredPrivacy(
            mechanism=str(stored.get("mechanism") or DEFAULT_MECHANISM),
            epsilon=stored.get("epsilon"),
            sensitivity_kw=stored.get("sensitivity_kw"),
            delta=stored.get("delta"),
            seed=stored.get("seed"),
            seeded=bool(stored.get("seeded", False)),
            scale_kw=stored.get("scale_kw"),
            library=stored.get("library"),
            noise_scale_kw=stored.get("noise_scale_kw"),
            daily_target=None if not target else DailyTarget(**target),
            location=(None if not location
                      else (float(location["latitude"]), float(location["longitude"]))),
            public_steps=_public_steps(stored.get("public_steps")),
        )


PRIVACY: Final = PrivacyCodec()


# --- control ------------------------------------------------------------------------------


_CONTROL_FIELDS: Final = frozenset(f.name for f in fields(ControlSpec))

FORECAST_BEFORE_FORECASTERS: Final = "perfect"
"""The forecast of a control record without one: runs stored before forecasters existed
planned on perfect forecasts (the default of a new run is another)."""


class ControlCodec:
    """``runs.control`` and ``live_sessions.control``: the control settings
    (:class:`dpflex.core.controllers.ControlSpec`, whose defaults fill the other keys an
    older row did not write; keys of settings that no longer exist are ignored)."""

    @staticmethod
    def encode(record: ControlSpec) -> dict[str, Any]:
        return record.as_dict()

    @staticmethod
    def decode(stored: Mapping[str, Any]) -> ControlSpec:
        known = {k: v for k, v in stored.items() if k in _CONTROL_FIELDS}
        return ControlSpec(**{"forecast": FORECAST_BEFORE_FORECASTERS, **known})


CONTROL: Final = ControlCodec()


# --- metrics ------------------------------------------------------------------------------


LIVE_KEY: Final = "live"
"""While a run runs, its ``metrics`` column holds ``{LIVE_KEY: {...}}``: the tracking of
the steps finished so far, which its metrics replace once it has succeeded (a failed or
cancelled run keeps it). The column is shared (no migration: it is free until the run
ends); :class:`StoredMetrics` tells the two apart."""


@dataclass(frozen=True)
class StoredMetrics:
    """What a run's ``metrics`` column holds: the metrics of a succeeded run
    (:meth:`dpflex.core.metrics.RunMetrics.as_dict`, as many keys as the version that ran
    it wrote), or, while it runs, its live tracking (``steps_done``, ``timestamp``,
    ``run_end``, ``reference_kw``, ``fleet_power_kw``, ``pv_kw``); never both, or
    neither (nothing tracked yet)."""

    summary: Mapping[str, Any] | None = None
    live: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.summary is not None and self.live is not None:
            raise ValueError("a run's metrics column holds its metrics or its live tracking")

    @property
    def rmse_all_kw(self) -> float | None:
        """The run's tracking RMSE [kW] (None: no metrics, or none recorded)."""
        value = None if self.summary is None else self.summary.get("rmse_all_kw")
        return None if value is None else float(value)


class MetricsCodec:
    """``runs.metrics`` (nullable)."""

    @staticmethod
    def encode(record: StoredMetrics) -> dict[str, Any] | None:
        if record.live is not None:
            return {LIVE_KEY: dict(record.live)}
        return None if record.summary is None else dict(record.summary)

    @staticmethod
    def decode(stored: Mapping[str, Any] | None) -> StoredMetrics:
        if stored is None:
            return StoredMetrics()
        if LIVE_KEY in stored:
            live = stored[LIVE_KEY]
            return StoredMetrics(live=live if isinstance(live, Mapping) else None)
        return StoredMetrics(summary=stored)


METRICS: Final = MetricsCodec()


# --- accounting ---------------------------------------------------------------------------


_ACCOUNTING_FIELDS: Final = frozenset(f.name for f in fields(PrivacyAccounting))


class AccountingCodec:
    """``runs.accounting`` and ``live_sessions.accounting``: every privacy figure
    (:class:`dpflex.core.privacy.PrivacyAccounting`; the figures added later have defaults
    there, which fill the keys an older row did not write)."""

    @staticmethod
    def encode(record: PrivacyAccounting) -> dict[str, Any]:
        return record.as_dict()

    @staticmethod
    def decode(stored: Mapping[str, Any]) -> PrivacyAccounting:
        return PrivacyAccounting(**{k: v for k, v in stored.items()
                                    if k in _ACCOUNTING_FIELDS})


ACCOUNTING: Final = AccountingCodec()

