"""The per-step choice problem as one SCIP model per fleet and horizon, updated each step.

Variables x_js ∈ {0, 1} (building j runs sequence s), one assignment row per building,
one row per horizon step tying the aggregate power to err_t = Σ_js P_j seq_s(t) x_js - r_t,
and a convex epigraph eta_t >= w_t err_t². Between steps only the objective coefficients
(comfort costs), the upper bounds (pruned sequences are fixed to 0) and the reference
(row sides) change, so the model is built once and re-solved 432 times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from pyscipopt import (
    SCIP_EVENTTYPE,
    SCIP_PARAMSETTING,
    Constraint,
    Eventhdlr,
    Model,
    Variable,
    quicksum,
)

from .budget import StopCheck
from .errors import RunCancelledError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass
class ScipOutcome:
    """choice: SCIP's best plan (None if it has none); bound: its dual bound on the
    shifted objective (add the comfort offset for the full one)."""

    choice: IntArray | None
    bound: float
    status: str
    nodes: int
    kept_sequences: int


class _StopHandler(Eventhdlr):
    """Asks ``should_stop`` after every LP and node; interrupts SCIP when it says so.

    An exception raised by ``should_stop`` (e.g. the worker is stopping) cannot cross
    SCIP's C callback: it is kept, SCIP is interrupted, and the caller re-raises it."""

    def __init__(self) -> None:
        self.should_stop: StopCheck | None = None
        self.stopped = False
        self.error: BaseException | None = None

    def eventinit(self) -> None:
        self.model.catchEvent(SCIP_EVENTTYPE.NODESOLVED | SCIP_EVENTTYPE.LPSOLVED, self)

    def eventexec(self, event: object) -> None:
        if self.should_stop is None or self.stopped:
            return
        try:
            stop = bool(self.should_stop())
        except BaseException as err:  # re-raised by ScipChoiceModel.solve
            self.error, stop = err, True
        if stop:
            self.stopped = True
            self.model.interruptSolve()


class ScipChoiceModel:
    """SCIP model of the choice problem for fixed unit powers, sequences and weights."""

    def __init__(self, power_per_unit_kw: FloatArray, seqs: np.ndarray, weights: FloatArray):
        n, n_seq, horizon = len(power_per_unit_kw), seqs.shape[0], seqs.shape[1]
        m = Model("dpflex-choice")
        m.hideOutput()
        m.setParam("display/verblevel", 0)
        m.setParam("heuristics/mpec/freq", -1)  # SCIP 10 MPEC heuristic crash (docs/solver.md)
        # work limits, not the clock, end a solve (reproducible decisions): the incumbent
        # comes from the local search, so SCIP's own heuristics and cut rounds (most of its
        # root time here, and never a better plan on the paper's case) are off
        m.setHeuristics(SCIP_PARAMSETTING.OFF)
        m.setPresolve(SCIP_PARAMSETTING.FAST)
        m.setParam("separating/maxroundsroot", 0)
        m.setParam("separating/maxrounds", 0)
        self.x = [[m.addVar(vtype="B", name=f"x{j}_{s}") for s in range(n_seq)]
                  for j in range(n)]
        for j in range(n):
            m.addCons(quicksum(self.x[j]) == 1)
        self.err: list[Variable] = []
        self.eta: list[Variable] = []
        self.rows: list[Constraint] = []
        for t in range(horizon):
            on = np.flatnonzero(seqs[:, t] > 0.5)
            err = m.addVar(lb=None, ub=None, name=f"err{t}")
            row = m.addCons(
                quicksum(float(power_per_unit_kw[j]) * self.x[j][s] for j in range(n) for s in on)
                - err == 0.0
            )
            eta = m.addVar(lb=0.0, ub=None, name=f"eta{t}")
            m.addCons(eta >= float(weights[t]) * err * err)
            self.err.append(err)
            self.eta.append(eta)
            self.rows.append(row)
        self._stop = _StopHandler()
        m.includeEventhdlr(self._stop, "dpflex-stop", "interrupts the solve on cancel")
        self.m = m
        self._side = [0.0] * horizon
        self.weights = np.asarray(weights, dtype=np.float64)
        self.power = np.asarray(power_per_unit_kw, dtype=np.float64)
        self.seqs = seqs

    def solve(  # noqa: C901, PLR0913  one SCIP solve: set the step's data, warm start, limits, read the status; split, the order of the model updates would be spread
        self,
        cost: FloatArray,
        reference_kw: FloatArray,
        keep: BoolArray,
        incumbent: IntArray,
        *,
        time_limit_s: float,
        mip_gap: float,
        node_limit: int = -1,
        lp_iteration_limit: int = -1,
        should_stop: StopCheck | None = None,
    ) -> ScipOutcome:
        """Minimise Σ_t w_t err_t² + Σ cost_js x_js over the ``keep`` sequences, starting
        from ``incumbent`` (which must be kept).

        SCIP runs without the GIL (other threads of the process, e.g. the worker's
        heartbeat, keep running) and calls ``should_stop`` after every LP and node; when
        it returns True the solve is interrupted and RunCancelledError raised."""
        m = self.m
        m.freeTransform()
        terms = []
        for j, xs in enumerate(self.x):
            for s, var in enumerate(xs):
                if keep[j, s]:
                    m.chgVarUb(var, 1.0)
                    terms.append(float(cost[j, s]) * var)
                else:
                    m.chgVarUb(var, 0.0)
        m.setObjective(quicksum(terms) + quicksum(self.eta), "minimize")
        for t, cons in enumerate(self.rows):
            value = float(reference_kw[t])
            if value >= self._side[t]:  # never let lhs pass rhs on the way
                m.chgRhs(cons, value)
                m.chgLhs(cons, value)
            else:
                m.chgLhs(cons, value)
                m.chgRhs(cons, value)
            self._side[t] = value
        m.setParam("limits/time", max(time_limit_s, 0.01))
        m.setParam("limits/gap", mip_gap)
        m.setParam("limits/nodes", int(node_limit))
        m.setParam("lp/rootiterlim", int(lp_iteration_limit))
        m.setParam("lp/iterlim", int(lp_iteration_limit))
        sol = m.createSol()
        for j, chosen in enumerate(incumbent):
            m.setSolVal(sol, self.x[j][int(chosen)], 1.0)
        err_inc = self.power @ self.seqs[incumbent] - reference_kw
        for t in range(len(self.rows)):
            m.setSolVal(sol, self.err[t], float(err_inc[t]))
            m.setSolVal(sol, self.eta[t], float(self.weights[t] * err_inc[t] ** 2))
        m.addSol(sol, free=True)
        self._stop.should_stop, self._stop.stopped, self._stop.error = should_stop, False, None
        try:
            m.optimizeNogil()
        finally:
            self._stop.should_stop = None
        if self._stop.error is not None:
            raise self._stop.error
        if self._stop.stopped:
            raise RunCancelledError("cancelled during the step (SCIP)")
        choice = None
        if m.getNSols() > 0:
            best = m.getBestSol()
            choice = incumbent.copy()
            for j, xs in enumerate(self.x):
                for idx in np.flatnonzero(keep[j]):
                    if m.getSolVal(best, xs[idx]) > 0.5:
                        choice[j] = idx
                        break
        return ScipOutcome(choice, float(m.getDualbound()), m.getStatus(), int(m.getNNodes()),
                           int(keep.sum()))
