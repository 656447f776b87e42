"""The privacy budget ledger of a profile's data (docs/privacy.md).

Every release of a run's reference spends privacy on the steps it covers. Releases of
the same data compose: on a step covered by several releases their epsilons add up
(basic composition). The budget is stated as epsilon per any 24-hour window: for every
window ``[s, s + 24 h)`` the epsilon of all releases' steps *starting* inside it, summed,
must stay at or below the cap (the half-open step-start convention of
:func:`dpflex.core.privacy.privacy_accounting`, so one Laplace release of 10-minute steps
at epsilon 0.1 spends 144 x 0.1 = 14.4 per day here as there).

- Laplace: each step spends its pure epsilon.
- Gaussian: each step is rho-zCDP; the ledger converts rho to epsilon at the
  organisation's delta with :func:`dpflex.core.privacy.zcdp_to_epsilon` (the conversion
  the run accounting uses) and adds that epsilon; the deltas add up too and are shown.

The ledger follows the data, not the upload: :func:`data_fingerprint` hashes the
profile's step instants and ``pv_kw``, so a re-upload of the same data shares its
budget. Instants are compared as integer microseconds since the epoch (UTC), so steps of
any length (10 min, 1 h, 1/7 h) and timestamps with any UTC offset line up exactly.
"""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import numpy as np
import numpy.typing as npt

from dpflex.core.budget_figures import epsilon_left
from dpflex.core.errors import PrivacyBudgetExceededError, PrivacyParameterError
from dpflex.core.privacy import PrivacySpec, opendp_measurement, zcdp_to_epsilon

WINDOW_H = 24.0
"""Length of the budget window [h]."""

BUDGET_TOLERANCE = 1e-9
"""Relative slack of the cap check, so that float sums that fit exactly (3 x 14.4 against
a cap of 43.2) are accepted; it lets a window exceed the cap by at most 1e-9 of it."""

FINGERPRINT_VERSION = b"dpflex-profile-data-v1"

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_US_PER_H = 3_600_000_000


def _instant_us(t: datetime) -> int:
    """Microseconds since the epoch of an aware datetime (exact integer)."""
    if t.tzinfo is None or t.utcoffset() is None:
        raise PrivacyParameterError("timestamp", f"must carry a UTC offset, got {t.isoformat()}")
    delta = t - _EPOCH
    return (delta.days * 86_400 + delta.seconds) * 1_000_000 + delta.microseconds


def data_fingerprint(timestamps: Sequence[datetime], pv_kw: npt.ArrayLike) -> str:
    """SHA-256 (hex) of a profile's data: each step's instant and PV, in order.

    Two uploads of the same measurements share a fingerprint whatever the file looked
    like (column order, number format, other columns, the UTC offset the timestamps were
    written in); a change of one PV value or one instant changes it.

    Parameters
    ----------
    timestamps : start of each step, timezone-aware
    pv_kw : PV of each step [kW] (as stored, i.e. after clipping)

    Returns
    -------
    str
        64 hex characters
    """
    pv = np.asarray(pv_kw, dtype=np.float64).ravel()
    if pv.shape != (len(timestamps),):
        raise PrivacyParameterError(
            "pv_kw", f"has {pv.size} values for {len(timestamps)} timestamps")
    digest = hashlib.sha256(FINGERPRINT_VERSION)
    digest.update(struct.pack("<q", len(timestamps)))
    for t, value in zip(timestamps, pv.tolist(), strict=True):
        # + 0.0 turns -0.0 into 0.0: the same measurement either way
        digest.update(struct.pack("<qd", _instant_us(t), value + 0.0))
    return digest.hexdigest()


@dataclass(frozen=True)
class StepSpend:
    """What one step of a release spends.

    Attributes
    ----------
    mechanism : ``"laplace"`` or ``"gaussian"``
    epsilon_per_step : epsilon the ledger adds per step [-] (Gaussian: converted at
        ``delta_per_step``)
    rho_per_step : zCDP budget of one step [-] (Laplace: epsilon^2 / 2)
    delta_per_step : the delta of ``epsilon_per_step`` [-]; None for Laplace (pure DP)
    """

    mechanism: str
    epsilon_per_step: float
    rho_per_step: float
    delta_per_step: float | None


def step_spend(spec: PrivacySpec, delta: float) -> StepSpend:
    """The per-step spend of a release made under ``spec``.

    Laplace: the pure epsilon of the mechanism's privacy map. Gaussian: its rho, and the
    epsilon of that rho at ``delta`` (the organisation's delta), by
    :func:`dpflex.core.privacy.zcdp_to_epsilon`.

    Raises
    ------
    PrivacyParameterError
        ``delta`` outside (0, 1), or a rho too large to convert.
    """
    if not (isinstance(delta, float | int) and 0.0 < float(delta) < 1.0):
        raise PrivacyParameterError("delta", f"must lie strictly between 0 and 1, got {delta!r}")
    privacy_map = float(opendp_measurement(spec).map(spec.sensitivity_kw))
    if spec.mechanism == "laplace":
        return StepSpend("laplace", privacy_map, privacy_map ** 2 / 2.0, None)
    epsilon = zcdp_to_epsilon(privacy_map, float(delta))
    if not math.isfinite(epsilon):
        raise PrivacyParameterError(
            "epsilon", f"rho {privacy_map:.6g} per step cannot be converted to epsilon at "
            f"delta {delta:g}")
    return StepSpend("gaussian", epsilon, privacy_map, float(delta))


