// The public page of a release (/public/releases/{token}): draws the figure the server
// embedded as JSON. No inline script: the page's Content-Security-Policy allows scripts
// from our origin only. The dashboard's Plotly config: nothing may send the figure away.

import { CONFIG, clearOfModeBar } from "./charts.js";

function draw() {
  const data = document.getElementById("release-figure");
  const chart = document.getElementById("release-chart");
  if (!data || !chart || typeof window.Plotly === "undefined") return;
  const figure = JSON.parse(data.textContent);
  const config = { ...CONFIG, toImageButtonOptions: { ...CONFIG.toImageButtonOptions,
    filename: "released_reference" } };
  window.Plotly.react(chart, figure.data, clearOfModeBar({ ...figure.layout, autosize: true }),
    config)
    .then(() => { chart.dataset.drawn = String(chart.data?.length ?? 0); });
}

if (document.readyState === "loading") {
  document.addEventListener("DOMContentLoaded", draw);
} else {
  draw();
}
