// Fit a fleet from thermostat telemetry: the form (telemetry file, profile, options), the
// job's progress, the fit report table and, on click, one building's measured and
// simulated temperatures.

import { api, ApiError } from "./api.js";
import { renderFigure } from "./charts.js";
import { dataTable } from "./table.js";
import { el, fmt, plural, setChildren } from "./util.js";

const POLL_MS = 1000;

function estimate(params, key, digits) {
  const p = params?.[key];
  if (!p) return "–";
  return p.se === null || p.se === undefined ? fmt(p.value, digits)
    : `${fmt(p.value, digits)} ± ${fmt(p.se, digits)}`;
}

/** The fit report as a table; clicking a row (or its button) draws that building. */
export function reportTable(report, onPick) {
  return dataTable(report.buildings, [
    { head: "building", rowHeader: true, cell: (b) => el("button", { type: "button", class: "link",
      "aria-label": `Show the fit of building ${b.building_id}` }, b.building_id) },
    { head: "R [°C/kW]", num: true, cell: (b) => estimate(b.params, "thermal_resistance_c_per_kw", 3) },
    { head: "C [kWh/°C]", num: true, cell: (b) => estimate(b.params, "thermal_capacitance_kwh_per_c", 2) },
    { head: "time constant R·C [h]", num: true, cell: (b) => estimate(b.params, "tau_h", 1) },
    { head: "one-step RMSE [°C]", num: true, cell: (b) => fmt(b.one_step_rmse_c, 3) },
    { head: "24-h RMSE [°C]", num: true, cell: (b) => fmt(b.open_loop_24h_rmse_c, 3) },
    { head: "band [°C]", attrs: (b) => ({ title: b.band.source }),
      cell: (b) => `${fmt(b.band.temp_min_c, 2)}–${fmt(b.band.temp_max_c, 2)}` },
    { head: "verdict", attrs: (b) => ({ title: b.reasons.join("; ") }), cell: (b) => [b.verdict,
      b.reasons.length ? el("span", { class: "hint" }, `: ${b.reasons.join("; ")}`) : null] },
    { head: "in fleet", cell: (b) => (b.in_fleet ? "yes" : "no") },
  ], { class: "fit-report",
    caption: `Fit report: ${report.counts.usable} usable, `
      + `${report.counts["poorly identified"]} poorly identified, ${report.counts.rejected} rejected`
      + ` of ${report.n_buildings}; the fleet keeps ${report.kept.length}.`,
    row: (b) => ({ dataset: { building: b.building_id }, class: "clickable", onclick: () => onPick(b) }) });
}

/** One building's held-out days: measured against simulated indoor temperature. */
export function buildingFigure(b) {
  const s = b.series || { time_h: [], measured_c: [], simulated_c: [] };
  return {
    data: [
      { type: "scatter", mode: "markers", name: "measured", x: s.time_h, y: s.measured_c,
        marker: { size: 3 } },
      { type: "scatter", mode: "lines", name: "simulated (24-h open loop)", x: s.time_h,
        y: s.simulated_c },
    ],
    layout: {
      title: { text: `Building ${b.building_id}: held-out days` },
      xaxis: { title: { text: "time since the first sample [h]" } },
      yaxis: { title: { text: "indoor temperature [°C]" } },
      legend: { orientation: "h" },
      margin: { t: 48, r: 16, b: 48, l: 56 },
    },
  };
}

