"""Realised-noise audit: how far what the grid sees departs from the released noise.

The guarantee covers the released reference ``reference_kw = pv_kw - noise_kw`` and what
is computed from it alone (docs/privacy.md). The grid does not see the
reference: it sees the net signal ``pv_kw - fleet_power_kw``. With perfect tracking
(``fleet_power_kw = reference_kw``) that signal would be exactly the sampled noise; in
fact it is the *realised* noise ``pv_kw - fleet_power_kw``, which departs from the
sampled noise by ``reference_kw - fleet_power_kw`` (minus the tracking error). The
departure depends on the buildings' private states: it is private, for the operator
only, and carries no guarantee.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dpflex.core.errors import InvalidParameterError

FloatArray = npt.NDArray[np.float64]

SCOPE_SENTENCE = (
    "Only the released reference carries the differential-privacy guarantee: what the grid "
    "sees, PV minus fleet power, departs from the sampled noise by the tracking error, "
    "which depends on the buildings' private states and is not covered."
)


@dataclass(frozen=True, eq=False)
class RealisedNoiseAudit:
    """The sampled noise against the noise the grid actually sees.

    Attributes
    ----------
    sampled_noise_kw : the released noise, pv_kw - reference_kw [kW]
    realised_noise_kw : what the grid sees, pv_kw - fleet_power_kw [kW]
    departure_kw : realised - sampled noise = reference_kw - fleet_power_kw [kW]
    steps : steps with finite values (used in the figures below)
    rms_sampled_noise_kw, rms_realised_noise_kw, rms_departure_kw : root mean squares [kW]
    mean_departure_kw : mean departure [kW]
    max_abs_departure_kw : largest |departure| [kW]
    correlation : Pearson correlation of sampled and realised noise [-] (None when either
        is constant)
    """

    sampled_noise_kw: FloatArray
    realised_noise_kw: FloatArray
    departure_kw: FloatArray
    steps: int
    rms_sampled_noise_kw: float
    rms_realised_noise_kw: float
    rms_departure_kw: float
    mean_departure_kw: float
    max_abs_departure_kw: float
    correlation: float | None

    def figures(self) -> dict[str, float | int | None]:
        """The summary figures as a JSON-ready dict."""
        return {"steps": self.steps, "rms_sampled_noise_kw": self.rms_sampled_noise_kw,
                "rms_realised_noise_kw": self.rms_realised_noise_kw,
                "rms_departure_kw": self.rms_departure_kw,
                "mean_departure_kw": self.mean_departure_kw,
                "max_abs_departure_kw": self.max_abs_departure_kw,
                "correlation": self.correlation}


def _vector(name: str, values: npt.ArrayLike) -> FloatArray:
    arr = np.array([math.nan if v is None else v for v in np.asarray(values, dtype=object)],
                   dtype=np.float64)
    if arr.ndim != 1:
        raise InvalidParameterError(name, f"must be a 1-D vector, got shape {arr.shape}")
    return arr


def _rms(x: FloatArray) -> float:
    return float(math.sqrt(np.mean(x ** 2)))


def realised_noise_audit(pv_kw: npt.ArrayLike, reference_kw: npt.ArrayLike,
                         fleet_power_kw: npt.ArrayLike) -> RealisedNoiseAudit:
    """Audit of the noise the grid sees against the noise that was released.

    Parameters
    ----------
    pv_kw : PV of each step [kW] (private)
    reference_kw : the released reference [kW]
    fleet_power_kw : the fleet's power [kW] (private)

    Returns
    -------
    RealisedNoiseAudit
        its statistics over the steps where all three are finite

    Raises
    ------
    InvalidParameterError
        vectors of different lengths, or no step with finite values.
    """
    pv = _vector("pv_kw", pv_kw)
    ref = _vector("reference_kw", reference_kw)
    fleet = _vector("fleet_power_kw", fleet_power_kw)
    if not pv.shape == ref.shape == fleet.shape:
        raise InvalidParameterError(
            "fleet_power_kw", f"pv_kw, reference_kw and fleet_power_kw have {pv.size}, "
            f"{ref.size} and {fleet.size} steps")
    sampled = pv - ref
    realised = pv - fleet
    departure = realised - sampled
    ok = np.isfinite(realised) & np.isfinite(sampled)
    if not ok.any():
        raise InvalidParameterError("fleet_power_kw", "no step has finite values")
    s, r, d = sampled[ok], realised[ok], departure[ok]
    correlation = None
    if np.std(s) > 0 and np.std(r) > 0:
        correlation = float(np.corrcoef(s, r)[0, 1])
    for arr in (sampled, realised, departure):
        arr.setflags(write=False)
    return RealisedNoiseAudit(
        sampled_noise_kw=sampled, realised_noise_kw=realised,
        departure_kw=departure, steps=int(ok.sum()),
        rms_sampled_noise_kw=_rms(s), rms_realised_noise_kw=_rms(r), rms_departure_kw=_rms(d),
        mean_departure_kw=float(np.mean(d)), max_abs_departure_kw=float(np.max(np.abs(d))),
        correlation=correlation)
