// Runs: filter (status, fleet, profile, controller, forecaster), sort (created, duration,
// RMSE), page through them (the server does all three: GET /api/runs), pick runs to
// compare; live progress, status and cancel; polls while shown. The filters live in the
// address (/runs?controller=miqp&sort=rmse&order=asc&offset=20), so a view can be shared.

import { api, isAborted, latestOnly, meta, query } from "./api.js";
import { showError } from "./notice.js";
import { ACTIVE, progressBar } from "./progress.js";
import { navigate } from "./router.js";
import { dataTable, tableRow } from "./table.js";
import { badge, confirmButton, el, fmt, fmtDate, fmtDuration, plural, setChildren } from "./util.js";

const POLL_ACTIVE_MS = 1000;
const POLL_IDLE_MS = 5000;
export const PAGE_SIZE = 20;

const SORTS = [["created", "created"], ["duration", "duration [s]"], ["rmse", "tracking RMSE [kW]"]];
const FILTERS = ["status", "fleet_id", "profile_id", "controller", "forecaster"];

function select(id, label, options, value, anyLabel) {
  const node = el("select", { id, name: id },
    anyLabel ? el("option", { value: "" }, anyLabel) : null,
    options.map(([v, text]) => el("option", { value: v }, text)));
  node.value = value ?? "";
  return el("div", { class: "filter" }, el("label", { for: id }, label), node);
}

