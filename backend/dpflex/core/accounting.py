"""Tight composition of per-step noise releases: the privacy loss distribution (PLD).

A run releases one noisy value per step; what an observer learns about one household
over a window of steps is the *composition* of those releases. Two figures are given
for every composition (``docs/privacy.md``):

- :func:`composed_epsilon`, the tight figure: the epsilon at ``delta`` of the composed
  privacy loss distribution, computed by Google's ``dp-accounting`` (PyPI
  ``dp-accounting``, ``dp_accounting.pld``) for Laplace and Gaussian steps. The PLDs are
  *pessimistic* (``pessimistic_estimate=True`` and dp-accounting's connect-the-dots
  discretisation, both upper bounds), so the figure never under-states the loss.
- :func:`basic_epsilon`, the basic-composition upper bound: the sum of the per-step
  epsilons (Laplace: the pure Delta Q / b; Gaussian: each step's epsilon at
  ``delta / n_gaussian_steps`` by the zCDP conversion of :mod:`dpflex.core.privacy`),
  never below the tight figure.

Neighbouring data sets differ by at most the source's sensitivity Delta Q [kW] at each
step, so one step is the pair of noise laws shifted by Delta Q: Laplace(b) (PLD of
``from_laplace_mechanism(b / Delta Q)``) or N(0, sigma^2) (``from_gaussian_mechanism(
sigma / Delta Q)``); only the ratio matters.

Discretisation: the privacy-loss grid step is 1/40 of the step's loss scale (Laplace:
its pure epsilon Delta Q / b; Gaussian: Delta Q / sigma), so one step's distribution has
about 80 (Laplace) or 800 (Gaussian) grid points whatever the scale; measured against a
5x finer grid this changes epsilon by < 1e-4 relative (up to 52,560 steps, i.e. 365
days of 10-minute steps) except where the per-step epsilon exceeds about 10, where the
result is within about 2e-3 and capped by basic composition anyway. Beyond
:data:`FINE_GRID_MAX_STEPS` composed steps the grid step grows with sqrt(steps / that)
(the composed loss spreads as sqrt(steps), so the grid points per spread stay put): a
year of 1-minute steps is then within about 1e-3, and still pessimistic. Groups of
identical steps are composed by ``self_compose`` (FFT), so a year of 10-minute steps
takes about a second. Laplace-only compositions are capped by basic composition (the sum
of pure epsilons is itself a valid (epsilon, 0) bound), which also covers steps with so
large an epsilon that the PLD has no finite figure.

``dp_accounting`` is imported inside the functions (it pulls in scipy and friends), so
importing this module costs nothing at CLI start-up.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import ROUND_CEILING, Decimal
from functools import lru_cache
from typing import Any

from dpflex.core.errors import PrivacyParameterError

MECHANISMS: tuple[str, ...] = ("laplace", "gaussian")
"""The noise mechanisms: the step mechanisms the accountant composes, the noise laws of
:mod:`dpflex.core.privacy`; ``"laplace"`` is the default (the paper's)."""

GRID_POINTS_PER_LOSS_SCALE = 40
"""Privacy-loss grid points per unit of a step's loss scale (see the module docstring)."""

MAX_PLD_STEP_EPSILON = 50.0
"""A Laplace step of a larger pure epsilon (likelihood ratio above e^50) is accounted by
its pure epsilon alone: dp-accounting's PLD of such a step overflows (no finite figure)
and the tight figure could not be meaningfully smaller."""

MAX_PLD_STEPS = 1_000_000
"""Most steps one PLD composition takes (365 days of 1-minute steps are 525,600); beyond
it :func:`guarantee_figures` gives no PLD figure (None) and :func:`composed_epsilon`
refuses, so that no request can tie up the accountant."""

FINE_GRID_MAX_STEPS = 20_000
"""Up to this many composed steps the grid keeps :data:`GRID_POINTS_PER_LOSS_SCALE`."""



@dataclass(frozen=True)
class StepMechanism:
    """One step's noise release, as the accountant sees it.

    Attributes
    ----------
    mechanism : ``"laplace"`` or ``"gaussian"``
    noise_scale_kw : Laplace scale b, or Gaussian standard deviation sigma [kW], > 0
    sensitivity_kw : the PV source's sensitivity Delta Q [kW], > 0

    Raises
    ------
    PrivacyParameterError
        naming ``mechanism``, ``noise_scale_kw`` or ``sensitivity_kw``.
    """

    mechanism: str
    noise_scale_kw: float
    sensitivity_kw: float

    def __post_init__(self) -> None:
        if not isinstance(self.mechanism, str) or self.mechanism not in MECHANISMS:
            raise PrivacyParameterError(
                "mechanism", f"must be one of {', '.join(MECHANISMS)}, got {self.mechanism!r}")
        for name in ("noise_scale_kw", "sensitivity_kw"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise PrivacyParameterError(name, f"must be a number [kW], got {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise PrivacyParameterError(
                    name, f"must be a finite number > 0 [kW], got {value!r}")
            object.__setattr__(self, name, float(value))

    def pure_epsilon(self) -> float | None:
        """Pure epsilon of one step [-]: Laplace Delta Q / b; Gaussian None (no pure DP)."""
        if self.mechanism == "laplace":
            return self.sensitivity_kw / self.noise_scale_kw
        return None

    @property
    def relative_scale(self) -> float:
        """noise_scale_kw / sensitivity_kw [-]: all the PLD depends on."""
        return self.noise_scale_kw / self.sensitivity_kw


def _check_delta(delta: object) -> float:
    if isinstance(delta, bool) or not isinstance(delta, int | float):
        raise PrivacyParameterError("delta", f"must be a number, got {delta!r}")
    if not (math.isfinite(delta) and 0.0 < delta < 1.0):
        raise PrivacyParameterError("delta", f"must lie strictly between 0 and 1, got {delta!r}")
    return float(delta)


def _merged(groups: Sequence[tuple[StepMechanism, int]]) -> dict[tuple[str, float], int]:
    """Counts per distinct (mechanism, relative scale), groups with count 0 left out."""
    merged: dict[tuple[str, float], int] = {}
    for index, group in enumerate(groups):
        try:
            step, count = group
        except (TypeError, ValueError) as err:
            raise PrivacyParameterError(
                "groups", f"item {index} must be a (StepMechanism, count) pair") from err
        if not isinstance(step, StepMechanism):
            raise PrivacyParameterError(
                "groups", f"item {index}: expected a StepMechanism, got {step!r}")
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise PrivacyParameterError(
                "count", f"item {index}: must be an integer >= 0, got {count!r}")
        if count:
            key = (step.mechanism, step.relative_scale)
            merged[key] = merged.get(key, 0) + count
    return merged


def _grid_step(mechanism: str, relative_scale: float) -> float:
    """Privacy-loss grid step for one step of ``relative_scale`` (module docstring)."""
    del mechanism  # both laws: loss scale Delta Q / scale
    return 1.0 / relative_scale / GRID_POINTS_PER_LOSS_SCALE


def _make_step_pld(mechanism: str, relative_scale: float, grid_step: float) -> Any:
    """Pessimistic PLD of one step (sensitivity 1, scale ``relative_scale``)."""
    from dp_accounting.pld import privacy_loss_distribution as pld

    if mechanism == "laplace":
        return pld.from_laplace_mechanism(
            relative_scale, sensitivity=1.0, pessimistic_estimate=True,
            value_discretization_interval=grid_step)
    return pld.from_gaussian_mechanism(
        relative_scale, sensitivity=1.0, pessimistic_estimate=True,
        value_discretization_interval=grid_step)


# The cached names wrap plain functions so that mutation testing, which leaves decorated
# functions alone, reaches the code.
_step_pld = lru_cache(maxsize=256)(_make_step_pld)


def _compute_composed(key: tuple[tuple[str, float, int], ...], delta: float) -> float:
    """Epsilon at ``delta`` of the composition of ``count`` steps of each key entry."""
    pure_total = sum(count / scale for mechanism, scale, count in key if mechanism == "laplace")
    if any(mechanism == "laplace" and 1.0 / scale > MAX_PLD_STEP_EPSILON
           for mechanism, scale, _ in key):
        rest = tuple(k for k in key if not (k[0] == "laplace"
                                            and 1.0 / k[1] > MAX_PLD_STEP_EPSILON))
        huge = sum(count / scale for mechanism, scale, count in key
                   if mechanism == "laplace" and 1.0 / scale > MAX_PLD_STEP_EPSILON)
        # pure epsilon-DP steps add their epsilon on top of any (epsilon, delta) bound
        return huge + (_compute_composed(rest, delta) if rest else 0.0)
    total = sum(count for _, _, count in key)
    widen = max(1.0, math.sqrt(total / FINE_GRID_MAX_STEPS))
    grid_step = widen * min(_grid_step(mechanism, scale) for mechanism, scale, _ in key)
    composed: Any = None
    for mechanism, scale, count in key:
        part = _step_pld(mechanism, scale, grid_step).self_compose(count)
        composed = part if composed is None else composed.compose(part)
    epsilon = float(composed.get_epsilon_for_delta(delta))
    if all(mechanism == "laplace" for mechanism, _, _ in key):
        epsilon = min(epsilon, pure_total)
    return epsilon


_composed_cached = lru_cache(maxsize=1024)(_compute_composed)


def composed_epsilon(groups: Sequence[tuple[StepMechanism, int]], delta: float) -> float:
    """Tight (PLD, dp_accounting) epsilon at ``delta`` of composing ``count`` x
    ``mechanism`` for each group.

    Parameters
    ----------
    groups : (step mechanism, number of such steps) pairs; counts of 0 are ignored and
        identical mechanisms are merged
    delta : [-], in (0, 1)

    Returns
    -------
    float
        epsilon [-] (a pessimistic estimate: the composition is (epsilon, delta)-DP);
        0.0 for no steps; inf when no finite epsilon reaches ``delta``

    Raises
    ------
    PrivacyParameterError
        naming ``delta``, ``groups`` or ``count``.
    """
    at = _check_delta(delta)
    merged = _merged(groups)
    if not merged:
        return 0.0
    total = sum(merged.values())
    if total > MAX_PLD_STEPS:
        raise PrivacyParameterError(
            "count", f"{total} steps are more than the {MAX_PLD_STEPS} one PLD composition "
            "takes")
    key = tuple(sorted((m, s, c) for (m, s), c in merged.items()))
    return _composed_cached(key, at)


def _gaussian_step_epsilon(relative_scale: float, delta: float) -> float:
    """Epsilon at ``delta`` of one Gaussian step, by the zCDP conversion of
    :func:`dpflex.core.privacy.zcdp_to_epsilon` (rho = 1 / (2 (sigma / Delta Q)^2))."""
    from dpflex.core.privacy import zcdp_to_epsilon

    return zcdp_to_epsilon(1.0 / (2.0 * relative_scale ** 2), delta)


def basic_epsilon(groups: Sequence[tuple[StepMechanism, int]], delta: float) -> float:
    """Basic-composition upper bound [-]: the sum of the per-step epsilons.

    Laplace steps add their pure epsilon Delta Q / b. Gaussian steps share ``delta``
    equally (each gets ``delta / n`` for the n Gaussian steps) and add their epsilon at
    that delta by the zCDP conversion of :mod:`dpflex.core.privacy`. The result is never
    below :func:`composed_epsilon` (the tight figure can only be better).

    Parameters
    ----------
    groups, delta : as :func:`composed_epsilon`

    Returns
    -------
    float
        epsilon [-]; 0.0 for no steps

    Raises
    ------
    PrivacyParameterError
        naming ``delta``, ``groups`` or ``count``.
    """
    at = _check_delta(delta)
    merged = _merged(groups)
    if not merged:
        return 0.0
    return max(_basic_sum(merged, at), composed_epsilon(groups, at))


def _basic_sum(merged: dict[tuple[str, float], int], delta: float) -> float:
    """The sum of per-step epsilons (Gaussian steps share ``delta`` equally)."""
    gaussian_steps = sum(c for (m, _), c in merged.items() if m == "gaussian")
    total = 0.0
    for (mechanism, scale), count in merged.items():
        if mechanism == "laplace":
            total += count / scale
        else:
            total += count * _gaussian_step_epsilon(scale, delta / gaussian_steps)
    return total





HORIZONS: tuple[tuple[str, int], ...] = (("per_24h", 1), ("per_30d", 30), ("per_365d", 365))
"""The cumulative horizons of :func:`guarantee_figures`: name and length [days]."""


def guarantee_figures(
    mechanism: StepMechanism, steps_per_day_private: int, delta: float
) -> dict[str, Any]:
    """The guarantee of a per-step noise release kept up day after day: the PLD figure
    and the basic-composition upper bound per step, per 24 hours, per 30 and per 365 days.

    A horizon of d days composes ``d * steps_per_day_private`` steps (the most private
    steps any 24-hour window holds, every day alike: an upper bound where some days hold
    fewer).

    Parameters
    ----------
    mechanism : the step's noise release
    steps_per_day_private : private (noised) steps in the worst 24-hour window, >= 0
    delta : delta of every figure [-], in (0, 1)

    Returns
    -------
    dict
        ``delta``, ``steps_per_day_private`` and, for ``per_step``, ``per_24h``,
        ``per_30d`` and ``per_365d``, a dict of ``steps``, ``epsilon_pld`` and
        ``epsilon_basic`` [-]

    Raises
    ------
    PrivacyParameterError
        naming ``steps_per_day_private`` or ``delta``.
    """
    at = _check_delta(delta)
    n = steps_per_day_private
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise PrivacyParameterError(
            "steps_per_day_private", f"must be an integer >= 0, got {n!r}")
    out: dict[str, Any] = {"delta": at, "steps_per_day_private": n}
    for name, count in (("per_step", 1),) + tuple((h, d * n) for h, d in HORIZONS):
        groups = [(mechanism, count)]
        if count > MAX_PLD_STEPS:
            out[name] = {"steps": count, "epsilon_pld": None,
                         "epsilon_basic": _basic_sum(_merged(groups), at),
                         "note": f"more than {MAX_PLD_STEPS} steps: no PLD figure"}
            continue
        out[name] = {"steps": count, "epsilon_pld": composed_epsilon(groups, at),
                     "epsilon_basic": basic_epsilon(groups, at)}
    return out


EPSILON_PER_DAY_RANGE = (0.0, 1e6)
"""Accepted daily target epsilon [-]: finite, > 0 and at most 1e6."""

DELTA_PER_DAY_RANGE = (0.0, 1e-3)
"""Accepted daily target delta [-]: > 0 and at most 1e-3."""

CALIBRATION_SIGNIFICANT_DIGITS = 4
"""The calibrated scale is rounded UP to this many significant digits, so it exceeds the
exact smallest scale by less than 1e-3 of it and still meets the target."""

_BISECTION_RELATIVE = 1e-8


@dataclass(frozen=True)
class Calibration:
    """The smallest noise scale whose 24-hour PLD composition meets a daily target.

    Attributes
    ----------
    mechanism : ``"laplace"`` or ``"gaussian"``
    noise_scale_kw : Laplace b or Gaussian sigma [kW]
    epsilon_per_step : the step's epsilon [-] (Laplace: pure Delta Q / b; Gaussian: the
        PLD figure of one step at ``delta``)
    achieved_epsilon_per_day : PLD epsilon of ``steps_per_day_private`` steps at
        ``delta`` [-], at most ``epsilon_per_day``
    delta : the target's delta [-]
    basic_epsilon_per_day : basic-composition figure of the same day [-]
    epsilon_per_day : the target [-]
    sensitivity_kw : Delta Q [kW]
    steps_per_day_private : steps composed per 24 hours
    """

    mechanism: str
    noise_scale_kw: float
    epsilon_per_step: float
    achieved_epsilon_per_day: float
    delta: float
    basic_epsilon_per_day: float
    epsilon_per_day: float
    sensitivity_kw: float
    steps_per_day_private: int

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _round_up(value: float, digits: int) -> float:
    """``value`` > 0 rounded up to ``digits`` significant digits (decimal, so 11.44 is
    the float nearest 11.44, which is still >= ``value``)."""
    exponent = math.floor(math.log10(value)) - digits + 1
    exact = Decimal(repr(value))
    return float(exact.quantize(Decimal(1).scaleb(exponent), rounding=ROUND_CEILING))


def _day_epsilon(mechanism: str, relative_scale: float, steps: int, delta: float) -> float:
    return composed_epsilon([(StepMechanism(mechanism, relative_scale, 1.0), steps)], delta)


def calibrate_daily(
    epsilon_per_day: float,
    delta: float,
    sensitivity_kw: float,
    steps_per_day_private: int,
    mechanism: str = "laplace",
) -> Calibration:
    """The smallest noise scale whose 24-hour PLD composition meets (epsilon, delta).

    The PLD epsilon of ``steps_per_day_private`` steps falls as the scale grows; a
    bisection on the scale (in log space, to 1e-8 relative) finds the smallest one that
    meets the target, and the result is rounded UP to
    :data:`CALIBRATION_SIGNIFICANT_DIGITS` significant digits (so it still meets it, and
    0.1 % less noise would not).

    Parameters
    ----------
    epsilon_per_day : target epsilon per any 24-hour window [-], finite, in (0, 1e6]
    delta : target delta [-], in (0, 1e-3]
    sensitivity_kw : Delta Q [kW], > 0
    steps_per_day_private : private steps in the worst 24-hour window, >= 1
    mechanism : ``"laplace"`` (default) or ``"gaussian"``

    Returns
    -------
    Calibration

    Raises
    ------
    PrivacyParameterError
        naming ``epsilon_per_day``, ``delta``, ``sensitivity_kw``,
        ``steps_per_day_private`` or ``mechanism``.
    """
    target = target_number("epsilon_per_day", epsilon_per_day, EPSILON_PER_DAY_RANGE)
    at = target_number("delta", delta, DELTA_PER_DAY_RANGE)
    n = steps_per_day_private
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_PLD_STEPS:
        raise PrivacyParameterError(
            "steps_per_day_private", f"must be an integer in [1, {MAX_PLD_STEPS}], got {n!r}")
    probe = StepMechanism(mechanism, 1.0, sensitivity_kw)  # validates both
    sensitivity = probe.sensitivity_kw

    def meets(scale: float) -> bool:
        return _day_epsilon(mechanism, scale, n, at) <= target

    # bracket [lo, hi] of the relative scale: lo fails, hi meets
    hi = max(n / target, 1e-9)
    while not meets(hi):
        hi *= 2.0
    lo = hi / 2.0
    while meets(lo):
        hi, lo = lo, lo / 2.0
        if lo < 1e-12:
            raise PrivacyParameterError(
                "epsilon_per_day", f"{target:g} is met by any noise scale; nothing to "
                "calibrate")
    while hi / lo > 1.0 + _BISECTION_RELATIVE:
        mid = math.sqrt(lo * hi)
        if meets(mid):
            hi = mid
        else:
            lo = mid
    scale_kw = _round_up(hi * sensitivity, CALIBRATION_SIGNIFICANT_DIGITS)
    step = StepMechanism(mechanism, scale_kw, sensitivity)
    pure = step.pure_epsilon()
    per_step = pure if pure is not None else composed_epsilon([(step, 1)], at)
    return Calibration(
        mechanism=mechanism, noise_scale_kw=scale_kw, epsilon_per_step=per_step,
        achieved_epsilon_per_day=composed_epsilon([(step, n)], at), delta=at,
        basic_epsilon_per_day=basic_epsilon([(step, n)], at), epsilon_per_day=target,
        sensitivity_kw=sensitivity, steps_per_day_private=n)


def target_number(name: str, value: object, bounds: tuple[float, float]) -> float:
    """A number in the half-open range (low, high]."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PrivacyParameterError(name, f"must be a number, got {value!r}")
    low, high = bounds
    if not (math.isfinite(value) and low < value <= high):
        raise PrivacyParameterError(
            name, f"must be a finite number in ({low:g}, {high:g}], got {value!r}")
    return float(value)


__all__ = [
    "MECHANISMS", "Calibration", "StepMechanism", "basic_epsilon", "calibrate_daily",
    "composed_epsilon", "guarantee_figures",
]
