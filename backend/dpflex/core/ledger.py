"""The privacy ledger of a PV source: spends per instant, composed per 24-hour window
(docs/privacy.md, "Ledger").

A release spends on each instant (step start, UTC) it covers, on its PV source's ledger:
one spend per (instant, draw of noise), whichever profile, upload or run it came from.
A spend is a mechanism and its noise scale b [kW]; what it costs is computed from b
against the source's sensitivity Delta Q (Laplace: epsilon = Delta Q / b per step), never
from what the run claimed.

The budget is (epsilon, delta) per any 24-hour window: for every window ``[s, s + 24 h)``
the spends *starting* inside it are composed with the privacy loss distribution
(:func:`dpflex.core.accounting.composed_epsilon`) at the organisation's delta, and the
result must stay at or below the budget; basic composition
(:func:`dpflex.core.accounting.basic_epsilon`, the sum of pure epsilons) is shown beside
it as an upper bound. Among all windows the spends change only when ``s`` passes an
instant, and the window starting *at* an instant holds every spend of any window between
it and the previous instant, so the windows starting at the ledger's instants include the
worst one.

A window's spends are a multiset of (mechanism, b) groups with counts, and composing is
monotone in the counts. The check first composes the largest count of each group over all
windows the release touches (an upper bound of every one of them: when it fits, all fit);
otherwise it composes the windows whose counts no other window dominates, each distinct
multiset once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import numpy as np
import numpy.typing as npt

from dpflex.core.accounting import StepMechanism, basic_epsilon, composed_epsilon
from dpflex.core.budget_figures import epsilon_left
from dpflex.core.errors import PrivacyBudgetExceededError, PrivacyParameterError

WINDOW_H = 24.0
"""Length of the budget window [h]."""

BUDGET_TOLERANCE = 1e-9
"""Relative slack of the budget check, so that a composition that fits exactly (three
draws against a budget made of three) is accepted despite float rounding; it lets a
window exceed the budget by at most 1e-9 of it."""

PLD_MAX_EPSILON_PER_STEP = 20.0
"""A Laplace step whose own epsilon exceeds this (noise scale below Delta Q / 20) is
composed by basic composition instead of PLD: such a step reveals its value to within a
few percent of Delta Q, the PLD figure is nearly as large (one step alone already spends
its epsilon minus 2 delta), and its loss grid would be very costly to compute."""

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_US_PER_H = 3_600_000_000

Groups = tuple[tuple[StepMechanism, int], ...]


def instant_us(t: datetime) -> int:
    """Microseconds since the epoch of an aware datetime (exact integer), so instants
    written with any UTC offset and steps of any length line up exactly."""
    if t.tzinfo is None or t.utcoffset() is None:
        raise PrivacyParameterError("timestamp", f"must carry a UTC offset, got {t.isoformat()}")
    delta = t - _EPOCH
    return (delta.days * 86_400 + delta.seconds) * 1_000_000 + delta.microseconds


def instant_of_us(us: int) -> datetime:
    return _EPOCH + timedelta(microseconds=int(us))


@dataclass(frozen=True)
class Spend:
    """One draw's spend at one instant of the ledger.

    Attributes
    ----------
    instant : the step's start, timezone-aware
    mechanism : ``"laplace"`` or ``"gaussian"``
    noise_scale_kw : Laplace b or Gaussian sigma [kW], > 0
    """

    instant: datetime
    mechanism: str
    noise_scale_kw: float


def step_mechanism(mechanism: str, noise_scale_kw: float, sensitivity_kw: float
                   ) -> StepMechanism:
    """What one spend is for the accountant: its noise against the source's Delta Q."""
    if not (math.isfinite(noise_scale_kw) and noise_scale_kw > 0):
        raise PrivacyParameterError("noise_scale_kw", f"must be a finite number > 0 kW, got "
                                    f"{noise_scale_kw!r}")
    if not (math.isfinite(sensitivity_kw) and sensitivity_kw > 0):
        raise PrivacyParameterError("sensitivity_kw", f"must be a finite number > 0 kW, got "
                                    f"{sensitivity_kw!r}")
    return StepMechanism(mechanism=mechanism, noise_scale_kw=float(noise_scale_kw),
                         sensitivity_kw=float(sensitivity_kw))


