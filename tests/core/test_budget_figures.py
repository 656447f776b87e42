"""What remains of the privacy budget is never negative and carries no float dust: a cap
spent exactly by float sums leaves 0, not 5.7e-14 nor -6.1e-13."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from dpflex.core.budget_figures import REMAINING_DUST, epsilon_left
from dpflex.core.errors import PrivacyBudgetExceededError
from dpflex.core.ledger import ReleaseSteps, check_release

T0 = datetime(2024, 6, 1, tzinfo=UTC)


def _release(n_steps: int, epsilon_per_step: float) -> ReleaseSteps:
    return ReleaseSteps([T0 + timedelta(minutes=10 * k) for k in range(n_steps)],
                        epsilon_per_step)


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


def test_a_cap_spent_exactly_leaves_exactly_nothing() -> None:
    ledger: list[ReleaseSteps] = []
    for _ in range(3):  # 3 x (144 steps x 0.1) = 43.2 in float sums
        window = check_release(ledger, _release(144, 0.1), epsilon_cap=43.2)
        ledger.append(_release(144, 0.1))
    assert window.fits
    assert window.epsilon_remaining_after == 0.0
    with pytest.raises(PrivacyBudgetExceededError) as caught:
        check_release(ledger, _release(144, 0.1), epsilon_cap=43.2)
    assert caught.value.epsilon_remaining == 0.0
    assert " and 0 remains" in str(caught.value)
