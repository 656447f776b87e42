// Live sessions (docs/live.md). /live: the organisation's sessions and a form that creates
// one (fleet, PV source, daily ε target, mode, step, clock speed). /live/{id}: one session
// as it runs: now and the next step, tracking so far against the released reference, the
// units fresh / stale / offline, deadline misses and fallbacks, the budget left in this
// 24 h, alarms, the command log; start a scheduled one now, stop it, switch shadow /
// dispatch. Polls while shown.

import { api } from "./api.js";
import { purgeCharts, renderFigure } from "./charts.js";
import { showError } from "./notice.js";
import { navigate } from "./router.js";
import { badge, confirmButton, el, fmt, fmtDate, fmtUnit, plural, setChildren } from "./util.js";

const POLL_MS = 2000;
const ACTIVE = new Set(["scheduled", "running"]);
const COMMANDS_SHOWN = 60;
const STATUS_KIND = { scheduled: "queued", running: "running", stopped: "cancelled",
  budget_exhausted: "warn", failed: "failed" };

export async function render(main, { params }) {
  if (params[0] !== undefined) return renderSession(main, Number(params[0]));
  return renderList(main);
}

function statusBadge(status) {
  return badge(String(status).replace("_", " "), STATUS_KIND[status] || status);
}

function clockWords(s) {
  return s.speed ? `simulated, ${fmt(s.speed, 2)}× the wall clock` : "the wall clock";
}

// --- the list and the create form ----------------------------------------------------

function field(id, label, input, hint) {
  return el("div", { class: "field" }, el("label", { for: id }, label), input,
    hint ? el("p", { class: "hint", id: `${id}-hint` }, hint) : null);
}

function createForm(fleets, sources, onCreated) {
  const fleet = el("select", { id: "live-fleet", name: "fleet_id", required: true },
    fleets.map((f) => el("option", { value: f.id }, `${f.name} (id ${f.id}, ${plural(f.n_buildings ?? f.buildings ?? 0, "building")})`)));
  const source = el("select", { id: "live-source", name: "pv_source_id", required: true },
    sources.map((s) => el("option", { value: s.id }, `${s.name} (ΔQ ${fmtUnit(s.sensitivity_kw, "kW")})`)));
  const epsilon = el("input", { id: "live-epsilon", type: "number", name: "epsilon_per_day",
    min: "0.01", step: "any", value: "10", required: true });
  const delta = el("input", { id: "live-delta", type: "number", name: "delta", min: "0",
    max: "0.001", step: "any", value: "0.00001", required: true });
  const mode = el("select", { id: "live-mode", name: "mode" },
    el("option", { value: "shadow" }, "shadow: decide and record, send no command"),
    el("option", { value: "dispatch" }, "dispatch: send the commands"));
  const step = el("input", { id: "live-step", type: "number", name: "step_minutes", min: "1",
    max: "60", step: "1", value: "10", required: true });
  const speed = el("input", { id: "live-speed", type: "number", name: "speed", min: "1",
    step: "any", placeholder: "wall clock" });
  const error = el("p", { class: "error-detail", id: "live-create-error", role: "alert", hidden: true });
  const submit = el("button", { type: "submit", class: "primary", id: "live-create" }, "Create session");
  const form = el("form", { id: "live-create-form", class: "panel run-form live-form",
    "aria-labelledby": "live-create-title" },
  el("h2", { id: "live-create-title" }, "New live session"),
  el("div", { class: "live-fields" },
    field("live-fleet", "Fleet", fleet),
    field("live-source", "PV source", source),
    field("live-epsilon", "Daily ε target", epsilon, "per any 24 hours (docs/privacy.md)"),
    field("live-delta", "δ of the daily target", delta),
    field("live-mode", "Mode", mode),
    field("live-step", "Step [min]", step, "1 to 60, divides a day"),
    field("live-speed", "Clock speed", speed, "empty: the wall clock; 60: a day in 24 min")),
  error, el("div", { class: "row" }, submit));
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    error.hidden = true;
    const body = {
      fleet_id: Number(fleet.value), pv_source_id: Number(source.value),
      privacy: { epsilon_per_day: Number(epsilon.value), delta: Number(delta.value) },
      mode: mode.value, step_minutes: Number(step.value),
    };
    if (speed.value !== "") body.clock = { speed: Number(speed.value) };
    submit.disabled = true;
    try {
      const made = await api("/api/live", { method: "POST", json: body });
      onCreated(made);
    } catch (err) {
      error.textContent = err.message;
      error.hidden = false;
    } finally {
      submit.disabled = false;
    }
  });
  return form;
}

