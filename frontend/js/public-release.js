// The public page of a release: draws the figure the server embedded as JSON (no inline
// script: the page's Content-Security-Policy allows scripts from our origin only).
function draw() {
  const data = document.getElementById("release-figure");
  const chart = document.getElementById("release-chart");
  if (!data || !chart || typeof window.Plotly === "undefined") return;
  const figure = JSON.parse(data.textContent);
  window.Plotly.react(chart, figure.data, figure.layout, { responsive: true, displaylogo: false });
  chart.dataset.drawn = "true";
}

if (document.readyState === "loading") {
  document.addEventListener("DOMContentLoaded", draw);
} else {
  draw();
}
