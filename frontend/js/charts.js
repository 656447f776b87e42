// Draw the server-built Plotly figures (dpflex.figures) with Plotly.react.
// Plotly itself is /vendor/plotly.min.js, served by dpflex from the plotly package.

import { fmtOffset, timeZonePreference } from "./util.js";

// The one Plotly config of the dashboard. The figures hold private data (docs/privacy.md), so
// nothing may send them away: no Plotly logo link and no "Share chart" button (Plotly 4
// shows one by default, posting the figure to plotlyServerURL), nor the older Chart
// Studio buttons. PNG export stays (drawn in the browser).
export const CONFIG = Object.freeze({
  responsive: true,
  displaylogo: false,
  showSendToCloud: false,
  showEditInChartStudio: false,
  plotlyServerURL: "",
  modeBarButtonsToRemove: ["lasso2d", "select2d", "autoScale2d", "sendChartToCloud",
    "sendDataToCloud", "editInChartStudio"],
  toImageButtonOptions: { format: "png", scale: 2 },
});

const PLOTLY_SRC = "/vendor/plotly.min.js";
let plotlyPromise = null;

/**
 * Load Plotly once (index.html preloads it, so it downloads while the page fetches its
 * data); resolves to window.Plotly.
 */
export function loadPlotly() {
  if (window.Plotly) return Promise.resolve(window.Plotly);
  if (!plotlyPromise) {
    plotlyPromise = new Promise((resolve, reject) => {
      const script = document.createElement("script");
      script.src = PLOTLY_SRC;
      script.async = true;
      script.onload = () => resolve(window.Plotly);
      script.onerror = () => {
        plotlyPromise = null;
        reject(new Error(`The chart library did not load (${PLOTLY_SRC}); reload the page.`));
      };
      document.head.append(script);
    });
  }
  return plotlyPromise;
}

// Plotly's mode bar (PNG export, zoom) floats over the top right of a chart: a title
// long enough to reach it (on a phone, most titles) was drawn under it. Every title hangs
// below a band of this height [px] kept free for the bar.
const MODEBAR_BAND_PX = 34;

export function clearOfModeBar(layout) {
  const title = layout.title;
  if (!title?.text) return layout;
  const margin = layout.margin ?? {};
  const pad = title.pad ?? {};
  // the band is added above the plot, not taken from it: the panels keep their height
  return {
    ...layout,
    height: layout.height === undefined ? undefined : layout.height + MODEBAR_BAND_PX,
    margin: { ...margin, t: (margin.t ?? 80) + MODEBAR_BAND_PX },
    title: { ...title, yref: "container", y: 1, yanchor: "top",
      pad: { ...pad, t: (pad.t ?? 0) + MODEBAR_BAND_PX } },
  };
}

// The server writes every time of a figure as a UTC date string without an offset
// ("2016-07-10 05:00:00", Plotly has no time zones) on an axis titled "time (UTC)".
const TIME_TITLE = /time \(UTC\)/;
const DATE_TEXT = /^(\d{4})-(\d{2})-(\d{2})[ T](\d{2}):(\d{2})(?::(\d{2})(\.\d+)?)?$/;

function shiftDate(value, offsetMs) {
  if (typeof value !== "string") return value;
  const m = value.match(DATE_TEXT);
  if (!m) return value;
  const t = Date.UTC(+m[1], +m[2] - 1, +m[3], +m[4], +m[5], +(m[6] ?? 0)) + offsetMs;
  return new Date(t).toISOString().slice(0, 19).replace("T", " ") + (m[7] ?? "");
}

const axisKey = (ref) => `xaxis${String(ref || "x").slice(1)}`;  // "x2" -> "xaxis2"

/**
 * `figure` with its time axes in the site's time, `offsetMinutes` from UTC: every date on
 * an x axis that carries dates or is titled "time (UTC)" (its traces' x, its range, shapes and annotations placed
 * on it) moved by the offset, and the axis titled "time (UTC+02:00, site)". Other axes
 * (kW of a histogram, forecast leads, ε) are left as they are. A new figure; `figure`
 * itself is not changed.
 */
