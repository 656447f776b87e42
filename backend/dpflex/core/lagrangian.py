"""Lagrangian dual of the per-step choice problem: a proven lower bound and prices.

The buildings are coupled only through the aggregate power z(t) = Σ_j p_j(t). Pricing
that coupling with multipliers λ(t) separates the problem:

    g(λ) = Σ_t [-λ_t r_t - λ_t² / (4 w_t)] + Σ_j min_s [c_js + Σ_t λ_t p_js(t)] + offset

For every λ, g(λ) is a lower bound on the objective of every plan (weak duality), and its
maximum equals the bound of the convex relaxation (fractional sequences). The dual has only
H variables; it is climbed with Newton's method on a smoothed g started from the prices of the
incumbent, λ_t = 2 w_t (z_t - r_t) (where g equals the Frank-Wolfe bound of the
incumbent). Each building's best response to the final prices is also a good plan
(Lagrangian heuristic).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .budget import StepBudget
from .choice_problem import ChoiceProblem

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class DualResult:
    """bound: best g(λ) found; prices: its λ [1/kW · objective units]; best_response: each
    building's cheapest sequence at those prices."""

    bound: float
    prices: FloatArray
    best_response: IntArray
    iterations: int


def dual_value(problem: ChoiceProblem, prices: FloatArray) -> tuple[float, IntArray, FloatArray]:
    """g(λ), the best responses and the aggregate power they draw (H,)."""
    r, w = problem.reference_kw, problem.weights
    # p_js(t) = P_j seq_s(t): price of sequence s for building j = P_j (seqs @ λ)_s
    per_seq = problem.seqs @ prices  # (S,)
    priced = problem.cost + problem.power_per_unit_kw[:, None] * per_seq[None, :]
    best = np.argmin(priced, axis=1).astype(np.int64)
    rows = np.arange(priced.shape[0])
    value = float(np.sum(-prices * r - prices**2 / (4.0 * w)) + priced[rows, best].sum())
    agg = problem.power_per_unit_kw @ problem.seqs[best]
    return value + problem.offset, best, np.asarray(agg, dtype=np.float64)


def _smoothed_dual(
    problem: ChoiceProblem, prices: FloatArray, tau: float
) -> tuple[float, FloatArray, FloatArray]:
    """g_τ(λ) (min over sequences replaced by a soft-min at temperature τ, so g_τ <= g),
    its gradient and its Hessian (negative definite)."""
    r, w = problem.reference_kw, problem.weights
    seqs, power = problem.seqs, problem.power_per_unit_kw
    priced = problem.cost + power[:, None] * (seqs @ prices)[None, :]
    low = priced.min(axis=1, keepdims=True)
    expo = np.exp(-(priced - low) / tau)
    total = expo.sum(axis=1, keepdims=True)
    softmin = low[:, 0] - tau * np.log(total[:, 0])
    shares = expo / total  # (N, S)
    mean_seq = shares @ seqs  # (N, H): expected on/off of each building
    value = float(np.sum(-prices * r - prices**2 / (4.0 * w)) + softmin.sum())
    grad = power @ mean_seq - r - prices / (2.0 * w)
    # d²softmin_j/dλ² = -P_j² Cov_j(seq) / τ
    weight_s = (power**2) @ shares  # (S,): Σ_j P_j² π_js
    second = seqs.T @ (weight_s[:, None] * seqs)
    cov = second - mean_seq.T @ ((power**2)[:, None] * mean_seq)
    hess = -cov / tau - np.diag(1.0 / (2.0 * w))
    return value + problem.offset, np.asarray(grad, dtype=np.float64), hess


def _newton_ascent(
    problem: ChoiceProblem, prices: FloatArray, tau: float, tol: float, max_iter: int = 12,
    budget: StepBudget | None = None,
) -> tuple[FloatArray, int]:
    """Maximise the smooth concave g_τ by Newton steps with backtracking, until the
    predicted gain (the Newton decrement) is below ``tol`` or the ``budget`` is spent
    (each evaluation of g_τ costs N · S sequence evaluations)."""
    value, grad, hess = _smoothed_dual(problem, prices, tau)
    evaluations = 1
    if budget is not None:
        budget.spend(problem.cost.size)
    for _ in range(max_iter):
        if budget is not None:
            if budget.exhausted:
                break
            budget.check_stop("dual iteration")
        step = -np.linalg.solve(hess, grad)
        slope = float(grad @ step)
        if slope <= tol:
            break
        t = 1.0
        while True:
            trial = prices + t * step
            t_value, t_grad, t_hess = _smoothed_dual(problem, trial, tau)
            evaluations += 1
            if budget is not None:
                budget.spend(problem.cost.size)
            if t_value >= value + 1e-4 * t * slope or t < 1e-6:
                break
            t *= 0.5
        if t_value < value:
            break
        prices, value, grad, hess = trial, t_value, t_grad, t_hess
    return prices, evaluations


def lagrangian_dual(
    problem: ChoiceProblem, prices0: FloatArray, *, scale: float, rounds: int = 4,
    budget: StepBudget | None = None,
) -> DualResult:
    """Maximise g(λ) from ``prices0``.

    g is concave but piecewise; its soft-min smoothing g_τ is smooth, concave and a lower
    bound of g (g - g_τ <= τ N log S), so Newton's method climbs g_τ with shrinking τ, and
    the exact g at each point reached is the bound kept. ``scale`` is the size of the
    objective that matters [objective units]; τ starts at all of it spread over the
    buildings (a smooth function Newton crosses in a few steps) and shrinks tenfold per
    round, each round starting where the last ended. A spent ``budget`` ends the climb;
    the bound is then the best g reached so far (every g(λ) is a valid bound).
    """
    n, n_seq = problem.cost.shape
    prices = np.asarray(prices0, dtype=np.float64).copy()
    best_value, best_resp, _ = dual_value(problem, prices)
    best_prices = prices.copy()
    evaluations = 1
    scale = max(scale, 1e-9)
    tau = scale / (n * max(np.log(n_seq), 1.0))
    for _ in range(rounds):
        if budget is not None and budget.exhausted:
            break
        prices, used = _newton_ascent(problem, prices, tau, tol=1e-5 * scale, budget=budget)
        evaluations += used + 1
        value, resp, _ = dual_value(problem, prices)
        if value > best_value:
            best_value, best_resp, best_prices = value, resp, prices.copy()
        tau /= 10.0
    return DualResult(best_value, best_prices, best_resp, evaluations)
