// Releases: publish a run's reference behind a public link within the organisation's
// privacy budget (the spend preview first, the link shown once), this run's releases
// with revoke, the realised-noise audit of a release, a profile's ledger chart and the
// organisation's budget (admins set it).

import { api, currentSession } from "./api.js";
import { renderFigure } from "./charts.js";
import { showError } from "./notice.js";
import { badge, confirmButton, el, fmt, fmtDate, plural, setChildren } from "./util.js";

/** The sentence of what a release would spend and leave (a preview's answer). */
export function spendWords(preview) {
  const s = preview.spend;
  const b = preview.budget || {};
  if (!s) return preview.reason || "";
  const w = b.worst_window || {};
  const per = s.mechanism === "gaussian"
    ? `ε ${fmt(s.epsilon_per_step, 4)} per step (ρ ${fmt(s.rho_per_step, 6)} zCDP converted at δ ${fmt(s.delta_per_step, 10)})`
    : `ε ${fmt(s.epsilon_per_step, 4)} per step`;
  const spend = `A release spends ${per} on ${plural(s.steps, "step")}: at most ` +
    `ε ${fmt(s.epsilon_per_day, 4)} in any 24 hours.`;
  if (b.epsilon_per_day_cap === null || b.epsilon_per_day_cap === undefined) {
    return `${spend} No budget is set, so nothing can be released.`;
  }
  return `${spend} In its fullest 24-hour window (from ${fmtDate(w.window_start)}) ` +
    `ε ${fmt(w.epsilon_spent, 4)} of the budget ${fmt(b.epsilon_per_day_cap, 4)} is spent; ` +
    (w.fits ? `after this release ${remains(w.epsilon_remaining_after, "would remain")}.`
      : `${w.epsilon_remaining === 0 ? "nothing remains" : `only ${remains(w.epsilon_remaining)}`}, so this release does not fit.`);
}

/** What remains of the budget, in words: the API sends 0 (never dust, never negative) when
 * nothing remains. */
function remains(epsilon, verb = "remains") {
  return epsilon === 0 ? `nothing ${verb}` : `${fmt(epsilon, 4)} ${verb}`;
}

function releaseRow(r, refresh, auditBox) {
  return el("tr", { dataset: { release: r.id } },
    el("td", {}, r.id),
    el("td", {}, fmtDate(r.created_at)),
    el("td", {}, r.created_by),
    el("td", { class: "num" }, fmt(r.epsilon_per_step, 4)),
    el("td", { class: "num" }, fmt(r.epsilon_per_day_spent, 4)),
    el("td", {}, r.active ? badge("public", "ok") : badge(`revoked ${fmtDate(r.revoked_at)}`, "cancelled")),
    el("td", {}, el("div", { class: "actions" },
      el("button", { type: "button", "data-audit": r.id,
        onclick: () => showAudit(r.id, auditBox) }, "Noise audit"),
      r.active ? confirmButton("Revoke", "Really revoke? (ε stays spent)", async () => {
        try {
          await api(`/api/releases/${r.id}`, { method: "DELETE" });
        } catch (err) {
          showError(err);
        }
        await refresh();
      }, { "data-revoke-release": r.id }) : null)));
}

/** The realised-noise audit of release `id`, drawn into `box` (private). */
export async function showAudit(id, box) {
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
      "Sampled noise and realised noise in kW over time, and the departure between them");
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
    "Publish the reference");
  const wrap = el("div", { class: "publish-wrap" },
    el("p", { class: "hint" }, "Publishing puts this run's released reference (timestamps and ",
      "reference_kw only: no PV, noise, fleet power or buildings) on a public page that ",
      "anyone with its link can open, without signing in. It spends privacy budget on the ",
      "profile's data, and revoking the link later does not give it back."),
    preview, el("div", { class: "actions" }, button), shown, list, auditBox);

  async function loadPreview() {
    try {
      const p = await api(`/api/runs/${run.id}/releases/preview`);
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
      if (!releases.length) {
        setChildren(list, el("p", { class: "hint" }, "Not published yet."));
      } else {
        setChildren(list, el("div", { class: "table-scroll" }, el("table", { class: "data", id: "release-table" },
          el("caption", {}, "Releases of this run"),
          el("thead", {}, el("tr", {}, ["id", "released", "by", "ε per step", "ε per day", "link", ""]
            .map((h) => el("th", { scope: "col" }, h)))),
          el("tbody", {}, releases.map((r) => releaseRow(r, refresh, auditBox))))));
      }
    } catch (err) {
      setChildren(list, el("p", { class: "error-detail" }, err.message));
    }
    await loadPreview();
  }

  button.addEventListener("click", async () => {
    button.disabled = true;
    try {
      const made = await api(`/api/runs/${run.id}/releases`, { method: "POST" });
      const link = el("a", { href: made.url, id: "release-url", target: "_blank",
        rel: "noopener noreferrer" }, made.url);
      setChildren(shown, el("p", { class: "notice-inline" },
        "Published. The public link (copy it now: it is shown once, only its hash is kept): "),
      el("p", {}, link),
      el("p", { class: "hint" }, `This release spent ε ${fmt(made.epsilon_per_day_spent, 4)} ` +
        "in its 24 hours; " + (made.budget.epsilon_remaining_after === null ? ""
        : `${remains(made.budget.epsilon_remaining_after)} in the fullest window.`)));
    } catch (err) {
      showError(err);
    }
    await refresh();
  });

  refresh();
  return wrap;
}

/** The ledger chart of profile `id` into `node` (ε per 24-hour window against the cap). */
export async function showLedger(id, node, words) {
  try {
    const ledger = await api(`/api/profiles/${id}/ledger`);
    const b = ledger.budget;
    words.textContent = b.set
      ? `${plural(ledger.releases.length, "release")} of this data; the fullest 24-hour window ` +
        `holds ε ${fmt(ledger.epsilon_max_window, 4)} of the budget ${fmt(b.epsilon_per_day, 4)} ` +
        `(${remains(ledger.epsilon_remaining_min)} there).`
      : `${plural(ledger.releases.length, "release")} of this data. No budget is set: nothing ` +
        "can be released until an admin sets one.";
    node.dataset.export = `profile_${id}_ledger`;
    await renderFigure(node, ledger.figure,
      "Privacy ledger: epsilon spent per 24-hour window against the budget, one mark per release");
    node.dataset.releases = String(ledger.releases.length);
  } catch (err) {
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
          ? `Budget: ε ${fmt(b.epsilon_per_day, 4)} per any 24-hour window of one profile's data ` +
            `(Gaussian releases converted at δ ${fmt(b.delta, 10)}).`
          : "No budget is set: nothing can be released."),
        el("p", { class: "hint", id: "budget-explanation" }, b.explanation),
        b.ledgers.length ? el("ul", { id: "budget-ledgers" }, b.ledgers.map((l) => el("li", {},
          `Data ${l.data_fingerprint.slice(0, 12)}… (profile ${l.profile_ids.join(", ") || "deleted"}): ` +
          `${plural(l.releases, "release")}, fullest 24-hour window ε ${fmt(l.epsilon_max_window, 4)}`)))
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
