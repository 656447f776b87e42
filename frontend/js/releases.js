// Releases: publish a run's reference behind a public link within the organisation's
// privacy budget (the spend preview first, the link shown once), this run's releases
// with revoke, the realised-noise audit of a release, the ledger chart of a profile's PV
// source, the organisation's budget and its PV sources (admins set them), and the source
// picker of the profile upload.

import { api, currentSession, isAborted } from "./api.js";
import { renderFigure } from "./charts.js";
import { showError } from "./notice.js";
import { dataTable } from "./table.js";
import { badge, confirmButton, el, fmt, fmtDate, plural, setChildren } from "./util.js";

/** The sentence of what a release would spend and leave (a preview's answer). */
export function spendWords(preview) {
  const s = preview.spend;
  const b = preview.budget || {};
  if (!s) return preview.reason || "";
  const w = b.worst_window;
  const per = `ε ${fmt(s.epsilon_per_step, 4)} per step (noise scale ${fmt(s.noise_scale_kw, 4)} kW ` +
    `against the sensitivity ${fmt(s.sensitivity_kw, 4)} kW of PV source “${s.pv_source}”)`;
  const day = `at most ε ${fmt(s.epsilon_per_day_pld, 4)} in any 24 hours (PLD at δ ${fmt(s.delta, 3)}; ` +
    `${fmt(s.epsilon_per_day_basic, 4)} by basic composition)`;
  if (!s.new_instants) return `${s.message || "This release spends nothing."}`;
  const spend = `A release spends ${per} on ${plural(s.new_instants, "instant")}: ${day}.`;
  if (b.epsilon_per_day_cap === null || b.epsilon_per_day_cap === undefined) {
    return `${spend} No budget is set, so nothing can be released.`;
  }
  if (!w) return spend;
  return `${spend} With the source's earlier releases its fullest 24-hour window (from ` +
    `${fmtDate(w.window_start)}) holds ε ${fmt(w.epsilon_spent, 4)} of the budget ` +
    `${fmt(b.epsilon_per_day_cap, 4)}; ` +
    (w.fits ? `after this release ε ${fmt(w.epsilon_after, 4)} (basic ${fmt(w.epsilon_basic_after, 4)}), ` +
      `${remains(w.epsilon_remaining_after, "would remain")}.`
      : `${w.epsilon_remaining === 0 ? "nothing remains" : `only ${remains(w.epsilon_remaining)}`}, so this release does not fit.`);
}

const PUBLISH_LABEL = "Publish the reference";
const CONFIRM_MS = 8000;

/** The label of an armed Publish button: what this release spends, said once more. */
function confirmWords(preview) {
  const s = preview?.spend;
  if (!s) return "Confirm: publish";
  if (!s.new_instants) return "Confirm: publish a new link (same draw, spends nothing)";
  return `Confirm: publish, spending up to ε ${fmt(s.epsilon_per_day_pld, 4)} per 24 hours ` +
    `of PV source “${s.pv_source}” (not refundable)`;
}

/** What remains of the budget, in words: the API sends 0 (never dust, never negative) when
 * nothing remains. */
function remains(epsilon, verb = "remains") {
  return epsilon === 0 ? `nothing ${verb}` : `${fmt(epsilon, 4)} ${verb}`;
}

