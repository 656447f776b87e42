"""MIQP receding-horizon controller (docs/model.md, Control problem).

Per step the problem is

    min  Σ_t w_t Q (Σ_j P_j u_j(t) - r(t))²  +  Σ_j [R_w Σ_t e_j(t)² + soft-band penalty]
    s.t. thermal model, u_j(t) ∈ {0, 1}

The soft-band penalty charges a step above the band, and a step below it only while the
unit is ON (cooling caused it); OFF below the band is free-floating drift (docs/model.md,
Cooling-only drift), which only R_w sees (:func:`.sequences.penalised_band_exit_c`).

With binary u the temperatures are determined by each building's own sequence, so the
problem is solved exactly as the choice of one sequence per building (x_js ∈ {0, 1},
Σ_s x_js = 1), each sequence's comfort cost a constant computed in closed form. On the
applied (first) step a choice that leaves the band while the other choice keeps the unit
inside is excluded, so control never causes an avoidable violation; otherwise (and over
the rest of the horizon) the band is soft.

Each step: (1) an incumbent from local search started at the shifted previous plan, the
priority stack and the comfort-best plan; (2) a proven lower bound and prices from the
Lagrangian dual (:mod:`.lagrangian`), whose best response, repaired, is another
candidate, and pair moves when the gap is still open; (3) SCIP (:mod:`.scip_choice`, one
model per fleet and horizon) on the sequences that survive exact pruning, up to the time
limit, while the gap exceeds ``mip_gap``. The gap reported is proven either way.
"""

from __future__ import annotations

import time
from concurrent.futures import Executor
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .budget import DEFAULT_STEP_WORK_LIMIT, StepBudget, StopCheck
from .choice_problem import ChoiceProblem
from .control import SolveStatus, StepContext, StepDecision, StepStats
from .easy_step import EasyStep, as_easy_step, certified_bound, certify_easy_step, edge_plan
from .envelope import avoidable_choices
from .fleet import Fleet
from .greedy import priority_stack_on
from .lagrangian import DualResult, lagrangian_dual
from .scip_choice import ScipChoiceModel, ScipOutcome
from .sequences import (
    MAX_FREE_BLOCKS,
    ComfortWeights,
    candidate_sequences,
    comfort_cost,
    predict_temperatures_c,
)
from .thermal import DiscreteThermalModel

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class MiqpSettings:
    """Settings of the MIQP controller.

    Attributes
    ----------
    horizon_steps : prediction horizon N_p [steps]
    tracking_weight_per_kw2 : Q [1/kW²]
    first_step_weight : multiplier of Q on the first (applied) step [-]
    comfort : comfort weight R_w and soft-band penalties
    solve_time_limit_s : SCIP wall-clock safety cap per step [s]; the solve is ended by
        its work limits below long before on the paper's case, so decisions do not depend
        on the clock (a step that does hit the cap says time_limit)
    scip_work_limit : SCIP's work per step [nodes x candidate sequences]: the node limit
        is this divided by the sequences that survive pruning (at least 1: the root; the
        paper's case gets the root alone, a 3-building step hundreds of nodes)
    scip_lp_iteration_limit : simplex iterations per LP solve [-]
    mip_gap : relative gap at which SCIP stops [-]
    max_blocks : move blocking above this many free decisions per building
    scip_max_buildings : above this fleet size SCIP is skipped (its model would have
        N · 2^H binaries); the step is then decided by the decomposition path alone
        (Lagrangian bound and prices, local and pair search), its gap still proven
    step_work_limit : work budget of the heuristics per step [sequence evaluations, see
        :mod:`.budget`]; once spent the step keeps its best plan and its proven gap
    easy_steps : first try the edge plan of :mod:`.easy_step` (every building at its
        lowest, or highest, allowed sequence, the buildings comfort pays to move moved),
        taken only when proven within ``mip_gap`` of the optimum; False: always search
    """

    horizon_steps: int = 6
    tracking_weight_per_kw2: float = 1.0
    first_step_weight: float = 1.0
    comfort: ComfortWeights = field(default_factory=ComfortWeights)
    solve_time_limit_s: float = 5.0
    mip_gap: float = 5e-3
    max_blocks: int = MAX_FREE_BLOCKS
    scip_max_buildings: int = 2000
    step_work_limit: int = DEFAULT_STEP_WORK_LIMIT
    scip_work_limit: int = 5000
    scip_lp_iteration_limit: int = 300
    easy_steps: bool = True

    def step_weights(self, horizon: int) -> FloatArray:
        """w_t Q for t = 1..horizon [1/kW²]."""
        w = np.full(horizon, self.tracking_weight_per_kw2)
        w[0] *= self.first_step_weight
        return w


