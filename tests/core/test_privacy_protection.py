"""What a per-step epsilon protects, in the accounting every run and the preview carry."""

from __future__ import annotations

import math

import pytest

from dpflex.core.privacy import (
    NONE_ABOVE_EPSILON,
    WEAK_ABOVE_EPSILON,
    PrivacySpec,
    privacy_accounting,
    protection_of,
)


@pytest.mark.parametrize(("epsilon", "level"), [
    (0.1, "private"), (WEAK_ABOVE_EPSILON, "private"), (1.5, "weak"),
    (NONE_ABOVE_EPSILON, "weak"), (10.5, "none"), (1000.0, "none")])
def test_the_protection_level_follows_the_stated_epsilons(epsilon: float, level: str) -> None:
    got, words = protection_of(epsilon)
    assert got == level
    assert f"ε = {epsilon:g} per step" in words
    if level == "none":
        assert words.startswith("No meaningful protection")
    if level == "weak":
        assert words.startswith("Weak protection")


def test_the_words_give_the_likelihood_ratio() -> None:
    assert f"e^ε = {math.exp(2.0):.3g} times" in protection_of(2.0)[1]
    assert "e^ε = 10^434 times" in protection_of(1000.0)[1]  # e^1000 overflows a float


@pytest.mark.parametrize("mechanism", ["laplace", "gaussian"])
def test_the_accounting_of_a_run_carries_its_protection(mechanism: str) -> None:
    delta = 1e-6 if mechanism == "gaussian" else None
    for epsilon, level in ((0.1, "private"), (5.0, "weak"), (50.0, "none")):
        spec = PrivacySpec(mechanism=mechanism, epsilon=epsilon, sensitivity_kw=3.0,
                           delta=delta)
        acc = privacy_accounting(spec, 24, 1.0).as_dict()
        assert acc["protection"] == level
        assert acc["protection_note"] == protection_of(acc["epsilon_per_step"])[1]
