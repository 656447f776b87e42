"""Shared helpers of the privacy tests (tests/core/test_privacy*.py): the specs most tests
release with."""

from __future__ import annotations

from dpflex.core.privacy import PrivacySpec


def laplace_spec(
    epsilon: float = 0.1, sensitivity_kw: float = 1.0, seed: int | None = None
) -> PrivacySpec:
    return PrivacySpec(epsilon=epsilon, sensitivity_kw=sensitivity_kw, seed=seed)


def gaussian_spec(
    epsilon: float = 0.5, sensitivity_kw: float = 2.0, delta: float = 1e-5, seed: int | None = None
) -> PrivacySpec:
    return PrivacySpec(
        mechanism="gaussian", epsilon=epsilon, sensitivity_kw=sensitivity_kw, delta=delta, seed=seed
    )