/** The columns of a run's releases (revoking one calls `refresh`; its audit opens in `auditBox`). */
function releaseColumns(refresh, auditBox, site) {
  return [
    { head: "id", cell: (r) => r.id },
    { head: "released", cell: (r) => fmtDate(r.created_at) },
    { head: "by", cell: (r) => r.created_by },
    { head: "PV source", cell: (r) => r.pv_source },
    { head: "ε per step", num: true, cell: (r) => fmt(r.epsilon_per_step, 4) },
    { head: "ε per day", num: true,
      cell: (r) => (r.new_instants ? fmt(r.epsilon_per_day_spent, 4) : "0 (same draw)") },
    { head: "link", cell: (r) => (r.active ? badge("public", "ok")
      : badge(`revoked ${fmtDate(r.revoked_at)}`, "cancelled")) },
    { head: "", cell: (r) => el("div", { class: "actions" },
      el("button", { type: "button", "data-audit": r.id,
        onclick: () => showAudit(r.id, auditBox, site) }, "Noise audit"),
      r.active ? confirmButton("Revoke", "Really revoke? (ε stays spent)", async () => {
        try {
          await api(`/api/releases/${r.id}`, { method: "DELETE" });
        } catch (err) {
          showError(err);
        }
        await refresh();
      }, { "data-revoke-release": r.id }) : null) },
  ];
}

/** The realised-noise audit of release `id`, drawn into `box` (private); `site` is the
 * site's UTC offset [min] for its time axis. */
export async function showAudit(id, box, site = null) {
  box.hidden = false;
  const chart = el("div", { id: "release-audit-chart", class: "chart-box" });
  chart.dataset.export = `release_${id}_audit`;
  setChildren(box, el("h3", {}, `Realised-noise audit of release ${id} (private)`),
    el("p", { class: "hint" }, "Loading…"), chart);
  try {
    const audit = await api(`/api/releases/${id}/audit`);
    const f = audit.figures;
    setChildren(box, el("h3", {}, `Realised-noise audit of release ${id} (private)`),
      el("p", { class: "scope", id: "release-audit-scope" }, audit.scope),
      el("p", { id: "release-audit-figures" },
        `rms sampled noise ${fmt(f.rms_sampled_noise_kw, 3)} kW, rms realised noise ` +
        `${fmt(f.rms_realised_noise_kw, 3)} kW, rms departure ${fmt(f.rms_departure_kw, 3)} kW ` +
        `(mean ${fmt(f.mean_departure_kw, 3)} kW, largest ${fmt(f.max_abs_departure_kw, 3)} kW), ` +
        `correlation ${fmt(f.correlation, 3)}, over ${plural(f.steps, "step")}.`), chart);
    await renderFigure(chart, audit.figure,
      "Sampled noise and realised noise in kW over time, and the departure between them", { site });
  } catch (err) {
    setChildren(box, el("p", { class: "error-detail" }, err.message));
  }
}

/** The run page's Publish section: spend preview, Publish button, link shown once, the
 * run's releases with revoke and audit. */
