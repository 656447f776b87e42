// New run: fleet, profile, privacy and controller settings, with the noise scale and
// the privacy guarantee (per step, hour, day, whole run) shown live before launching.

import { api, ApiError, isAborted, latestOnly, meta } from "./api.js";
import { fillFromRun } from "./clone.js";
import { navigate } from "./router.js";
import { guaranteeTable, publicWords, targetWords } from "./guarantee.js";
import { ledgerTable } from "./ledger.js";
import { spendWords } from "./releases.js";
import { debounce, el, fmt, plural, setChildren } from "./util.js";

const CONTROL_FIELDS = [
  // [id, ControlIn field, label, unit, step]
  ["run-horizon", "horizon_steps", "Horizon", "steps", "1"],
  ["run-first-step-weight", "first_step_weight", "Weight of the first step's error", "×", "any"],
  ["run-tracking-weight", "tracking_weight_per_kw2", "Tracking weight Q", "1/kW²", "any"],
  ["run-comfort-weight", "comfort_weight_per_c2", "Comfort weight R_w", "1/°C²", "any"],
  ["run-penalty-c", "comfort_penalty_per_c", "Comfort slack penalty (linear)", "1/°C", "any"],
  ["run-penalty-c2", "comfort_penalty_per_c2", "Comfort slack penalty (quadratic)", "1/°C²", "any"],
  ["run-time-limit", "solve_time_limit_s", "SCIP clock cap per step (binds SCIP only)", "s", "any"],
  ["run-scip-work-limit", "scip_work_limit", "SCIP work limit per step", "nodes × sequences", "1"],
  ["run-work-limit", "step_work_limit", "Heuristics' work budget per step", "sequence evaluations", "1"],
  ["run-mip-gap", "mip_gap", "Relative MIP gap to stop at", "–", "any"],
];

const FIELD_INPUT = {
  fleet_id: "run-fleet", profile_id: "run-profile", steps: "run-steps",
  "privacy.mechanism": "run-mechanism", "privacy.epsilon": "run-epsilon",
  "privacy.epsilon_per_day": "run-epsilon-day",
  "privacy.sensitivity_kw": "run-sensitivity", "privacy.delta": "run-delta",
  "privacy.seed": "run-seed", "control.controller": "run-controller",
  "control.forecast": "run-forecast", "control.value_of_information": "run-voi",
  ...Object.fromEntries(CONTROL_FIELDS.map(([id, name]) => [`control.${name}`, id])),
};

let controlDefaults = null;

async function loadDefaults() {
  if (controlDefaults) return controlDefaults;
  const schema = await api("/openapi.json");
  const props = schema.components.schemas.ControlIn.properties;
  controlDefaults = Object.fromEntries(Object.entries(props).map(([k, v]) => [k, v.default]));
  return controlDefaults;
}

function field(id, label, input, { unit, hint } = {}) {
  return el("div", { class: "field" },
    el("label", { for: id }, label, unit ? el("span", { class: "unit" }, ` [${unit}]`) : null),
    input,
    hint ? el("p", { class: "hint", id: `${id}-hint` }, hint) : null,
    el("p", { class: "field-error", id: `${id}-error`, hidden: true }));
}

function numberInput(id, value, attrs = {}) {
  return el("input", { type: "number", id, name: id, value: value ?? "", step: "any",
    inputmode: "decimal", ...attrs });
}

function readNumber(id) {
  const raw = document.getElementById(id).value.trim();
  if (raw === "") return undefined;
  const value = Number(raw);
  return Number.isFinite(value) ? value : NaN;
}

/** What the selects say of each name GET /api/meta lists (a name without words shows as
 * itself). */
const MECHANISM_WORDS = { laplace: "Laplace (pure ε-DP per step, the paper's)",
                          gaussian: "Gaussian ((ε, δ)-DP per step, via zCDP)" };
const CONTROLLER_WORDS = { miqp: "MIQP receding horizon (SCIP)",
                           greedy: "Greedy priority stack (no look-ahead)" };