def sequence_costs(
    fleet: Fleet, t_step_h: float, temp_c: FloatArray, drive_c: FloatArray, seqs: np.ndarray,
    comfort: ComfortWeights, allowed: npt.NDArray[np.bool_] | None = None,
    locked: npt.NDArray[np.bool_] | None = None,
) -> FloatArray:
    """The per-building subproblem: comfort cost of every sequence for every building of
    ``fleet`` (N, S), inf where the first step would cause an avoidable violation and
    where ``allowed`` (N, S) is False (a sequence that breaks a minimum on/off time).

    ``locked`` (N,): units compressor protection holds in their state this step; the
    avoidable-violation rule does not apply to them (the lock wins, comfort is soft).
    A plain function of plain data, so an executor (threads, processes, a cluster) can run
    it on chunks of the fleet.
    """
    model = DiscreteThermalModel.for_fleet(fleet, t_step_h)
    temps = predict_temperatures_c(model, temp_c, drive_c, seqs)
    cost = comfort_cost(model, temps, comfort, seqs)
    # the applied step never leaves the band when the other choice would keep it there
    on_avoidable, off_avoidable = avoidable_choices(model, temp_c, drive_c[0])
    if locked is not None:
        on_avoidable, off_avoidable = on_avoidable & ~locked, off_avoidable & ~locked
    first_on = seqs[:, 0] > 0.5
    forbidden = (on_avoidable[:, None] & first_on[None, :]) | (
        off_avoidable[:, None] & ~first_on[None, :]
    )
    cost[forbidden] = np.inf
    if allowed is not None:
        cost[~allowed] = np.inf
    return cost


def build_choice_problem(
    model: DiscreteThermalModel,
    ctx: StepContext,
    settings: MiqpSettings,
    executor: Executor | None = None,
    chunk_buildings: int = 1000,
) -> ChoiceProblem:
    """The step as a choice problem; with an ``executor`` the per-building subproblems run
    on chunks of ``chunk_buildings`` buildings through it."""
    horizon = ctx.reference_kw.shape[0]
    seqs = candidate_sequences(horizon, settings.max_blocks)
    fleet, n = model.fleet, model.fleet.size
    allowed, locked = None, None
    if ctx.compressor is not None and ctx.compressor.limits.active:
        # compressor protection: only sequences that keep every minimum on/off time
        allowed, locked = ctx.compressor.allowed_sequences(seqs), ctx.compressor.locked
    if executor is None or n <= chunk_buildings:
        cost = sequence_costs(fleet, model.t_step_h, ctx.temp_c, ctx.drive_c, seqs,
                              settings.comfort, allowed, locked)
    else:
        chunks = [np.arange(a, min(a + chunk_buildings, n)) for a in range(0, n, chunk_buildings)]
        parts = executor.map(
            sequence_costs,
            [fleet.subset(c) for c in chunks],
            [model.t_step_h] * len(chunks),
            [ctx.temp_c[c] for c in chunks],
            [ctx.drive_c[:, c] for c in chunks],
            [seqs] * len(chunks),
            [settings.comfort] * len(chunks),
            [None if allowed is None else allowed[c] for c in chunks],
            [None if locked is None else locked[c] for c in chunks],
        )
        cost = np.concatenate(list(parts), axis=0)
    base = cost.min(axis=1)
    return ChoiceProblem(
        seqs, fleet.hvac_power_kw, cost - base[:, None], float(base.sum()),
        np.asarray(ctx.reference_kw, dtype=np.float64), settings.step_weights(horizon),
    )


LOCAL_SEARCH_CHUNK = 1024
"""Buildings visited between two looks at the budget and the stop check."""