function sessionsTable(sessions) {
  if (!sessions.length) return el("p", { class: "hint", id: "live-none" }, "No live session yet.");
  return el("div", { class: "table-scroll" }, el("table", { class: "data runs live-list", id: "live-table" },
    el("thead", {}, el("tr", {}, ["Session", "Fleet", "Status", "Mode", "Step", "Start", "Clock"]
      .map((h) => el("th", { scope: "col" }, h)))),
    el("tbody", {}, sessions.map((s) => el("tr", { dataset: { session: s.id } },
      el("td", { "data-label": "Session" }, el("a", { href: `/live/${s.id}` }, `#${s.id}`)),
      el("td", { "data-label": "Fleet" }, s.fleet_name ?? `fleet ${s.fleet_id}`),
      el("td", { "data-label": "Status" }, statusBadge(s.status)),
      el("td", { "data-label": "Mode" }, s.mode),
      el("td", { "data-label": "Step" }, `${s.step_minutes} min × ${s.steps}`),
      el("td", { "data-label": "Start" }, fmtDate(s.start_at)),
      el("td", { "data-label": "Clock" }, clockWords(s)))))));
}

async function renderList(main) {
  const [fleets, sources, sessions] = await Promise.all([
    api("/api/fleets").catch(() => []), api("/api/pv-sources").catch(() => []), api("/api/live")]);
  const list = el("div", { id: "live-sessions" }, sessionsTable(sessions));
  const form = fleets.length && sources.length
    ? createForm(fleets, sources, (made) => navigate(`/live/${made.id}`))
    : el("p", { class: "hint" }, "A live session needs a fleet and a PV source: upload a fleet first.");
  setChildren(main, el("div", { class: "title-row" }, el("h1", {}, "Live sessions")),
    el("p", { class: "lede" }, "A live session operates a fleet step by step: it reads the fleet's " +
      "and the PV meter's telemetry, releases the private reference of the step that ended and " +
      "decides the next one within its deadline (docs/live.md)."),
    list, form);
  let timer = null;
  let stopped = false;
  const refresh = async () => {
    try {
      const now = await api("/api/live");
      if (!stopped) setChildren(list, sessionsTable(now));
    } catch { /* the next poll tries again */ }
    if (!stopped) timer = setTimeout(refresh, POLL_MS * 3);
  };
  timer = setTimeout(refresh, POLL_MS * 3);
  return () => { stopped = true; clearTimeout(timer); };
}

// --- one session ------------------------------------------------------------------------

function kpi(id, label, value, detail) {
  return el("div", { class: "kpi", id },
    el("div", { class: "kpi-label" }, label),
    el("div", { class: "kpi-value" }, value),
    detail ? el("div", { class: "kpi-detail" }, detail) : null);
}

