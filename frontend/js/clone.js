// Run again: the run page's "Run again" opens /new-run?from={id}, and the new-run form is
// filled with that run's fleet, profile, steps, privacy and controller settings (the seed
// only if the run was seeded), for the operator to change and launch.

import { api } from "./api.js";
import { el, fmt } from "./util.js";

/** Words for the settings the form has no field for (a cloned run keeps them as they were). */
const CARRIED_WORDS = {
  robust_margin: "planning band tightened by the learned forecast error",
  mip_gap: "SCIP's relative gap setting",
  scip_max_buildings: "SCIP used up to this many buildings",
};

function carriedText(name, value) {
  const words = CARRIED_WORDS[name] || name.replaceAll("_", " ");
  if (typeof value === "boolean") return `${words}: ${value ? "on" : "off"}`;
  if (name === "mip_gap") return `${words}: ${fmt(100 * value, 3)} %`;
  return `${words}: ${typeof value === "number" ? fmt(value, 6) : value}`;
}

/** The "Run again" link of a run's page. */
export function runAgainLink(run) {
  return el("a", { href: `/new-run?from=${run.id}`, class: "button", id: "run-again",
    title: "Open the new-run form filled with this run's settings" }, "Run again…");
}

function setValue(id, value) {
  const input = document.getElementById(id);
  if (!input || value === undefined || value === null) return false;
  if (input.type === "checkbox") input.checked = Boolean(value);
  else input.value = String(value);
  return true;
}

/**
 * Fill the new-run form (its inputs by `fieldInput`: "privacy.epsilon" -> input id) with
 * run `runId`'s settings and put a note above it. Returns the note, or null.
 */
export async function fillFromRun(runId, form, fieldInput, profiles) {
  let run;
  try {
    run = await api(`/api/runs/${Number(runId)}`);
  } catch (err) {
    const note = el("p", { id: "clone-note", class: "error-detail" },
      `Could not read run #${runId}'s settings: ${err.message}`);
    form.prepend(note);
    return note;
  }
  const missing = [];
  const fleetOk = run.fleet_id !== null && setOption("run-fleet", run.fleet_id);
  if (!fleetOk) missing.push(`its fleet "${run.fleet_name}" was deleted`);
  const profileOk = run.profile_id !== null && setOption("run-profile", run.profile_id);
  if (!profileOk) missing.push(`its profile "${run.profile_name}" was deleted`);
  const profile = profiles.find((p) => p.id === run.profile_id);
  setValue("run-steps", profile && run.progress.steps === profile.steps ? "" : run.progress.steps);
  const p = run.privacy;
  setValue(fieldInput["privacy.mechanism"], p.mechanism);
  setValue(fieldInput["privacy.epsilon"], p.epsilon);
  setValue(fieldInput["privacy.sensitivity_kw"], p.sensitivity_kw);
  document.getElementById("run-delta").disabled = p.mechanism !== "gaussian";
  if (p.mechanism === "gaussian") setValue(fieldInput["privacy.delta"], p.delta);
  const seeded = Boolean(p.seeded);  // an unseeded run's noise is drawn afresh again
  setValue("run-seeded", seeded);
  document.getElementById("run-seed").disabled = !seeded;
  form.classList.toggle("seeded", seeded);
  if (seeded) setValue(fieldInput["privacy.seed"], p.seed);
  const carry = {};  // settings the form has no field for go with the new run unchanged
  for (const [name, value] of Object.entries(run.control || {})) {
    if (!setValue(fieldInput[`control.${name}`], value)) carry[name] = value;
  }
  form.dataset.carry = JSON.stringify(carry);
  const note = el("p", { id: "clone-note", class: missing.length ? "warn-box" : "panel info" },
    `Settings of run #${run.id} (${run.fleet_name} · ${run.profile_name}, ${run.control.controller}, ` +
    `ε = ${p.epsilon}${seeded ? `, seed ${p.seed}` : ""}): change what you want and launch.`,
    Object.keys(carry).length ? ` Kept as they were: ${Object.entries(carry)
      .map(([k, v]) => carriedText(k, v)).join("; ")}.` : "",
    missing.length ? ` Choose again: ${missing.join("; ")}.` : "");
  form.prepend(note);
  form.dispatchEvent(new Event("change"));
  return note;
}

function setOption(id, value) {
  const select = document.getElementById(id);
  if (![...select.options].some((o) => o.value === String(value))) return false;
  select.value = String(value);
  return true;
}
