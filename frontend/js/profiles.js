// Profiles: upload, list, download, delete, and a chart of PV, outdoor temperature and
// irradiance.

import { api } from "./api.js";
import { purgeCharts, renderProfile } from "./charts.js";
import { showError } from "./notice.js";
import { showLedger, sourcePicker } from "./releases.js";
import { uploadPanel } from "./upload.js";
import { confirmButton, el, fmt, fmtDate, fmtOffset, setChildren } from "./util.js";

export async function render(main, { search }) {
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
    try {
      const body = await api(`/api/profiles/${id}/figure`);
      await renderProfile(chart, body.figure);
      await showLedger(id, ledger, ledgerWords);
      chartSection.scrollIntoView({ block: "nearest" });
    } catch (err) {
      setChildren(chart, el("p", { class: "error-detail" }, err.message));
    }
  }

  async function refresh() {
    try {
      const profiles = await api("/api/profiles");
      renderList(profiles);
      return profiles;
    } catch (err) {
      setChildren(list, el("p", { class: "error-detail" }, err.message));
      return [];
    }
  }

  function renderList(profiles) {
    if (!profiles.length) {
      setChildren(list, el("p", { class: "hint" }, "No profiles yet: upload one above."));
      return;
    }
    setChildren(list, el("div", { class: "table-scroll" }, el("table", { class: "data" },
      el("thead", {}, el("tr", {},
        ["id", "name", "steps", "step [min]", "start", "end", "site offset", "PV peak [kW]", "clipped", "actions"]
          .map((h) => el("th", { scope: "col" }, h)))),
      el("tbody", {}, profiles.map((p) => el("tr", { dataset: { id: p.id } },
        el("td", {}, p.id),
        el("th", { scope: "row" }, p.name),
        el("td", { class: "num" }, p.steps),
        el("td", { class: "num" }, fmt(p.step_minutes, 1)),
        el("td", {}, fmtDate(p.start, { site: "own" })),
        el("td", {}, fmtDate(p.end, { site: "own" })),
        el("td", { class: "site-offset", title: "the UTC offset of the profile's first timestamp" },
          p.utc_offset_minutes === null || p.utc_offset_minutes === undefined ? "–" : fmtOffset(p.utc_offset_minutes)),
        el("td", { class: "num" }, fmt(p.pv_peak_kw, 2)),
        el("td", { class: "num", title: "negative pv_kw cells clipped to 0" }, p.negative_pv_clipped),
        el("td", {}, el("div", { class: "actions" },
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
          }, { "aria-label": `Delete profile ${p.name}` })))))))));
  }

  const profiles = await refresh();
  const wanted = Number(search.get("chart"));
  if (wanted) await showChart(wanted);
  else if (profiles.length) await showChart(profiles[0].id);
}
