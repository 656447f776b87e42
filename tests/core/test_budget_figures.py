"""What remains of the privacy budget is never negative and carries no float dust: a cap
spent exactly by float sums leaves 0, not 5.7e-14 nor -6.1e-13."""

from __future__ import annotations

import pytest

from dpflex.core.budget_figures import REMAINING_DUST, epsilon_left


@pytest.mark.parametrize(("cap", "spent", "left"), [
    (43.2, 43.2 - 5.7e-14, 0.0),   # dust below the cap
    (43.2, 43.2 + 6.1e-13, 0.0),   # dust above it: never negative
    (43.2, 50.0, 0.0),             # over the cap: clamped
    (43.2, 43.2 * (1 - 2 * REMAINING_DUST), 43.2 - 43.2 * (1 - 2 * REMAINING_DUST)),
    (43.2, 28.8, 43.2 - 28.8),
    (43.2, 0.0, 43.2),
])
def test_epsilon_left(cap: float, spent: float, left: float) -> None:
    assert epsilon_left(cap, spent) == left


# A budget spent exactly by the per-instant ledger (three draws composed to the cap) leaving
# "none remains" and refusing the next is tested through the API, where the ledger is
# composed: tests/api/test_releases_api.py, test_the_budget_accepts_the_release_that_fits_
# exactly_and_refuses_the_next.