const FORECAST_WORDS = {
  auto: "Auto: per lead the forecaster that beat persistence on the run's past",
  "clearsky-persistence": "Clear-sky-index persistence (solar baseline)",
  ml: "Machine-learned (gradient-boosted trees on the past)",
  persistence: "Persistence (last measured step)",
  "day-persistence": "Day persistence (same time yesterday)",
  uploaded: "Uploaded with the profile (vendor forecast)",
  perfect: "Perfect: the paper's oracle (not achievable)",
};

export async function render(main, { search, signal }) {
  const [fleets, profiles, defaults, sources, names] = await Promise.all([
    api("/api/fleets", { signal }), api("/api/profiles", { signal }), loadDefaults(),
    api("/api/pv-sources", { signal }).catch(() => []), meta()]);
  signal.throwIfAborted();
  // the accountant's answer for the settings shown: a newer ask aborts the one before
  const accounting = latestOnly(signal);
  const fleetSelect = el("select", { id: "run-fleet", required: true },
    fleets.map((f) => el("option", { value: f.id }, `${f.name} (id ${f.id}, ${plural(f.buildings, "building")})`)));
  const profileSelect = el("select", { id: "run-profile", required: true },
    profiles.map((p) => el("option", { value: p.id },
      `${p.name} (id ${p.id}, ${plural(p.steps, "step")} of ${fmt(p.step_minutes, 1)} min)`)));
  if (search.get("fleet")) fleetSelect.value = search.get("fleet");
  if (search.get("profile")) profileSelect.value = search.get("profile");

  const mechanism = el("select", { id: "run-mechanism" },
    names.mechanisms.map((m) => el("option", { value: m }, MECHANISM_WORDS[m] ?? m)));
  const privacyMode = el("select", { id: "run-privacy-mode" },
    el("option", { value: "step" }, "per step ε"),
    el("option", { value: "daily" }, "daily target (ε, δ) per 24 h"));
  const seeded = el("input", { type: "checkbox", id: "run-seeded" });
  const seedInput = numberInput("run-seed", 1, { step: "1", min: 0, disabled: true });
  const controller = el("select", { id: "run-controller" },
    names.controllers.map((c) => el("option", { value: c }, CONTROLLER_WORDS[c] ?? c)));
  controller.value = defaults.controller || "miqp";
  // the server's forecasters, in the order of FORECAST_WORDS (the oracle last), new ones after
  const forecast = el("select", { id: "run-forecast" },
    [...Object.keys(FORECAST_WORDS).filter((f) => names.forecasters.includes(f)),
      ...names.forecasters.filter((f) => !(f in FORECAST_WORDS))]
      .map((f) => el("option", { value: f }, FORECAST_WORDS[f] ?? f)));
  forecast.value = defaults.forecast || "auto";
  const voi = el("input", { type: "checkbox", id: "run-voi" });
  voi.checked = Boolean(defaults.value_of_information);

  const live = el("section", { id: "privacy-live", class: "panel live", "aria-live": "polite",
    "aria-labelledby": "privacy-live-h" });
  const launchStatus = el("div", { class: "launch-status", role: "status", "aria-live": "polite" });
  const launch = el("button", { type: "submit", id: "launch", class: "primary big" }, "Launch run");

  const noInputs = !fleets.length || !profiles.length;
  const demoButton = el("button", { type: "button", id: "load-demo", onclick: loadDemo },
    "Load the demo fleet and profile");

  const form = el("form", { id: "new-run-form", class: "run-form", novalidate: true },
    el("fieldset", {}, el("legend", {}, "Inputs"),
      field("run-fleet", "Fleet", fleetSelect),
      field("run-profile", "Profile", profileSelect),
      field("run-steps", "Steps to run", numberInput("run-steps", "", { step: "1", min: 2,
        placeholder: "all of the profile" }), { unit: "steps",
        hint: "Leave empty to run the whole profile." })),
    el("fieldset", {}, el("legend", {}, "Privacy"),
      field("run-mechanism", "Mechanism", mechanism),
      field("run-privacy-mode", "Privacy stated as", privacyMode, {
        hint: "A daily target lets the server pick the smallest noise whose 24-hour composition " +
          "(privacy loss distribution) meets (ε, δ) per any 24 hours." }),
      field("run-epsilon", "ε per step", numberInput("run-epsilon", 0.1, { min: 0 }), { unit: "–",
        hint: "The paper uses 0.1. Smaller is more private and noisier." }),
      field("run-epsilon-day", "ε per 24 h (daily target)", numberInput("run-epsilon-day", 5.81,
        { min: 0, disabled: true }), { unit: "–",
        hint: "Daily target only; with δ below. 5.81 at δ = 1e-6 is what the paper's ε = 0.1 per " +
          "step certifies over 144 ten-minute steps." }),
      field("run-sensitivity", "Sensitivity ΔQ", numberInput("run-sensitivity", 3, { min: 0 }),
        { unit: "kW", hint: "The most one household can change the aggregate PV in one step." }),
      field("run-delta", "δ", numberInput("run-delta", "1e-6", { min: 0, disabled: true }),
        { unit: "–", hint: "Per step for the Gaussian mechanism; per 24 h for a daily target (at most 1e-3)." }),
      el("div", { class: "field seed-field" },
        el("label", { class: "check" }, seeded,
          " Reproducible noise from a seed: ", el("strong", { class: "warn-text" }, "NOT private")),
        el("label", { for: "run-seed", class: "sr-only" }, "Seed"), seedInput,
        el("p", { class: "hint" }, "For research and tests only: numpy draws the noise from the ",
          "seed, so anyone with the seed can remove it. Without a seed OpenDP's vetted sampler ",
          "is used."),
        el("p", { class: "field-error", id: "run-seed-error", hidden: true })),
      el("div", { class: "field" },
        el("label", { for: "run-sweep" }, "Also launch for these ε (epsilon sweep)"),
        el("input", { type: "text", id: "run-sweep", placeholder: "e.g. 0.05, 0.2, 0.5, 1",
          autocomplete: "off" }),
        el("p", { class: "hint" }, "Optional, comma-separated: one more run per value, for ",
          el("a", { href: "/compare" }, "Compare"), "."),
        el("p", { class: "field-error", id: "run-sweep-error", hidden: true }))),
    el("fieldset", {}, el("legend", {}, "Controller"),
      field("run-controller", "Controller", controller),
      field("run-forecast", "Forecasts the controller plans on", forecast, {
        hint: "Realistic forecasters see only the past; 'perfect' shows what an oracle would do." }),
      el("div", { class: "field checkbox" }, voi,
        el("label", { for: "run-voi" }, " Also measure the value of information (one more closed loop with perfect forecasts, same noise)"),
        el("p", { class: "field-error", id: "run-voi-error", hidden: true })),
      el("details", { class: "weights" }, el("summary", {}, "Horizon, weights and solver limits"),
        CONTROL_FIELDS.map(([id, name, label, unit, step]) =>
          field(id, label, numberInput(id, defaults[name], { step }), { unit })))),
    el("div", { class: "launch-row" }, launch, launchStatus));

  setChildren(main,
    el("h1", {}, "New run"),
    noInputs ? el("div", { class: "panel warn" },
      el("p", {}, "A run needs a fleet and a profile. Upload them on ",
        el("a", { href: "/fleets" }, "Fleets"), " and ", el("a", { href: "/profiles" }, "Profiles"),
        ", or load the demo (100 buildings, 432 ten-minute steps of measured July data)."),
      demoButton) : null,
    el("div", { class: "run-layout" }, form, live));

  const refreshLive = () => updateLive(live, profiles, accounting);
  const refreshAccounting = debounce(() => updateAccounting(live, profiles, accounting), 250);
  form.addEventListener("input", (event) => {
    if (event.target?.id === "run-seeded") {
      seedInput.disabled = !seeded.checked;
      form.classList.toggle("seeded", seeded.checked);
    }
    if (event.target?.id === "run-mechanism" || event.target?.id === "run-privacy-mode") {
      const daily = privacyMode.value === "daily";
      document.getElementById("run-delta").disabled = mechanism.value !== "gaussian" && !daily;
      document.getElementById("run-epsilon").disabled = daily;
      document.getElementById("run-epsilon-day").disabled = !daily;
      document.getElementById("run-sweep").disabled = daily;
    }
    refreshLive();
    refreshAccounting();
  });
  form.addEventListener("change", () => { refreshLive(); refreshAccounting(); });
  form.addEventListener("submit", (event) => {
    event.preventDefault();
    submit(form, launch, launchStatus);
  });
  // ΔQ is the profile's PV source's (set by an admin): the form starts from it, and a run
  // may add more noise than it calls for, never less (the server refuses a smaller one)
  let sensitivityEdited = false;
  const sensitivityInput = document.getElementById("run-sensitivity");
  sensitivityInput.addEventListener("input", () => { sensitivityEdited = true; });
  const sourceHint = document.getElementById("run-sensitivity-hint");
  const plainHint = sourceHint?.textContent;
  function applySourceSensitivity() {
    const profile = profiles.find((p) => String(p.id) === profileSelect.value);
    const source = sources.find((x) => x.id === profile?.pv_source_id);
    const dq = source?.sensitivity_kw;
    if (dq === null || dq === undefined) {
      if (sourceHint) sourceHint.textContent = plainHint;
      return;
    }
    if (!sensitivityEdited) sensitivityInput.value = String(dq);
    if (sourceHint) {
      sourceHint.textContent = `PV source “${source.name}” has ΔQ ${fmt(dq, 4)} kW: a run ` +
        "may use more, never less.";
    }
  }
  profileSelect.addEventListener("change", applySourceSensitivity);
  applySourceSensitivity();
  if (search.get("from")) await fillFromRun(search.get("from"), form, FIELD_INPUT, profiles);
  refreshLive();
  updateAccounting(live, profiles, accounting);
  return undefined;

  async function loadDemo() {
    demoButton.disabled = true;
    demoButton.textContent = "Loading the demo…";
    try {
      const demo = await api("/api/demo", { method: "POST" });
      navigate(`/new-run?fleet=${demo.fleet.id}&profile=${demo.profile.id}`);
    } catch (err) {
      demoButton.disabled = false;
      demoButton.textContent = "Load the demo fleet and profile";
      setChildren(launchStatus, el("p", { class: "error-detail" }, err.message));
    }
  }
}

