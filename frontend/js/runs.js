// Runs: every run with live progress (step k of K, elapsed, estimated remaining),
// status and cancel; polls GET /api/runs while shown.

import { api } from "./api.js";
import { showError } from "./notice.js";
import { ACTIVE, progressBar } from "./progress.js";
import { badge, confirmButton, el, fmt, fmtDate, setChildren } from "./util.js";

const POLL_ACTIVE_MS = 1000;
const POLL_IDLE_MS = 5000;

export async function render(main) {
  const table = el("div", { id: "runs-table" }, el("p", { class: "hint" }, "Loading runs…"));
  const updated = el("p", { class: "hint updated", "aria-live": "off" });
  setChildren(main,
    el("div", { class: "title-row" }, el("h1", {}, "Runs"),
      el("a", { href: "/new-run", class: "button primary" }, "New run")),
    table, updated);
  let timer = null;
  let stopped = false;

  async function poll() {
    let runs = null;
    try {
      runs = await api("/api/runs?limit=200");
      renderTable(runs);
      updated.textContent = `Updated ${fmtDate(new Date(), { seconds: true })}.`;
    } catch (err) {
      updated.textContent = `Could not refresh: ${err.message}`;
    }
    if (stopped) return;
    const active = runs?.some((r) => ACTIVE.has(r.status));
    timer = setTimeout(poll, active ? POLL_ACTIVE_MS : POLL_IDLE_MS);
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
      setChildren(table, el("p", { class: "hint" }, "No runs yet. ",
        el("a", { href: "/new-run" }, "Start one"), "."));
      return;
    }
    if (!tbody || !table.contains(tbody)) {
      tbody = el("tbody", {});
      rows.clear();
      setChildren(table, el("div", { class: "table-scroll" }, el("table", { class: "data runs" },
        el("thead", {}, el("tr", {},
          ["run", "fleet · profile", "privacy", "controller", "status", "progress", "created", "actions"]
            .map((h) => el("th", { scope: "col" }, h)))),
        tbody)));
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

  function row(run) {
    const p = run.privacy;
    const actions = [el("a", { href: `/runs/${run.id}`, class: "button",
      dataset: { focusKey: `open-${run.id}` } }, "Open")];
    if (ACTIVE.has(run.status) && !run.cancel_requested) {
      actions.push(el("button", { type: "button", class: "danger", dataset: { focusKey: `cancel-${run.id}` },
        "aria-label": `Cancel run ${run.id}`, onclick: async (event) => {
          event.target.disabled = true;
          try {
            await api(`/api/runs/${run.id}/cancel`, { method: "POST" });
          } catch (err) {
            showError(err);
          }
          clearTimeout(timer);
          poll();
        } }, "Cancel"));
    } else if (!ACTIVE.has(run.status)) {
      actions.push(confirmButton("Delete", "Confirm delete", async () => {
        try {
          await api(`/api/runs/${run.id}`, { method: "DELETE" });
        } catch (err) {
          showError(err);
        }
        clearTimeout(timer);
        poll();
      }, { "aria-label": `Delete run ${run.id}` }));
    }
    return el("tr", { dataset: { run: run.id, status: run.status } },
      el("th", { scope: "row" }, el("a", { href: `/runs/${run.id}` }, `#${run.id}`)),
      el("td", {}, `${run.fleet_name} · ${run.profile_name}`,
        el("div", { class: "hint" }, `${run.n_buildings} buildings`)),
      el("td", {}, `${p.mechanism} ε = ${fmt(p.epsilon, 4)}`,
        el("div", { class: "hint" }, `b = ${fmt(p.scale_kw, 3)} kW`),
        p.seeded ? badge("NOT private", "danger")
          : run.accounting?.protection === "none" ? badge("no meaningful protection", "danger")
            : run.accounting?.protection === "weak" ? badge("weak protection", "warn") : null),
      el("td", {}, run.control.controller),
      el("td", {}, badge(run.cancel_requested && run.status === "running" ? "cancelling" : run.status),
        run.error ? el("div", { class: "hint error-detail" }, run.error.detail) : null),
      el("td", { class: "progress-cell" }, progressBar(run)),
      el("td", {}, fmtDate(run.created_at)),
      el("td", {}, el("div", { class: "actions" }, actions)));
  }

  await poll();
  return () => { stopped = true; clearTimeout(timer); };
}
