// The tight privacy guarantee as the server's accountant states it: per step, per 24 h, per
// 30 days and per 365 days, the privacy loss distribution (PLD) figure beside the
// basic-composition upper bound (docs/privacy.md). Shown on the new-run form and the run page.

import { el, fmt, plural } from "./util.js";

const HORIZONS = [["per_step", "per step"], ["per_24h", "per 24 h"], ["per_30d", "per 30 days"],
  ["per_365d", "per 365 days"]];

/** The guarantee table of an accounting (`accounting.guarantee`); null when it has none. */
export function guaranteeTable(accounting, { id = "guarantee-table" } = {}) {
  const g = accounting?.guarantee;
  if (!g) return null;
  return el("table", { class: "ledger", id },
    el("caption", {}, `Guarantee at δ = ${fmt(g.delta, 10)} if this noise is kept up every day ` +
      `(${plural(g.steps_per_day_private, "private step")} per 24 h)`),
    el("thead", {}, el("tr", {}, ["scope", "ε (PLD, tight)", "ε (basic, upper bound)", "steps"]
      .map((h) => el("th", { scope: "col" }, h)))),
    el("tbody", {}, HORIZONS.map(([key, label]) => el("tr", { "data-horizon": key },
      el("th", { scope: "row" }, label),
      el("td", { class: "num", id: `${id}-${key}-pld` }, fmt(g[key].epsilon_pld, 4)),
      el("td", { class: "num", id: `${id}-${key}-basic` }, fmt(g[key].epsilon_basic, 4)),
      el("td", { class: "num" }, String(g[key].steps))))));
}

/** Words on a daily target and its calibration; null without one. */
export function targetWords(accounting, scaleKw) {
  const t = accounting?.daily_target;
  if (!t) return null;
  return el("p", { id: "daily-target", class: "hint" },
    `Calibrated to ε = ${fmt(t.epsilon_per_day, 4)} per 24 h at δ = ${fmt(t.delta, 10)}: `,
    el("strong", {}, `${fmt(scaleKw, 4)} kW`),
    ` is the smallest noise whose 24-hour composition over ${plural(t.steps_per_day_private, "private step")} `,
    `meets it (achieved ${fmt(t.achieved_epsilon_per_day, 4)}; basic composition of the same noise: `,
    `${fmt(t.basic_epsilon_per_day, 4)}).`);
}

/** Words on the public steps (released as 0 without noise); null when there were none. */
export function publicWords(accounting) {
  const n = accounting?.public_steps;
  if (!n) return null;
  return el("p", { id: "public-steps", class: "hint" },
    `${plural(n, "step")} with the sun more than 6° below the horizon at the PV source were `,
    "public: released as exactly 0, without noise, spending nothing.");
}
