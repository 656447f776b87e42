"""Fit each building's 1R1C model (``docs/model.md``) to its thermostat telemetry.

The model, exactly as the simulator runs it, over a sample interval of ``dt_k`` hours::

    a_k = exp(-dt_k / τ),  τ = R C
    T(k+1) = a_k T(k) + (1 - a_k) (T_out(k) + b_A GHI(k) + b_q - b_u u(k))

with ``b_A = R A / 1000`` [°C m²/W], ``b_q = R q_int`` [°C], ``b_u = R cop P`` [°C]. The
temperatures depend on the parameters only through ``(τ, b_A, b_q, b_u)``: these are what
telemetry identifies. ``R`` follows from ``b_u`` only given the nameplate ``cop`` and
``P``; then ``C = τ / R``, ``A = 1000 b_A / R``, ``q_int = b_q / R``. Without a nameplate
``cop`` the fit assumes :data:`ASSUMED_COP` and says so: the resulting fleet simulates
the same temperatures, but its R (and C, A, q_int) carry the assumption.

Method, per building:

1. Start: linear regression of the one-step form on consecutive samples (interval at
   most 1.5 sampling intervals) of the training days, ``T(k+1)`` on ``T(k)``, ``T_out``,
   ``GHI``, 1 and ``u``, giving ``a`` and so τ; then a coarse scan of τ (inner linear
   least squares for the other parameters) in case the quantised one-step regression is
   biased (errors in ``T(k)`` bias ``a`` towards 0).
2. Nonlinear least squares (``scipy.optimize.least_squares``, trust-region reflective)
   on the open-loop simulation error over windows of at most 24 h, each window's initial
   temperature a parameter: a measurement error of the initial temperature does not enter
   the dynamics, so the fit is robust to the 0.5 °F quantisation of thermostats. Short
   gaps (at most :data:`BRIDGE_STEPS` sampling intervals, and at most 1 h) are bridged by
   holding the interval's inputs (the zero-order hold); longer gaps end a window.
3. Standard errors from the Jacobian, ``s² (JᵀJ)⁻¹`` inflated by the AR(1) factor
   ``(1 + ρ) / (1 - ρ)`` of the residuals' lag-1 autocorrelation ρ (quantisation errors of a
   slowly varying temperature are correlated), propagated to R, C, A and q_int by the
   delta method.
4. Validation on the held-out days (the last :data:`HOLDOUT_FRACTION` of the days): the
   one-step RMSE, and the open-loop RMSE of 24-hour simulations started from the measured
   temperature at each held-out day's first sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from dpflex.core.fleet import FLEET_NUMERIC_COLUMNS, Fleet
from dpflex.core.physical_ranges import FLEET_RANGES, INDOOR_TEMP_C
from dpflex.core.profile import Profile

from .telemetry import (
    SECONDS_PER_HOUR,
    BuildingTelemetry,
    check_profile_covers,
    interval_means,
    profile_time_s,
)

FloatArray = npt.NDArray[np.float64]

#: Share of the days (the last ones) held out from the fit for validation [-].
HOLDOUT_FRACTION = 0.2
#: Gaps of at most this many sampling intervals are bridged (inputs held) [-].
BRIDGE_STEPS = 3.5
#: A window of the open-loop fit lasts at most this long [h].
WINDOW_H = 24.0
#: Fewer days of telemetry than this leave a building poorly identified [d].
MIN_DAYS = 5.0
#: Fewer switch-ons than this in the training days: no HVAC cycling [-].
MIN_SWITCH_ONS = 4
#: The unit running more than this share of the training time: saturated [-].
SATURATED_SHARE = 0.95
#: Relative standard error of τ or of R·cop·P above this: poorly identified [-].
MAX_RELATIVE_SE = 0.2
#: A 24-hour open-loop RMSE on held-out days above this: poorly identified [°C].
MAX_USABLE_RMSE_C = 0.5
#: A 24-hour open-loop RMSE on held-out days above this: rejected [°C].
MAX_RMSE_C = 1.5
#: The cop assumed when neither the telemetry nor the caller gives one [-].
ASSUMED_COP = 2.5
#: τ is searched in this range [h].
TAU_BOUNDS_H = (0.25, 2000.0)
#: A comfort band is at least this wide [°C].
MIN_BAND_WIDTH_C = 0.5

USABLE = "usable"
POORLY_IDENTIFIED = "poorly identified"
REJECTED = "rejected"


@dataclass(frozen=True)
class FitOptions:
    """Options of :func:`fit_fleet`.

    Attributes
    ----------
    hvac_power_kw : rated electric power when ON for every building [kW]; overrides the
        telemetry's ``hvac_power_kw``; one of the two is required
    cop : nameplate cop for every building [-]; overrides the telemetry's ``cop``
    include_all : keep poorly identified buildings in the fleet too
    holdout_fraction : share of the days held out for validation [-]
    """

    hvac_power_kw: float | None = None
    cop: float | None = None
    include_all: bool = False
    holdout_fraction: float = HOLDOUT_FRACTION


@dataclass(frozen=True)
class Estimate:
    """A fitted value with its standard error (None when the data do not give one)."""

    value: float
    se: float | None

    def as_dict(self) -> dict[str, float | None]:
        return {"value": self.value, "se": self.se}


@dataclass
class BuildingFit:
    """The fit of one building (see :func:`fit_building`); ``as_dict`` is its report row.

    Attributes
    ----------
    params : R, C, A, q_int, τ, R·cop·P, ... as :class:`Estimate` (absent when the fit
        could not give them)
    fleet_row : the building's fleet values (``FLEET_NUMERIC_COLUMNS``), or None
    series : times [h from the first sample], measured and simulated temperature [°C]
        of the held-out days (simulated from each day's first measured sample)
    """

    building_id: str
    verdict: str
    reasons: list[str]
    not_separable: list[str]
    params: dict[str, Estimate] = field(default_factory=dict)
    hvac_power_kw: float | None = None
    cop: float | None = None
    cop_assumed: bool = False
    one_step_rmse_c: float | None = None
    open_loop_24h_rmse_c: float | None = None
    band: dict[str, object] = field(default_factory=dict)
    days: float = 0.0
    training_days: int = 0
    held_out_days: int = 0
    samples: int = 0
    switch_ons: int = 0
    hvac_share: float = 0.0
    fleet_row: dict[str, float] | None = None
    series: dict[str, list[float]] = field(default_factory=dict)

    def as_dict(self, *, with_series: bool = True) -> dict[str, object]:
        out: dict[str, object] = {
            "building_id": self.building_id,
            "verdict": self.verdict,
            "reasons": list(self.reasons),
            "not_separable": list(self.not_separable),
            "params": {k: v.as_dict() for k, v in self.params.items()},
            "hvac_power_kw": self.hvac_power_kw,
            "cop": self.cop,
            "cop_assumed": self.cop_assumed,
            "one_step_rmse_c": self.one_step_rmse_c,
            "open_loop_24h_rmse_c": self.open_loop_24h_rmse_c,
            "band": dict(self.band),
            "days": self.days,
            "training_days": self.training_days,
            "held_out_days": self.held_out_days,
            "samples": self.samples,
            "switch_ons": self.switch_ons,
            "hvac_share": self.hvac_share,
            "in_fleet": False,
        }
        if with_series:
            out["series"] = {k: list(v) for k, v in self.series.items()}
        return out


@dataclass
class FleetFit:
    """The fitted fleet and its report.

    Attributes
    ----------
    fleet : the buildings kept (usable ones; poorly identified ones too with
        ``include_all``), or None when none is kept
    buildings : every building's fit, in telemetry order
    kept : ids of the buildings in ``fleet``
    """

    fleet: Fleet | None
    buildings: list[BuildingFit]
    kept: list[str]
    options: FitOptions

    def report(self, *, with_series: bool = True) -> dict[str, object]:
        """The fit report as JSON-ready data (``docs/formats.md``, fit report)."""
        rows = []
        kept = set(self.kept)
        for b in self.buildings:
            row = b.as_dict(with_series=with_series)
            row["in_fleet"] = b.building_id in kept
            rows.append(row)
        counts = {v: sum(b.verdict == v for b in self.buildings)
                  for v in (USABLE, POORLY_IDENTIFIED, REJECTED)}
        return {
            "kind": "dpflex.fleet_fit_report",
            "version": 1,
            "model": "1R1C zero-order hold (docs/model.md); tau = R C",
            "method": "one-step linear regression start, then scipy.optimize.least_squares on"
            " the open-loop simulation error over windows of at most 24 h",
            "options": {
                "hvac_power_kw": self.options.hvac_power_kw,
                "cop": self.options.cop,
                "include_all": self.options.include_all,
                "holdout_fraction": self.options.holdout_fraction,
            },
            "thresholds": {
                "min_days": MIN_DAYS,
                "min_switch_ons": MIN_SWITCH_ONS,
                "saturated_share": SATURATED_SHARE,
                "max_relative_se": MAX_RELATIVE_SE,
                "max_usable_rmse_c": MAX_USABLE_RMSE_C,
                "max_rmse_c": MAX_RMSE_C,
            },
            "n_buildings": len(self.buildings),
            "counts": counts,
            "kept": list(self.kept),
            "buildings": rows,
        }


# --- windows and simulation -------------------------------------------------------------


@dataclass(frozen=True)
class _Windows:
    """Sample windows as a padded (W, L) layout; ``idx[w, i]`` is the sample index of
    position i of window w (-1 for padding)."""

    idx: npt.NDArray[np.int64]
    elapsed_h: FloatArray  # (W, L) time since the window's first sample [h]
    valid: npt.NDArray[np.bool_]  # (W, L)

    @property
    def count(self) -> int:
        return int(self.idx.shape[0])


def _windows(starts: list[int], ends: list[int], t_h: FloatArray) -> _Windows:
    """Windows of samples ``starts[w]..ends[w]`` (inclusive)."""
    length = max(e - s + 1 for s, e in zip(starts, ends, strict=True))
    idx = np.full((len(starts), length), -1, dtype=np.int64)
    for w, (s, e) in enumerate(zip(starts, ends, strict=True)):
        idx[w, : e - s + 1] = np.arange(s, e + 1)
    valid = idx >= 0
    safe = np.where(valid, idx, 0)
    elapsed = np.where(valid, t_h[safe] - t_h[safe[:, :1]], 0.0)
    return _Windows(idx, elapsed, valid)


def _split(sample_ok: npt.NDArray[np.bool_], bridge: npt.NDArray[np.bool_],
           t_h: FloatArray) -> tuple[list[int], list[int]]:
    """Windows over the samples where ``sample_ok``: a window ends at an interval that is
    not bridged or at a sample outside, and lasts at most :data:`WINDOW_H`."""
    starts: list[int] = []
    ends: list[int] = []
    n = len(t_h)
    k = 0
    while k < n:
        if not sample_ok[k]:
            k += 1
            continue
        s = k
        while (k + 1 < n and sample_ok[k + 1] and bridge[k]
               and t_h[k + 1] - t_h[s] <= WINDOW_H + 1e-9):
            k += 1
        if k > s:
            starts.append(s)
            ends.append(k)
        k += 1
    return starts, ends


class _Problem:
    """The open-loop simulation of one building over a set of windows.

    ``x_in`` holds the interval inputs (T_out, GHI/1000, 1, -u) of every sample (the last
    sample's are unused)."""

    def __init__(self, win: _Windows, x_in: FloatArray, temp_c: FloatArray,
                 use_u: bool) -> None:
        self.win = win
        self.use_u = use_u
        safe = np.where(win.valid, win.idx, 0)
        # inputs of the interval starting at each window position; zero at the last
        # position of a window and on padding
        has_next = np.zeros_like(win.valid)
        has_next[:, :-1] = win.valid[:, 1:]
        self.inputs = np.where(has_next[..., None], x_in[safe], 0.0)  # (W, L, 4)
        self.measured = temp_c[safe]
        self.mask = win.valid

    def basis(self, tau_h: float) -> tuple[FloatArray, FloatArray]:
        """(W, L) response to the initial temperature, and (W, L, 4) to each input
        coefficient (T_out, b_A, b_q, b_u) at time constant ``tau_h``."""
        growth = np.exp(self.win.elapsed_h / tau_h)  # E_i
        weights = np.zeros_like(growth)
        weights[:, :-1] = growth[:, 1:] - growth[:, :-1]  # E_{i+1} - E_i
        contrib = weights[..., None] * self.inputs
        summed = np.zeros_like(contrib)
        summed[:, 1:] = np.cumsum(contrib[:, :-1], axis=1)
        inv = 1.0 / growth
        return inv, summed * inv[..., None]

    def linear_design(self, tau_h: float) -> tuple[FloatArray, FloatArray]:
        """Design matrix of the linear parameters (T0 per window, b_A, b_q[, b_u]) and the
        target (measured minus the T_out response), over the valid samples."""
        inv, resp = self.basis(tau_h)
        w_count = self.win.count
        t0_cols = np.zeros((*inv.shape, w_count))
        t0_cols[np.arange(w_count), :, np.arange(w_count)] = inv
        cols = [t0_cols, resp[..., 1:2], resp[..., 2:3]]
        if self.use_u:
            cols.append(resp[..., 3:4])
        design = np.concatenate(cols, axis=-1)[self.mask]
        target = (self.measured - resp[..., 0])[self.mask]
        return design, target

    def predict(self, tau_h: float, lin: FloatArray) -> FloatArray:
        design, target = self.linear_design(tau_h)
        return np.asarray(design @ lin + (self.measured[self.mask] - target))


def _lstsq(design: FloatArray, target: FloatArray) -> tuple[FloatArray, float]:
    """Least squares by the normal equations (the design has a few columns only)."""
    gram = design.T @ design
    try:
        coef = np.linalg.solve(gram, design.T @ target)
    except np.linalg.LinAlgError:
        coef = np.linalg.pinv(gram) @ (design.T @ target)
    resid = design @ coef - target
    return np.asarray(coef, dtype=np.float64), float(resid @ resid)


# --- one building -------------------------------------------------------------------------


def _switch_ons(u: FloatArray) -> int:
    on = u >= 0.5
    return int(np.count_nonzero(on[1:] & ~on[:-1]))


def _band(b: BuildingTelemetry, u: FloatArray) -> dict[str, object]:
    """The comfort band the telemetry shows (see the module doc of the report)."""
    temp = b.temp_indoor_c
    if b.temp_setpoint_c is not None:
        sp = b.temp_setpoint_c
        on = u >= 0.5
        starts = np.flatnonzero(on[1:] & ~on[:-1]) + 1
        stops = np.flatnonzero(~on[1:] & on[:-1]) + 1
        setpoint = float(np.median(sp))
        if len(starts) and len(stops):
            half = 0.5 * float(np.median(temp[starts] - sp[starts])
                               - np.median(temp[stops] - sp[stops]))
            source = "set-point ± half the observed deadband (switch-on minus switch-off)"
        else:
            half = 0.0
            source = "set-point (no switching observed: the deadband is unknown)"
        half = max(half, MIN_BAND_WIDTH_C / 2)
        low, high = setpoint - half, setpoint + half
    else:
        low, high = (float(v) for v in np.percentile(temp, [5.0, 95.0]))
        source = "5-95 % range of the measured indoor temperature (no set-points given)"
        if high - low < MIN_BAND_WIDTH_C:
            mid = 0.5 * (low + high)
            low, high = mid - MIN_BAND_WIDTH_C / 2, mid + MIN_BAND_WIDTH_C / 2
        setpoint = 0.5 * (low + high)
    low = max(low, INDOOR_TEMP_C.low)
    high = min(high, INDOOR_TEMP_C.high)
    setpoint = min(max(setpoint, low), high)
    return {"temp_min_c": round(low, 3), "temp_max_c": round(high, 3),
            "temp_setpoint_c": round(setpoint, 3), "source": source}


def _nameplate(b: BuildingTelemetry, options: FitOptions) -> tuple[float, float, bool]:
    power = options.hvac_power_kw if options.hvac_power_kw is not None else b.hvac_power_kw
    if power is None:
        raise ValueError(f"building '{b.building_id}': no hvac_power_kw")
    cop = options.cop if options.cop is not None else b.cop
    return float(power), float(cop if cop is not None else ASSUMED_COP), cop is None


def fit_building(b: BuildingTelemetry, profile: Profile, options: FitOptions,
                 profile_start_s: FloatArray | None = None) -> BuildingFit:
    """Fit one building (see the module doc).

    Parameters
    ----------
    b : its telemetry; the profile must cover it (:func:`check_profile_covers`)
    profile : the weather (outdoor temperature, GHI)
    options : nameplate values and the held-out share
    profile_start_s : :func:`profile_time_s` of ``profile`` (computed when None)

    Returns
    -------
    BuildingFit
    """
    if profile_start_s is None:
        profile_start_s = profile_time_s(profile)
    power_kw, cop, cop_assumed = _nameplate(b, options)
    t_h = (b.time_s - b.time_s[0]) / SECONDS_PER_HOUR
    dt_h = np.diff(t_h)
    nominal_h = float(np.median(dt_h))
    t_out, ghi = interval_means(profile, profile_start_s, b.time_s[:-1], b.time_s[1:])
    u = np.clip(b.hvac_fraction, 0.0, 1.0)
    x_in = np.zeros((b.samples, 4))
    x_in[:-1, 0] = t_out
    x_in[:-1, 1] = ghi / 1000.0
    x_in[:-1, 2] = 1.0
    x_in[:-1, 3] = -u[:-1]
    bridge = dt_h <= min(BRIDGE_STEPS * nominal_h, 1.0) + 1e-12
    consecutive = dt_h <= 1.5 * nominal_h

    days = float(t_h[-1]) / 24.0
    n_days = max(1, math.ceil(days - 1e-9))
    held = max(1, round(options.holdout_fraction * n_days)) if n_days >= 2 else 0
    split_h = 24.0 * (n_days - held)
    train = t_h < split_h
    fit = BuildingFit(
        building_id=b.building_id, verdict=USABLE, reasons=[], not_separable=[],
        hvac_power_kw=power_kw, cop=cop, cop_assumed=cop_assumed,
        band=_band(b, u), days=round(days, 3), training_days=n_days - held,
        held_out_days=held, samples=b.samples,
    )
    u_train = u[:-1][train[:-1]]
    fit.switch_ons = _switch_ons(u_train)
    fit.hvac_share = round(float(np.mean(u_train)), 4) if len(u_train) else 0.0
    use_u = True
    if fit.hvac_share > SATURATED_SHARE:
        use_u = False
        fit.verdict = POORLY_IDENTIFIED
        fit.reasons.append(
            f"saturated: the unit ran {100 * fit.hvac_share:.1f} % of the training time"
            " (always on), so its cooling cannot be told from the internal gain")
    elif fit.switch_ons < MIN_SWITCH_ONS:
        use_u = False
        fit.verdict = POORLY_IDENTIFIED
        what = "no HVAC cycling" if fit.switch_ons == 0 else "too little HVAC cycling"
        fit.reasons.append(
            f"{what}: {fit.switch_ons} switch-on(s) in the training days"
            f" (at least {MIN_SWITCH_ONS} needed), so R·cop·P is not identifiable")
    if days < MIN_DAYS:
        fit.verdict = POORLY_IDENTIFIED
        fit.reasons.append(f"too few days: {days:.1f} d of telemetry (at least"
                           f" {MIN_DAYS:g} d: {MIN_DAYS - 1:g} to fit and 1 held out)")

    starts, ends = _split(train, bridge, t_h)
    if not starts:
        fit.verdict = REJECTED
        fit.reasons.append("no window of consecutive samples in the training days")
        return fit
    problem = _Problem(_windows(starts, ends, t_h), x_in, b.temp_indoor_c, use_u)
    n_lin = problem.win.count + 2 + int(use_u)

    # 1. start: one-step regression, then a coarse scan of tau
    candidates = list(np.geomspace(1.0, 500.0, 15))
    one_step = _one_step_regression(b.temp_indoor_c, x_in, train, consecutive, nominal_h,
                                    use_u)
    if one_step is not None:
        candidates.append(one_step)
    costs = [_lstsq(*problem.linear_design(tau))[1] for tau in candidates]
    tau0 = float(candidates[int(np.argmin(costs))])
    lin0, _ = _lstsq(*problem.linear_design(tau0))

    # 2. nonlinear least squares on the open-loop error
    from scipy.optimize import least_squares

    measured = problem.measured[problem.mask]

    def residual(p: FloatArray) -> FloatArray:
        return problem.predict(math.exp(p[0]), p[1:]) - measured

    def jacobian(p: FloatArray) -> FloatArray:
        design, _ = problem.linear_design(math.exp(p[0]))
        h = 1e-6
        d_tau = (problem.predict(math.exp(p[0] + h), p[1:])
                 - problem.predict(math.exp(p[0] - h), p[1:])) / (2 * h)
        return np.column_stack([d_tau, design])

    low = np.full(n_lin + 1, -np.inf)
    high = np.full(n_lin + 1, np.inf)
    low[0], high[0] = math.log(TAU_BOUNDS_H[0]), math.log(TAU_BOUNDS_H[1])
    w = problem.win.count
    low[1 + w: 1 + w + 2] = 0.0  # b_A >= 0, b_q >= 0 (A >= 0, q_int >= 0)
    if use_u:
        low[1 + w + 2] = 0.0  # b_u >= 0: the unit cools
    x0 = np.concatenate(([math.log(tau0)], lin0))
    x0 = np.clip(x0, low, high)
    sol = least_squares(residual, x0, jac=jacobian, bounds=(low, high), method="trf",
                        x_scale="jac")
    p = sol.x
    tau_h = math.exp(p[0])
    b_a, b_q = float(p[1 + w]), float(p[2 + w])
    b_u = float(p[3 + w]) if use_u else None

    # 3. standard errors
    jac = jacobian(p)
    resid = residual(p)
    dof = max(1, len(resid) - len(p))
    s2 = float(resid @ resid) / dof
    rho = _lag1(resid, problem)
    inflate = (1 + rho) / (1 - rho) if 0 < rho < 0.99 else (199.0 if rho >= 0.99 else 1.0)
    cov_full = np.linalg.pinv(jac.T @ jac) * s2 * inflate
    keep = [0, 1 + w, 2 + w] + ([3 + w] if use_u else [])
    cov = cov_full[np.ix_(keep, keep)]
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    fit.params["tau_h"] = Estimate(tau_h, tau_h * float(se[0]))
    fit.params["r_times_a_c_m2_per_kw"] = Estimate(b_a, float(se[1]))
    fit.params["r_times_q_int_c"] = Estimate(b_q, float(se[2]))
    if b_u is not None:
        fit.params["r_cop_p_c"] = Estimate(b_u, float(se[3]))
        _physical(fit, tau_h, b_a, b_q, b_u, cov, power_kw, cop)
    fit.not_separable = _not_separable(cop_assumed, use_u, cop, b_u, tau_h)

    # 4. validation on held-out days
    _validate(fit, b, x_in, t_h, bridge, consecutive, split_h, tau_h,
              np.array([b_a, b_q, b_u or 0.0]))
    _verdict(fit, sol.success, tau_h, b_u, use_u)
    return fit


def _one_step_regression(temp: FloatArray, x_in: FloatArray, train: npt.NDArray[np.bool_],
                         consecutive: npt.NDArray[np.bool_], nominal_h: float,
                         use_u: bool) -> float | None:
    """τ from regressing T(k+1) on T(k) and the inputs (nominal interval), or None."""
    pairs = consecutive & train[:-1] & train[1:]
    if np.count_nonzero(pairs) < 10:
        return None
    cols = [temp[:-1], x_in[:-1, 0], x_in[:-1, 1], x_in[:-1, 2]]
    if use_u:
        cols.append(x_in[:-1, 3])
    design = np.column_stack(cols)[pairs]
    coef, _ = _lstsq(design, temp[1:][pairs])
    a = float(coef[0])
    if not 0.0 < a < 1.0:
        return None
    tau = -nominal_h / math.log(a)
    return tau if TAU_BOUNDS_H[0] <= tau <= TAU_BOUNDS_H[1] else None


def _lag1(resid: FloatArray, problem: _Problem) -> float:
    """Lag-1 autocorrelation of the residuals, within windows."""
    full = np.zeros(problem.mask.shape)
    full[problem.mask] = resid
    pair = problem.mask[:, 1:] & problem.mask[:, :-1]
    a, b = full[:, 1:][pair], full[:, :-1][pair]
    den = float(np.sqrt((a @ a) * (b @ b)))
    return float(a @ b) / den if den > 0 else 0.0


def _physical(fit: BuildingFit, tau_h: float, b_a: float, b_q: float, b_u: float,
              cov: FloatArray, power_kw: float, cop: float) -> None:
    """R, C, A, q_int from (log τ, b_A, b_q, b_u) and the nameplate, delta-method se."""
    if b_u <= 0:
        return
    thermal_kw = cop * power_kw
    r = b_u / thermal_kw
    c = tau_h / r
    values = {
        "thermal_resistance_c_per_kw": (r, np.array([0.0, 0.0, 0.0, 1.0 / thermal_kw])),
        "thermal_capacitance_kwh_per_c": (c, np.array([c, 0.0, 0.0, -c / b_u])),
        "solar_aperture_m2": (b_a / r,
                              np.array([0.0, 1.0 / r, 0.0, -b_a / r / b_u])),
        "internal_gain_kw": (b_q / r, np.array([0.0, 0.0, 1.0 / r, -b_q / r / b_u])),
    }
    for name, (value, grad) in values.items():
        fit.params[name] = Estimate(value, float(np.sqrt(max(0.0, grad @ cov @ grad))))


def _not_separable(cop_assumed: bool, use_u: bool, cop: float, b_u: float | None,
                   tau_h: float) -> list[str]:
    notes = ["temperatures identify only tau = R·C, R·A, R·q_int and R·cop·P; R, C, A and"
             " q_int follow from the nameplate cop and hvac_power_kw"]
    if cop_assumed:
        what = f" = {b_u:.3g} °C" if b_u is not None else ""
        notes.append(f"no nameplate cop: R cannot be separated from the cop (R·cop·P{what},"
                     f" R·C = {tau_h:.3g} h are identified); R, C, A and q_int assume cop"
                     f" = {cop:g}")
    if not use_u:
        notes.append("R·cop·P is not identified (the unit did not cycle), so neither R nor C"
                     " is; only tau, R·A and R·q_int are")
    notes.append("a constant bias of the temperature sensor is indistinguishable from"
                 " R·q_int")
    return notes


def _validate(  # noqa: PLR0913  the fit and the arrays it was made from, all needed once
        fit: BuildingFit, b: BuildingTelemetry, x_in: FloatArray, t_h: FloatArray,
              bridge: npt.NDArray[np.bool_], consecutive: npt.NDArray[np.bool_],
              split_h: float, tau_h: float, coef: FloatArray) -> None:
    """One-step and 24-hour open-loop RMSE on the held-out days."""
    held = t_h >= split_h
    if not held.any():
        return
    temp = b.temp_indoor_c
    # one step: T(k+1) = a_k T(k) + (1 - a_k) x_k
    a = np.exp(-np.diff(t_h) / tau_h)
    drive = x_in[:-1, 0] + x_in[:-1, 1:] @ coef
    pairs = consecutive & held[:-1] & held[1:]
    if pairs.any():
        pred = a * temp[:-1] + (1 - a) * drive
        err = (pred - temp[1:])[pairs]
        fit.one_step_rmse_c = round(float(np.sqrt(np.mean(err**2))), 4)
    # open loop per held-out day, from its first measured sample
    day = np.floor((t_h - split_h) / 24.0 + 1e-9)
    day_ok = np.concatenate((day[1:] == day[:-1], [False]))
    starts, ends = _split(held, bridge & day_ok[:-1], t_h)
    if not starts:
        return
    times: list[float] = []
    meas: list[float] = []
    sim: list[float] = []
    sq = 0.0
    count = 0
    for s, e in zip(starts, ends, strict=True):
        temps = np.empty(e - s + 1)
        temps[0] = temp[s]
        for k in range(s, e):
            temps[k - s + 1] = a[k] * temps[k - s] + (1 - a[k]) * drive[k]
        err = temps[1:] - temp[s + 1: e + 1]
        sq += float(err @ err)
        count += len(err)
        times.extend(t_h[s: e + 1].tolist())
        meas.extend(temp[s: e + 1].tolist())
        sim.extend(temps.tolist())
    if count:
        fit.open_loop_24h_rmse_c = round(math.sqrt(sq / count), 4)
    step = max(1, len(times) // 600)
    fit.series = {"time_h": [round(v, 4) for v in times[::step]],
                  "measured_c": [round(v, 3) for v in meas[::step]],
                  "simulated_c": [round(v, 3) for v in sim[::step]]}


def _verdict(  # noqa: C901  one test per verdict reason, read top to bottom
        fit: BuildingFit, converged: bool, tau_h: float, b_u: float | None,
             use_u: bool) -> None:
    rejected: list[str] = []
    poor: list[str] = []
    if not converged:
        rejected.append("the least-squares fit did not converge")
    if not TAU_BOUNDS_H[0] * 1.01 < tau_h < TAU_BOUNDS_H[1] * 0.99:
        rejected.append(f"the time constant R·C = {tau_h:.3g} h is at the edge of the"
                        f" searched range {TAU_BOUNDS_H[0]:g}-{TAU_BOUNDS_H[1]:g} h")
    if use_u and (b_u is None or b_u <= 1e-6):
        rejected.append("the unit shows no cooling effect (R·cop·P = 0)")
    rmse = fit.open_loop_24h_rmse_c
    if rmse is not None and rmse > MAX_RMSE_C:
        rejected.append(f"24-hour open-loop RMSE {rmse:.3g} °C on held-out days is above"
                        f" {MAX_RMSE_C:g} °C: the model does not describe this building")
    elif rmse is not None and rmse > MAX_USABLE_RMSE_C:
        poor.append(f"24-hour open-loop RMSE {rmse:.3g} °C on held-out days is above"
                    f" {MAX_USABLE_RMSE_C:g} °C")
    if rmse is None:
        poor.append("no held-out day to validate on")
    for key, label in (("tau_h", "R·C"), ("r_cop_p_c", "R·cop·P")):
        est = fit.params.get(key)
        if est is not None and est.se is not None and est.value > 0:
            rel = est.se / est.value
            if rel > MAX_RELATIVE_SE:
                poor.append(f"standard errors too large: {label} ± {100 * rel:.0f} %"
                            f" (at most {100 * MAX_RELATIVE_SE:.0f} %)")
    row = _fleet_row(fit) if not rejected else None
    if row is None and not rejected and "r_cop_p_c" in fit.params:
        rejected.append("a fitted value is outside the physical ranges of a fleet")
    fit.fleet_row = row
    if rejected:
        fit.verdict = REJECTED
        fit.reasons.extend(rejected)
    elif poor or fit.verdict == POORLY_IDENTIFIED:
        fit.verdict = POORLY_IDENTIFIED
        fit.reasons.extend(poor)


def _fleet_row(fit: BuildingFit) -> dict[str, float] | None:
    """The building's fleet values, or None when incomplete or outside FLEET_RANGES."""
    p = fit.params
    names = ("thermal_resistance_c_per_kw", "thermal_capacitance_kwh_per_c",
             "solar_aperture_m2", "internal_gain_kw")
    if any(n not in p for n in names) or fit.hvac_power_kw is None or fit.cop is None:
        return None
    band = fit.band
    row = {n: p[n].value for n in names}
    row["internal_gain_kw"] = max(0.0, row["internal_gain_kw"])
    row["solar_aperture_m2"] = max(0.0, row["solar_aperture_m2"])
    row.update(hvac_power_kw=fit.hvac_power_kw, cop=fit.cop,
               temp_min_c=float(band["temp_min_c"]),  # type: ignore[arg-type]
               temp_max_c=float(band["temp_max_c"]),  # type: ignore[arg-type]
               temp_setpoint_c=float(band["temp_setpoint_c"]))  # type: ignore[arg-type]
    row["temp_initial_c"] = row["temp_setpoint_c"]
    if not all(FLEET_RANGES[k].contains(v) for k, v in row.items()):
        return None
    return row


# --- the fleet ----------------------------------------------------------------------------


def fit_fleet(buildings: Sequence[BuildingTelemetry], profile: Profile,
              options: FitOptions | None = None,
              progress: Callable[[int, int], None] | None = None) -> FleetFit:
    """Fit every building and assemble the fleet (see the module doc).

    Parameters
    ----------
    buildings : telemetry per building (e.g. :func:`dpflex.io.telemetry_csv.read_telemetry_csv`)
    profile : the weather; must cover every sample
    options : nameplate values, ``include_all``
    progress : called with (buildings fitted, N) after each building

    Returns
    -------
    FleetFit

    Raises
    ------
    InvalidParameterError
        The profile does not cover a building's telemetry; no ``hvac_power_kw`` for a
        building (parameter ``hvac_power_kw``).
    """
    from threadpoolctl import threadpool_limits

    from dpflex.core.errors import InvalidParameterError

    opts = options or FitOptions()
    for b in buildings:
        check_profile_covers(profile, b)
        if opts.hvac_power_kw is None and b.hvac_power_kw is None:
            raise InvalidParameterError(
                "hvac_power_kw",
                f"building '{b.building_id}' has no hvac_power_kw column values and no"
                " --hvac-power-kw was given: the electric power is not in the temperatures",
            )
    start_s = profile_time_s(profile)
    fits: list[BuildingFit] = []
    # The matrices are small (a few thousand rows, tens of columns): BLAS threads only
    # contend for the cores.
    with threadpool_limits(limits=1, user_api="blas"):
        for i, b in enumerate(buildings):
            fits.append(fit_building(b, profile, opts, start_s))
            if progress is not None:
                progress(i + 1, len(buildings))
    allowed = {USABLE, POORLY_IDENTIFIED} if opts.include_all else {USABLE}
    kept = [f for f in fits if f.verdict in allowed and f.fleet_row is not None]
    fleet = None
    if kept:
        fleet = Fleet(tuple(f.building_id for f in kept),
                      *(np.array([f.fleet_row[c] for f in kept  # type: ignore[index]
                                  ]) for c in FLEET_NUMERIC_COLUMNS))
    return FleetFit(fleet, fits, [f.building_id for f in kept], opts)