export function inSiteTime(figure, offsetMinutes) {
  const offsetMs = offsetMinutes * 60000;
  const timeAxes = new Set();
  for (const trace of figure.data || []) {
    const x = trace.x;
    if (Array.isArray(x) && x.some((v) => typeof v === "string" && DATE_TEXT.test(v))) {
      timeAxes.add(axisKey(trace.xaxis));
    }
  }
  const layout = { ...(figure.layout || {}) };
  const titleOf = (axis) => (typeof axis?.title === "string" ? axis.title : axis?.title?.text);
  for (const [key, axis] of Object.entries(layout)) {  // titled so (a chart with no time yet)
    if (/^xaxis\d*$/.test(key) && TIME_TITLE.test(titleOf(axis) ?? "")) timeAxes.add(key);
  }
  for (const [key, axis] of Object.entries(layout)) {  // axes tied to a time axis are time axes too
    if (/^xaxis\d*$/.test(key) && axis?.matches && timeAxes.has(axisKey(axis.matches))) timeAxes.add(key);
  }
  if (!timeAxes.size) return figure;
  const title = `time (${fmtOffset(offsetMinutes)}, site)`;
  const data = figure.data.map((trace) => (timeAxes.has(axisKey(trace.xaxis)) && Array.isArray(trace.x)
    ? { ...trace, x: trace.x.map((v) => shiftDate(v, offsetMs)) } : trace));
  for (const key of timeAxes) {
    const axis = { ...(layout[key] || {}) };
    if (Array.isArray(axis.range)) axis.range = axis.range.map((v) => shiftDate(v, offsetMs));
    const text = titleOf(axis);
    if (text) axis.title = { ...(typeof axis.title === "object" ? axis.title : {}), text: text.replace(TIME_TITLE, title) };
    layout[key] = axis;
  }
  const onTime = (item) => timeAxes.has(axisKey(item.xref)) && !String(item.xref ?? "x").includes("domain") &&
    String(item.xref ?? "x") !== "paper";
  if (Array.isArray(layout.shapes)) {
    layout.shapes = layout.shapes.map((sh) => (onTime(sh)
      ? { ...sh, x0: shiftDate(sh.x0, offsetMs), x1: shiftDate(sh.x1, offsetMs) } : sh));
  }
  if (Array.isArray(layout.annotations)) {
    layout.annotations = layout.annotations.map((an) => (onTime(an) ? { ...an, x: shiftDate(an.x, offsetMs) } : an));
  }
  return { ...figure, data, layout };
}

/** The figure as the header's switch says: in UTC, or at `site` (the site's UTC offset
 * in minutes; none known: UTC). */
export function inChosenTime(figure, site) {
  return timeZonePreference() === "site" && Number.isFinite(site) ? inSiteTime(figure, site) : figure;
}

/**
 * Draw `figure` ({data, layout}) into `el`. `label` describes the chart for screen readers.
 * With `site` (the site's UTC offset in minutes) its time axes follow the header's switch
 * (UTC or the site's time). Resolves once drawn; el.dataset.traces then holds the number
 * of traces drawn, el.dataset.timeAxes "site" or "utc".
 */
export async function renderFigure(el, figure, label, { site = null } = {}) {
  const shown = inChosenTime(figure, site);
  el.dataset.timeAxes = shown === figure ? "utc" : "site";
  figure = shown;
  // an exported PNG is named after what it shows (data-export, e.g. run_12_tracking)
  const filename = el.dataset.export || el.id || "dpflex_chart";
  const config = { ...CONFIG, toImageButtonOptions: { ...CONFIG.toImageButtonOptions, filename } };
  el.setAttribute("role", "img");
  if (label) el.setAttribute("aria-label", label);
  el.classList.add("chart");
  if (!el.classList.contains("js-plotly-plot")) el.replaceChildren();  // drop "Drawing…"
  const layout = clearOfModeBar({ ...figure.layout, autosize: true });
  const Plotly = await loadPlotly();
  await Plotly.react(el, figure.data, layout, config);
  el.dataset.traces = String(el.data?.length ?? 0);
  return el;
}

export const renderTracking = (el, fig, options) => renderFigure(
  el, fig, "Tracking: PV, the private reference, the fleet power and the flexibility envelope, in kW over time", options);
export const renderTemperatures = (el, fig, options) => renderFigure(
  el, fig, "Indoor temperatures in °C over time, with the comfort band shaded", options);
export const renderNoise = (el, fig, options) => renderFigure(
  el, fig, "Privacy noise in kW over time, and its histogram with the theoretical density", options);
export const renderForecast = (el, fig, options) => renderFigure(
  el, fig, "Forecast against actual PV, error by lead and value of information", options);
export const renderSolver = (el, fig, options) => renderFigure(
  el, fig, "Solver telemetry: solve time in seconds and relative gap in percent per step", options);
export const renderProfile = (el, fig, options) => renderFigure(
  el, fig, "Profile: PV in kW, outdoor temperature in °C and irradiance in W/m² over time", options);
export const renderCompare = (el, fig, options) => renderFigure(
  el, fig, "Comparison: tracking RMSE and noise scale in kW against epsilon", options);

/** Release the Plotly resources of the charts inside `root` (when a view is left). */
export function purgeCharts(root) {
  if (!window.Plotly) return;
  const charts = [...root.querySelectorAll(".js-plotly-plot")];
  if (root.classList?.contains("js-plotly-plot")) charts.push(root);
  for (const el of charts) window.Plotly.purge(el);
}