/** The "Fit a fleet from thermostat telemetry" section; `onFitted` gets the fleet id. */
export function fitPanel({ onFitted }) {
  const file = el("input", { type: "file", id: "fit-file", accept: ".csv,text/csv" });
  const profile = el("select", { id: "fit-profile" }, el("option", { value: "" }, "Loading profiles…"));
  const power = el("input", { type: "number", id: "fit-power", min: 0, step: "any",
    placeholder: "from the file's hvac_power_kw" });
  const cop = el("input", { type: "number", id: "fit-cop", min: 0, step: "any",
    placeholder: "from the file's cop (else 2.5, said in the report)" });
  const includeAll = el("input", { type: "checkbox", id: "fit-include-all" });
  const submit = el("button", { type: "submit", class: "primary" }, "Fit fleet");
  const status = el("p", { class: "fit-status", role: "status", "aria-live": "polite" });
  const progress = el("progress", { class: "fit-progress", max: 1, value: 0, hidden: true });
  const errorBox = el("div", { class: "fit-error-box", id: "fit-error", role: "alert", hidden: true });
  const report = el("div", { class: "fit-report-box" });
  const chart = el("div", { class: "chart fit-chart", id: "fit-chart", hidden: true,
    dataset: { export: "fleet_fit_building" } });

  api("/api/profiles").then((profiles) => {
    setChildren(profile, profiles.length
      ? profiles.map((p) => el("option", { value: p.id }, `${p.name} (id ${p.id}, ${p.start} to ${p.end})`))
      : [el("option", { value: "" }, "No profiles: upload one first")]);
  }).catch((err) => setChildren(profile, el("option", { value: "" }, err.message)));

  const form = el("form", { class: "upload-form fit-form", novalidate: true },
    el("p", { class: "hint" }, "Columns: timestamp, building_id, temp_indoor_c, and hvac_on (0/1) or ",
      "hvac_runtime_fraction (0-1); optional hvac_power_kw [kW], cop, temp_setpoint_c [°C]. ",
      "Any interval from 1 to 60 min, gaps allowed. The weather (outdoor temperature, GHI) comes ",
      "from the chosen profile, which must cover the telemetry."),
    el("div", { class: "row" }, el("label", { for: "fit-file" }, "Telemetry CSV"), file),
    el("div", { class: "row" }, el("label", { for: "fit-profile" }, "Weather profile"), profile),
    el("div", { class: "row" }, el("label", { for: "fit-power" }, "HVAC power [kW]"), power),
    el("div", { class: "row" }, el("label", { for: "fit-cop" }, "Nameplate COP"), cop),
    el("div", { class: "row" }, includeAll,
      el("label", { for: "fit-include-all" }, "Keep poorly identified buildings in the fleet")),
    el("div", { class: "row" }, submit),
    status, progress, errorBox, report, chart);

  async function pick(b) {
    chart.hidden = false;
    for (const row of report.querySelectorAll("tr.selected")) row.classList.remove("selected");
    report.querySelector(`tr[data-building="${CSS.escape(b.building_id)}"]`)?.classList.add("selected");
    await renderFigure(chart, buildingFigure(b),
      `Building ${b.building_id}: measured and simulated indoor temperature in °C over hours`);
  }

  async function follow(job) {
    progress.hidden = false;
    for (;;) {
      const total = job.progress.buildings;
      progress.max = total;
      progress.value = job.progress.buildings_fitted;
      status.textContent = `Fit ${job.id} ${job.status}: ${job.progress.buildings_fitted} of ${total} buildings fitted.`;
      if (job.status === "succeeded" || job.status === "failed") break;
      await new Promise((resolve) => { setTimeout(resolve, POLL_MS); });
      job = await api(`/api/fleets/fit/${job.id}`);
    }
    submit.disabled = false;
    if (job.status === "failed") {
      setChildren(errorBox, el("p", { class: "error-title" }, "The fit failed."),
        el("p", { class: "error-detail" }, job.error?.detail ?? ""));
      errorBox.hidden = false;
      return;
    }
    const fitted = `${job.progress.buildings_fitted} of ${job.progress.buildings} buildings fitted`;
    status.textContent = job.fleet_id
      ? `Fit ${job.id} succeeded: ${fitted}; fleet ${job.fleet_id} stored with ${plural(job.report.kept.length, "building")}.`
      : `Fit ${job.id} succeeded: ${fitted}, but no building is usable: no fleet stored.`;
    setChildren(report, reportTable(job.report, pick));
    onFitted?.(job.fleet_id);
  }

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    errorBox.hidden = true;
    const chosen = file.files?.[0];
    if (!chosen || !profile.value) {
      setChildren(errorBox, el("p", { class: "error-detail" },
        !chosen ? "Choose a telemetry CSV file." : "Choose a weather profile."));
      errorBox.hidden = false;
      return;
    }
    const body = new FormData();
    body.append("file", chosen, chosen.name);
    body.append("profile_id", profile.value);
    if (power.value.trim()) body.append("hvac_power_kw", power.value.trim());
    if (cop.value.trim()) body.append("cop", cop.value.trim());
    body.append("include_all", includeAll.checked ? "true" : "false");
    submit.disabled = true;
    setChildren(report);
    chart.hidden = true;
    status.textContent = `Uploading ${chosen.name}…`;
    try {
      await follow(await api("/api/fleets/fit", { method: "POST", form: body }));
    } catch (err) {
      status.textContent = "";
      progress.hidden = true;
      const where = err instanceof ApiError && err.body
        ? [err.body.file, err.body.row !== null && err.body.row !== undefined ? `row ${err.body.row}` : null,
          err.body.column ? `column '${err.body.column}'` : null].filter(Boolean).join(", ") : "";
      setChildren(errorBox, el("p", { class: "error-title" }, "The server did not accept this fit."),
        el("p", { class: "error-detail" }, err.message), where ? el("p", { class: "hint" }, where) : null);
      errorBox.hidden = false;
      submit.disabled = false;
    }
  });
  return form;
}
