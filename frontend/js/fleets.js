// Fleets: upload (picker or drag-and-drop, preview, errors at row and column), list,
// download, delete.

import { api, isAborted, latestOnly } from "./api.js";
import { fitPanel } from "./fleetfit.js";
import { showError } from "./notice.js";
import { dataTable } from "./table.js";
import { uploadPanel } from "./upload.js";
import { confirmButton, el, fmt, fmtDate, setChildren } from "./util.js";

export async function render(main, { signal }) {
  const ask = latestOnly(signal);  // a refresh after a change replaces one still on its way
  const list = el("div", { id: "fleet-list" }, el("p", { class: "hint" }, "Loading fleets…"));
  setChildren(main,
    el("h1", {}, "Fleets"),
    el("p", { class: "lede" }, "A fleet is one CSV row per building: thermal resistance and ",
      "capacitance, HVAC power and COP, solar aperture, internal gain, comfort band, ",
      "set-point and initial temperature. Units are in the column names."),
    el("section", { "aria-labelledby": "fleet-upload-h" },
      el("h2", { id: "fleet-upload-h" }, "Upload a fleet"),
      uploadPanel({
        kind: "fleet", endpoint: "/api/fleets", templateHref: "/api/templates/fleet.csv",
        help: "Columns: building_id, thermal_resistance_c_per_kw, thermal_capacitance_kwh_per_c, " +
          "hvac_power_kw, cop, solar_aperture_m2, internal_gain_kw, temp_min_c, temp_max_c, " +
          "temp_setpoint_c, temp_initial_c; optional: min_on_minutes, min_off_minutes " +
          "(0-240 min, compressor protection), hvac_on_initial (0/1), spell_initial_minutes, " +
          "max_starts_per_hour (1-60).",
        onUploaded: () => refresh(),
      })),
    el("section", { "aria-labelledby": "fleet-fit-h" },
      el("h2", { id: "fleet-fit-h" }, "Fit a fleet from thermostat telemetry"),
      fitPanel({ onFitted: () => refresh() })),
    el("section", { "aria-labelledby": "fleet-list-h" },
      el("h2", { id: "fleet-list-h" }, "Stored fleets"), list));

  async function refresh() {
    try {
      const fleets = await api("/api/fleets", { signal: ask() });
      renderList(fleets);
    } catch (err) {
      if (isAborted(err)) return;
      setChildren(list, el("p", { class: "error-detail" }, err.message));
    }
  }

  function renderList(fleets) {
    if (!fleets.length) {
      setChildren(list, el("p", { class: "hint" }, "No fleets yet: upload one above, or load ",
        "the demo from ", el("a", { href: "/new-run" }, "New run"), "."));
      return;
    }
    setChildren(list, dataTable(fleets, [
      { head: "id", cell: (f) => f.id },
      { head: "name", rowHeader: true, cell: (f) => el("a", { href: `/fleets/${f.id}` }, f.name) },
      { head: "buildings", num: true, cell: (f) => f.buildings },
      { head: "total HVAC power [kW]", num: true, cell: (f) => fmt(f.hvac_power_total_kw, 1) },
      { head: "file", cell: (f) => f.file_name || "–" },
      { head: "uploaded", cell: (f) => fmtDate(f.created_at) },
      { head: "actions", cell: (f) => el("div", { class: "actions" },
        el("a", { href: `/new-run?fleet=${f.id}`, class: "button" }, "Run"),
        el("a", { href: `/fleets/${f.id}`, class: "button" }, "Buildings"),
        el("a", { href: f.links.buildings_csv, download: `fleet_${f.id}.csv`, class: "button" },
          "Download CSV"),
        confirmButton("Delete", "Confirm delete", async () => {
          try {
            await api(`/api/fleets/${f.id}`, { method: "DELETE" });
            await refresh();
          } catch (err) {
            showError(err);
          }
        }, { "aria-label": `Delete fleet ${f.name}` })) },
    ], { row: (f) => ({ dataset: { id: f.id } }) }));
  }

  await refresh();
}