@dataclass(frozen=True)
class ReleaseSteps:
    """The steps one release covers and what each spends.

    Attributes
    ----------
    step_starts : start of each covered step, timezone-aware
    epsilon_per_step : [-], > 0
    delta_per_step : [-], 0 for pure DP
    """

    step_starts: Sequence[datetime]
    epsilon_per_step: float
    delta_per_step: float = 0.0


@dataclass(frozen=True)
class WindowSpend:
    """One 24-hour window of a ledger, before and after a release.

    Attributes
    ----------
    start, end : the window [start, end), UTC
    epsilon_spent : epsilon already spent in it [-]
    epsilon_release : what the release adds to it [-]
    epsilon_cap : the budget per 24-hour window [-] (None: not set)
    delta_spent : deltas of the steps already in it, added up [-]
    delta_release : what the release adds [-]
    """

    start: datetime
    end: datetime
    epsilon_spent: float
    epsilon_release: float
    epsilon_cap: float | None
    delta_spent: float = 0.0
    delta_release: float = 0.0

    @property
    def epsilon_after(self) -> float:
        return self.epsilon_spent + self.epsilon_release

    @property
    def epsilon_remaining(self) -> float | None:
        """What remains of the cap before the release [-] (see :func:`epsilon_left`)."""
        return None if self.epsilon_cap is None else epsilon_left(self.epsilon_cap,
                                                                  self.epsilon_spent)

    @property
    def epsilon_remaining_after(self) -> float | None:
        """What would remain after the release [-]; 0 when it uses the rest or does not
        fit (``fits`` says which), never negative (see :func:`epsilon_left`)."""
        return None if self.epsilon_cap is None else epsilon_left(self.epsilon_cap,
                                                                  self.epsilon_after)

    @property
    def fits(self) -> bool:
        """The release keeps this window within the cap (with :data:`BUDGET_TOLERANCE`)."""
        if self.epsilon_cap is None:
            return False
        return self.epsilon_after <= self.epsilon_cap * (1.0 + BUDGET_TOLERANCE)

    def as_dict(self) -> dict[str, object]:
        return {"window_start": self.start.isoformat(), "window_end": self.end.isoformat(),
                "epsilon_spent": self.epsilon_spent, "epsilon_release": self.epsilon_release,
                "epsilon_after": self.epsilon_after, "epsilon_cap": self.epsilon_cap,
                "epsilon_remaining": self.epsilon_remaining,
                "epsilon_remaining_after": self.epsilon_remaining_after,
                "delta_spent": self.delta_spent, "delta_release": self.delta_release,
                "fits": self.fits}


def _masses(releases: Sequence[ReleaseSteps]) -> tuple[npt.NDArray[np.int64],
                                                         npt.NDArray[np.float64],
                                                         npt.NDArray[np.float64]]:
    """Distinct step instants (sorted, us) and the epsilon and delta spent at each."""
    eps: dict[int, list[float]] = {}
    dlt: dict[int, list[float]] = {}
    for release in releases:
        if not (math.isfinite(release.epsilon_per_step) and release.epsilon_per_step > 0):
            raise PrivacyParameterError(
                "epsilon_per_step", f"must be a finite number > 0, got "
                f"{release.epsilon_per_step!r}")
        seen: set[int] = set()
        for t in release.step_starts:
            us = _instant_us(t)
            if us in seen:
                raise PrivacyParameterError("timestamp", f"step {t.isoformat()} appears twice "
                                            "in one release")
            seen.add(us)
            eps.setdefault(us, []).append(release.epsilon_per_step)
            dlt.setdefault(us, []).append(release.delta_per_step)
    instants = np.array(sorted(eps), dtype=np.int64)
    return (instants, np.array([math.fsum(eps[int(u)]) for u in instants], dtype=np.float64),
            np.array([math.fsum(dlt[int(u)]) for u in instants], dtype=np.float64))


def _window_sums(instants: npt.NDArray[np.int64], mass: npt.NDArray[np.float64],
                 starts: npt.NDArray[np.int64], window_us: int) -> npt.NDArray[np.float64]:
    """For each window start s: the mass at instants in [s, s + window)."""
    if instants.size == 0:
        return np.zeros(starts.size, dtype=np.float64)
    lo = np.searchsorted(instants, starts, side="left")
    hi = np.searchsorted(instants, starts + window_us, side="left")
    cumulative = np.concatenate(([0.0], np.cumsum(mass)))
    sums: npt.NDArray[np.float64] = cumulative[hi] - cumulative[lo]
    # differences of a running sum can leave -1e-17 where nothing was spent
    return np.where(hi > lo, np.maximum(sums, 0.0), 0.0)