class Composer:
    """PLD and basic epsilon of multisets of (mechanism, b) groups at one delta and one
    Delta Q, each distinct multiset composed once."""

    def __init__(self, sensitivity_kw: float, delta: float) -> None:
        if not (math.isfinite(delta) and 0.0 < delta < 1.0):
            raise PrivacyParameterError("delta", f"must lie strictly between 0 and 1, got "
                                        f"{delta!r}")
        self.sensitivity_kw = float(sensitivity_kw)
        self.delta = float(delta)
        self._pld: dict[Groups, float] = {}
        self.compositions = 0
        """how many PLD compositions were computed (the rest came from the cache)"""

    def groups(self, keys: Sequence[tuple[str, float]], counts: Sequence[int]) -> Groups:
        return tuple((step_mechanism(m, b, self.sensitivity_kw), int(n))
                     for (m, b), n in zip(keys, counts, strict=True) if n > 0)

    def pld(self, groups: Groups) -> float:
        """PLD epsilon of the groups at :attr:`delta` (basic composition, an upper bound,
        once one step of a Laplace group alone exceeds :data:`PLD_MAX_EPSILON_PER_STEP`)."""
        if not groups:
            return 0.0
        if groups not in self._pld:
            if _too_revealing(groups):
                self._pld[groups] = self.basic(groups)
            else:
                self.compositions += 1
                self._pld[groups] = float(composed_epsilon(list(groups), self.delta))
        return self._pld[groups]

    def basic(self, groups: Groups) -> float:
        """Basic composition: the sum of the per-step epsilons [-] (Laplace: Delta Q / b
        each)."""
        if not groups:
            return 0.0
        if not _too_revealing(groups):
            return float(basic_epsilon(list(groups), self.delta))
        laplace = [(m, n) for m, n in groups if m.mechanism == "laplace"]
        others = [(m, n) for m, n in groups if m.mechanism != "laplace"]
        total = math.fsum(n * m.sensitivity_kw / m.noise_scale_kw for m, n in laplace)
        return total + (float(basic_epsilon(others, self.delta)) if others else 0.0)


def _too_revealing(groups: Groups) -> bool:
    """One Laplace step alone spends more than :data:`PLD_MAX_EPSILON_PER_STEP`."""
    return any(m.mechanism == "laplace"
               and m.sensitivity_kw / m.noise_scale_kw > PLD_MAX_EPSILON_PER_STEP
               for m, _ in groups)


@dataclass(frozen=True)
class WindowSpend:
    """One 24-hour window of a source's ledger, before and after a release.

    Attributes
    ----------
    start, end : the window [start, end), UTC
    epsilon_spent, epsilon_after : PLD epsilon of its spends before / after the release [-]
    epsilon_basic_spent, epsilon_basic_after : the same by basic composition [-]
    spends_before, spends_release : how many spends it held / the release adds
    epsilon_cap : the budget per 24-hour window [-] (None: not set)
    delta : the delta of the budget [-]
    """

    start: datetime
    end: datetime
    epsilon_spent: float
    epsilon_after: float
    epsilon_basic_spent: float
    epsilon_basic_after: float
    spends_before: int
    spends_release: int
    epsilon_cap: float | None
    delta: float

    @property
    def epsilon_release(self) -> float:
        """What the release adds to the window's PLD epsilon [-]."""
        return max(0.0, self.epsilon_after - self.epsilon_spent)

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
        """The release keeps this window within the budget (with
        :data:`BUDGET_TOLERANCE`)."""
        if self.epsilon_cap is None:
            return False
        return self.epsilon_after <= self.epsilon_cap * (1.0 + BUDGET_TOLERANCE)

    def as_dict(self) -> dict[str, object]:
        return {"window_start": self.start.isoformat(), "window_end": self.end.isoformat(),
                "epsilon_spent": self.epsilon_spent, "epsilon_release": self.epsilon_release,
                "epsilon_after": self.epsilon_after,
                "epsilon_basic_spent": self.epsilon_basic_spent,
                "epsilon_basic_after": self.epsilon_basic_after,
                "spends_before": self.spends_before, "spends_release": self.spends_release,
                "epsilon_cap": self.epsilon_cap, "delta": self.delta,
                "epsilon_remaining": self.epsilon_remaining,
                "epsilon_remaining_after": self.epsilon_remaining_after,
                "fits": self.fits}


