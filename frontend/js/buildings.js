// Buildings: a fleet's buildings table (/fleets/{id}, paged for big fleets), and on a run's
// page which buildings left their comfort band (when, by how much) with one building's
// trace (indoor temperature against its band, HVAC on/off) drawn on click.

import { api, isAborted, latestOnly, query } from "./api.js";
import { renderFigure } from "./charts.js";
import { dataTable } from "./table.js";
import { el, fmt, fmtDate, plural, setChildren } from "./util.js";

const PAGE = 50;
const VIOLATIONS_PAGE = 20;

const COLUMNS = [
  // [field, header, digits]
  ["thermal_resistance_c_per_kw", "R", 3],
  ["thermal_capacitance_kwh_per_c", "C", 3],
  ["hvac_power_kw", "HVAC power", 2],
  ["cop", "COP", 2],
  ["temp_min_c", "band min", 2],
  ["temp_max_c", "band max", 2],
  ["temp_setpoint_c", "set-point", 2],
  ["temp_initial_c", "initial", 2],
  ["solar_aperture_m2", "solar aperture", 2],
  ["internal_gain_kw", "internal gain", 3],
  // compressor protection (optional columns; "–": not given, the organisation's default)
  ["min_on_minutes", "min on", 1],
  ["min_off_minutes", "min off", 1],
  ["hvac_on_initial", "initially on", 0],
  ["spell_initial_minutes", "for", 1],
  ["max_starts_per_hour", "max starts/h", 1],
];

/** Previous / next buttons and "a–b of n" for a paged table; `go(offset)` shows a page. */
function pager(id, offset, limit, total, go) {
  const last = Math.min(offset + limit, total);
  return el("div", { class: "pager", id },
    el("button", { type: "button", class: "pager-prev", disabled: offset <= 0,
      onclick: () => go(Math.max(0, offset - limit)) }, "← Previous"),
    el("span", { class: "pager-text", role: "status" },
      total ? `${fmt(offset + 1, 0)}–${fmt(last, 0)} of ${fmt(total, 0)}` : "none"),
    el("button", { type: "button", class: "pager-next", disabled: last >= total,
      onclick: () => go(offset + limit) }, "Next →"));
}

/** /fleets/{id}: the fleet's buildings, PAGE at a time. */
export async function render(main, { params, search, signal }) {
  const id = Number(params[0]);
  const askPage = latestOnly(signal);  // the page asked last is the one shown
  let fleet;
  try {
    fleet = await api(`/api/fleets/${id}`, { signal });
  } catch (err) {  // e.g. a deleted fleet: said as the run page says it, with a way back
    if (isAborted(err)) throw err;
    setChildren(main, el("h1", {}, `Fleet ${id}`),
      el("p", { class: "error-detail" }, err.message),
      el("p", {}, el("a", { href: "/fleets" }, "Back to the fleets")));
    return;
  }
  const holder = el("div", { id: "buildings-table" });
  setChildren(main,
    el("p", {}, el("a", { href: "/fleets" }, "← Fleets")),
    el("h1", {}, `Fleet ${fleet.name}`),
    el("p", { class: "lede" }, `${plural(fleet.buildings, "building")}, total HVAC power `,
      `${fmt(fleet.hvac_power_total_kw, 1)} kW. Thermal model: R and C of each building, `,
      "its comfort band and HVAC power (docs/model.md, Thermal model); minimum on/off times of its ",
      "compressor and the state it starts a run in (– : the organisation's default)."),
    holder);
  async function show(offset) {
    let page;
    try {
      page = await api(`/api/fleets/${id}/buildings${query({ limit: PAGE, offset })}`, { signal: askPage() });
    } catch (err) {
      if (isAborted(err)) return;
      throw err;
    }
    const u = page.units;
    setChildren(holder,
      pager("buildings-pager", offset, PAGE, page.total, show),
      dataTable(page.buildings, [
        { head: "building", rowHeader: true, cell: (b) => b.building_id },
        ...COLUMNS.map(([f, h, digits]) => ({ head: `${h} [${u[f]}]`, num: true, cell: (b) => fmt(b[f], digits) })),
      ], { class: "buildings", row: (b) => ({ dataset: { building: b.building_id } }),
      caption: `Buildings ${fmt(offset + 1, 0)}–${fmt(offset + page.buildings.length, 0)} of ${fmt(page.total, 0)}` }));
    main.dataset.state = "ready";
  }
  await show(Math.max(0, Number(search.get("offset")) || 0));
}

