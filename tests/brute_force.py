"""Brute force over every on/off plan of one MPC step, independent of the solver's code.

The objective (docs/model.md, Control problem) is written out again from the zero-order-hold
physics (docs/model.md, Thermal model), so a solver's reported objective, bound, gap and
status can be checked against the true optimum of instances small enough to enumerate
(3-4 buildings, 3 steps).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pytest

from dpflex.core.control import SolveStatus, StepStats
from dpflex.core.fleet import Fleet
from dpflex.core.mpc import MiqpSettings


@dataclass(frozen=True)
class Enumerated:
    """Brute force over every plan of one step.

    optimum : least objective over all plans the applied-step rule allows
    offset : Σ_j least comfort cost of building j (what every plan pays)
    best_by_first : least objective among the plans with a given applied decision
    optimum_without_rule : least objective over every plan, the rule ignored
    """

    optimum: float
    offset: float
    best_by_first: dict[tuple[int, ...], float]
    optimum_without_rule: float


def zoh_temperatures_c(fleet: Fleet, temp0_c: np.ndarray, u: np.ndarray, t_out_c: np.ndarray,
                       ghi_w_m2: np.ndarray, t_step_h: float) -> np.ndarray:
    """The thermal model (docs/model.md): temperatures at the END of each step, (H, N) [°C]."""
    r, c = fleet.thermal_resistance_c_per_kw, fleet.thermal_capacitance_kwh_per_c
    a = np.exp(-t_step_h / (r * c))
    temps, temp = [], np.asarray(temp0_c, dtype=float)
    for k in range(u.shape[0]):
        q_kw = fleet.solar_aperture_m2 * ghi_w_m2[k] / 1000.0 + fleet.internal_gain_kw
        temp = a * temp + (1 - a) * (t_out_c[k] + r * (q_kw - u[k] * fleet.cop
                                                       * fleet.hvac_power_kw))
        temps.append(temp)
    return np.array(temps)


def _outside_band_c(fleet: Fleet, temps_c: np.ndarray) -> np.ndarray:
    return np.maximum(temps_c - fleet.temp_max_c, 0.0) + np.maximum(fleet.temp_min_c - temps_c,
                                                                    0.0)


def enumerate_step(  # noqa: PLR0913  one step's whole state, as the controller sees it
        fleet: Fleet, temp0_c: np.ndarray, t_out_c: np.ndarray, ghi_w_m2: np.ndarray,
                   reference_kw: np.ndarray, settings: MiqpSettings, t_step_h: float, *,
                   applied_step_rule: bool = True,
                   spell: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
                   ) -> Enumerated:
    """Every plan of one step over ``len(reference_kw)`` steps (2^(N H) of them).

    ``applied_step_rule``: the applied step never takes a choice that leaves the band when
    the other keeps the unit inside (the MIQP controller's rule); False: every plan counts.
    ``spell``: (state before the step (N,) bool, minutes in it (N,), minimum on (N,),
    minimum off (N,) [min]): only plans in which every spell that ends within the horizon
    (the carried-in one included) lasted its minimum count; a unit locked in its state
    (its spell shorter than its minimum) is exempt from the applied-step rule.
    """
    n, horizon = fleet.size, len(reference_kw)
    seqs = np.array(list(itertools.product((0, 1), repeat=horizon)), dtype=float)  # (S, H)
    comfort = np.empty((n, len(seqs)))  # buildings are independent: one sequence for all
    for s, seq in enumerate(seqs):
        temps = zoh_temperatures_c(fleet, temp0_c, np.repeat(seq[:, None], n, axis=1),
                                   t_out_c, ghi_w_m2, t_step_h)
        # the soft band charges every step above it, and below it only while ON: OFF below
        # the band is drift (docs/model.md, Cooling-only drift)
        above = np.maximum(temps - fleet.temp_max_c, 0.0)
        below = np.maximum(fleet.temp_min_c - temps, 0.0)
        viol = above + below * seq[:, None]
        w = settings.comfort
        comfort[:, s] = (w.comfort_weight_per_c2 * ((temps - fleet.temp_setpoint_c) ** 2).sum(0)
                         + w.penalty_per_c * viol.sum(0) + w.penalty_per_c2 * (viol**2).sum(0))
    viol_off, viol_on = (
        _outside_band_c(fleet, zoh_temperatures_c(fleet, temp0_c, np.full((1, n), u0), t_out_c,
                                                  ghi_w_m2, t_step_h))[0]
        for u0 in (0.0, 1.0)
    )
    on_banned, off_banned = (viol_on > 0) & (viol_off == 0), (viol_off > 0) & (viol_on == 0)
    if not applied_step_rule:
        on_banned[:] = off_banned[:] = False
    keeps_minimums = np.ones((n, len(seqs)), dtype=bool)
    if spell is not None:
        state0, minutes0, min_on, min_off = spell
        locked = minutes0 < np.where(state0, min_on, min_off) - 1e-9
        on_banned &= ~locked
        off_banned &= ~locked
        for j in range(n):
            for s, seq in enumerate(seqs):
                state, minutes = bool(state0[j]), float(minutes0[j])
                for u in seq:
                    if bool(u) != state:
                        if minutes < (min_on[j] if state else min_off[j]) - 1e-9:
                            keeps_minimums[j, s] = False
                        state, minutes = bool(u), 0.0
                    minutes += t_step_h * 60.0
    first_on = seqs[:, 0] == 1
    allowed = ~((on_banned[:, None] & first_on) | (off_banned[:, None] & ~first_on))
    allowed &= keeps_minimums
    plans = np.array(list(itertools.product(range(len(seqs)), repeat=n)))  # (S^N, N)
    rows = np.arange(n)
    fleet_kw = np.einsum("pnh,n->ph", seqs[plans], fleet.hvac_power_kw)  # (P, H)
    weights = np.full(horizon, settings.tracking_weight_per_kw2)
    weights[0] *= settings.first_step_weight
    objective = ((fleet_kw - reference_kw) ** 2) @ weights + comfort[rows, plans].sum(axis=1)
    without_rule = float(objective.min())
    ok = allowed[rows, plans].all(axis=1)
    plans, objective = plans[ok], objective[ok]
    best_by_first: dict[tuple[int, ...], float] = {}
    for first, value in zip(map(tuple, seqs[plans, 0].astype(int)), objective, strict=True):
        best_by_first[first] = min(best_by_first.get(first, np.inf), float(value))
    offset = float(np.where(allowed, comfort, np.inf).min(axis=1).sum())
    return Enumerated(float(objective.min()), offset, best_by_first, without_rule)


def assert_claims_hold(truth: Enumerated, stats: StepStats, first: tuple[int, ...],
                       mip_gap: float) -> None:
    """The claims a step's statistics make, against the brute force ``truth``.

    bound <= true optimum <= objective; a plan starting with the applied decision reaches
    the objective; gap >= true gap and gap = (objective - bound) / (objective - offset);
    OPTIMAL means within ``mip_gap`` of the optimum; TIME_LIMIT and WORK_LIMIT a gap above
    ``mip_gap``.
    """
    tol = 1e-9 * max(1.0, truth.optimum)  # rounding: closed form vs simulation
    opt, obj, bound = truth.optimum, stats.objective, stats.best_bound
    assert bound <= opt + tol, f"bound {bound} above the true optimum {opt}"
    assert opt <= obj + tol, f"objective {obj} below the true optimum {opt}: no plan reaches it"
    assert truth.best_by_first[first] <= obj + tol, (
        f"no plan starting with the applied decision {first} reaches the objective {obj}")
    avoidable = obj - truth.offset
    assert avoidable > 0
    true_gap = (obj - opt) / avoidable
    assert stats.gap >= true_gap - 1e-9, f"gap {stats.gap} below the true gap {true_gap}"
    assert stats.gap == pytest.approx((obj - bound) / avoidable, rel=1e-9, abs=1e-12)
    if stats.status == SolveStatus.OPTIMAL:
        assert true_gap <= mip_gap + 1e-9, (
            f"claimed optimal, but {true_gap:.3g} from the optimum (tolerance {mip_gap})")
    else:
        assert stats.status in (SolveStatus.TIME_LIMIT, SolveStatus.WORK_LIMIT)
        assert stats.gap > mip_gap