function trackingFigure(steps) {
  const decided = steps.filter((s) => s.status === "decided");
  // step k's reference is released by step k+1, once the meter reported step k
  const released = steps.filter((s) => s.reference_kw !== null && s.reference_kw !== undefined);
  const stepTrace = (x, y, name, color, dash) => ({ x, y, name, type: "scatter", mode: "lines",
    line: { shape: "hv", color, width: 2, dash } });
  return {
    data: [
      stepTrace(released.map((s) => s.valid_from), released.map((s) => s.reference_kw),
        "released reference", "#d9822b"),
      stepTrace(decided.map((s) => s.valid_from), decided.map((s) => s.fleet_power_kw),
        "fleet power (decided)", "#0b5cad"),
    ],
    layout: {
      title: { text: "Tracking so far" }, height: 320, margin: { l: 56, r: 16, b: 48, t: 40 },
      xaxis: { title: { text: "session time (UTC)" } }, yaxis: { title: { text: "kW" } },
      legend: { orientation: "h", y: -0.25 },
    },
  };
}

function unitsWords(status) {
  if (status.units_fresh === null || status.units_fresh === undefined) return "no step decided yet";
  return `${fmt(status.units_fresh, 0)} fresh · ${fmt(status.units_stale ?? 0, 0)} stale · ` +
    `${fmt(status.units_offline ?? 0, 0)} offline`;
}

function stepCounts(steps, controller) {
  const decided = steps.filter((s) => s.status === "decided");
  return {
    decided: decided.length,
    missed: steps.filter((s) => s.status === "missed").length,
    deadlineMisses: decided.filter((s) => s.deadline_met === false).length,
    // decided by another path than the session's controller (the shifted plan, greedy)
    fallbacks: decided.filter((s) => s.decided_by && s.decided_by !== controller).length,
    byPath: decided.reduce((acc, s) => ({ ...acc, [s.decided_by ?? "?"]: (acc[s.decided_by ?? "?"] ?? 0) + 1 }), {}),
  };
}

function alarmsList(alarms) {
  if (!alarms?.length) return el("p", { class: "hint", id: "live-no-alarms" }, "No alarm.");
  return el("ul", { class: "alarms", id: "live-alarms-list" }, alarms.map((a) =>
    el("li", { class: "alarm", dataset: { kind: a.kind ?? "" } },
      el("strong", {}, String(a.kind ?? "alarm").replaceAll("_", " ")), ` at step ${a.k ?? "–"}`,
      alarmWords(a), el("span", { class: "hint" }, ` (${fmtDate(a.raised_at, { seconds: true })})`))));
}

function alarmWords(a) {
  const d = a.detail || {};
  if (a.kind === "unit_offline") {
    const ids = (d.building_ids || []).slice(0, 5).join(", ");
    return `: ${plural(d.count ?? 0, "unit")} (${ids}${(d.count ?? 0) > 5 ? ", …" : ""})`;
  }
  if (a.kind === "deadline_missed") return `: ${fmt(d.used_s, 2)} s of ${fmt(d.deadline_s, 2)} s, decided by ${d.decided_by}`;
  if (typeof d.detail === "string") return `: ${d.detail}`;
  return a.building_id ? `: ${a.building_id}` : "";
}

function commandsTable(commands) {
  if (!commands.length) {
    return el("p", { class: "hint", id: "live-no-commands" }, "No command sent yet (a session in shadow mode sends none).");
  }
  const shown = commands.slice(-COMMANDS_SHOWN).reverse();
  return el("div", { class: "table-scroll" }, el("table", { class: "data live-commands", id: "live-commands-table" },
    el("caption", { class: "hint" }, `The last ${plural(shown.length, "command")} of ${fmt(commands.length, 0)}, newest first`),
    el("thead", {}, el("tr", {}, ["Step", "Building", "State", "Valid from", "Valid until"]
      .map((h) => el("th", { scope: "col" }, h)))),
    el("tbody", {}, shown.map((c) => el("tr", {},
      el("td", { class: "num" }, c.k ?? c.step ?? "–"),
      el("td", {}, c.building_id),
      el("td", {}, c.hvac_on ? "ON" : "OFF"),
      el("td", {}, fmtDate(c.valid_from, { seconds: true })),
      el("td", {}, fmtDate(c.valid_until, { seconds: true })))))));
}