/**
 * The run page's section: buildings that left their band (worst first, paged), and the
 * trace of the building clicked. Only for a succeeded run.
 */
export function violationsSection(run, signal = null) {
  const askPage = latestOnly(signal);  // the list and the trace asked last are shown
  const askTrace = latestOnly(signal);
  const summary = el("p", { id: "violations-summary", class: "hint" }, "Loading the buildings…");
  const table = el("div", { id: "violations-table" });
  const trace = el("div", { id: "chart-building", class: "chart-box", hidden: true,
    dataset: { export: `run_${run.id}_building` } });
  const showAll = el("select", { id: "violations-show", "aria-label": "Buildings listed" },
    el("option", { value: "outside" }, "only buildings that left their band"),
    el("option", { value: "all" }, "every building"));
  let offset = 0;
  showAll.addEventListener("change", () => { offset = 0; load(); });
  const section = el("section", { id: "buildings", class: "run-section", "aria-labelledby": "buildings-h" },
    el("h2", { id: "buildings-h" }, "7 · Buildings outside their comfort band"),
    el("p", { class: "hint" }, "From the indoor temperature at the start of each step (as in ",
      "buildings.csv): each step outside counts its excess above the band's max or below its min ",
      "times the step length, whatever the cause (the comfort card above counts what control ",
      "caused). Click a building to see its trace."),
    el("div", { class: "row" }, el("label", { for: "violations-show" }, "List "), showAll),
    summary, table, trace);

  async function load() {
    let page;
    try {
      page = await api(`/api/runs/${run.id}/violations${query({ show: showAll.value,
        limit: VIOLATIONS_PAGE, offset })}`, { signal: askPage() });
    } catch (err) {
      if (isAborted(err)) return;
      setChildren(summary, err.message);
      summary.className = "hint error-detail";
      return;
    }
    summary.textContent = `${plural(page.buildings_outside, "building")} of ${fmt(page.buildings, 0)} ` +
      `left the band at least once over ${plural(page.steps, "step")}; ` +
      `${fmt(page.violation_degh_total, 3)} °C·h in all.`;
    if (!page.total) { setChildren(table); return; }
    setChildren(table,
      pager("violations-pager", offset, VIOLATIONS_PAGE, page.total, (o) => { offset = o; load(); }),
      dataTable(page.rows, [
        { head: "building", rowHeader: true, cell: (b) => el("button", { type: "button", class: "link-button",
          "aria-label": `Show the trace of building ${b.building_id}`,
          onclick: () => showTrace(b.building_id) }, b.building_id) },
        { head: "band [°C]", cell: (b) => `${fmt(b.temp_min_c, 2)}–${fmt(b.temp_max_c, 2)}` },
        { head: "steps outside", num: true,
          cell: (b) => `${b.steps_outside} (${b.steps_above} hot, ${b.steps_below} cold)` },
        { head: "first outside", cell: (b) => fmtDate(b.first_outside, { site: "own" }) },
        { head: "last outside", cell: (b) => fmtDate(b.last_outside, { site: "own" }) },
        { head: "max above [°C]", num: true, cell: (b) => fmt(b.max_above_c, 3) },
        { head: "max below [°C]", num: true, cell: (b) => fmt(b.max_below_c, 3) },
        { head: "outside [°C·h]", num: true, cell: (b) => fmt(b.violation_degh, 3) },
      ], { class: "violations",
        row: (b) => ({ dataset: { building: b.building_id }, class: b.steps_outside ? "bad" : null }) }));
  }

  async function showTrace(buildingId) {
    trace.hidden = false;
    trace.dataset.building = buildingId;
    try {
      const out = await api(`/api/runs/${run.id}/buildings/${encodeURIComponent(buildingId)}/trace`,
        { signal: askTrace() });
      await renderFigure(trace, out.figure,
        `Building ${buildingId}: indoor temperature in °C against its comfort band, and HVAC on or off, over time`,
        { site: run.site_utc_offset_minutes });
      trace.dataset.drawn = buildingId;
    } catch (err) {
      if (isAborted(err)) return;  // another building was clicked since
      setChildren(trace, el("p", { class: "error-detail" }, err.message));
    }
  }

  load();
  return section;
}