function settings(profiles) {
  const profile = profiles.find((p) => String(p.id) === document.getElementById("run-profile")?.value);
  const steps = readNumber("run-steps");
  return {
    profile,
    steps: profile ? (steps === undefined ? profile.steps : steps) : steps,
    tStepH: profile?.t_step_h,
    mechanism: document.getElementById("run-mechanism").value,
    daily: document.getElementById("run-privacy-mode").value === "daily",
    epsilonDay: readNumber("run-epsilon-day"),
    epsilon: readNumber("run-epsilon"),
    sensitivity: readNumber("run-sensitivity"),
    delta: readNumber("run-delta"),
    seeded: document.getElementById("run-seeded").checked,
    seed: readNumber("run-seed"),
  };
}

/** The ledger of the settings `s` for the preview: the server's accounting `a`, or
 * `placeholder` figures while it is asked ("…") or when nothing is asked ("–"). */
function previewLedger(s, a, { valid, placeholder }) {
  return ledgerTable(a, { laplace: s.mechanism === "laplace", cellIds: "ledger", placeholder,
    stepEpsilon: valid && !s.daily ? s.epsilon : undefined, delta: s.delta,
    caption: valid ? `Privacy guarantee over ${plural(Math.round(s.steps), "step")} of ` +
      `${fmt(s.tStepH * 60, 1)} min` : "Privacy guarantee" });
}

