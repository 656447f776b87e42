// The privacy ledger of a run: ε per step, per hour, per day and over the whole run (pure,
// and at the accountant's δ), each with how it was composed (docs/privacy.md,
// Accounting). One table for the run page (the run's accounting) and the new-run form
// (the server's accounting of the settings, "…" while it is asked).

import { el, fmt, plural } from "./util.js";

/**
 * The ledger table of `a`, the server's accounting (null while unknown: each figure is
 * `placeholder`, "…" while asked or "–" when there is nothing to ask).
 *
 * Options: `laplace` (the mechanism is Laplace: pure ε-DP; else Gaussian), `caption`,
 * `id` of the table, `cellIds` (a prefix: the value cells get ids `${prefix}-step`,
 * `-hour`, `-day`, `-run-pure`, `-run-approx`), `stepEpsilon` and `delta` (the settings'
 * per-step ε and δ, shown while the accounting is unknown), `rho` (a row for zCDP ρ).
 */
export function ledgerTable(a, { laplace, caption, id, cellIds, stepEpsilon, delta,
  placeholder = "…", rho = false } = {}) {
  const known = Boolean(a);
  const value = (x) => (known ? fmt(x, 4) : placeholder);
  const composed = (steps) => (known ? `${plural(steps, "step")} × ε, basic composition`
    : "basic composition");
  const zcdp = known ? `zCDP, at δ = ${fmt(a.delta_run_approx, 10)}` : "zCDP, from the server";
  const perStepDelta = known ? a.delta_per_step : delta;
  const rows = [
    ["step", "per step (event level)",
      known ? fmt(a.epsilon_per_step, 4) : stepEpsilon === undefined ? placeholder : fmt(stepEpsilon, 4),
      laplace ? "pure ε-DP" : `(ε, δ = ${fmt(perStepDelta, 10)})`],
    ["hour", "per hour", value(a?.epsilon_per_hour), laplace ? composed(a?.steps_per_hour) : zcdp],
    ["day", "per day", value(a?.epsilon_per_day), laplace ? composed(a?.steps_per_day) : zcdp],
    ["run-pure", "whole run, pure",
      !laplace ? "none" : known && a.epsilon_run_pure === null ? "none" : value(a?.epsilon_run_pure),
      laplace ? composed(a?.steps) : "no pure-DP guarantee (Gaussian)"],
    ["run-approx", known ? `whole run, (ε, δ = ${fmt(a.delta_run_approx, 10)})` : "whole run, (ε, δ)",
      value(a?.epsilon_run_approx), "OpenDP zCDP accountant"],
  ];
  if (rho && known) {
    rows.push(["rho", "zCDP ρ per step / whole run", `${fmt(a.rho_per_step, 6)} / ${fmt(a.rho_run, 4)}`, ""]);
  }
  return el("table", { class: "ledger", id },
    caption ? el("caption", {}, caption) : null,
    el("thead", {}, el("tr", {}, ["scope", "ε", "how"].map((h) => el("th", { scope: "col" }, h)))),
    el("tbody", {}, rows.map(([key, label, shown, how]) => el("tr", { dataset: { scope: key } },
      el("th", { scope: "row" }, label),
      el("td", { class: "num", id: cellIds ? `${cellIds}-${key}` : null }, shown),
      el("td", { class: "how" }, how)))));
}