export function publishSection(run) {
  const preview = el("div", { id: "release-preview", "aria-live": "polite" },
    el("p", { class: "hint" }, "Checking what a release would spend…"));
  const shown = el("div", { id: "release-link", "aria-live": "polite" });
  const list = el("div", { id: "release-list" });
  const auditBox = el("div", { id: "release-audit", class: "panel", hidden: true });
  const button = el("button", { type: "button", id: "publish-run", class: "primary", disabled: true },
    PUBLISH_LABEL);
  const already = el("p", { class: "hint", id: "release-already", hidden: true });
  let lastPreview = null;
  const wrap = el("div", { class: "publish-wrap" },
    el("p", { class: "hint" }, "Publishing puts this run's released reference (timestamps and ",
      "reference_kw only: no PV, noise, fleet power or buildings) on a public page that ",
      "anyone with its link can open, without signing in. It spends privacy budget on each ",
      "instant it covers, on the ledger of the profile's PV source (publishing this run ",
      "again spends nothing more), and revoking the link later does not give it back."),
    preview, already, el("div", { class: "actions" }, button), shown, list, auditBox);

  async function loadPreview() {
    try {
      const p = await api(`/api/runs/${run.id}/releases/preview`);
      lastPreview = p;
      setChildren(preview,
        el("p", { id: "release-spend" }, spendWords(p)),
        p.releasable ? null : el("p", { class: "warn-box", id: "release-blocked" }, p.reason),
        p.budget && !p.budget.set ? el("p", { class: "hint" }, "An admin sets the budget on the ",
          el("a", { href: "/account#budget" }, "Account page"), ".") : null);
      const session = await currentSession().catch(() => null);
      const mayPublish = !session || session.scope !== "read";
      button.disabled = !p.releasable || !mayPublish;
      if (!mayPublish) {
        preview.append(el("p", { class: "hint", id: "release-role" },
          "Publishing needs the operator or admin role."));
      }
      preview.dataset.state = "ready";
    } catch (err) {
      setChildren(preview, el("p", { class: "error-detail" }, err.message));
    }
  }

  async function refresh() {
    try {
      const releases = await api(`/api/releases?run_id=${run.id}`);
      const live = releases.filter((r) => r.active);
      already.hidden = !live.length;
      already.textContent = live.length
        ? `Already published: ${live.map((r) => `release ${r.id} (since ${fmtDate(r.created_at)})`)
          .join(", ")}, listed below. Its link was shown once, when it was made; publishing ` +
          "again makes another link to the same draw and spends nothing."
        : "";
      if (!releases.length) {
        setChildren(list, el("p", { class: "hint" }, "Not published yet."));
      } else {
        setChildren(list, dataTable(releases, releaseColumns(refresh, auditBox, run.site_utc_offset_minutes), {
          id: "release-table", caption: "Releases of this run",
          row: (r) => ({ dataset: { release: r.id } }) }));
      }
    } catch (err) {
      setChildren(list, el("p", { class: "error-detail" }, err.message));
    }
    await loadPreview();
  }

  // A release asks once, naming what it spends; the second click within CONFIRM_MS
  // publishes. Publishing again is a new link to the same draw and spends nothing.
  let armed = false;
  let disarmTimer = null;
  const disarm = () => {
    armed = false;
    clearTimeout(disarmTimer);
    button.textContent = PUBLISH_LABEL;
    button.classList.remove("armed");
  };
  button.addEventListener("click", async () => {
    if (!armed) {
      armed = true;
      button.textContent = confirmWords(lastPreview);
      button.classList.add("armed");
      disarmTimer = setTimeout(disarm, CONFIRM_MS);
      return;
    }
    disarm();
    button.disabled = true;
    try {
      const made = await api(`/api/runs/${run.id}/releases`, { method: "POST" });
      const link = el("a", { href: made.url, id: "release-url", target: "_blank",
        rel: "noopener noreferrer" }, made.url);
      setChildren(shown, el("p", { class: "notice-inline" },
        "Published. The public link (copy it now: it is shown once, only its hash is kept): "),
      el("p", {}, link),
      el("p", { class: "hint", id: "release-spent" }, made.new_instants
        ? `This release spent ε ${fmt(made.epsilon_per_day_spent, 4)} in its 24 hours; ` +
          `${remains(made.budget.epsilon_remaining_after)} in the fullest window.`
        : made.spend.message));
    } catch (err) {
      showError(err);
    }
    await refresh();
  });

  refresh();
  return wrap;
}

/** The ledger chart of profile `id`'s PV source into `node` (ε per 24-hour window
 * against the cap); `site` is the profile's UTC offset [min] for its time axis. */
export async function showLedger(id, node, words, signal = null, site = null) {
  try {
    const ledger = await api(`/api/profiles/${id}/ledger`, { signal });
    const b = ledger.budget;
    const src = ledger.pv_source;
    const of = `${plural(ledger.releases.length, "release")} on PV source “${src.name}”`;
    const most = ledger.epsilon_max_window;
    words.textContent = src.sensitivity_kw === null
      ? `${of}. Its sensitivity is not set: nothing of it can be released until an admin sets it.`
      : b.set
        ? `${of}; the fullest 24-hour window holds ε ${fmt(most ?? 0, 4)} (PLD; ` +
          `${fmt(ledger.epsilon_basic_max_window ?? 0, 4)} by basic composition) of the budget ` +
          `${fmt(b.epsilon_per_day, 4)} (${remains(ledger.epsilon_remaining_min)} there).`
        : `${of}. No budget is set: nothing can be released until an admin sets one.`;
    node.dataset.export = `profile_${id}_ledger`;
    await renderFigure(node, ledger.figure,
      "Privacy ledger: epsilon spent per 24-hour window against the budget, one mark per release",
      { site });
    node.dataset.releases = String(ledger.releases.length);
  } catch (err) {
    if (isAborted(err)) throw err;  // another profile's ledger is asked for
    setChildren(node, el("p", { class: "error-detail" }, err.message));
  }
}