def _window_us(window_h: float) -> int:
    if not (math.isfinite(window_h) and window_h > 0):
        raise PrivacyParameterError("window_h", f"must be a finite number > 0, got {window_h!r}")
    return round(window_h * _US_PER_H)


def _by_group(spends: Sequence[Spend]) -> dict[tuple[str, float], npt.NDArray[np.int64]]:
    """Sorted instants (us, with repeats) of each (mechanism, b) group."""
    out: dict[tuple[str, float], list[int]] = {}
    for s in spends:
        out.setdefault((s.mechanism, float(s.noise_scale_kw)), []).append(instant_us(s.instant))
    return {k: np.sort(np.array(v, dtype=np.int64)) for k, v in out.items()}


def _counts(instants: npt.NDArray[np.int64] | None, starts: npt.NDArray[np.int64],
            span: int) -> npt.NDArray[np.int64]:
    """For each window start s: how many instants lie in [s, s + span)."""
    if instants is None or instants.size == 0:
        return np.zeros(starts.size, dtype=np.int64)
    lo = np.searchsorted(instants, starts, side="left")
    hi = np.searchsorted(instants, starts + span, side="left")
    return (hi - lo).astype(np.int64)


def _undominated(vectors: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Indices of the rows no other row dominates (>= everywhere, > somewhere); of equal
    rows the first."""
    keep: list[int] = []
    order = np.argsort(-vectors.sum(axis=1), kind="stable")
    for i in order:
        v = vectors[i]
        if not any(bool(np.all(vectors[j] >= v)) for j in keep):
            keep.append(int(i))
    return np.array(keep, dtype=np.int64)


@dataclass(frozen=True)
class _Windows:
    keys: list[tuple[str, float]]
    starts: npt.NDArray[np.int64]
    before: npt.NDArray[np.int64]
    after: npt.NDArray[np.int64]


def _touched_windows(existing: Sequence[Spend], release: Sequence[Spend], span: int
                     ) -> _Windows:
    old = _by_group(existing)
    new = _by_group(release)
    keys = sorted(set(old) | set(new))
    new_t = np.unique(np.concatenate([new[k] for k in new]))
    all_t = np.unique(np.concatenate([new_t, *[old[k] for k in old]]))
    # windows starting at an instant of the ledger that hold an instant of the release
    lo = np.searchsorted(new_t, all_t, side="left")
    hi = np.searchsorted(new_t, all_t + span, side="left")
    starts = all_t[hi > lo]
    before = np.stack([_counts(old.get(k), starts, span) for k in keys], axis=1)
    added = np.stack([_counts(new.get(k), starts, span) for k in keys], axis=1)
    return _Windows(keys=keys, starts=starts, before=before, after=before + added)


def _window(w: _Windows, i: int, composer: Composer, span: int, cap: float | None
            ) -> WindowSpend:
    g_before = composer.groups(w.keys, list(w.before[i]))
    g_after = composer.groups(w.keys, list(w.after[i]))
    start = int(w.starts[i])
    return WindowSpend(
        start=instant_of_us(start), end=instant_of_us(start + span),
        epsilon_spent=composer.pld(g_before), epsilon_after=composer.pld(g_after),
        epsilon_basic_spent=composer.basic(g_before),
        epsilon_basic_after=composer.basic(g_after),
        spends_before=int(w.before[i].sum()),
        spends_release=int((w.after[i] - w.before[i]).sum()),
        epsilon_cap=cap, delta=composer.delta)


def worst_window(existing: Sequence[Spend], release: Sequence[Spend], *, sensitivity_kw: float,
                 delta: float, epsilon_cap: float | None, window_h: float = WINDOW_H,
                 composer: Composer | None = None) -> WindowSpend:
    """The 24-hour window that ``release`` fills most (PLD), among those it touches.

    Windows the release does not touch are left out: a budget lowered after earlier
    releases does not block a release on other days. With a budget, the search stops at
    the first window found over it (the one with the largest basic epsilon among the
    undominated ones), so that a refusal costs few compositions.

    Parameters
    ----------
    existing : spends already on the source's ledger
    release : the spends the release adds (at least one)
    sensitivity_kw : the source's Delta Q [kW]
    delta : the delta of the budget [-]
    epsilon_cap : budget per 24-hour window [-], None when not set
    window_h : window length [h]
    composer : a :class:`Composer` to reuse (its cache), else a new one

    Returns
    -------
    WindowSpend
        the fullest window after the release, or the first one found over the budget
    """
    if not release:
        raise PrivacyParameterError("steps", "a release spends on at least one instant")
    span = _window_us(window_h)
    comp = composer or Composer(sensitivity_kw, delta)
    w = _touched_windows(existing, release, span)
    bound = w.after.max(axis=0)
    hit = np.flatnonzero(np.all(w.after == bound, axis=1))
    if hit.size:  # one window holds every group's largest count: it is the worst
        return _window(w, int(hit[0]), comp, span, epsilon_cap)
    bound_fits = (epsilon_cap is not None and comp.pld(comp.groups(w.keys, list(bound)))
                  <= epsilon_cap * (1.0 + BUDGET_TOLERANCE))
    front = _undominated(w.after)
    basic = [comp.basic(comp.groups(w.keys, list(w.after[i]))) for i in front]
    worst: WindowSpend | None = None
    for i in front[np.argsort(basic, kind="stable")[::-1]]:
        window = _window(w, int(i), comp, span, epsilon_cap)
        if epsilon_cap is not None and not bound_fits and not window.fits:
            return window
        if worst is None or window.epsilon_after > worst.epsilon_after:
            worst = window
    assert worst is not None
    return worst


def check_release(existing: Sequence[Spend], release: Sequence[Spend], *, sensitivity_kw: float,
                  delta: float, epsilon_cap: float, window_h: float = WINDOW_H) -> WindowSpend:
    """The fullest window of ``release`` (as :func:`worst_window`); raises when a window
    would exceed ``epsilon_cap``.

    Raises
    ------
    PrivacyBudgetExceededError
        naming that window, what is spent there and what remains.
    """
    if not (math.isfinite(epsilon_cap) and epsilon_cap > 0):
        raise PrivacyParameterError("epsilon_cap",
                                    f"must be a finite number > 0, got {epsilon_cap!r}")
    window = worst_window(existing, release, sensitivity_kw=sensitivity_kw, delta=delta,
                          epsilon_cap=epsilon_cap, window_h=window_h)
    if not window.fits:
        raise PrivacyBudgetExceededError(
            window_start=window.start.isoformat(), window_end=window.end.isoformat(),
            epsilon_spent=window.epsilon_spent, epsilon_release=window.epsilon_release,
            epsilon_cap=epsilon_cap)
    return window


@dataclass(frozen=True)
class LedgerWindows:
    """The composed spends of the 24-hour window starting at each instant of a ledger.

    Attributes
    ----------
    starts : window starts (every distinct instant), UTC
    epsilon : PLD epsilon of the spends in [start, start + 24 h) [-]
    epsilon_basic : the same by basic composition [-]
    spends : how many spends each window holds
    """

    starts: tuple[datetime, ...]
    epsilon: npt.NDArray[np.float64]
    epsilon_basic: npt.NDArray[np.float64]
    spends: npt.NDArray[np.int64]

    @property
    def epsilon_max(self) -> float:
        """The most any 24-hour window holds, PLD [-] (0 for an empty ledger)."""
        return float(self.epsilon.max()) if self.epsilon.size else 0.0

    @property
    def epsilon_basic_max(self) -> float:
        return float(self.epsilon_basic.max()) if self.epsilon_basic.size else 0.0


def ledger_windows(spends: Sequence[Spend], *, sensitivity_kw: float | None, delta: float,
                   window_h: float = WINDOW_H, pld: bool = True) -> LedgerWindows:
    """PLD and basic epsilon of the 24-hour window starting at each instant of a ledger
    (``sensitivity_kw`` None: the source has no Delta Q, every figure is nan; ``pld``
    False: the PLD figures are left nan)."""
    span = _window_us(window_h)
    groups = _by_group(spends)
    keys = sorted(groups)
    starts = (np.unique(np.concatenate([groups[k] for k in keys])) if keys
              else np.zeros(0, dtype=np.int64))
    counts = (np.stack([_counts(groups[k], starts, span) for k in keys], axis=1) if keys
              else np.zeros((0, 0), dtype=np.int64))
    n = starts.size
    pld_eps = np.full(n, math.nan)
    basic = np.full(n, math.nan)
    if sensitivity_kw is not None:
        comp = Composer(sensitivity_kw, delta)
        rows: dict[tuple[int, ...], tuple[float, float]] = {}
        for i in range(n):
            key = tuple(int(c) for c in counts[i])
            if key not in rows:
                g = comp.groups(keys, list(key))
                rows[key] = (comp.pld(g) if pld else math.nan, comp.basic(g))
            pld_eps[i], basic[i] = rows[key]
    return LedgerWindows(starts=tuple(instant_of_us(int(u)) for u in starts), epsilon=pld_eps,
                         epsilon_basic=basic,
                         spends=counts.sum(axis=1) if n else np.zeros(0, dtype=np.int64))


def release_alone(mechanism: str, noise_scale_kw: float, instants: Sequence[datetime], *,
                  sensitivity_kw: float, delta: float, window_h: float = WINDOW_H
                  ) -> tuple[float, float, int]:
    """(PLD epsilon, basic epsilon, spends) of one release's fullest 24-hour window, as if
    nothing else were on the ledger."""
    spends = [Spend(t, mechanism, noise_scale_kw) for t in instants]
    w = ledger_windows(spends, sensitivity_kw=sensitivity_kw, delta=delta, window_h=window_h)
    if not w.spends.size:
        return 0.0, 0.0, 0
    i = int(np.argmax(w.spends))
    return float(w.epsilon[i]), float(w.epsilon_basic[i]), int(w.spends[i])


def per_step_epsilon(mechanism: str, noise_scale_kw: float, sensitivity_kw: float,
                     delta: float) -> float:
    """Epsilon of one step [-]: Laplace Delta Q / b (pure); Gaussian the PLD epsilon of
    one step at ``delta``."""
    if mechanism == "laplace":
        return float(sensitivity_kw) / float(noise_scale_kw)
    return Composer(sensitivity_kw, delta).pld(
        ((step_mechanism(mechanism, noise_scale_kw, sensitivity_kw), 1),))


__all__ = [
    "BUDGET_TOLERANCE", "WINDOW_H", "Composer", "LedgerWindows", "Spend", "WindowSpend",
    "check_release", "instant_of_us", "instant_us", "ledger_windows", "per_step_epsilon",
    "release_alone", "step_mechanism", "worst_window",
]