function updateLive(live, profiles, accounting) {
  if (!live.isConnected) return;
  // The table is drawn anew: an accounting answer still on its way is for the old one (the
  // debounced updateAccounting that follows every redraw asks again when the settings are valid).
  accounting.drop();
  const s = settings(profiles);
  const stepsProblem = stepsError(s);
  const valid = privacyGiven(s) && s.sensitivity > 0 && s.profile && !stepsProblem;
  const laplace = s.mechanism === "laplace";
  // Every figure of the table comes from the server's accountant (updateAccounting):
  // "…" until its answer for these settings is in, "–" where there is none to ask for.
  const pending = valid ? "…" : "–";
  setChildren(live,
    el("h2", { id: "privacy-live-h" }, "What this run will release"),
    s.seeded ? el("p", { class: "badge-line" }, el("span", { class: "badge badge-danger" },
      "NOT private"), " seeded numpy noise: reproducible, for research and tests only") :
      el("p", { class: "badge-line" }, el("span", { class: "badge badge-queued", id: "protection-badge" },
        valid ? "checking ε…" : "not checked: see below"), " noise from OpenDP's vetted sampler"),
    el("p", { id: "protection-live", class: "hint" }),
    el("p", { class: "scale" }, "Noise scale ",
      s.daily ? el("span", {}, laplace ? "b" : "σ", " calibrated to the daily target = ",
        el("strong", { id: "scale-b" }, pending))
      : laplace ? el("span", {}, "b = ΔQ / ε = ", fmt(s.sensitivity, 4), " kW / ", fmt(s.epsilon, 4),
        " = ", el("strong", { id: "scale-b" }, pending))
        : el("span", {}, "σ = ", el("strong", { id: "scale-b" }, pending), " (from the server's accountant)")),
    !valid ? el("p", { class: "field-error", id: "privacy-live-error" }, stepsProblem ||
      (s.daily ? "Enter a daily ε > 0 and δ > 0" : "Enter ε > 0") +
      ", a sensitivity > 0 and choose a profile to see the guarantee.") : null,
    el("div", { id: "target-live" }),
    el("div", { id: "ledger-live" }, previewLedger(s, null, { valid, placeholder: pending })),
    el("div", { id: "guarantee-live" }),
    el("p", { class: "hint" }, "The guarantee covers the released reference and what is ",
      "computed from it alone. What the grid sees differs from the sampled noise by the ",
      "tracking error; the run page reports that difference."),
    el("p", { id: "release-live", class: "hint" }, valid ? "Checking what publishing this run would spend…" : ""));
  live.dataset.valid = valid ? "1" : "0";
}

