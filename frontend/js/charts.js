// Draw the server-built Plotly figures (dpflex.figures) with Plotly.react.
// Plotly itself is /vendor/plotly.min.js, served by dpflex from the plotly package.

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

/**
 * Draw `figure` ({data, layout}) into `el`. `label` describes the chart for screen readers.
 * Resolves once drawn; el.dataset.traces then holds the number of traces drawn.
 */
export async function renderFigure(el, figure, label) {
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

export const renderTracking = (el, fig) => renderFigure(
  el, fig, "Tracking: PV, the private reference, the fleet power and the flexibility envelope, in kW over time");
export const renderTemperatures = (el, fig) => renderFigure(
  el, fig, "Indoor temperatures in °C over time, with the comfort band shaded");
export const renderNoise = (el, fig) => renderFigure(
  el, fig, "Privacy noise in kW over time, and its histogram with the theoretical density");
export const renderForecast = (el, fig) => renderFigure(
  el, fig, "Forecast against actual PV, error by lead and value of information");
export const renderSolver = (el, fig) => renderFigure(
  el, fig, "Solver telemetry: solve time in seconds and relative gap in percent per step");
export const renderProfile = (el, fig) => renderFigure(
  el, fig, "Profile: PV in kW, outdoor temperature in °C and irradiance in W/m² over time");
export const renderCompare = (el, fig) => renderFigure(
  el, fig, "Comparison: tracking RMSE and noise scale in kW against epsilon");

/** Release the Plotly resources of the charts inside `root` (when a view is left). */
export function purgeCharts(root) {
  if (!window.Plotly) return;
  const charts = [...root.querySelectorAll(".js-plotly-plot")];
  if (root.classList?.contains("js-plotly-plot")) charts.push(root);
  for (const el of charts) window.Plotly.purge(el);
}
