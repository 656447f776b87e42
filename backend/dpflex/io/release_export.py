"""What a public release shows: its CSV (``timestamp, step, reference_kw``) and JSON.

Both are built from plain values that are released anyway (the step timestamps, the
reference) and public settings (mechanism, epsilon, sensitivity); nothing here takes
``pv_kw``, the noise, the fleet power, the envelope, the buildings or any id or name.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ._csv import format_float, write_csv

RELEASE_COLUMNS = ("timestamp", "step", "reference_kw")

PRIVACY_FIELDS = (
    "mechanism", "epsilon_per_step", "epsilon_per_hour", "epsilon_per_day",
    "epsilon_per_day_basic", "epsilon_run_pure", "epsilon_run_approx", "delta_run_approx",
    "delta_per_step", "rho_per_step", "rho_run", "steps_per_hour", "steps_per_day",
    "sensitivity_kw", "noise_scale_kw", "method", "pv_source", "delta", "public_steps",
    "window_start", "window_end", "window_epsilon_pld", "window_epsilon_basic", "guarantee",
)
"""The privacy figures a release states: all derived from public settings (the
mechanism, its noise scale, the PV source's name and sensitivity): per step; over its
fullest 24 hours alone (``epsilon_per_day`` PLD at ``delta``, ``epsilon_per_day_basic``
basic composition); and the fullest 24-hour window of the source's ledger it touched,
with every release of the source before it (``window_*``, PLD and basic); and
``guarantee``, the same noise kept up every day, per step, 24 hours, 30 and 365 days (PLD
and basic)."""


def scope_text(mechanism: str, epsilon_per_step: float, epsilon_per_day: float,
               sensitivity_kw: float) -> str:
    """The plain-language scope of a release's guarantee."""
    kind = ("pure ε-differential privacy" if mechanism == "laplace"
            else "(ε, δ)-differential privacy")
    return (
        "This series is an aggregator's solar PV with random noise added by a "
        f"differential-privacy mechanism ({kind}). A change of up to {sensitivity_kw:.4g} kW "
        "in one step of the PV (the most one household can contribute) changes the "
        "probability of anything computed from this series by a factor of at most "
        f"e^ε, with ε = {epsilon_per_step:.4g} per step and {epsilon_per_day:.4g} over any "
        "24 hours. The guarantee covers this series and whatever is computed from it "
        "alone; it says nothing about other data, such as what the grid measures."
    )


def _reference(reference_kw: npt.ArrayLike, n: int) -> list[float]:
    ref = np.asarray(reference_kw, dtype=np.float64).ravel()
    if ref.shape != (n,):
        raise ValueError(f"reference_kw has {ref.size} values for {n} timestamps")
    if not np.all(np.isfinite(ref)):
        raise ValueError("reference_kw must be finite")
    return [float(v) for v in ref.tolist()]


def release_csv(timestamps: Sequence[str], reference_kw: npt.ArrayLike) -> str:
    """``timestamp, step, reference_kw``: one row per step (floats in their shortest
    exact form)."""
    ref = _reference(reference_kw, len(timestamps))
    rows = [(str(t), str(k), format_float(v)) for k, (t, v) in
            enumerate(zip(timestamps, ref, strict=True))]
    return write_csv(RELEASE_COLUMNS, rows)


def release_document(*, timestamps: Sequence[str], reference_kw: npt.ArrayLike,
                     t_step_h: float, privacy: Mapping[str, Any], released_at: str
                     ) -> dict[str, Any]:
    """The public JSON of a release.

    Parameters
    ----------
    timestamps : ISO 8601 start of each released step
    reference_kw : the released reference [kW]
    t_step_h : step length [h]
    privacy : at least the keys of :data:`PRIVACY_FIELDS` (others are dropped)
    released_at : ISO 8601 time of the release

    Returns
    -------
    dict
        ``{"released_at", "steps", "t_step_h", "start", "end", "privacy", "scope",
        "columns", "data": {column: [...]}}``
    """
    ref = _reference(reference_kw, len(timestamps))
    facts = {k: privacy.get(k) for k in PRIVACY_FIELDS}
    return {
        "released_at": released_at,
        "steps": len(ref),
        "t_step_h": float(t_step_h),
        "start": str(timestamps[0]) if timestamps else None,
        "end": str(timestamps[-1]) if timestamps else None,
        "privacy": facts,
        "scope": scope_text(str(privacy["mechanism"]), float(privacy["epsilon_per_step"]),
                            float(privacy["epsilon_per_day"]), float(privacy["sensitivity_kw"])),
        "columns": list(RELEASE_COLUMNS),
        "data": {"timestamp": [str(t) for t in timestamps], "step": list(range(len(ref))),
                 "reference_kw": ref},
    }