async function updateAccounting(live, profiles, accounting) {
  if (!live.isConnected) return;  // the view was left before the debounce fired
  const s = settings(profiles);
  if (!(privacyGiven(s) && s.sensitivity > 0 && s.profile && !stepsError(s))) {
    accounting.drop();  // an answer still on its way is for settings no longer shown
    clearPreviewMarks();  // the preview says what is wrong now
    return;
  }
  const privacy = s.daily
    ? { mechanism: s.mechanism, epsilon_per_day: s.epsilonDay, delta: s.delta, sensitivity_kw: s.sensitivity }
    : { mechanism: s.mechanism, epsilon: s.epsilon, sensitivity_kw: s.sensitivity };
  if (s.mechanism === "gaussian" && !s.daily) privacy.delta = s.delta;
  if (s.seeded && Number.isInteger(s.seed)) privacy.seed = s.seed;
  try {
    const out = await api("/api/privacy/accounting", { method: "POST", signal: accounting(),
      json: { privacy, steps: Math.round(s.steps), t_step_h: s.tStepH, profile_id: s.profile.id } });
    const release = live.querySelector("#release-live");
    if (release && out.release) {
      release.textContent = `If published: ${spendWords(out.release)}` +
        (out.release.releasable || !out.release.reason ? "" : ` (${out.release.reason})`);
      release.className = out.release.releasable ? "hint" : "warn-box";
    }
    clearPreviewMarks({ accepted: true });
    showAccounting(live, out, s);
    showProtection(live, out);
    live.dataset.accounting = "ready";
  } catch (err) {
    if (isAborted(err)) return;
    setChildren(live.querySelector("#ledger-live"), previewLedger(s, null, { valid: true, placeholder: "–" }));
    live.querySelector("#scale-b").textContent = "–";
    // The server refuses these settings: the preview says so (nothing is "checking" any
    // more, nothing would be published) and, when the server names the field, the reason
    // is said once, at that field, as the launch would say it.
    const badgeNode = live.querySelector("#protection-badge");
    if (badgeNode) { badgeNode.textContent = "refused"; badgeNode.className = "badge badge-danger"; }
    const release = live.querySelector("#release-live");
    if (release) { release.textContent = ""; release.className = "hint"; }
    const input = err instanceof ApiError && err.field ? FIELD_INPUT[err.field] : null;
    const note = live.querySelector(".accounting-error") ||
      live.appendChild(el("p", { class: "error-detail accounting-error", id: "accounting-error" }));
    if (input && document.getElementById(`${input}-error`)) {
      markField(input, err.body?.detail || err.message, { focus: false, fromPreview: true });
      const word = err.field.split(".").pop().replace(/_kw$/, "").replaceAll("_", " ");
      note.textContent = `Not checked: the server refuses this ${word} (see the marked field).`;
    } else {
      note.textContent = err.message;
    }
  }
}

