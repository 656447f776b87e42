// Audit log (/audit, admins only): the organisation's entries newest first (time, actor,
// action, target, detail, client address), filtered by action and by actor, paged by the
// server (GET /api/audit, its total in X-Total-Count). The filters live in the address
// (/audit?action=sign_in&actor=op%40&offset=20), so a view can be shared.

import { api, currentSession, query } from "./api.js";
import { adminsOnly } from "./users.js";
import { debounce, el, fmt, fmtDate, setChildren } from "./util.js";

export const PAGE_SIZE = 25;

/** The actions the log records (dpflex.services.audit.ACTIONS; a test keeps them equal). */
export const ACTIONS = [
  "sign_in", "sign_in_failed", "sign_in_link", "sign_out", "password_changed",
  "key_created", "key_revoked", "user_created", "user_role_changed", "user_deleted",
  "upload", "run", "cancel", "delete", "demo_loaded", "release", "release_revoked",
  "budget_changed", "pv_source_created", "pv_source_changed",
  "live_session_created", "live_session_changed", "live_session_deleted",
];

/** An entry's detail as "key: value; key: value". */
function detailText(detail) {
  if (!detail || typeof detail !== "object") return "";
  return Object.entries(detail).map(([k, v]) =>
    `${k}: ${v !== null && typeof v === "object" ? JSON.stringify(v) : v}`).join("; ");
}

export async function render(main, { search }) {
  const session = await currentSession();
  const state = {
    action: ACTIONS.includes(search.get("action")) ? search.get("action") : "",
    actor: (search.get("actor") || "").slice(0, 400),
    offset: Math.max(0, Number(search.get("offset")) || 0),
    limit: Math.min(1000, Math.max(1, Number(search.get("limit")) || PAGE_SIZE)),
  };
  const action = el("select", { id: "audit-action", name: "action" },
    el("option", { value: "" }, "any"), ACTIONS.map((a) => el("option", { value: a }, a)));
  action.value = state.action;
  const actor = el("input", { type: "search", id: "audit-actor", name: "actor", maxlength: "400",
    placeholder: "e-mail or key id", value: state.actor });
  const filters = el("form", { id: "audit-filters", class: "filters", role: "search",
    "aria-label": "Filter the audit log" },
  el("div", { class: "filter" }, el("label", { for: "audit-action" }, "Action"), action),
  el("div", { class: "filter" }, el("label", { for: "audit-actor" }, "Actor contains"), actor));
  const pagerBox = el("div", { id: "audit-pager", class: "pager" });
  const table = el("div", { id: "audit-table" }, el("p", { class: "hint" }, "Loading the audit log…"));

  function params() {
    const p = { limit: state.limit, offset: state.offset };
    if (state.action) p.action = state.action;
    if (state.actor.trim()) p.actor = state.actor.trim();
    return p;
  }

  let latest = 0;  // a newer filter wins over an older answer still on its way

  async function load() {
    const mine = ++latest;
    const p = params();
    const shown = { ...p };
    if (shown.limit === PAGE_SIZE) delete shown.limit;
    if (!shown.offset) delete shown.offset;
    history.replaceState({}, "", `/audit${query(shown)}`);
    let total = 0;
    const entries = await api(`/api/audit${query(p)}`, {
      onHeaders: (h) => { total = Number(h.get("x-total-count")); } });
    if (mine !== latest) return;
    if (!entries.length && total > 0 && state.offset > 0) {  // past the end: go back one page
      state.offset = Math.max(0, Math.floor((total - 1) / state.limit) * state.limit);
      await load();
      return;
    }
    renderPager(total, entries.length);
    renderTable(entries);
    table.dataset.shown = query(p);  // what the rows answer (tests wait for it)
  }

  async function reload() {
    try {
      await load();
    } catch (err) {
      setChildren(table, el("p", { class: "error-detail" }, err.message));
    }
  }

  function renderPager(total, shown) {
    const first = total ? state.offset + 1 : 0;
    setChildren(pagerBox,
      el("button", { type: "button", class: "pager-prev", disabled: state.offset <= 0,
        onclick: () => { state.offset = Math.max(0, state.offset - state.limit); reload(); } }, "← Newer"),
      el("span", { class: "pager-text", id: "audit-count", role: "status" },
        total ? `entries ${fmt(first, 0)}–${fmt(state.offset + shown, 0)} of ${fmt(total, 0)}, newest first`
          : "no entry matches"),
      el("button", { type: "button", class: "pager-next", disabled: state.offset + shown >= total,
        onclick: () => { state.offset += state.limit; reload(); } }, "Older →"));
  }

  function renderTable(entries) {
    if (!entries.length) {
      setChildren(table, el("p", { class: "hint" }, state.action || state.actor.trim()
        ? "No entry matches these filters." : "The audit log is empty."));
      return;
    }
    setChildren(table, el("div", { class: "table-scroll" }, el("table", { class: "data audit" },
      el("thead", {}, el("tr", {}, ["time", "actor", "action", "target", "detail", "from"]
        .map((h) => el("th", { scope: "col" }, h)))),
      el("tbody", {}, entries.map((e) => el("tr", { dataset: { entry: e.id, action: e.action } },
        el("td", { class: "when" }, fmtDate(e.created_at, { seconds: true })),
        el("td", { class: "actor" }, e.actor),
        el("td", { class: "action" }, e.action),
        el("td", { class: "target" }, e.target || ""),
        el("td", { class: "detail" }, detailText(e.detail)),
        el("td", { class: "from" }, e.client_addr || "")))))));
  }

  try {  // the first page, or the API's 403 said as "admins only"
    await load();
  } catch (err) {
    if (err.status === 403) { adminsOnly(main, "Audit log", session, "The audit log and users"); return; }
    throw err;
  }
  action.addEventListener("change", () => { state.action = action.value; state.offset = 0; reload(); });
  const typed = debounce(() => { state.actor = actor.value; state.offset = 0; reload(); }, 300);
  actor.addEventListener("input", typed);
  filters.addEventListener("submit", (event) => { event.preventDefault(); typed(); });
  setChildren(main,
    el("h1", {}, "Audit log"),
    el("p", { class: "lede" }, `Who did what in ${session.organisation.name}, and when: sign-ins `,
      "(failed ones too), keys, users, uploads, runs, cancels, deletes, releases, the budget. ",
      "Times in UTC."),
    filters, pagerBox, table);
  main.dataset.state = "ready";
}