function controls(session, reload) {
  const active = ACTIVE.has(session.status);
  const other = session.mode === "dispatch" ? "shadow" : "dispatch";
  const modeButton = el("button", { type: "button", id: "live-mode-switch", disabled: !active,
    onclick: async () => {
      modeButton.disabled = true;
      try {
        await api(`/api/live/${session.id}`, { method: "PATCH", json: { mode: other } });
        await reload();
      } catch (err) { showError(err); } finally { modeButton.disabled = false; }
    } }, other === "dispatch" ? "Dispatch: send commands" : "Shadow: stop sending commands");
  const stop = confirmButton("Stop session", "Really stop?", async () => {
    try {
      await api(`/api/live/${session.id}`, { method: "PATCH", json: { stop: true } });
      await reload();
    } catch (err) { showError(err); }
  }, { id: "live-stop", disabled: !active });
  return el("div", { class: "actions live-actions" }, modeButton, stop);
}

// A scheduled session (the wall clock, t_0 still ahead) can start now: t_0 moves to the
// step under way when its cut-off is still ahead, else to the next boundary, and the noise
// is drawn again over the new calendar (PATCH {start: true}; docs/live.md). Starting spends
// nothing by itself, so it asks nothing; the hint says what it does.
function startControl(session, reload) {
  if (session.status !== "scheduled") return null;
  const hint = el("p", { class: "hint", id: "live-start-hint" },
    `Starts now instead of ${fmtDate(session.start_at)}: step 0 becomes the step under way ` +
    "(the next one if its cut-off has passed). Nothing is spent by starting; the noise is drawn again for the new times.");
  const button = el("button", { type: "button", class: "primary", id: "live-start",
    "aria-describedby": "live-start-hint",
    onclick: async () => {
      button.disabled = true;
      try {
        await api(`/api/live/${session.id}`, { method: "PATCH", json: { start: true } });
        await reload();
      } catch (err) { showError(err); button.disabled = false; }
    } }, "Start now");
  return el("section", { class: "panel live-start", "aria-label": "Start" }, button, hint);
}

