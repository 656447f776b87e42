"""Figures of one run: tracking, indoor temperatures, noise, solver telemetry.

Every builder takes plain lists and arrays (what the run stored) and returns a Plotly
figure dict. :func:`run_figures` builds them all from a :class:`RunFigureInput`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from dpflex.text import plural

from .style import (
    COLORS,
    SAMPLE_COLORS,
    TITLE_LINE_PX,
    band_traces,
    hang_title,
    new_figure,
    optional_values,
    plain_text,
    style,
    time_axis,
    to_json,
    values,
)

FloatArray = npt.NDArray[np.float64]

ALL_LINES_MAX_BUILDINGS = 12
"""Up to this many buildings every building gets its own temperature line; above it the
figure shows percentile bands and a few sample buildings, so that a 10,000-building run
draws as fast as a 10-building one."""

SAMPLE_BUILDINGS = 3
PERCENTILES = (5.0, 25.0, 50.0, 75.0, 95.0)
RUN_FIGURES = ("tracking", "forecast", "temperatures", "noise", "solver")
"""Names of the figures of a run, in page order."""


@dataclass(frozen=True)
class RunFigureInput:
    """What the run figures are drawn from (all as stored with the run).

    Attributes
    ----------
    timestamps : ISO 8601 timestamp of each step's start, with UTC offset
    timeseries : timeseries.csv columns by name [kW] (None for missing values)
    temp_indoor_c : indoor temperature at the start of each step, (K, N) [°C]
    building_ids : the N building ids, in fleet order
    temp_min_c, temp_max_c : comfort band of each building [°C]; None when the fleet
        was deleted after the run
    mechanism : ``"laplace"`` or ``"gaussian"``
    scale_kw : noise scale: Laplace b, Gaussian sigma [kW]
    solver : per-step solver record: status, wall_s [s], objective, best_bound, gap [-],
        and ``forecasts`` (what the controller was told, (K, H) per variable)
    forecast : the manifest's forecast section (forecaster, value of information), if any
    rmse_all_kw : the run's tracking RMSE over all steps [kW], if known
        and (MIQP) scip_ran, scip_improved, scip_certified
    control : the run's control settings (solve_time_limit_s, step_work_limit, ...)
    """

    timestamps: Sequence[str]
    timeseries: Mapping[str, Sequence[Any]]
    temp_indoor_c: FloatArray
    building_ids: Sequence[str]
    temp_min_c: FloatArray | None
    temp_max_c: FloatArray | None
    mechanism: str
    scale_kw: float
    solver: Mapping[str, Any]
    forecast: Mapping[str, Any] | None = None
    rmse_all_kw: float | None = None
    control: Mapping[str, Any] = field(default_factory=dict)


def _column(ts: Mapping[str, Sequence[Any]], name: str) -> FloatArray:
    return np.array([math.nan if v is None else float(v) for v in ts[name]], dtype=np.float64)


def tracking_traces(x: Sequence[str], pv_kw: Iterable[float | None],
                    reference_kw: Iterable[float | None],
                    fleet_power_kw: Iterable[float | None]) -> list[go.Scatter]:
    """PV, the released reference P_NetPV and the fleet power [kW] on the time axis ``x``
    (None or nan: no value): the lines of the run's tracking figure and of the live
    tracking of a running run."""
    return [
        go.Scatter(
            x=x, y=optional_values(pv_kw), name="PV P_PV", mode="lines",
            line={"color": COLORS["pv"], "width": 2},
            hovertemplate="%{y:.2f} kW<extra>PV</extra>"),
        go.Scatter(
            x=x, y=optional_values(reference_kw), name="reference P_NetPV = P_PV − noise",
            mode="lines", line={"color": COLORS["reference"], "width": 1.5, "dash": "dot"},
            hovertemplate="%{y:.2f} kW<extra>reference</extra>"),
        go.Scatter(
            x=x, y=optional_values(fleet_power_kw), name="fleet power", mode="lines",
            line={"color": COLORS["fleet"], "width": 2, "shape": "hv"},
            hovertemplate="%{y:.2f} kW<extra>fleet power</extra>"),
    ]


def tracking_figure(timestamps: Sequence[str], ts: Mapping[str, Sequence[Any]]
                    ) -> dict[str, Any]:
    """PV, the released reference P_NetPV, the fleet power and the flexibility envelope
    as a shaded band, all [kW] against time."""
    x, x_title = time_axis(timestamps)
    fig = new_figure("Tracking: fleet power follows the private reference", height=420)
    for trace in band_traces(
        x, _column(ts, "envelope_min_kw"), _column(ts, "envelope_max_kw"),
        name="flexibility envelope", fillcolor=COLORS["envelope"], unit="kW",
        hover_label=("envelope min", "envelope max"), legendgroup="envelope",
        line_width=1.0, line_color="rgba(0, 114, 178, 0.45)", line_shape="hv",
    ):
        fig.add_trace(trace)
    for trace in tracking_traces(x, _column(ts, "pv_kw"), _column(ts, "reference_kw"),
                                 _column(ts, "fleet_power_kw")):
        fig.add_trace(trace)
    fig.update_xaxes(title_text=x_title)
    fig.update_yaxes(title_text="power [kW]")
    return to_json(fig)


def _sample_indices(temps: FloatArray, n: int) -> list[int]:
    """Hottest, coolest, then evenly spaced buildings (fleet order), ``n`` in all."""
    n_buildings = temps.shape[1]
    picks: list[int] = []
    if n_buildings == 0:
        return picks
    finite = np.where(np.isfinite(temps), temps, np.nan)
    for idx in (int(np.nanargmax(np.nanmax(finite, axis=0))),
                int(np.nanargmin(np.nanmin(finite, axis=0)))):
        if idx not in picks:
            picks.append(idx)
    for idx in np.linspace(0, n_buildings - 1, n).round().astype(int).tolist():
        if len(picks) >= n:
            break
        if idx not in picks:
            picks.append(idx)
    return picks[:n]


def temperature_figure(
    timestamps: Sequence[str],
    temp_indoor_c: npt.ArrayLike,
    building_ids: Sequence[str],
    temp_min_c: npt.ArrayLike | None,
    temp_max_c: npt.ArrayLike | None,
    *,
    all_lines_max: int = ALL_LINES_MAX_BUILDINGS,
    samples: int = SAMPLE_BUILDINGS,
) -> dict[str, Any]:
    """Indoor temperatures [°C] with the comfort band shaded.

    Small fleets: one line per building. Large fleets: the 5–95 % and 25–75 % bands and
    the median over buildings at each step, plus ``samples`` sample buildings (the
    hottest, the coolest and evenly spaced ones). When buildings have different bands,
    the shaded band runs from the median temp_min_c to the median temp_max_c (said in
    the legend).
    """
    temps = np.asarray(temp_indoor_c, dtype=np.float64)
    if temps.ndim != 2:
        raise ValueError(f"temp_indoor_c must be (steps, buildings), got shape {temps.shape}")
    n_steps, n_buildings = temps.shape
    x, x_title = time_axis(timestamps[:n_steps])
    large = n_buildings > all_lines_max
    title = (f"Indoor temperatures of {plural(n_buildings, 'building')}"
             + (" (percentile bands and sample buildings)" if large else ""))
    fig = new_figure(title, height=420)
    if temp_min_c is not None and temp_max_c is not None and n_buildings:
        lo = np.asarray(temp_min_c, dtype=np.float64)
        hi = np.asarray(temp_max_c, dtype=np.float64)
        uniform = bool(np.ptp(lo) == 0 and np.ptp(hi) == 0)
        band_lo, band_hi = float(np.median(lo)), float(np.median(hi))
        name = (f"comfort band {band_lo:g}–{band_hi:g} °C" if uniform
                else f"comfort band (median of buildings) {band_lo:g}–{band_hi:g} °C")
        for trace in band_traces(
            x, np.full(n_steps, band_lo), np.full(n_steps, band_hi), name=name,
            fillcolor=COLORS["comfort"], unit="°C", hover_label=("comfort min", "comfort max"),
            legendgroup="comfort",
        ):
            fig.add_trace(trace)
    if large:
        p5, p25, p50, p75, p95 = np.nanpercentile(temps, PERCENTILES, axis=1)
        for trace in band_traces(x, p5, p95, name="5–95 % of buildings",
                                 fillcolor=COLORS["band_outer"], unit="°C",
                                 hover_label=("5th percentile", "95th percentile"),
                                 legendgroup="p5"):
            fig.add_trace(trace)
        for trace in band_traces(x, p25, p75, name="25–75 % of buildings",
                                 fillcolor=COLORS["band_inner"], unit="°C",
                                 hover_label=("25th percentile", "75th percentile"),
                                 legendgroup="p25"):
            fig.add_trace(trace)
        fig.add_trace(go.Scatter(
            x=x, y=values(p50), name="median", mode="lines",
            line={"color": COLORS["median"], "width": 2},
            hovertemplate="%{y:.2f} °C<extra>median</extra>"))
        picks = _sample_indices(temps, samples)
    else:
        picks = list(range(n_buildings))
    for i, j in enumerate(picks):
        bid = plain_text(building_ids[j])
        label = f"building {bid}" if large else bid
        fig.add_trace(go.Scatter(
            x=x, y=values(temps[:, j]), name=label, mode="lines",
            line={"width": 1.2 if large else 1.4,
                  "color": SAMPLE_COLORS[i % len(SAMPLE_COLORS)] if large else None},
            opacity=0.9, hovertemplate=f"%{{y:.2f}} °C<extra>{bid}</extra>",
            legendgroup="samples" if large else None,
        ))
    fig.update_xaxes(title_text=x_title)
    fig.update_yaxes(title_text="indoor temperature [°C]")
    return to_json(fig)


def noise_density(x_kw: npt.ArrayLike, mechanism: str, scale_kw: float) -> FloatArray:
    """The theoretical density [1/kW] of the noise at ``x_kw``: Laplace(0, b) or
    Normal(0, sigma) with b or sigma = ``scale_kw``."""
    x = np.asarray(x_kw, dtype=np.float64)
    if mechanism == "laplace":
        out: FloatArray = np.exp(-np.abs(x) / scale_kw) / (2.0 * scale_kw)
        return out
    if mechanism == "gaussian":
        out = np.exp(-0.5 * (x / scale_kw) ** 2) / (scale_kw * math.sqrt(2.0 * math.pi))
        return out
    raise ValueError(f"unknown mechanism {mechanism!r}")


def noise_figure(timestamps: Sequence[str], ts: Mapping[str, Sequence[Any]], *,
                 mechanism: str, scale_kw: float) -> dict[str, Any]:
    """Left: the sampled noise P_DPPV and the realised noise the grid sees (P_PV − fleet
    power) over time [kW]. Right: histogram of the sampled noise as a density [1/kW]
    with the theoretical Laplace (or Gaussian) density overlaid."""
    x, x_title = time_axis(timestamps)
    noise = _column(ts, "noise_kw")
    realised = _column(ts, "pv_kw") - _column(ts, "fleet_power_kw")
    fig = make_subplots(rows=1, cols=2, column_widths=[0.62, 0.38], horizontal_spacing=0.1,
                        subplot_titles=("noise over time", "noise distribution"))
    style(fig, "Privacy noise: sampled and realised", height=400)
    fig.add_trace(go.Scatter(
        x=x, y=values(noise), name="sampled noise P_DPPV", mode="lines",
        line={"color": COLORS["noise"], "width": 1.5},
        hovertemplate="%{y:.2f} kW<extra>sampled noise</extra>"), row=1, col=1)
    fig.add_trace(go.Scatter(
        x=x, y=values(realised), name="realised noise P_PV − fleet power", mode="lines",
        line={"color": COLORS["realised"], "width": 1.2, "shape": "hv"},
        hovertemplate="%{y:.2f} kW<extra>realised noise</extra>"), row=1, col=1)
    finite = noise[np.isfinite(noise)]
    label = "Laplace" if mechanism == "laplace" else "Gaussian"
    symbol = "b" if mechanism == "laplace" else "σ"
    if finite.size:
        reach = max(float(np.max(np.abs(finite))), 3.0 * scale_kw)
        n_bins = int(np.clip(round(math.sqrt(finite.size) * 1.5), 8, 60))
        density, edges = np.histogram(finite, bins=n_bins, range=(-reach, reach), density=True)
        centers = 0.5 * (edges[:-1] + edges[1:])
        fig.add_trace(go.Bar(
            x=values(centers), y=values(density, 6), width=float(edges[1] - edges[0]),
            name=f"histogram of {finite.size} draws", marker={"color": COLORS["noise"]},
            opacity=0.75,
            hovertemplate="noise %{x:.1f} kW: %{y:.4f} 1/kW<extra>histogram</extra>"),
            row=1, col=2)
        grid = np.linspace(-reach, reach, 241)
        fig.add_trace(go.Scatter(
            x=values(grid), y=values(noise_density(grid, mechanism, scale_kw), 6),
            name=f"theoretical {label} density ({symbol} = {scale_kw:.3g} kW)", mode="lines",
            line={"color": COLORS["density"], "width": 2},
            hovertemplate=f"noise %{{x:.1f}} kW: %{{y:.4f}} 1/kW<extra>{label}</extra>"),
            row=1, col=2)
    fig.update_xaxes(title_text=x_title, row=1, col=1)
    fig.update_yaxes(title_text="noise [kW]", row=1, col=1)
    fig.update_xaxes(title_text="noise [kW]", row=1, col=2)
    fig.update_yaxes(title_text="density [1/kW]", row=1, col=2)
    fig.update_layout(bargap=0.02, hovermode="x")
    return to_json(fig)


def scip_words(solver: Mapping[str, Sequence[Any]], step: int) -> str:
    """What SCIP did at ``step`` in plain words (from the stored per-step flags)."""
    def flag(key: str) -> bool | None:
        column = solver.get(key)
        if column is None or step >= len(column) or column[step] is None:
            return None
        return bool(column[step])

    ran = flag("scip_ran")
    if ran is None:
        return "no SCIP stage"
    if not ran:
        return "SCIP not needed"
    did = ["improved the plan" if flag("scip_improved") else "kept the heuristics' plan",
           "certified it" if flag("scip_certified") else "did not certify it"]
    return "SCIP " + ", ".join(did)


def solver_figure(timestamps: Sequence[str], solver: Mapping[str, Sequence[Any]], *,
                  solve_time_limit_s: float | None = None,
                  step_work_limit: int | None = None,
                  scip_work_limit: int | None = None,
                  controller: str = "miqp") -> dict[str, Any]:
    """Per-step whole step time [s] (heuristics and SCIP; the greedy controller's own
    step for ``controller="greedy"``, which runs no SCIP), relative optimality gap [%] and
    absolute gap [objective units], with each step's status and what SCIP did in the
    hover. ``solve_time_limit_s`` (SCIP's clock cap: it binds SCIP only) is drawn as a
    line on the time panel; ``step_work_limit`` (it bounds the heuristics) and
    ``scip_work_limit`` (SCIP's nodes x sequences) are named in the title. The time
    axis ends at the last step's start, as on the other figures."""
    status = [str(s) for s in solver.get("status", [])]
    n = len(status)
    wall = optional_values(solver.get("wall_s", []), 6)
    gaps = [None if g is None else 100.0 * float(g) for g in solver.get("gap", [])]
    objective = list(solver.get("objective", [None] * n))
    bound = list(solver.get("best_bound", [None] * n))
    gaps_abs = [None if o is None or b is None else max(float(o) - float(b), 0.0)
                for o, b in zip(objective, bound, strict=False)]
    what = [f"{status[k]}; {scip_words(solver, k)}" for k in range(n)]
    x, x_title = time_axis(timestamps[:n])
    limits = []
    if step_work_limit is not None:
        mantissa, exponent = f"{step_work_limit:.2e}".split("e")
        work = f"{float(mantissa):g}e{int(exponent)}"
        limits.append(f"heuristics: ≤ {work} evaluations per step")
    # one limit a line, each short enough for a phone (390 px)
    if scip_work_limit is not None:
        limits.append(f"SCIP: ≤ {scip_work_limit:g} nodes × sequences per step")
    if solve_time_limit_s is not None:
        limits.append(f"SCIP clock cap: {solve_time_limit_s:g} s per step")
    step_title = ("whole step time (heuristics + SCIP)" if controller == "miqp"
                  else f"whole step time ({controller}, no SCIP)")
    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.1,
                        subplot_titles=(step_title,
                                        "relative gap per step",
                                        "absolute gap (objective − bound)"))
    lines = ["Solver telemetry", *limits]
    style(fig, "<br>".join(lines), height=600 + TITLE_LINE_PX * len(limits))
    hang_title(fig, len(lines))  # above the first panel's title, nothing cut at the top
    fig.add_trace(go.Scatter(
        x=x, y=wall, name="whole step time", customdata=what, mode="markers+lines",
        line={"color": COLORS["time"], "width": 1}, marker={"size": 5},
        hovertemplate="%{y:.4f} s (%{customdata})<extra>whole step</extra>"), row=1, col=1)
    if solve_time_limit_s is not None and x:
        fig.add_trace(go.Scatter(
            x=[x[0], x[-1]], y=[solve_time_limit_s, solve_time_limit_s],
            name=f"SCIP clock cap {solve_time_limit_s:g} s (binds SCIP only)", mode="lines",
            line={"color": COLORS["gap"], "dash": "dash", "width": 1.5},
            hovertemplate=f"SCIP clock cap {solve_time_limit_s:g} s<extra></extra>"),
            row=1, col=1)
    gap_values = optional_values(gaps, 4)
    fig.add_trace(go.Scatter(
        x=x, y=gap_values, name="relative gap", mode="lines+markers", customdata=what,
        line={"color": COLORS["gap"], "width": 1.5}, marker={"size": 4},
        hovertemplate="%{y:.3f} % (%{customdata})<extra>relative gap</extra>"), row=2, col=1)
    fig.add_trace(go.Scatter(
        x=x, y=optional_values(gaps_abs, 6), name="absolute gap", mode="lines+markers",
        customdata=what, line={"color": COLORS["median"], "width": 1.5}, marker={"size": 4},
        hovertemplate="%{y:.4g} objective units (%{customdata})<extra>absolute gap</extra>"),
        row=3, col=1)
    if not any(g is not None for g in gap_values):
        for axis in ("2", "3"):
            fig.add_annotation(
                text="no optimality gap: these steps have no proven bound (heuristic controller)",
                xref=f"x{axis} domain", yref=f"y{axis} domain", x=0.5, y=0.5, showarrow=False,
                font={"color": "#5b6675"})
    if x:
        fig.update_xaxes(range=[x[0], x[-1]])
    fig.update_xaxes(title_text=x_title, row=3, col=1)
    fig.update_yaxes(title_text="step time [s]", row=1, col=1, rangemode="tozero")
    fig.update_yaxes(title_text="gap [%]", row=2, col=1, rangemode="tozero")
    fig.update_yaxes(title_text="gap [objective units]", row=3, col=1, rangemode="tozero")
    fig.update_layout(showlegend=True)
    return to_json(fig)


def run_figures(data: RunFigureInput) -> dict[str, dict[str, Any]]:
    """All figures of a run by name (:data:`RUN_FIGURES`)."""
    return {name: run_figure(data, name) for name in RUN_FIGURES}


def run_figure(data: RunFigureInput, name: str) -> dict[str, Any]:
    """One figure of a run by name (one of :data:`RUN_FIGURES`)."""
    if name == "tracking":
        return tracking_figure(data.timestamps, data.timeseries)
    if name == "temperatures":
        return temperature_figure(data.timestamps, data.temp_indoor_c, data.building_ids,
                                  data.temp_min_c, data.temp_max_c)
    if name == "noise":
        return noise_figure(data.timestamps, data.timeseries, mechanism=data.mechanism,
                            scale_kw=data.scale_kw)
    if name == "solver":
        miqp = data.control.get("controller", "miqp") == "miqp"
        limit = data.control.get("solve_time_limit_s") if miqp else None
        work = data.control.get("step_work_limit") if miqp else None
        scip = data.control.get("scip_work_limit") if miqp else None
        return solver_figure(data.timestamps, data.solver,
                             solve_time_limit_s=None if limit is None else float(limit),
                             step_work_limit=None if work is None else int(work),
                             scip_work_limit=None if scip is None else int(scip),
                             controller=str(data.control.get("controller", "miqp")))
    if name == "forecast":
        from .forecast import forecast_figure

        fc = data.forecast or {}
        stored = data.solver.get("forecasts") or {}
        return forecast_figure(
            data.timestamps, data.timeseries["pv_kw"], stored.get("pv_kw", []),
            forecaster=str(fc.get("forecaster", "perfect" if not stored else "unknown")),
            value_of_information=fc.get("value_of_information"), rmse_all_kw=data.rmse_all_kw)
    raise KeyError(name)