/** The inputs whose values the preview's accounting request sends (and so checks). */
const PREVIEW_INPUTS = ["run-profile", "run-steps", "run-mechanism", "run-epsilon",
  "run-epsilon-day", "run-sensitivity", "run-delta"];

/** The settings state a privacy level: a per-step ε, or a daily ε with its δ. */
function privacyGiven(s) {
  return s.daily ? s.epsilonDay > 0 && s.delta > 0 : s.epsilon > 0;
}

/** Take back the field marks the preview made; once the server has `accepted` the
 * preview's settings, also a launch's marks on the fields the preview sent. */
function clearPreviewMarks({ accepted = false } = {}) {
  const marks = [...document.querySelectorAll(".field-error[data-from-preview]")];
  if (accepted) {
    for (const id of PREVIEW_INPUTS) {
      const node = document.getElementById(`${id}-error`);
      if (node && !node.hidden && !marks.includes(node)) marks.push(node);
    }
  }
  for (const node of marks) {
    clearMark(node);
    document.getElementById(node.id.replace(/-error$/, ""))?.removeAttribute("aria-invalid");
  }
}

/** Empty and hide one field's error note. */
function clearMark(node) {
  node.hidden = true;
  node.textContent = "";
  node.removeAttribute("data-from-preview");
}

/** The server's accounting in the table: every ε, the noise scale, and how each was composed. */
function showAccounting(live, out, s) {
  const a = out.accounting;
  setChildren(live.querySelector("#ledger-live"), previewLedger(s, a, { valid: true }));
  live.querySelector("#scale-b").textContent = `${fmt(out.scale_kw, 4)} kW`;
  setChildren(live.querySelector("#target-live"), targetWords(a, out.scale_kw), publicWords(a));
  setChildren(live.querySelector("#guarantee-live"), guaranteeTable(a, { id: "guarantee-live-table" }));
}

/** The steps the server accepts: a whole number in [2, the profile's steps]; else the reason. */
function stepsError(s) {
  if (!s.profile) return null;
  const n = s.steps;
  if (Number.isInteger(n) && n >= 2 && n <= s.profile.steps) return null;
  return `Steps to run must be a whole number in [2, ${s.profile.steps}] (the profile's steps).`;
}

/** The badge and words of what this ε protects, as the server's accountant says. */
function showProtection(live, out) {
  const badgeNode = live.querySelector("#protection-badge");
  const note = live.querySelector("#protection-live");
  const level = out.accounting.protection;
  if (badgeNode) {
    const [text, kind] = out.seeded ? ["NOT private", "danger"] : level === "none"
      ? ["no meaningful protection", "danger"] : level === "weak" ? ["weak protection", "warn"]
        : ["private", "ok"];
    badgeNode.textContent = text;
    badgeNode.className = `badge badge-${kind}`;
  }
  if (note) {
    note.textContent = out.accounting.protection_note || "";
    note.className = level === "private" ? "hint" : "warn-box";
  }
}

function clearFieldErrors(form) {
  for (const node of form.querySelectorAll(".field-error")) clearMark(node);
  for (const node of form.querySelectorAll("[aria-invalid]")) node.removeAttribute("aria-invalid");
}