async function renderSession(main, id) {
  let session = await api(`/api/live/${id}`);
  const head = el("div", { class: "title-row", id: "live-head" });
  const now = el("section", { class: "panel", id: "live-now", "aria-labelledby": "live-now-title" });
  const kpis = el("div", { class: "kpis", id: "live-kpis" });
  const chart = el("div", { id: "chart-live-tracking", class: "chart-box", dataset: { export: `live_${id}_tracking` } },
    el("p", { class: "hint" }, "Drawn once a step has been decided."));
  const alarms = el("section", { class: "panel", id: "live-alarms", "aria-labelledby": "live-alarms-title" });
  const log = el("section", { class: "panel", id: "live-commands", "aria-labelledby": "live-commands-title" });
  const updated = el("p", { class: "hint updated", id: "live-updated", "aria-live": "off" });
  const startBox = el("div", { id: "live-start-box" });
  setChildren(main, head, startBox, now, kpis,
    el("section", { class: "panel", id: "live-tracking", "aria-labelledby": "live-tracking-title" },
      el("h2", { id: "live-tracking-title" }, "Tracking"), chart),
    alarms, log, updated);
  let commands = [];
  let since = 0;
  let drawnSteps = -1;
  let stopped = false;
  let timer = null;

  async function load() {
    session = await api(`/api/live/${id}`);
    const [status, steps] = await Promise.all([
      api(`/api/live/${id}/status`), api(`/api/live/${id}/steps`)]);
    for (;;) {
      const page = await api(`/api/live/${id}/commands?since=${since}`);
      commands = commands.concat(page.commands ?? []);
      const next = Number(page.next_since ?? since);
      if (!(page.commands ?? []).length || next === since) break;
      since = next;
    }
    if (stopped) return;
    draw(status, steps);
  }

  function draw(status, steps) {
    setChildren(head,
      el("h1", {}, `Live session #${session.id}`, statusBadge(session.status), badge(session.mode, session.mode === "dispatch" ? "ok" : "queued")),
      controls(session, load));
    setChildren(startBox, startControl(session, load));
    const stepMs = session.step_minutes * 60_000;
    const start = Date.parse(session.start_at);
    const current = Math.floor((Date.parse(status.now) - start) / stepMs);
    const next = status.next_step;
    setChildren(now,
      el("h2", { id: "live-now-title" }, "Now"),
      el("dl", { class: "live-facts" },
        el("dt", {}, "Session time"), el("dd", { id: "live-clock" }, fmtDate(status.now, { seconds: true }), ` (${clockWords(session)})`),
        el("dt", {}, "Current step"), el("dd", { id: "live-step-now" },
          current < 0 ? "not started" : current >= session.steps ? "all steps over"
            : `${fmt(current, 0)} of ${fmt(session.steps, 0)} (steps 0 to ${fmt(session.steps - 1, 0)})`),
        el("dt", {}, "Next step to decide"), el("dd", { id: "live-step-next" },
          next === null || next === undefined ? "none"
            : `${fmt(next, 0)} from ${fmtDate(new Date(start + next * stepMs).toISOString(), { seconds: true })}, ` +
              `cut-off ${fmtDate(status.next_cutoff, { seconds: true })}`),
        el("dt", {}, "Fleet"), el("dd", {}, `${session.fleet_name ?? ""} (${plural(session.n_buildings ?? 0, "building")}), step ${session.step_minutes} min`),
        el("dt", {}, "Meter"), el("dd", { id: "live-meter" }, status.meter_silent ? "silent: nothing released for the last step" : "reporting")));
    const counts = stepCounts(steps, session.control?.controller);
    const paths = Object.entries(counts.byPath).map(([k, v]) => `${k} ${v}`).join(", ") || "none yet";
    setChildren(kpis,
      kpi("live-kpi-units", "Units", unitsWords(status), "fresh: a reading within the last step; stale: planned at its thermostat's state; offline: excluded"),
      kpi("live-kpi-steps", "Steps decided", fmt(counts.decided, 0), `paths: ${paths}; missed ${fmt(counts.missed, 0)}`),
      kpi("live-kpi-deadline", "Deadline misses and fallbacks", `${fmt(counts.deadlineMisses, 0)} · ${fmt(counts.fallbacks, 0)}`,
        "steps whose MIQP missed the deadline · steps decided by the shifted plan or greedy"),
      kpi("live-kpi-budget", "Budget left in this 24 h", budgetWords(status), "ε of the organisation's daily budget"));
    if (steps.length !== drawnSteps && steps.some((s) => s.status === "decided")) {
      drawnSteps = steps.length;
      renderFigure(chart, trackingFigure(steps), "Tracking so far: the released reference and the decided fleet power in kW over session time")
        .catch((err) => setChildren(chart, el("p", { class: "error-detail" }, err.message)));
    }
    setChildren(alarms, el("h2", { id: "live-alarms-title" }, "Alarms"), alarmsList(status.alarms));
    setChildren(log, el("h2", { id: "live-commands-title" }, "Command log"), commandsTable(commands));
    updated.textContent = `Updated ${new Date().toLocaleTimeString()}`;
    main.dataset.state = "ready";
  }

  function budgetWords(status) {
    const left = status.epsilon_left_24h;
    return left === undefined || left === null ? "no budget set" : `ε ${fmt(left, 3)}`;
  }

  async function tick() {
    try {
      await load();
    } catch (err) {
      updated.textContent = `Not updated: ${err.message}`;
    }
    if (!stopped && ACTIVE.has(session.status)) timer = setTimeout(tick, POLL_MS);
  }
  await tick();
  return () => { stopped = true; clearTimeout(timer); purgeCharts(main); };
}