def local_search(
    problem: ChoiceProblem, choice: IntArray, max_passes: int = 50,
    budget: StepBudget | None = None,
) -> IntArray:
    """Best-response passes: each building in turn takes its best sequence given the others,
    until no building can improve (a local optimum of the choice problem), or until the
    ``budget`` is spent (checked every ``LOCAL_SEARCH_CHUNK`` buildings)."""
    choice = choice.copy()
    n = choice.shape[0]
    agg = problem.aggregate_kw(choice)
    ref, w, seqs = problem.reference_kw, problem.weights, problem.seqs
    power = problem.power_per_unit_kw
    n_seq = seqs.shape[0]
    for _ in range(max_passes):
        improved = False
        for j in range(n):
            if budget is not None and j % LOCAL_SEARCH_CHUNK == 0:
                if budget.exhausted:
                    return choice
                budget.check_stop("local search")
                budget.spend(min(LOCAL_SEARCH_CHUNK, n - j) * n_seq)
            rest = agg - power[j] * seqs[choice[j]]
            err = rest[None, :] + power[j] * seqs - ref[None, :]
            totals = (err**2) @ w + problem.cost[j]
            best = int(np.argmin(totals))
            if totals[best] < totals[choice[j]] - 1e-9:
                choice[j] = best
                agg = rest + power[j] * seqs[best]
                improved = True
        if not improved:
            break
    return choice


def pair_search(
    problem: ChoiceProblem,
    choice: IntArray,
    prices: FloatArray,
    *,
    per_building: int = 4,
    max_moves: int = 600,
    max_rounds: int = 40,
    budget: StepBudget | None = None,
) -> IntArray:
    """Improve ``choice`` by changing two buildings at once (what single moves cannot do
    when the aggregate must hit the reference exactly). Candidate moves are each building's
    ``per_building`` cheapest alternatives at the Lagrangian ``prices``, at most
    ``max_moves`` of them, the most promising first."""
    choice = choice.copy()
    seqs, power, w = problem.seqs, problem.power_per_unit_kw, problem.weights
    n = choice.shape[0]
    priced = problem.cost + power[:, None] * (seqs @ prices)[None, :]
    reduced = priced - priced[np.arange(n), choice][:, None]
    k = min(per_building + 1, seqs.shape[0])
    cand = np.argpartition(reduced, k - 1, axis=1)[:, :k]
    rows = np.repeat(np.arange(n), k)
    alts = cand.ravel()
    keep = (alts != choice[rows]) & np.isfinite(problem.cost[rows, alts])
    rows, alts = rows[keep], alts[keep]
    if rows.size > max_moves:
        best = np.argsort(reduced[rows, alts], kind="stable")[:max_moves]
        rows, alts = rows[best], alts[best]
    for _ in range(max_rounds):
        if rows.size < 2:
            break
        if budget is not None:
            if budget.exhausted:
                return choice
            budget.check_stop("pair moves")
            budget.spend(rows.size * rows.size)
        err = problem.aggregate_kw(choice) - problem.reference_kw
        delta = power[rows, None] * (seqs[alts] - seqs[choice[rows]])  # (M, H)
        dcost = problem.cost[rows, alts] - problem.cost[rows, choice[rows]]
        single = (2.0 * err[None, :] * delta + delta**2) @ w + dcost
        pair = single[:, None] + single[None, :] + 2.0 * (delta * w) @ delta.T
        pair[rows[:, None] == rows[None, :]] = np.inf
        i, j = np.unravel_index(int(np.argmin(pair)), pair.shape)
        if not pair[i, j] < -1e-9 * max(1.0, problem.objective(choice)):
            break
        choice[rows[i]], choice[rows[j]] = alts[i], alts[j]
        stale = (alts == choice[rows]) | (rows == rows[i]) | (rows == rows[j])
        rows, alts = rows[~stale], alts[~stale]
    return local_search(problem, choice, budget=budget)


def nearest_sequence(
    seqs: np.ndarray, wanted: np.ndarray, allowed: npt.NDArray[np.bool_] | None = None
) -> IntArray:
    """Index of the sequence closest (Hamming) to each row of ``wanted`` (N, H), among the
    ``allowed`` (N, S) ones if given (a row with none allowed takes its closest)."""
    dist = np.abs(wanted[:, None, :] - seqs[None, :, :]).sum(axis=2)
    if allowed is not None:
        dist = np.where(allowed | ~allowed.any(axis=1, keepdims=True), dist, np.inf)
    return np.asarray(np.argmin(dist, axis=1), dtype=np.int64)


