// Compare: pick two or more succeeded runs (e.g. an epsilon sweep) and see tracking RMSE
// and noise scale against epsilon, and their key figures side by side.

import { api, isAborted, query } from "./api.js";
import { navigate } from "./router.js";
import { purgeCharts, renderCompare } from "./charts.js";
import { dataTable } from "./table.js";
import { el, fmt, fmtDate, fmtUnit, setChildren } from "./util.js";

const ROWS = [
  ["mechanism", (r) => r.privacy.mechanism],
  ["ε per step", (r) => fmt(r.privacy.epsilon, 4)],
  ["noise scale [kW]", (r) => fmt(r.privacy.scale_kw, 3)],
  ["noise", (r) => (r.privacy.seeded ? "seeded: NOT private"
    : { none: "OpenDP, ε too large: no meaningful protection", weak: "OpenDP, weak protection (ε > 1)" }[
      r.accounting?.protection] || "OpenDP (private)")],
  ["ε per day", (r) => fmt(r.accounting.epsilon_per_day, 3)],
  ["ε whole run, pure", (r) => (r.accounting.epsilon_run_pure === null ? "none" : fmt(r.accounting.epsilon_run_pure, 3))],
  ["ε whole run, (ε, δ)", (r) => `${fmt(r.accounting.epsilon_run_approx, 3)} at δ = ${fmt(r.accounting.delta_run_approx, 10)}`],
  ["fleet · buildings", (r) => `${r.fleet_name} · ${r.n_buildings}`],
  ["profile · steps", (r) => `${r.profile_name} · ${r.progress.steps}`],
  ["controller", (r) => `${r.control.controller}, horizon ${r.control.horizon_steps}`],
  ["forecast", (r) => (r.control.forecast === "perfect" ? "perfect (oracle, not achievable)" : (r.control.forecast ?? "perfect (before forecasts)"))],
  ["forecast-caused violation [°C·h]", (r) => fmt(r.metrics?.forecast_caused_violation_degh, 3)],
  ["RMSE, shared steps [kW]", (r, s) => fmt(s?.rmse_all_kw, 3)],
  ["RMSE inside envelope, shared steps [kW]", (r, s) => fmt(s?.rmse_inside_envelope_kw, 3)],
  ["RMSE all, the run's own steps [kW]", (r) => fmt(r.metrics?.rmse_all_kw, 3)],
  ["steps inside envelope", (r) => `${fmt(100 * (r.metrics?.fraction_inside_envelope ?? NaN), 1)} %`],
  ["control-caused violation [°C·h]", (r) => fmt(r.metrics?.control_caused_violation_degh, 3)],
  ["switches per unit per day", (r) => fmt(r.metrics?.switches_per_unit_per_day_mean, 2)],
  ["PV absorbed [kWh]", (r) => fmt(r.metrics?.pv_absorbed_kwh, 1)],
  ["solve time total [s]", (r) => fmt(r.metrics?.solve_time_total_s, 2)],
];

export async function render(main, { search, signal }) {
  const picked = new Set((search.get("runs") || "").split(",").map(Number).filter(Boolean));
  const chooser = el("div", { id: "compare-chooser" }, el("p", { class: "hint" }, "Loading runs…"));
  const status = el("p", { class: "compare-status", role: "status", "aria-live": "polite" });
  const chart = el("div", { id: "chart-compare", class: "chart-box", hidden: true });
  const table = el("div", { id: "compare-table" });
  setChildren(main,
    el("h1", {}, "Compare runs"),
    el("p", { class: "lede" }, "Choose two or more succeeded runs, for example an epsilon sweep ",
      "(launch one from ", el("a", { href: "/new-run" }, "New run"), " with several ε)."),
    chooser, status, chart, table);

  const runs = await api("/api/runs?status=succeeded&limit=500", { signal });
  if (!runs.length) {
    setChildren(chooser, el("p", { class: "hint" }, "No succeeded runs yet."));
    return undefined;
  }
  const form = el("form", { class: "chooser" },
    el("fieldset", {}, el("legend", {}, "Runs to compare"),
      el("div", { class: "checks" }, runs.map((r) => el("label", { class: "check" },
        el("input", { type: "checkbox", name: "run", value: r.id, checked: picked.has(r.id) }),
        ` #${r.id} · ε ${fmt(r.privacy.epsilon, 4)} · ${r.control.controller} · ${r.fleet_name} · ` +
        `${r.control.forecast ?? "perfect"} · RMSE ${fmtUnit(r.metrics?.rmse_all_kw, "kW")}`)))),
    el("button", { type: "submit", class: "primary", id: "compare-go" }, "Compare"));
  setChildren(chooser, form);
  form.addEventListener("submit", (event) => {
    event.preventDefault();
    const ids = [...form.querySelectorAll("input[name=run]:checked")].map((i) => i.value);
    if (ids.length < 2) {
      status.textContent = "Choose at least two runs.";
      return;
    }
    navigate(`/compare?runs=${ids.join(",")}`);
  });

  if (picked.size >= 2) {
    status.textContent = "Loading the comparison…";
    try {
      const body = await api(`/api/compare${query({ run_ids: [...picked] })}`, { signal });
      const shared = body.shared_steps;
      const own = new Map(shared.per_run.map((p) => [p.run_id, p]));
      status.textContent = `Tracking is judged on the ${shared.steps} steps all these runs share ` +
        `(${fmtDate(shared.first_step)} to ${fmtDate(shared.last_step)})` +
        (shared.all_steps_shared ? "." : `; the runs' other steps are left out (${
          shared.per_run.map((p) => `#${p.run_id}: ${p.steps} steps`).join(", ")}).`);
      chart.hidden = false;
      chart.dataset.export = `compare_runs_${[...picked].sort((a, b) => a - b).join("_")}`;
      await renderCompare(chart, body.figure);
      const ordered = [...body.runs].sort((a, b) => a.privacy.epsilon - b.privacy.epsilon);
      // one row per figure, one column per run
      setChildren(table, dataTable(ROWS, [
        { head: "", rowHeader: true, cell: ([label]) => label },
        ...ordered.map((r) => ({ head: el("a", { href: `/runs/${r.id}` }, `run #${r.id}`),
          num: true, cell: ([, get]) => get(r, own.get(r.id)) })),
      ], { class: "compare", caption: "Side by side, sorted by ε" }));
    } catch (err) {
      if (isAborted(err)) return undefined;
      status.textContent = err.message;
    }
  } else if (picked.size === 1) {
    status.textContent = "Choose at least one more run.";
  }
  return () => purgeCharts(chart);
}
