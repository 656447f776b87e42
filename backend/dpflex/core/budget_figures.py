"""The privacy budget that remains, as the product states it: never negative, and no float
dust (a cap spent exactly by float sums, 3 x 14.4 against 43.2, leaves 0, not 5.7e-14 or
-6.1e-13). See docs/privacy.md (ledger)."""

from __future__ import annotations

REMAINING_DUST = 1e-9
"""What remains is 0 when it is within this fraction of the cap [-] (the relative slack of
the cap check, :data:`dpflex.core.ledger.BUDGET_TOLERANCE`, is the same size)."""


def epsilon_left(epsilon_cap: float, epsilon_spent: float) -> float:
    """What remains of ``epsilon_cap`` once ``epsilon_spent`` is spent [-].

    Parameters
    ----------
    epsilon_cap : the budget [-]
    epsilon_spent : what is (or would be) spent [-]

    Returns
    -------
    float
        ``epsilon_cap - epsilon_spent``, clamped at 0, and exactly 0 when it is at most
        :data:`REMAINING_DUST` x ``epsilon_cap`` (nothing remains).
    """
    left = epsilon_cap - epsilon_spent
    if left <= REMAINING_DUST * abs(epsilon_cap):
        return 0.0
    return left
