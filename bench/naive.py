"""The straightforward formulation, for comparison: the control problem of docs/model.md written in
cvxpy with temperatures as variables and handed to SCIP, rebuilt at every step."""

from __future__ import annotations

import time

import cvxpy as cp

from dpflex.core.control import SolveStatus, StepContext, StepDecision, StepStats
from dpflex.core.mpc import MiqpSettings
from dpflex.core.thermal import DiscreteThermalModel


class NaiveCvxpyController:
    """u binary (N, H), T continuous (N, H+1), soft band with slack; cvxpy -> SCIP."""

    name = "naive-cvxpy-scip"

    def __init__(self, settings: MiqpSettings, time_limit_s: float) -> None:
        self.settings = settings
        self.horizon_steps = settings.horizon_steps
        self.time_limit_s = time_limit_s
        self._model: DiscreteThermalModel | None = None

    def reset(self, model: DiscreteThermalModel) -> None:
        self._model = model

    def decide(self, ctx: StepContext) -> StepDecision:
        assert self._model is not None
        t0 = time.perf_counter()
        model, s = self._model, self.settings
        fleet = model.fleet
        n, horizon = fleet.size, ctx.reference_kw.shape[0]
        u = cp.Variable((n, horizon), boolean=True)
        temp = cp.Variable((n, horizon + 1))
        slack = cp.Variable((n, horizon), nonneg=True)
        cons = [temp[:, 0] == ctx.temp_c]
        for t in range(horizon):
            cons.append(temp[:, t + 1] == cp.multiply(model.decay, temp[:, t]) + ctx.drive_c[t]
                        - cp.multiply(model.cooling_drop_c, u[:, t]))
        # the soft band charges below it only while ON (OFF below is drift,
        # docs/model.md, Cooling-only drift):
        # big-M on the lower side, M larger than any temperature difference reachable
        big_m = 100.0
        cons += [temp[:, 1:] <= fleet.temp_max_c[:, None] + slack,
                 temp[:, 1:] >= fleet.temp_min_c[:, None] - slack - big_m * (1 - u)]
        w = s.step_weights(horizon)
        err = fleet.hvac_power_kw @ u - ctx.reference_kw
        c = s.comfort
        objective = (cp.sum(cp.multiply(w, cp.square(err)))
                     + c.comfort_weight_per_c2 * cp.sum_squares(temp[:, 1:]
                                                                - fleet.temp_setpoint_c[:, None])
                     + c.penalty_per_c * cp.sum(slack) + c.penalty_per_c2 * cp.sum_squares(slack))
        problem = cp.Problem(cp.Minimize(objective), cons)
        try:
            problem.solve(solver=cp.SCIP, scip_params={"limits/time": self.time_limit_s,
                                                       "heuristics/mpec/freq": -1})
            value = float(problem.value) if problem.value is not None else float("inf")
            on = (u.value[:, 0] > 0.5) if u.value is not None else ctx.freedom.must_on.copy()
        except cp.SolverError:
            value, on = float("inf"), ctx.freedom.must_on.copy()
        stats = StepStats(SolveStatus.TIME_LIMIT, time.perf_counter() - t0, value,
                          extra={"status": 0.0 if problem.status == "optimal" else 1.0})
        return StepDecision(on, stats)