/** The organisation's privacy budget (admins can set it), with what to choose. */
export function budgetPanel(session) {
  const box = el("div", { id: "budget-panel" }, el("p", { class: "hint" }, "Loading the budget…"));
  const admin = session.user.role === "admin";

  async function load() {
    try {
      const b = await api("/api/organisation/privacy-budget");
      const input = el("input", { type: "number", id: "budget-epsilon", min: "0", step: "any",
        value: b.epsilon_per_day ?? "", placeholder: "not set" });
      const form = el("form", { id: "budget-form", class: "row" },
        el("label", { for: "budget-epsilon" }, "ε per any 24-hour window"), input,
        el("button", { type: "submit", class: "primary" }, "Set budget"));
      form.addEventListener("submit", async (event) => {
        event.preventDefault();
        const value = input.value.trim() === "" ? null : Number(input.value);
        try {
          await api("/api/organisation", { method: "PATCH",
            json: { privacy_budget_epsilon_per_day: value } });
          await load();
        } catch (err) {
          showError(err);
        }
      });
      setChildren(box,
        el("p", { id: "budget-now" }, b.set
          ? `Budget: ε ${fmt(b.epsilon_per_day, 4)} at δ ${fmt(b.delta, 3)} per any 24-hour ` +
            "window of one PV source."
          : "No budget is set: nothing can be released."),
        el("p", { class: "hint", id: "budget-explanation" }, b.explanation),
        b.ledgers.length ? el("ul", { id: "budget-ledgers" }, b.ledgers.map((l) => el("li", {},
          `PV source “${l.pv_source}” (profiles ${l.profile_ids.join(", ") || "deleted"}): ` +
          `${plural(l.releases, "release")}, fullest 24-hour window ε ` +
          `${fmt(l.epsilon_max_window ?? 0, 4)} (basic ${fmt(l.epsilon_basic_max_window ?? 0, 4)})`)))
          : null,
        admin ? form : el("p", { class: "hint" }, "Only an admin can change it."));
      box.dataset.state = "ready";
    } catch (err) {
      setChildren(box, el("p", { class: "error-detail" }, err.message));
    }
  }

  load();
  return box;
}

function sourceLabel(s) {
  const dq = s.sensitivity_kw === null ? "sensitivity not set" : `ΔQ ${fmt(s.sensitivity_kw, 4)} kW`;
  return `${s.name} (${dq}${s.is_default ? ", default" : ""})`;
}

/** The PV source picker of the profile upload: `{ node, fields }` for uploadPanel. */
export function sourcePicker(id) {
  const select = el("select", { id, name: "pv_source_id" });
  const node = el("span", { class: "row-item" }, el("label", { for: id }, "PV source"), select);
  api("/api/pv-sources").then((sources) => {
    setChildren(select, ...sources.map((s) => el("option", { value: String(s.id),
      selected: s.is_default ? "" : null }, sourceLabel(s))));
    select.dataset.state = "ready";
  }).catch((err) => setChildren(select, el("option", { value: "" }, err.message)));
  return { node, fields: () => (select.value ? [["pv_source_id", select.value]] : []) };
}

/** The organisation's PV sources: everyone sees them, an admin declares one and sets its
 * sensitivity ΔQ and location. */