function markField(inputId, message, { focus = true, fromPreview = false } = {}) {
  const input = document.getElementById(inputId);
  const note = document.getElementById(`${inputId}-error`);
  if (input) {
    input.setAttribute("aria-invalid", "true");
    input.closest("details")?.setAttribute("open", "");
    if (focus) input.focus();
  }
  if (note) {
    note.textContent = message;
    note.hidden = false;
    if (fromPreview) note.dataset.fromPreview = "1";
    else note.removeAttribute("data-from-preview");
  }
}

function sweepValues(epsilon) {
  const raw = document.getElementById("run-sweep").value.trim();
  if (!raw) return [];
  const values = raw.split(/[,;\s]+/).filter(Boolean).map(Number);
  const bad = values.find((v) => !(Number.isFinite(v) && v > 0));
  if (bad !== undefined) throw new Error("every ε of the sweep must be a number > 0");
  return [...new Set(values)].filter((v) => v !== epsilon);
}

function runBody() {
  const body = {
    fleet_id: Number(document.getElementById("run-fleet").value),
    profile_id: Number(document.getElementById("run-profile").value),
    privacy: {
      mechanism: document.getElementById("run-mechanism").value,
      sensitivity_kw: readNumber("run-sensitivity"),
    },
    control: {
      // settings of a cloned run the form has no field for (e.g. robust_margin), kept as they were
      ...JSON.parse(document.getElementById("new-run-form").dataset.carry || "{}"),
      controller: document.getElementById("run-controller").value,
      forecast: document.getElementById("run-forecast").value,
      value_of_information: document.getElementById("run-voi").checked,
    },
  };
  const steps = readNumber("run-steps");
  if (steps !== undefined) body.steps = steps;
  const daily = document.getElementById("run-privacy-mode").value === "daily";
  if (daily) {
    body.privacy.epsilon_per_day = readNumber("run-epsilon-day");
    body.privacy.delta = readNumber("run-delta");
  } else {
    body.privacy.epsilon = readNumber("run-epsilon");
    if (body.privacy.mechanism === "gaussian") body.privacy.delta = readNumber("run-delta");
  }
  if (document.getElementById("run-seeded").checked) body.privacy.seed = readNumber("run-seed");
  for (const [id, name] of CONTROL_FIELDS) {
    const value = readNumber(id);
    if (value !== undefined) body.control[name] = value;
  }
  return body;
}

async function submit(form, launch, status) {
  clearFieldErrors(form);
  setChildren(status);
  if (!document.getElementById("run-fleet").value || !document.getElementById("run-profile").value) {
    setChildren(status, el("p", { class: "error-detail" },
      "Choose a fleet and a profile first (upload them on Fleets and Profiles)."));
    return;
  }
  const body = runBody();
  for (const [key, value] of Object.entries({ ...body.privacy, ...body.control, steps: body.steps })) {
    if (typeof value === "number" && Number.isNaN(value)) {
      const fieldName = key in body.privacy ? `privacy.${key}` : key === "steps" ? "steps" : `control.${key}`;
      markField(FIELD_INPUT[fieldName], "must be a number");
      return;
    }
  }
  let sweep;
  try {
    sweep = body.privacy.epsilon === undefined ? [] : sweepValues(body.privacy.epsilon);
  } catch (err) {
    markField("run-sweep", err.message);
    return;
  }
  launch.disabled = true;
  setChildren(status, el("p", {}, "Queueing…"));
  try {
    const run = await api("/api/runs", { method: "POST", json: body });
    const extra = [];
    for (const epsilon of sweep) {
      extra.push(await api("/api/runs", { method: "POST",
        json: { ...body, privacy: { ...body.privacy, epsilon } } }));
    }
    navigate(extra.length ? "/runs" : `/runs/${run.id}`);
  } catch (err) {
    launch.disabled = false;
    const input = err instanceof ApiError && err.field ? FIELD_INPUT[err.field] : null;
    // said once: at the field when the server names one, else beside the button
    if (input) {
      markField(input, err.body?.detail || err.message);
      setChildren(status, el("p", { class: "error-detail", id: "launch-error" },
        "Not launched: see the marked field."));
    } else {
      setChildren(status, el("p", { class: "error-detail", id: "launch-error" }, err.message));
    }
  }
}
