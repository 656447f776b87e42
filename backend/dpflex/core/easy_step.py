"""A step decided without search when the reference lies beyond what the fleet can draw.

When the reference is far below the fleet's least draw (or far above its largest), the
answer is at the edge: every unit at its lowest (highest) allowed sequence, except units
whose comfort pays for moving. The general path (:mod:`.mpc`) finds such a plan only
after many best-response passes over the whole fleet. This module certifies it directly.

The proof (docs/solver.md, Easy steps). Write the step as the choice problem of
:class:`.choice_problem.ChoiceProblem`: F(y) = f(z(y)) + Σ_j c_j(y_j), with the tracking
term f(z) = Σ_t w_t (z_t - r_t)², z(y)_t = Σ_j P_j y_j(t) and c_j the comfort cost
(inf for a sequence that is not allowed: an avoidable first-step violation or a broken
minimum on/off time). Let x_j be building j's *lowest* allowed sequence: x_j(t) <= s(t)
for every allowed s and every t (it exists for most units: all OFF, or ON for the steps
a lock or the applied-step rule forces; where a building has none the path is not taken).
For any plan y, put d_j = P_j (y_j - x_j) >= 0 (componentwise) and D = Σ_j d_j. Then,
with e = z(x) - r,

    f(z(x) + D) - f(z(x)) = Σ_t w_t (2 e_t D_t + D_t²)
                         >= Σ_j Σ_t w_t (2 e_t d_jt + d_jt²)  =: Σ_j Δ_j(y_j)

because D_t² = Σ_j d_jt² + Σ_{j≠k} d_jt d_kt and every cross term is >= 0 (all d_jt
have the same sign). Δ_j(s) is the tracking cost building j alone adds by moving from x_j
to s while every other building stays at its x (the cost of its power at the smallest
overshoot the others leave). Hence, with m_j(s) = Δ_j(s) + c_j(s) - c_j(x_j) and
δ_j = min_s m_j(s) <= 0 (s = x_j gives 0),

    F(y) >= F(x) + Σ_j δ_j        for every plan y,

a proven lower bound. In particular x is optimal exactly when no building prefers to move
alone (every δ_j = 0, the comfort a move buys is never worth its tracking cost): the
condition is necessary (a building with δ_j < 0 improves x by moving) and sufficient (the
bound equals F(x)). The symmetric case takes each building's *highest* allowed sequence
(d_j <= 0, the cross terms are again >= 0). The bound holds for every reference; it is
only tight when the reference lies beyond the edge, where few buildings move.

When some δ_j < 0, the buildings that prefer to move take their best move at once
(candidate y'), and the step is certified when the better of x and y' is within the gap
setting of the larger of two proven bounds: F(x) + Σ_j δ_j and the Lagrangian dual value
g(λ) at the prices of that plan (:func:`.lagrangian.dual_value`; every λ gives a bound).
Otherwise the general path decides the step, unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .choice_problem import ChoiceProblem
from .lagrangian import dual_value

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class EasyStep:
    """A certified plan at the edge of the fleet's range.

    choice : (N,) sequence index per building
    objective : its objective F; bound : proven lower bound on every plan's objective
    edge : "low" (every building from its lowest allowed sequence) or "high"
    movers : buildings that left their edge sequence (comfort paid for it)
    """

    choice: IntArray
    objective: float
    bound: float
    edge: str
    movers: int


def edge_sequences(problem: ChoiceProblem, high: bool) -> IntArray | None:
    """Each building's lowest (``high``: highest) allowed sequence, pointwise over the
    horizon, (N,); None when some building has no such sequence among its allowed ones."""
    allowed = np.isfinite(problem.cost)  # (N, S)
    on = problem.seqs > 0.5  # (S, H)
    horizon = on.shape[1]
    match = allowed.copy()
    for t in range(horizon):
        if high:  # ON at t if some allowed sequence is
            target = np.any(allowed & on[None, :, t], axis=1)
        else:  # ON at t only if every allowed sequence is
            target = ~np.any(allowed & ~on[None, :, t], axis=1)
        match &= on[None, :, t] == target[:, None]
    if not bool(match.any(axis=1).all()):
        return None
    return np.asarray(np.argmax(match, axis=1), dtype=np.int64)


def move_costs(problem: ChoiceProblem, edge: IntArray) -> FloatArray:
    """m_j(s) = Δ_j(s) + c_j(s) - c_j(x_j), (N, S): what building j alone moving from its
    edge sequence x_j = ``edge[j]`` to s changes in the objective, all others at x.

    Δ_j(s) = Σ_t w_t (2 e_t d_t + d_t²), d = P_j (s - x_j), e = z(x) - r, written as
    P_j (A_s - A_x) + P_j² (B_s + B_x - 2 G_xs) with A = seqs · 2we, B = seqs · w and
    G = seqs diag(w) seqsᵀ (sequences are 0/1, so s² = s)."""
    seqs, w, power = problem.seqs, problem.weights, problem.power_per_unit_kw
    err = problem.aggregate_kw(edge) - problem.reference_kw
    lin = seqs @ (2.0 * w * err)  # (S,)
    sq = seqs @ w  # (S,)
    gram = seqs @ (w[:, None] * seqs.T)  # (S, S)
    rows = np.arange(edge.shape[0])
    tracking = (power[:, None] * (lin[None, :] - lin[edge][:, None])
                + (power**2)[:, None] * (sq[None, :] + sq[edge][:, None] - 2.0 * gram[edge]))
    with np.errstate(invalid="ignore"):
        moved = tracking + problem.cost - problem.cost[rows, edge][:, None]
    moved[rows, edge] = 0.0
    return np.asarray(moved, dtype=np.float64)


def relative_gap(objective: float, bound: float, offset: float) -> float:
    """(objective - bound) relative to the part of the objective a plan can change."""
    avoidable = objective - offset
    return max(objective - bound, 0.0) / avoidable if avoidable > 1e-9 else 0.0


@dataclass(frozen=True, eq=False)
class EdgePlan:
    """The edge plan x, its movers' repair y' and the bound F(x) + Σ_j δ_j (module proof)."""

    edge: IntArray
    repaired: IntArray
    bound: float
    high: bool


def edge_plan(problem: ChoiceProblem, high: bool) -> EdgePlan | None:
    """The low (``high``: high) edge plan with its bound; None where a building has no edge
    sequence."""
    edge = edge_sequences(problem, high)
    if edge is None:
        return None
    moves = move_costs(problem, edge)
    best = np.asarray(np.argmin(moves, axis=1), dtype=np.int64)
    delta = np.minimum(moves[np.arange(edge.shape[0]), best], 0.0)
    repaired = np.where(delta < 0.0, best, edge)
    return EdgePlan(edge, repaired, problem.objective(edge) + float(delta.sum()), high)


def certified_bound(problem: ChoiceProblem, choice: IntArray, edge_bound: float) -> float:
    """The larger of the edge bound and the Lagrangian dual value at the prices of
    ``choice``, λ = 2w(z - r) (both proven lower bounds), capped at F(choice)."""
    err = problem.aggregate_kw(choice) - problem.reference_kw
    dual = dual_value(problem, 2.0 * problem.weights * err)[0]
    return min(max(edge_bound, dual), problem.objective(choice))


def as_easy_step(problem: ChoiceProblem, plan: EdgePlan, choice: IntArray, bound: float,
                 mip_gap: float) -> EasyStep | None:
    """``choice`` as a decided step if ``bound`` proves it within ``mip_gap``, else None."""
    objective = problem.objective(choice)
    if relative_gap(objective, bound, problem.offset) > mip_gap:
        return None
    return EasyStep(choice, objective, bound, "high" if plan.high else "low",
                    int(np.count_nonzero(choice != plan.edge)))


def certify_edge(problem: ChoiceProblem, high: bool, mip_gap: float) -> EasyStep | None:
    """The edge plan (or its movers' repair) if proven within ``mip_gap`` of the optimum,
    else None (see the module's proof)."""
    plan = edge_plan(problem, high)
    if plan is None:
        return None
    edge_objective = problem.objective(plan.edge)
    if plan.bound >= edge_objective:  # nobody moves: x is optimal
        return as_easy_step(problem, plan, plan.edge, edge_objective, mip_gap)
    choice = plan.edge
    if problem.objective(plan.repaired) < edge_objective:
        choice = plan.repaired
    return as_easy_step(problem, plan, choice, certified_bound(problem, choice, plan.bound),
                        mip_gap)


def certify_easy_step(problem: ChoiceProblem, mip_gap: float) -> EasyStep | None:
    """A plan proven within ``mip_gap`` of the optimum from the low edge, else from the high
    edge, else None (the step needs the general path)."""
    return certify_edge(problem, False, mip_gap) or certify_edge(problem, True, mip_gap)