export function sourcesPanel(session) {
  const box = el("div", { id: "sources-panel" }, el("p", { class: "hint" }, "Loading PV sources…"));
  const admin = session.user.role === "admin";

  function numberOrNull(input) {
    return input.value.trim() === "" ? null : Number(input.value);
  }

  function locationFields(prefix, s = {}) {
    const lat = el("input", { type: "number", id: `${prefix}-lat`, step: "any", min: "-90", max: "90",
      value: s.latitude ?? "", placeholder: "latitude °" });
    const lon = el("input", { type: "number", id: `${prefix}-lon`, step: "any", min: "-180", max: "180",
      value: s.longitude ?? "", placeholder: "longitude °" });
    return { lat, lon, nodes: [el("label", { for: `${prefix}-lat` }, "Latitude [°]"), lat,
      el("label", { for: `${prefix}-lon` }, "Longitude [°]"), lon] };
  }

  function sourceRow(s) {
    const dq = el("input", { type: "number", id: `source-${s.id}-dq`, min: "0", step: "any",
      value: s.sensitivity_kw ?? "", placeholder: "not set" });
    const where = locationFields(`source-${s.id}`, s);
    const form = el("form", { class: "row", dataset: { source: s.id } },
      el("label", { for: `source-${s.id}-dq` }, "ΔQ [kW]"), dq, ...where.nodes,
      el("button", { type: "submit" }, "Save"));
    form.addEventListener("submit", async (event) => {
      event.preventDefault();
      try {
        await api(`/api/pv-sources/${s.id}`, { method: "PATCH", json: {
          sensitivity_kw: numberOrNull(dq), latitude: numberOrNull(where.lat),
          longitude: numberOrNull(where.lon) } });
        await load();
      } catch (err) {
        showError(err);
      }
    });
    return el("li", { dataset: { source: s.id } },
      el("p", {}, el("strong", {}, s.name), s.is_default ? " (default)" : "", ": ",
        s.sensitivity_kw === null ? "sensitivity not set, nothing of it can be released"
          : `ΔQ ${fmt(s.sensitivity_kw, 4)} kW`,
        s.latitude === null ? "" : `, at ${fmt(s.latitude, 6)}°, ${fmt(s.longitude, 6)}°`,
        `; ${plural(s.releases, "release")}.`),
      admin ? form : null);
  }

  async function load() {
    try {
      const sources = await api("/api/pv-sources");
      const name = el("input", { type: "text", id: "source-name", maxlength: "200", required: "" });
      const dq = el("input", { type: "number", id: "source-dq", min: "0", step: "any",
        placeholder: "not set" });
      const where = locationFields("source-new");
      const create = el("form", { id: "source-form", class: "row" },
        el("label", { for: "source-name" }, "Name"), name,
        el("label", { for: "source-dq" }, "ΔQ [kW]"), dq, ...where.nodes,
        el("button", { type: "submit", class: "primary" }, "Add PV source"));
      create.addEventListener("submit", async (event) => {
        event.preventDefault();
        try {
          await api("/api/pv-sources", { method: "POST", json: { name: name.value.trim(),
            sensitivity_kw: numberOrNull(dq), latitude: numberOrNull(where.lat),
            longitude: numberOrNull(where.lon) } });
          await load();
        } catch (err) {
          showError(err);
        }
      });
      setChildren(box,
        el("p", { class: "hint" }, "A profile belongs to a PV source (a site, a meter, a ",
          "feeder's households). Its sensitivity ΔQ is the most one household can change the ",
          "source's PV in one step (the largest installation's AC rating, or a cap the data is ",
          "clipped to): every release is accounted against it, whatever its run claimed. ",
          "It can be raised at any time, lowered only while nothing of the source is released."),
        el("ul", { id: "source-list" }, sources.map(sourceRow)),
        admin ? create : el("p", { class: "hint" }, "Only an admin can add or change them."));
      box.dataset.state = "ready";
    } catch (err) {
      setChildren(box, el("p", { class: "error-detail" }, err.message));
    }
  }

  load();
  return box;
}
