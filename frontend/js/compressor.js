// The organisation's compressor defaults (docs/model.md, Compressor protection): the
// minimum on/off time and the most starts per hour of every unit whose fleet row and run
// give none. Everyone sees them; an admin sets them (an empty field unsets one).

import { api } from "./api.js";
import { showError } from "./notice.js";
import { el, fmt, setChildren } from "./util.js";

const FIELDS = [
  ["min_on_minutes", "Minimum on time [min]", "0", "240"],
  ["min_off_minutes", "Minimum off time [min]", "0", "240"],
  ["max_starts_per_hour", "Maximum starts per hour", "0", "60"],
];

function shown(value, unit) {
  return value === null ? "none" : `${fmt(value, 4)} ${unit}`;
}

export function compressorPanel(session) {
  const box = el("div", { id: "compressor-panel" },
    el("p", { class: "hint" }, "Loading the compressor defaults…"));
  const admin = session.user.role === "admin";

  async function load() {
    try {
      const d = await api("/api/organisation/compressor-defaults");
      const inputs = Object.fromEntries(FIELDS.map(([name, , min, max]) => [name,
        el("input", { type: "number", id: `compressor-${name.replaceAll("_", "-")}`, min, max,
          step: "any", value: d[name] ?? "", placeholder: "none" })]));
      const form = el("form", { id: "compressor-form", class: "row" },
        ...FIELDS.flatMap(([name, label]) => [
          el("label", { for: inputs[name].id }, label), inputs[name]]),
        el("button", { type: "submit", class: "primary" }, "Set defaults"));
      form.addEventListener("submit", async (event) => {
        event.preventDefault();
        const body = Object.fromEntries(FIELDS.map(([name]) => [name,
          inputs[name].value.trim() === "" ? null : Number(inputs[name].value)]));
        try {
          await api("/api/organisation/compressor-defaults", { method: "PATCH", json: body });
          await load();
        } catch (err) {
          showError(err);
        }
      });
      setChildren(box,
        el("p", { id: "compressor-now" },
          `Minimum on ${shown(d.min_on_minutes, "min")}, minimum off ` +
          `${shown(d.min_off_minutes, "min")}, maximum starts ` +
          `${shown(d.max_starts_per_hour, "per hour")}.`),
        el("p", { class: "hint", id: "compressor-explanation" }, d.explanation),
        admin ? form : el("p", { class: "hint" }, "Only an admin can change them."));
      box.dataset.state = "ready";
    } catch (err) {
      setChildren(box, el("p", { class: "error-detail" }, err.message));
    }
  }

  load();
  return box;
}