def surviving_sequences(
    problem: ChoiceProblem, incumbent: IntArray, dual: DualResult | None
) -> npt.NDArray[np.bool_]:
    """Sequences that can still be in an optimal plan, (N, S).

    Two exact tests remove the others: a sequence whose own comfort cost exceeds the
    incumbent's objective, and Lagrangian reduced-cost fixing: with prices λ, a plan that
    gives building j sequence s costs at least g(λ) + rc_js, where rc_js is how much
    dearer s is than j's best response at those prices; if that exceeds the incumbent,
    s is out.
    """
    n = problem.cost.shape[0]
    upper = problem.objective(incumbent)
    keep = problem.cost <= upper - problem.offset + 1e-9
    if dual is not None:
        per_seq = problem.seqs @ dual.prices
        priced = problem.cost + problem.power_per_unit_kw[:, None] * per_seq[None, :]
        reduced = priced - priced.min(axis=1, keepdims=True)
        keep &= reduced <= (upper - dual.bound) * (1 + 1e-9) + 1e-9
    keep[np.arange(n), incumbent] = True
    return keep


class MiqpController:
    """Receding-horizon MIQP (docs/model.md, Control problem), warm-started by a local search."""

    name = "miqp"

    def __init__(
        self, settings: MiqpSettings | None = None, *, executor: Executor | None = None
    ) -> None:
        """``executor`` (e.g. a ProcessPoolExecutor, or a Dask client's executor) runs the
        per-building subproblems of large fleets in chunks; None runs them in-process."""
        self.settings = settings or MiqpSettings()
        self.executor = executor
        self.horizon_steps = self.settings.horizon_steps
        self._model: DiscreteThermalModel | None = None
        self._previous_plan: np.ndarray | None = None
        self._scip: dict[int, ScipChoiceModel] = {}

    @property
    def plan(self) -> np.ndarray | None:
        """The (N, H) on/off plan of the last decided step (None before the first): the
        next step starts its search from it shifted one step."""
        return self._previous_plan

    @plan.setter
    def plan(self, plan: np.ndarray | None) -> None:
        """Replace it (a step decided outside the MIQP: :mod:`.deadline`)."""
        self._previous_plan = None if plan is None else np.asarray(plan, dtype=np.float64)

    def restore_plan(self, plan: np.ndarray | None, decided_by: str | None = None) -> None:
        """The state after a step decided elsewhere with ``plan`` (the next step starts
        its search from it); ``decided_by`` is for controllers with fallbacks."""
        self.plan = plan

    def reset(self, model: DiscreteThermalModel) -> None:
        self._model = model
        self._previous_plan = None
        self._scip = {}

    def _solve_with_scip(
        self, problem: ChoiceProblem, incumbent: IntArray, dual: DualResult,
        should_stop: StopCheck | None = None,
    ) -> ScipOutcome:
        """SCIP on the sequences that survive, from ``incumbent``; the model for this
        horizon length is built on first use and updated afterwards."""
        horizon = problem.seqs.shape[1]
        if horizon not in self._scip:
            self._scip[horizon] = ScipChoiceModel(
                problem.power_per_unit_kw, problem.seqs, problem.weights
            )
        keep = surviving_sequences(problem, incumbent, dual)
        return self._scip[horizon].solve(
            problem.cost, problem.reference_kw, keep, incumbent,
            time_limit_s=self.settings.solve_time_limit_s, mip_gap=self.settings.mip_gap,
            node_limit=max(1, self.settings.scip_work_limit // max(int(keep.sum()), 1)),
            lp_iteration_limit=self.settings.scip_lp_iteration_limit,
            should_stop=should_stop,
        )

    def _starts(self, problem: ChoiceProblem, ctx: StepContext) -> list[IntArray]:
        assert self._model is not None
        seqs = problem.seqs
        horizon = seqs.shape[1]
        starts = [np.argmin(problem.cost, axis=1).astype(np.int64)]
        first = priority_stack_on(
            self._model.fleet.hvac_power_kw, ctx.temp_c, ctx.freedom.must_on,
            ctx.freedom.free, float(ctx.reference_kw[0]),
        )
        # priority stack on the first step, the comfort-best continuation after it
        masked = np.where(seqs[None, :, 0] == first[:, None].astype(float), problem.cost, np.inf)
        starts.append(np.argmin(masked, axis=1).astype(np.int64))
        if self._previous_plan is not None:
            prev = self._previous_plan
            shifted = np.concatenate([prev[:, 1:], prev[:, -1:]], axis=1)
            if shifted.shape[1] >= horizon:
                shifted = shifted[:, :horizon]
            else:
                pad = np.repeat(shifted[:, -1:], horizon - shifted.shape[1], axis=1)
                shifted = np.concatenate([shifted, pad], axis=1)
            # under compressor protection the shifted plan may break a minimum: start from
            # the nearest plan that keeps them (and the applied-step rule)
            limited = ctx.compressor is not None and ctx.compressor.limits.active
            mask = np.isfinite(problem.cost) if limited else None
            starts.append(nearest_sequence(seqs, shifted, mask))
        return starts

    def _search_from_edge(self, problem: ChoiceProblem, high: bool, budget: StepBudget,
                          max_passes: int = 50) -> EasyStep | None:
        """Best-response passes from the repaired edge plan, each followed by the proven
        bound of :func:`.easy_step.certified_bound`; the plan of the first pass within
        ``mip_gap`` decides the step. None (the general path decides) when the passes
        converge or the budget runs out first."""
        plan = edge_plan(problem, high)
        if plan is None:
            return None
        choice = plan.repaired
        if problem.objective(plan.edge) <= problem.objective(choice):
            choice = plan.edge
        for _ in range(max_passes):
            moved = local_search(problem, choice, max_passes=1, budget=budget)
            budget.spend(problem.cost.size)
            bound = certified_bound(problem, moved, plan.bound)
            easy = as_easy_step(problem, plan, moved, bound, self.settings.mip_gap)
            if easy is not None:
                return easy
            if np.array_equal(moved, choice) or budget.exhausted:
                return None
            choice = moved
        return None

    def _decide_easy(self, problem: ChoiceProblem, easy: EasyStep, t0: float,
                     budget: StepBudget) -> StepDecision:
        """The step decided by a certified edge plan (no search, no SCIP)."""
        budget.spend(2 * problem.cost.size)
        self._previous_plan = problem.seqs[easy.choice]
        gap = _relative_gap(easy.objective, easy.bound, problem.offset)
        wall_s = time.perf_counter() - t0
        stats = StepStats(
            SolveStatus.OPTIMAL, wall_s, easy.objective, easy.bound, gap,
            extra={
                "heuristic_s": wall_s,
                "lagrangian_bound": float("nan"),
                "scip_nodes": 0.0,
                "scip_sequences": 0.0,
                "best_start": -1.0,
                "work_evaluations": budget.used,
                "heuristic_objective": easy.objective,
                "scip_ran": 0.0,
                "scip_improved": 0.0,
                "scip_certified": 0.0,
                "easy_step": 1.0 if easy.edge == "low" else 2.0,
                "easy_step_movers": float(easy.movers),
            },
        )
        return StepDecision(problem.seqs[easy.choice, 0] > 0.5, stats)

    def decide(self, ctx: StepContext) -> StepDecision:
        if self._model is None:
            raise RuntimeError("reset() must be called before decide()")
        t0 = time.perf_counter()
        settings = self.settings
        budget = StepBudget(settings.step_work_limit, ctx.should_stop)
        model = ctx.planning_model or self._model
        problem = build_choice_problem(model, ctx, settings, self.executor)
        budget.spend(problem.cost.size)
        budget.check_stop("building the step")
        # 0. a reference beyond the fleet's range: the edge plan, when proven (easy_step)
        easy = certify_easy_step(problem, settings.mip_gap) if settings.easy_steps else None
        edge = _beyond_envelope(model, ctx) if settings.easy_steps and easy is None else None
        if edge is not None:
            easy = self._search_from_edge(problem, edge, budget)
        if easy is not None:
            return self._decide_easy(problem, easy, t0, budget)
        # 1. incumbent: local search from the shifted plan, the priority stack, comfort-best
        #    (a large fleet searches from the best of them only: a pass costs N moves)
        starts = self._starts(problem, ctx)
        if problem.cost.shape[0] > settings.scip_max_buildings:
            starts = [min(starts, key=problem.objective)]
        candidates = [local_search(problem, s, budget=budget) for s in starts]
        # 2. bound: Lagrangian dual priced from the best incumbent; its best response, repaired
        #    by local search, is one more candidate
        first = min(candidates, key=problem.objective)
        err = problem.aggregate_kw(first) - problem.reference_kw
        scale = problem.objective(first) - problem.offset
        dual = lagrangian_dual(problem, 2.0 * problem.weights * err, scale=scale, budget=budget)
        candidates.append(local_search(problem, dual.best_response, budget=budget))
        objectives = [problem.objective(c) for c in candidates]
        best_i = int(np.argmin(objectives))
        choice, objective = candidates[best_i], objectives[best_i]
        if _relative_gap(objective, dual.bound, problem.offset) > settings.mip_gap:
            choice = pair_search(problem, choice, dual.prices, budget=budget)
            objective = problem.objective(choice)
        bound = min(dual.bound, objective)
        t_heur = time.perf_counter() - t0
        nodes, kept, proven, scip_stop, ran, improved = 0, 0, False, "", False, False
        heuristic_objective = objective
        # 3. SCIP only while the gap is open
        use_scip = problem.cost.shape[0] <= settings.scip_max_buildings and not budget.exhausted
        if use_scip and _relative_gap(objective, bound, problem.offset) > settings.mip_gap:
            budget.check_stop("before SCIP")
            outcome = self._solve_with_scip(problem, choice, dual, ctx.should_stop)
            nodes, kept, ran = outcome.nodes, outcome.kept_sequences, True
            if outcome.choice is not None and problem.objective(outcome.choice) < objective:
                choice = outcome.choice
                objective = problem.objective(choice)
                improved = True
            bound = min(max(bound, outcome.bound + problem.offset), objective)
            proven = outcome.status in ("optimal", "gaplimit")  # within SCIP's tolerances
            scip_stop = outcome.status
        gap = _relative_gap(objective, bound, problem.offset)
        if proven or gap <= settings.mip_gap:
            status = SolveStatus.OPTIMAL
        elif budget.exhausted or scip_stop in _SCIP_WORK_LIMITS:
            status = SolveStatus.WORK_LIMIT
        else:
            status = SolveStatus.TIME_LIMIT
        self._previous_plan = problem.seqs[choice]
        stats = StepStats(
            status, time.perf_counter() - t0, objective, bound, gap,
            extra={
                "heuristic_s": t_heur,
                "lagrangian_bound": dual.bound,
                "scip_nodes": float(nodes),
                "scip_sequences": float(kept),
                "best_start": float(best_i),
                "work_evaluations": budget.used,
                # what SCIP did: ran at all, found a better plan than the heuristics,
                # proved the plan optimal within its tolerances
                "heuristic_objective": heuristic_objective,
                "scip_ran": float(ran),
                "scip_improved": float(improved),
                "scip_certified": float(proven),
            },
        )
        return StepDecision(problem.seqs[choice, 0] > 0.5, stats)


def _beyond_envelope(model: DiscreteThermalModel, ctx: StepContext) -> bool | None:
    """False: the applied step's reference lies below the envelope's minimum (Σ must-ON
    P); True: above its maximum; None: inside it."""
    power, f = model.fleet.hvac_power_kw, ctx.freedom
    ref0 = float(ctx.reference_kw[0])
    if ref0 < float(power[f.must_on].sum()):
        return False
    if ref0 > float(power[~f.must_off].sum()):
        return True
    return None


#: SCIP statuses of a solve ended by its work limits (nodes, LP iterations), not the clock.
_SCIP_WORK_LIMITS = frozenset({"nodelimit", "totalnodelimit", "stallnodelimit"})


def _relative_gap(objective: float, bound: float, offset: float) -> float:
    """(objective - bound) relative to the part of the objective a plan can change."""
    avoidable = objective - offset
    return max(objective - bound, 0.0) / avoidable if avoidable > 1e-9 else 0.0