def _window_us(window_h: float) -> int:
    if not (math.isfinite(window_h) and window_h > 0):
        raise PrivacyParameterError("window_h", f"must be a finite number > 0, got {window_h!r}")
    return round(window_h * _US_PER_H)


@dataclass(frozen=True)
class LedgerWindows:
    """Epsilon spent in the 24-hour window starting at each step of a ledger.

    Attributes
    ----------
    starts : window starts (every distinct step instant), UTC
    epsilon : epsilon spent in [start, start + 24 h) [-]
    delta : deltas spent there, added up [-]
    """

    starts: tuple[datetime, ...]
    epsilon: npt.NDArray[np.float64]
    delta: npt.NDArray[np.float64]

    @property
    def epsilon_max(self) -> float:
        """The most any 24-hour window holds [-] (0 for an empty ledger)."""
        return float(self.epsilon.max()) if self.epsilon.size else 0.0


def ledger_windows(releases: Sequence[ReleaseSteps], window_h: float = WINDOW_H
                   ) -> LedgerWindows:
    """Epsilon per 24-hour window of a ledger, one window per distinct step start.

    Among all windows [s, s + 24 h) the sums change only when s passes a step start, and
    the window starting *at* a step holds every step that any window between it and the
    previous step start holds, so these windows include the worst one.
    """
    span = _window_us(window_h)
    instants, eps, dlt = _masses(releases)
    eps_sums = _window_sums(instants, eps, instants, span)
    dlt_sums = _window_sums(instants, dlt, instants, span)
    starts = tuple(_EPOCH + timedelta(microseconds=int(u)) for u in instants)
    return LedgerWindows(starts=starts, epsilon=eps_sums, delta=dlt_sums)


def worst_window(existing: Sequence[ReleaseSteps], release: ReleaseSteps,
                 epsilon_cap: float | None, window_h: float = WINDOW_H) -> WindowSpend:
    """The 24-hour window that ``release`` would fill most, among those it touches.

    Windows that the release does not touch are left out: a cap lowered after earlier
    releases does not block a release on other days.

    Parameters
    ----------
    existing : releases already in the ledger (revoked ones too: what was published
        stays spent)
    release : the release to check
    epsilon_cap : budget per 24-hour window [-], None when not set
    window_h : window length [h]

    Returns
    -------
    WindowSpend
        the window with the largest epsilon after the release (the earliest on a tie)
    """
    if not release.step_starts:
        raise PrivacyParameterError("steps", "a release covers at least one step")
    span = _window_us(window_h)
    old_t, old_eps, old_dlt = _masses(existing)
    new_t, new_eps, new_dlt = _masses([release])
    # worst windows start at a step start of either side (see ledger_windows)
    starts = np.union1d(old_t, new_t)
    added = _window_sums(new_t, new_eps, starts, span)
    touched = added > 0
    starts, added = starts[touched], added[touched]
    before = _window_sums(old_t, old_eps, starts, span)
    after = before + added
    best = int(np.argmax(after))
    start_us = int(starts[best])
    return WindowSpend(
        start=_EPOCH + timedelta(microseconds=start_us),
        end=_EPOCH + timedelta(microseconds=start_us + span),
        epsilon_spent=float(before[best]),
        epsilon_release=float(added[best]),
        epsilon_cap=epsilon_cap,
        delta_spent=float(_window_sums(old_t, old_dlt, starts[best:best + 1], span)[0]),
        delta_release=float(_window_sums(new_t, new_dlt, starts[best:best + 1], span)[0]),
    )


def check_release(existing: Sequence[ReleaseSteps], release: ReleaseSteps,
                  epsilon_cap: float, window_h: float = WINDOW_H) -> WindowSpend:
    """The worst window of ``release``; raises when it would exceed ``epsilon_cap``.

    Parameters
    ----------
    existing, release, window_h : as :func:`worst_window`
    epsilon_cap : budget per 24-hour window [-], finite, > 0

    Returns
    -------
    WindowSpend
        the window the release fills most (it fits)

    Raises
    ------
    PrivacyBudgetExceededError
        naming that window, what is spent there and what remains.
    """
    if not (math.isfinite(epsilon_cap) and epsilon_cap > 0):
        raise PrivacyParameterError("epsilon_cap",
                                    f"must be a finite number > 0, got {epsilon_cap!r}")
    window = worst_window(existing, release, epsilon_cap, window_h)
    if not window.fits:
        raise PrivacyBudgetExceededError(
            window_start=window.start.isoformat(), window_end=window.end.isoformat(),
            epsilon_spent=window.epsilon_spent, epsilon_release=window.epsilon_release,
            epsilon_cap=epsilon_cap)
    return window


__all__ = [
    "BUDGET_TOLERANCE", "WINDOW_H", "LedgerWindows", "ReleaseSteps", "StepSpend",
    "WindowSpend", "check_release", "data_fingerprint", "ledger_windows", "step_spend",
    "worst_window",
]
