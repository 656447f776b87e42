// Profiles: upload, list, download, delete, and a chart of PV, outdoor temperature and
// irradiance.

import { api, isAborted, latestOnly } from "./api.js";
import { purgeCharts, renderProfile } from "./charts.js";
import { showError } from "./notice.js";
import { showLedger, sourcePicker } from "./releases.js";
import { dataTable } from "./table.js";
import { uploadPanel } from "./upload.js";
import { confirmButton, el, fmt, fmtDate, fmtOffset, setChildren } from "./util.js";

export async function render(main, { search, signal }) {
  // the chart of the profile picked last, the list after the last change: a request that
  // a newer one replaces is aborted, so a slow earlier answer never draws over a later one
  const askChart = latestOnly(signal);
  const askList = latestOnly(signal);
  let known = new Map();  // the profiles listed, by id
  const list = el("div", { id: "profile-list" }, el("p", { class: "hint" }, "Loading profiles…"));
  const chartTitle = el("h2", { id: "profile-chart-h" }, "Profile chart");
  const chart = el("div", { id: "profile-chart", class: "chart-box" });
  const ledgerWords = el("p", { id: "profile-ledger-words", class: "hint" });
  const ledger = el("div", { id: "profile-ledger", class: "chart-box" });
  const chartSection = el("section", { class: "panel", "aria-labelledby": "profile-chart-h", hidden: true },
    chartTitle, chart,
    el("h3", { id: "profile-ledger-h" }, "Privacy budget ledger of this profile's PV source"),
    ledgerWords, ledger);
  const picker = sourcePicker("profile-source");
  setChildren(main,
    el("h1", {}, "Profiles"),
    el("p", { class: "lede" }, "A profile is the aggregate PV and the weather, one row per ",
      "equally spaced step: timestamp (ISO 8601 with UTC offset), pv_kw, temp_outdoor_c, ",
      "ghi_w_m2 and optionally base_load_kw. The step length of a run is the profile's."),
    el("section", { "aria-labelledby": "profile-upload-h" },
      el("h2", { id: "profile-upload-h" }, "Upload a profile"),
      uploadPanel({
        kind: "profile", endpoint: "/api/profiles", templateHref: "/api/templates/profile.csv",
        help: "Negative PV (night-time) is clipped to 0 and counted. The profile joins the PV " +
          "source you pick: every release of its runs spends on that source's privacy ledger.",
        extra: picker,
        onUploaded: async (created) => { await refresh(); await showChart(created.id); },
      })),
    chartSection,
    el("section", { "aria-labelledby": "profile-list-h" },
      el("h2", { id: "profile-list-h" }, "Stored profiles"), list));

  async function showChart(id) {
    chartSection.hidden = false;
    chart.dataset.profile = String(id);
    chart.dataset.export = `profile_${id}`;
    const asked = askChart();
    const site = known.get(id)?.utc_offset_minutes;  // its time axes as the header's switch says
    try {
      const body = await api(`/api/profiles/${id}/figure`, { signal: asked });
      await renderProfile(chart, body.figure, { site });
      await showLedger(id, ledger, ledgerWords, asked, site);
      chartSection.scrollIntoView({ block: "nearest" });
    } catch (err) {
      if (isAborted(err)) return;
      setChildren(chart, el("p", { class: "error-detail" }, err.message));
    }
  }

  async function refresh() {
    try {
      const profiles = await api("/api/profiles", { signal: askList() });
      known = new Map(profiles.map((p) => [p.id, p]));
      renderList(profiles);
      return profiles;
    } catch (err) {
      if (isAborted(err)) return [];
      setChildren(list, el("p", { class: "error-detail" }, err.message));
      return [];
    }
  }

  function renderList(profiles) {
    if (!profiles.length) {
      setChildren(list, el("p", { class: "hint" }, "No profiles yet: upload one above."));
      return;
    }
    setChildren(list, dataTable(profiles, [
      { head: "id", cell: (p) => p.id },
      { head: "name", rowHeader: true, cell: (p) => p.name },
      { head: "steps", num: true, cell: (p) => p.steps },
      { head: "step [min]", num: true, cell: (p) => fmt(p.step_minutes, 1) },
      { head: "start", cell: (p) => fmtDate(p.start, { site: "own" }) },
      { head: "end", cell: (p) => fmtDate(p.end, { site: "own" }) },
      { head: "site offset", class: "site-offset",
        attrs: () => ({ title: "the UTC offset of the profile's first timestamp" }),
        cell: (p) => (p.utc_offset_minutes === null || p.utc_offset_minutes === undefined
          ? "–" : fmtOffset(p.utc_offset_minutes)) },
      { head: "PV peak [kW]", num: true, cell: (p) => fmt(p.pv_peak_kw, 2) },
      { head: "clipped", num: true, attrs: () => ({ title: "negative pv_kw cells clipped to 0" }),
        cell: (p) => p.negative_pv_clipped },
      { head: "actions", cell: (p) => el("div", { class: "actions" },
        el("button", { type: "button", onclick: () => showChart(p.id),
          "aria-label": `Chart of profile ${p.name}` }, "Chart"),
        el("a", { href: `/new-run?profile=${p.id}`, class: "button" }, "Run"),
        el("a", { href: p.links.csv, download: `profile_${p.id}.csv`, class: "button" },
          "Download CSV"),
        confirmButton("Delete", "Confirm delete", async () => {
          try {
            await api(`/api/profiles/${p.id}`, { method: "DELETE" });
            if (chart.dataset.profile === String(p.id)) {
              purgeCharts(chartSection);
              chartSection.hidden = true;
            }
            await refresh();
          } catch (err) {
            showError(err);
          }
        }, { "aria-label": `Delete profile ${p.name}` })) },
    ], { row: (p) => ({ dataset: { id: p.id } }) }));
  }

  const profiles = await refresh();
  const wanted = Number(search.get("chart"));
  if (wanted) await showChart(wanted);
  else if (profiles.length) await showChart(profiles[0].id);
}