export async function render(main, { search, signal }) {
  const state = {
    ...Object.fromEntries(FILTERS.map((f) => [f, search.get(f) || ""])),
    sort: search.get("sort") || "created",
    order: search.get("order") || "desc",
    offset: Math.max(0, Number(search.get("offset")) || 0),
    limit: Math.min(1000, Math.max(1, Number(search.get("limit")) || PAGE_SIZE)),
  };
  const picked = new Set();
  const [fleets, profiles, names] = await Promise.all([
    api("/api/fleets", { signal }).catch(() => []), api("/api/profiles", { signal }).catch(() => []),
    meta()]);
  signal.throwIfAborted();
  const table = el("div", { id: "runs-table" }, el("p", { class: "hint" }, "Loading runs…"));
  const pagerBox = el("div", { id: "runs-pager", class: "pager" });
  const updated = el("p", { class: "hint updated", "aria-live": "off" });
  const compareButton = el("button", { type: "button", id: "compare-picked", class: "primary",
    disabled: true, onclick: () => navigate(`/compare?runs=${[...picked].join(",")}`) },
  "Compare selected");
  const filters = el("form", { id: "runs-filters", class: "filters", role: "search",
    "aria-label": "Filter and sort runs" },
  select("filter-status", "Status", names.run_statuses.map((s) => [s, s]), state.status, "any"),
  select("filter-fleet", "Fleet", fleets.map((f) => [f.id, `${f.name} (id ${f.id})`]), state.fleet_id, "any"),
  select("filter-profile", "Profile", profiles.map((p) => [p.id, `${p.name} (id ${p.id})`]), state.profile_id, "any"),
  select("filter-controller", "Controller", names.controllers.map((c) => [c, c]), state.controller, "any"),
  select("filter-forecaster", "Forecaster", names.forecasters.map((f) => [f, f]), state.forecaster, "any"),
  select("sort-by", "Sort by", SORTS, state.sort),
  select("sort-order", "Order", [["desc", "largest / newest first"], ["asc", "smallest / oldest first"]], state.order));
  const filterIds = { status: "filter-status", fleet_id: "filter-fleet", profile_id: "filter-profile",
    controller: "filter-controller", forecaster: "filter-forecaster" };
  filters.addEventListener("change", () => {
    for (const [key, id] of Object.entries(filterIds)) state[key] = document.getElementById(id).value;
    state.sort = document.getElementById("sort-by").value;
    state.order = document.getElementById("sort-order").value;
    state.offset = 0;
    refreshNow();
  });
  filters.addEventListener("submit", (event) => event.preventDefault());
  setChildren(main,
    el("div", { class: "title-row" }, el("h1", {}, "Runs"),
      el("div", { class: "actions" }, compareButton,
        el("a", { href: "/new-run", class: "button primary" }, "New run"))),
    filters, pagerBox, table, updated);
  let timer = null;

  function params() {
    const p = { limit: state.limit, offset: state.offset, sort: state.sort, order: state.order };
    for (const f of FILTERS) if (state[f]) p[f] = state[f];
    return p;
  }

  function remember() {  // the view's address follows the filters (no new history entry)
    const p = params();
    if (p.limit === PAGE_SIZE) delete p.limit;
    if (p.sort === "created") delete p.sort;
    if (p.order === "desc") delete p.order;
    if (!p.offset) delete p.offset;
    const path = location.pathname === "/" && !Object.keys(p).length ? "/" : "/runs";
    history.replaceState({}, "", `${path}${query(p)}`);
  }

  function refreshNow() {
    clearTimeout(timer);
    remember();
    poll();
  }

  // a filter change asks again at once: the request still on its way is aborted
  const ask = latestOnly(signal);

  async function poll() {
    let runs = null;
    let total = null;
    try {
      const asked = query(params());
      runs = await api(`/api/runs${asked}`, { signal: ask(),
        onHeaders: (h) => { total = Number(h.get("x-total-count")); } });
      if (!runs.length && total > 0 && state.offset > 0) {  // the page emptied: go back one
        state.offset = Math.max(0, state.offset - state.limit);
        refreshNow();
        return;
      }
      renderPager(total, runs.length);
      renderTable(runs);
      table.dataset.shown = asked;  // what the rows answer (tests wait for it)
      updated.textContent = `Updated ${fmtDate(new Date(), { seconds: true })}.`;
    } catch (err) {
      if (isAborted(err)) return;
      updated.textContent = `Could not refresh: ${err.message}`;
    }
    if (signal.aborted) return;
    const active = runs?.some((r) => ACTIVE.has(r.status));
    timer = setTimeout(poll, active ? POLL_ACTIVE_MS : POLL_IDLE_MS);
  }

  function renderPager(total, shown) {
    const first = total ? state.offset + 1 : 0;
    setChildren(pagerBox,
      el("button", { type: "button", class: "pager-prev", disabled: state.offset <= 0,
        onclick: () => { state.offset = Math.max(0, state.offset - state.limit); refreshNow(); } }, "← Previous"),
      el("span", { class: "pager-text", id: "runs-count", role: "status" },
        total ? `runs ${fmt(first, 0)}–${fmt(state.offset + shown, 0)} of ${fmt(total, 0)}` : "no runs match"),
      el("button", { type: "button", class: "pager-next", disabled: state.offset + shown >= total,
        onclick: () => { state.offset += state.limit; refreshNow(); } }, "Next →"));
  }

  function updateCompare() {
    compareButton.disabled = picked.size === 0;
    compareButton.textContent = picked.size ? `Compare selected (${picked.size})` : "Compare selected";
  }

  // Rows are kept while nothing they show changes, so a focused or armed button
  // (e.g. "Confirm delete") survives the refresh of the other rows.
  const rows = new Map();
  let tbody = null;

  function signature(run) {
    const active = ACTIVE.has(run.status);
    return JSON.stringify([run.status, run.cancel_requested, run.progress, run.error,
      run.finished_at, active ? Math.floor(Date.now() / 1000) : 0]);
  }

  function renderTable(runs) {
    if (!runs.length) {
      rows.clear();
      tbody = null;
      const filtered = FILTERS.some((f) => state[f]);
      setChildren(table, filtered ? el("p", { class: "hint" }, "No run matches these filters.")
        : el("p", { class: "hint" }, "No runs yet. ", el("a", { href: "/new-run" }, "Start one"), "."));
      return;
    }
    if (!tbody || !table.contains(tbody)) {
      tbody = el("tbody", {});
      rows.clear();
      setChildren(table, dataTable([], columns, { class: "runs", body: tbody }));
    }
    const focused = document.activeElement?.dataset?.focusKey;
    const seen = new Set();
    const nodes = runs.map((run) => {
      seen.add(run.id);
      const sig = signature(run);
      const kept = rows.get(run.id);
      if (kept && kept.sig === sig) return kept.node;
      const node = row(run);
      rows.set(run.id, { sig, node });
      return node;
    });
    for (const id of [...rows.keys()]) if (!seen.has(id)) rows.delete(id);
    nodes.forEach((node, i) => {
      if (tbody.children[i] !== node) tbody.insertBefore(node, tbody.children[i] || null);
    });
    while (tbody.children.length > nodes.length) tbody.lastElementChild.remove();
    if (focused && !document.activeElement?.dataset?.focusKey) {
      table.querySelector(`[data-focus-key="${focused}"]`)?.focus();
    }
  }

  // One Cancel button per active run, moved into each rebuilt row (an active row is rebuilt
  // every second), so its first click ("Confirm cancel") survives the refresh: cancelling
  // asks twice, like Delete and Revoke.
  const cancelButtons = new Map();

  function cancelButton(runId) {
    let button = cancelButtons.get(runId);
    if (!button) {
      button = confirmButton("Cancel", "Confirm cancel", async () => {
        try {
          await api(`/api/runs/${runId}/cancel`, { method: "POST" });
        } catch (err) {
          showError(err);
        }
        refreshNow();
      }, { dataset: { focusKey: `cancel-${runId}` }, "aria-label": `Cancel run ${runId}` });
      cancelButtons.set(runId, button);
    }
    return button;
  }

  function actionsOf(run) {
    const actions = [el("a", { href: `/runs/${run.id}`, class: "button",
      dataset: { focusKey: `open-${run.id}` } }, "Open")];
    if (ACTIVE.has(run.status) && !run.cancel_requested) {
      actions.push(cancelButton(run.id));
    } else {
      cancelButtons.delete(run.id);
    }
    if (!ACTIVE.has(run.status)) {
      actions.push(confirmButton("Delete", "Confirm delete", async () => {
        try {
          await api(`/api/runs/${run.id}`, { method: "DELETE" });
        } catch (err) {
          showError(err);
        }
        picked.delete(run.id);
        updateCompare();
        refreshNow();
      }, { "aria-label": `Delete run ${run.id}` }));
    }
    return el("div", { class: "actions" }, actions);
  }

  function pickOf(run) {
    const comparable = run.status === "succeeded";
    const pick = el("input", { type: "checkbox", class: "pick", "aria-label": `Pick run ${run.id} to compare`,
      disabled: !comparable, title: comparable ? null : "only succeeded runs can be compared",
      dataset: { focusKey: `pick-${run.id}` } });
    pick.checked = picked.has(run.id);
    pick.addEventListener("change", () => {
      if (pick.checked) picked.add(run.id); else picked.delete(run.id);
      updateCompare();
    });
    return el("span", { class: "check" }, pick, el("a", { href: `/runs/${run.id}` }, `#${run.id}`));
  }

  function privacyOf(run) {
    const p = run.privacy;
    return [`${p.mechanism} ε = ${fmt(p.epsilon, 4)}`,
      el("div", { class: "hint" }, `b = ${fmt(p.scale_kw, 3)} kW`),
      p.seeded ? badge("NOT private", "danger")
        : run.accounting?.protection === "none" ? badge("no meaningful protection", "danger")
          : run.accounting?.protection === "weak" ? badge("weak protection", "warn") : null];
  }

  const given = (x) => x !== null && x !== undefined;
  const columns = [
    { head: "run (pick to compare)", rowHeader: true, cell: pickOf },
    { head: "fleet · profile", label: "fleet · profile", cell: (run) => [
      `${run.fleet_name} · ${run.profile_name}`, el("div", { class: "hint" }, plural(run.n_buildings, "building"))] },
    { head: "privacy", label: "privacy", cell: privacyOf },
    { head: "controller · forecaster", label: "controller · forecaster", cell: (run) => [
      run.control.controller, el("div", { class: "hint" }, run.control.forecast ?? "perfect")] },
    { head: "status", label: "status", cell: (run) => [
      badge(run.cancel_requested && run.status === "running" ? "cancelling" : run.status),
      run.error ? el("div", { class: "hint error-detail" }, run.error.detail) : null] },
    { head: "progress", label: "progress", class: "progress-cell", cell: progressBar },
    { head: "created", label: "created",
      cell: (run) => fmtDate(run.created_at, { site: run.site_utc_offset_minutes }) },
    { head: "duration", label: "duration", num: true, class: "duration",
      cell: (run) => (given(run.duration_s) ? fmtDuration(run.duration_s) : "–") },
    { head: "RMSE [kW]", label: "RMSE [kW]", num: true, class: "rmse",
      cell: (run) => (given(run.metrics?.rmse_all_kw) ? fmt(run.metrics.rmse_all_kw, 3) : "–") },
    { head: "actions", class: "row-actions", cell: actionsOf },
  ];

  function row(run) {
    return tableRow(run, columns, { dataset: { run: run.id, status: run.status } });
  }

  remember();
  await poll();
  return () => clearTimeout(timer);
}
