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
its pure epsilon Delta Q / b; Gaussian: Delta Q / sigma), at most 0.01; measured against
a 5x finer grid this changes epsilon by < 1e-4 relative (up to 52,560 steps, i.e. 365
days of 10-minute steps) except where the per-step epsilon exceeds about 10, where the
result is within about 2e-3 and capped by basic composition anyway. Groups of identical
steps are composed by ``self_compose`` (FFT), so a year of 10-minute steps takes well
under a second.

``dp_accounting`` is imported inside the functions (it pulls in scipy and friends), so
importing this module costs nothing at CLI start-up.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from dpflex.core.errors import PrivacyParameterError

MECHANISMS: tuple[str, ...] = ("laplace", "gaussian")
"""Step mechanisms the accountant composes (the noise laws of :mod:`dpflex.core.privacy`)."""

GRID_POINTS_PER_LOSS_SCALE = 40
"""Privacy-loss grid points per unit of a step's loss scale (see the module docstring)."""

MAX_GRID_STEP = 0.01
"""Coarsest privacy-loss grid step [-]."""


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
    return min(MAX_GRID_STEP, 1.0 / relative_scale / GRID_POINTS_PER_LOSS_SCALE)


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
    grid_step = min(_grid_step(mechanism, scale) for mechanism, scale, _ in key)
    composed: Any = None
    for mechanism, scale, count in key:
        part = _step_pld(mechanism, scale, grid_step).self_compose(count)
        composed = part if composed is None else composed.compose(part)
    return float(composed.get_epsilon_for_delta(delta))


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
    gaussian_steps = sum(c for (m, _), c in merged.items() if m == "gaussian")
    total = 0.0
    for (mechanism, scale), count in merged.items():
        if mechanism == "laplace":
            total += count / scale
        else:
            total += count * _gaussian_step_epsilon(scale, at / gaussian_steps)
    return max(total, composed_epsilon(groups, at))


__all__ = ["MECHANISMS", "StepMechanism", "basic_epsilon", "composed_epsilon"]
