// One run (/runs/{id}): status and live progress while it runs; once it has succeeded,
// KPI cards, tracking, temperatures, noise, privacy ledger, solver telemetry, downloads.

import { guaranteeTable, publicWords, targetWords } from "./guarantee.js";
import { api, isAborted } from "./api.js";
import { purgeCharts, renderForecast, renderNoise, renderSolver, renderTemperatures, renderTracking } from "./charts.js";
import { runAgainLink } from "./clone.js";
import { violationsSection } from "./buildings.js";
import { ledgerTable } from "./ledger.js";
import { liveChart, updateLiveChart } from "./livechart.js";
import { showError } from "./notice.js";
import { ACTIVE, progressBar, timing } from "./progress.js";
import { publishSection } from "./releases.js";
import { badge, confirmButton, el, fmt, fmtDate, fmtDuration, fmtUnit, plural, setChildren, timeZonePreference } from "./util.js";

const POLL_MS = 700;

function kpi(id, label, value, detail) {
  return el("div", { class: "kpi", id },
    el("div", { class: "kpi-label" }, label),
    el("div", { class: "kpi-value" }, value),
    detail ? el("div", { class: "kpi-detail" }, detail) : null);
}

export function kpiCards(run) {
  const m = run.metrics || {};
  const pct = (x) => (x === null || x === undefined ? "–" : `${fmt(100 * x, 1)} %`);
  return el("div", { class: "kpis" },
    kpi("kpi-rmse-all", "Tracking RMSE, all steps", fmtUnit(m.rmse_all_kw, "kW"),
      `mean |error| ${fmtUnit(m.mean_abs_error_kw, "kW")}, max ${fmtUnit(m.max_abs_error_kw, "kW")}`),
    kpi("kpi-rmse-inside", "Tracking RMSE, reference inside envelope",
      m.steps_inside_envelope === 0 ? "no such step" : fmtUnit(m.rmse_inside_envelope_kw, "kW"),
      `${m.steps_inside_envelope ?? "–"} of ${m.steps === undefined ? "–" : plural(m.steps, "step")} inside (${pct(m.fraction_inside_envelope)}); ` +
      `infeasible demand ${fmtUnit(m.infeasible_demand_kwh, "kWh", 1)}`),
    kpi("kpi-comfort", "Comfort violations caused by control",
      fmtUnit(m.control_caused_violation_degh, "°C·h", 3),
      el("span", {}, "= too hot while OFF ",
        el("span", { class: "part", dataset: { part: "cause" } }, fmtUnit(m.above_band_after_off_degh, "°C·h", 3)),
        " + too cold while ON ",
        el("span", { class: "part", dataset: { part: "cause" } }, fmtUnit(m.below_band_after_on_degh, "°C·h", 3)),
        el("br"), "= avoidable at that step ",
        el("span", { class: "part", dataset: { part: "avoidable" } }, fmtUnit(m.avoidable_violation_degh, "°C·h", 3)),
        " + set up by earlier steps (both choices left the band) ",
        el("span", { class: "part", dataset: { part: "avoidable" } }, fmtUnit(m.control_caused_not_avoidable_degh, "°C·h", 3)),
        " + held by a minimum on/off time (the lock wins, comfort is soft) ",
        el("span", { class: "part", dataset: { part: "lock" } }, fmtUnit(m.lock_caused_violation_degh ?? 0, "°C·h", 3)),
        el("br"), "Not caused by control, not counted: too hot while ON (capacity) ",
        fmtUnit(m.above_band_after_on_degh, "°C·h", 3), ", drifting too cold while OFF ",
        fmtUnit(m.below_band_drift_off_degh, "°C·h", 3), ".")),
    kpi("kpi-switches", "Switches", fmt(m.switches_total, 0),
      el("span", {},
        `${fmt(m.switches_per_unit_per_day_mean, 2)} per unit per day on average; the most-switched unit ` +
        `switched ${fmt(m.switches_per_unit_max, 0)} times over the whole run`,
        el("br"), el("span", { class: "part", dataset: { part: "starts" } },
          `Starts per unit per day: mean ${fmt(m.starts_per_unit_per_day_mean, 1)}, ` +
          `max ${fmt(m.starts_per_unit_per_day_max, 1)}`),
        el("br"), el("span", { class: "part", dataset: { part: "spells" } },
          `Spells (complete ones: not the first, begun before the run, nor the last): ` +
          `ON ${spellRange(m.spell_shortest_on_minutes, m.spell_longest_on_minutes)}, ` +
          `OFF ${spellRange(m.spell_shortest_off_minutes, m.spell_longest_off_minutes)}; ` +
          `${fmt(m.spells_shorter_than_minimum, 0)} shorter than the unit's minimum on/off time` +
          compressorWords(m)))),
    kpi("kpi-pv", "PV absorbed by the fleet", fmtUnit(m.pv_absorbed_kwh, "kWh", 1),
      `${pct(m.pv_absorbed_fraction)} of ${fmtUnit(m.pv_energy_kwh, "kWh", 1)} PV; fleet used ` +
      `${fmtUnit(m.energy_kwh, "kWh", 1)}`),
    kpi("kpi-solver", "Whole step time, total", fmtUnit(m.solve_time_total_s, "s", 2),
      `median ${fmtUnit(m.solve_time_median_s, "s", 4)}, p95 ${fmtUnit(m.solve_time_p95_s, "s", 4)}, ` +
      `max ${fmtUnit(m.solve_time_max_s, "s", 3)} per step ` +
      `(${(run.control || {}).controller === "greedy" ? "the greedy controller, no SCIP" : "heuristics and SCIP"}). ` +
      solverLimits(run)),
    kpi("kpi-gap", "Optimality gap per step",
      m.gap_median === null || m.gap_median === undefined ? "no proven bound"
        : `median ${fmt(100 * m.gap_median, 3)} %`,
      m.gap_median === null || m.gap_median === undefined
        ? "The greedy controller proves no bound."
        : `p95 ${fmt(100 * m.gap_p95, 3)} %; absolute: median ${fmt(m.gap_abs_median, 4)}, ` +
          `p95 ${fmt(m.gap_abs_p95, 4)} objective units. ${scipWords(m, run.control || {})}`));
}

/** "10–60 min" for a spell range, "none" when the run has no complete spell. */
function spellRange(shortest, longest) {
  if (shortest === null || shortest === undefined) return "none complete";
  return `${fmt(shortest, 0)}–${fmt(longest, 0)} min`;
}

/** The minimum on/off times the run kept (from its metrics; absent: none). */
function compressorWords(m) {
  if (!m.buildings_with_minimums) return " (no minimum on/off times set).";
  return ` (minimums up to ${fmt(m.min_on_minutes_max, 0)} min ON and ` +
    `${fmt(m.min_off_minutes_max, 0)} min OFF, on ${plural(m.buildings_with_minimums, "building")}).`;
}

/** The run's privacy badge: seeded noise, or what its per-step ε protects (server's words). */
export function privacyBadge(p, a) {
  if (p.seeded) return badge("NOT private", "danger");
  if (a?.protection === "none") return badge("no meaningful protection", "danger");
  if (a?.protection === "weak") return badge("weak protection", "warn");
  return badge("private", "ok");
}

/** The per-step limits of the run's controller, named apart: SCIP's time, the heuristics' work. */
function solverLimits(run) {
  const c = run.control || {};
  if (c.controller !== "miqp") return "The greedy controller has no solver limits.";
  const work = c.step_work_limit === undefined ? "" : `the heuristics by a work budget of ` +
    `${Number(c.step_work_limit).toExponential(0).replace("e+", "e")} sequence evaluations, `;
  const nodes = c.scip_work_limit === undefined ? "" : `its work limit of ${fmt(c.scip_work_limit, 0)} ` +
    "nodes × sequences and ";
  return `Limits per step: ${work}SCIP by ${nodes}its clock cap ${fmtUnit(c.solve_time_limit_s, "s", 3)} ` +
    "(it binds SCIP only, not the whole step).";
}

/** What SCIP did over the run, in plain words. */
function scipWords(m, control) {
  if (m.steps_scip_ran === undefined || m.steps_scip_ran === null) return "";
  const k = m.steps;
  // "optimal" is SCIP's: proven within the run's relative gap setting, not a zero gap
  const within = control.mip_gap === undefined ? ""
    : ` (proven within the ${fmt(100 * control.mip_gap, 3)} % gap setting)`;
  return `SCIP ran at ${m.steps_scip_ran} of ${plural(k, "step")}: it improved the ` +
    `heuristics' plan at ${plural(m.steps_scip_improved, "step")} and certified it optimal at ` +
    `${plural(m.steps_scip_certified, "step")}; ${m.steps_optimal ?? 0} ${m.steps_optimal === 1 ? "step was" : "steps were"} optimal${within} in all, ` +
    `${m.steps_time_limit ?? 0} stopped at the time limit, ${m.steps_work_limit ?? 0} at the work limit.`;
}

export function forecastNote(run) {
  const name = (run.control || {}).forecast || "perfect";
  const m = run.metrics || {};
  return el("p", { id: "forecast-note" },
    name === "perfect"
      ? [badge("oracle", "danger"), " Perfect forecasts: the paper's assumption that the future is known. Not achievable."]
      : [badge(name, "ok"), ` The controller planned on ${name} forecasts issued from the past only; `,
        `forecast-caused violations ${fmtUnit(m.forecast_caused_violation_degh, "°C·h", 3)}.`]);
}

export function privacyLedger(run) {
  const p = run.privacy;
  const a = run.accounting || {};
  const laplace = p.mechanism === "laplace";
  const m = run.metrics;
  const cancelled = run.status === "cancelled";
  return el("div", { class: "ledger-wrap" },
    el("p", { class: "badge-line" }, privacyBadge(p, a),
      " ", p.seeded ? "Seeded numpy noise: reproducible, for research and tests; it protects nothing."
        : "Noise drawn by OpenDP's vetted sampler.", " ", el("span", { class: "hint" }, p.library)),
    a.protection_note ? el("p", { id: "protection-note",
      class: a.protection === "private" ? "hint" : "warn-box" }, a.protection_note) : null,
    cancelled ? el("p", { id: "ledger-cancelled", class: "warn-box" },
      ...(run.progress.step
        ? [`This run was cancelled at step ${run.progress.step} of ${plural(run.progress.steps, "step")}: `,
          `the controller computed ${plural(run.progress.step, "step")}; none of its results were kept `,
          "(only the tracking seen while it ran, on this page) and nothing ",
          "is published from a cancelled run, so nothing was released. The ledger below is what the "]
        : ["This run was cancelled before its first step: nothing was computed and nothing was ",
          "released. The ledger below is what the "]),
      `whole run of ${plural(run.progress.steps, "step")} would have spent.`) : null,
    el("p", {}, laplace ? "Laplace mechanism, noise scale b = ΔQ / ε = " : "Gaussian mechanism, σ = ",
      laplace ? `${fmt(p.sensitivity_kw, 4)} kW / ${fmt(p.epsilon, 4)} = ` : "",
      el("strong", {}, `${fmt(p.scale_kw, 4)} kW`),
      laplace ? "" : ` (ΔQ ${fmt(p.sensitivity_kw, 4)} kW, δ per step ${fmt(p.delta, 10)})`, "."),
    ledgerTable(a, { laplace, id: "privacy-ledger", rho: true,
      caption: cancelled ? `Privacy ledger of the run as launched (${plural(a.steps ?? 0, "step")}; nothing released)`
        : `Privacy ledger over ${plural(a.steps ?? 0, "step")}` }),
    targetWords(a, p.scale_kw),
    publicWords(a),
    guaranteeTable(a),
    el("p", { class: "scope" }, "Scope: the guarantee covers the released reference P_NetPV and what ",
      "is computed from it alone. The grid sees P_PV − fleet power, which differs from the sampled ",
      "noise by the tracking error",
      m ? [": rms ", el("strong", {}, fmtUnit(m.rmse_all_kw, "kW")), " over the run."] : "."),
    a.method ? el("details", {}, el("summary", {}, "How these figures were computed"),
      el("p", { class: "method" }, a.method)) : null);
}

function downloads(run) {
  const l = run.links;
  const item = (href, name, what) => el("li", {},
    el("a", { href, download: name, class: "button" }, name), " ", el("span", { class: "hint" }, what));
  return el("ul", { class: "downloads" },
    item(l.timeseries_csv, `run_${run.id}_timeseries.csv`, "one row per step: PV, noise, reference, fleet power, envelope, error [kW]"),
    item(l.buildings_csv, `run_${run.id}_buildings.csv`, "one row per building per step: HVAC on/off, indoor temperature [°C]"),
    l.forecasts_csv ? item(l.forecasts_csv, `run_${run.id}_forecasts.csv`, "what the controller was told: one row per step and lead (PV, outdoor temperature, irradiance forecasts)") : null,
    item(l.manifest_json, `run_${run.id}_manifest.json`, "settings, data provenance, privacy accounting, metrics, forecast errors, versions"));
}

function activeNote(run) {
  return run.status === "queued" ? "Queued: a worker picks it up when free."
    : `Running; this page follows it. Elapsed ${fmtDuration(timing(run).elapsed)}.`;
}

function section(id, title, ...children) {
  return el("section", { id, class: "run-section", "aria-labelledby": `${id}-h` },
    el("h2", { id: `${id}-h` }, title), ...children);
}

function header(run) {
  const p = run.privacy;
  return el("div", { class: "run-header" },
    el("div", { class: "title-row" },
      el("h1", { dataset: { title: `Run #${run.id}` } }, `Run #${run.id} `, badge(run.cancel_requested && run.status === "running" ? "cancelling" : run.status)),
      el("div", { class: "actions" },
        ACTIVE.has(run.status) && !run.cancel_requested ? confirmButton("Cancel run", "Confirm cancel", async () => {
          try { await api(`/api/runs/${run.id}/cancel`, { method: "POST" }); } catch (err) { showError(err); }
        }, { id: "cancel-run" }) : null,
        run.status === "succeeded" ? el("a", { href: `/compare?runs=${run.id}`, class: "button" }, "Compare…") : null,
        runAgainLink(run))),
    el("p", { class: "run-meta" },
      `${run.fleet_name} (${plural(run.n_buildings, "building")}) · ${run.profile_name} · ${p.mechanism} ε = ${fmt(p.epsilon, 4)}, `,
      `b = ${fmt(p.scale_kw, 3)} kW · ${run.control.controller}, horizon ${run.control.horizon_steps} · `,
      `created ${fmtDate(run.created_at, { site: run.site_utc_offset_minutes })}`,
      timeZonePreference() === "site" && !Number.isFinite(run.site_utc_offset_minutes)
        ? el("span", { class: "hint", id: "chart-zone-note" }, " · no site offset known: times in UTC")
        : null,
      p.seeded || ["weak", "none"].includes(run.accounting?.protection) ? [" · ", privacyBadge(p, run.accounting)] : null));
}

export async function render(main, { params, signal }) {
  const id = Number(params[0]);
  let timer = null;
  let shownStatus = null;
  let headerKey = null;

  const top = el("div", {});
  const body = el("div", {});
  setChildren(main, top, body);

  async function load() {
    let run;
    try {
      run = await api(`/api/runs/${id}`, { signal });
    } catch (err) {
      if (isAborted(err)) return;  // the page was left
      if (shownStatus === null) {
        setChildren(top, el("h1", {}, `Run #${id}`));
        setChildren(body, el("p", { class: "error-detail" }, err.message),
          el("p", {}, el("a", { href: "/runs" }, "Back to the runs")));
        main.dataset.state = "ready";
        return;
      }
      showError(err);
      schedule(POLL_MS * 3);
      return;
    }
    const key = `${run.status}:${run.cancel_requested}`;
    if (key !== headerKey) {  // keep the header (and a focused Cancel button) while it holds
      headerKey = key;
      setChildren(top, header(run));
    }
    if (ACTIVE.has(run.status)) {
      const bar = body.querySelector("#run-progress .progress");
      if (shownStatus === run.status && bar) {
        bar.replaceWith(progressBar(run));
        const note = body.querySelector("#run-progress-note");
        if (note) note.textContent = activeNote(run);
        updateLiveChart(body.querySelector("#live-tracking"), run, signal);
        schedule(POLL_MS);
        return;
      }
      shownStatus = run.status;
      setChildren(body,
        section("run-progress", "Progress", progressBar(run),
          el("p", { class: "hint", id: "run-progress-note" }, activeNote(run)), liveChart(run)),
        section("privacy", "Privacy ledger", privacyLedger(run)));
      updateLiveChart(body.querySelector("#live-tracking"), run, signal);
      main.dataset.state = "ready";
      schedule(POLL_MS);
      return;
    }
    if (shownStatus === run.status) return;
    shownStatus = run.status;
    if (run.status !== "succeeded") {
      setChildren(body,
        section("run-progress", "Progress", progressBar(run),
          run.status === "cancelled" ? el("p", { id: "cancelled-note" }, run.progress.step
            ? `Cancelled at step ${run.progress.step} of ${run.progress.steps}: ` +
              `${plural(run.progress.step, "step")} computed; no results, figures or downloads are kept ` +
              "(only the tracking seen while it ran, below), and nothing is published."
            : "Cancelled before its first step: nothing was computed, kept or published.") : null,
          run.error ? el("div", { class: "error-box", role: "alert" },
            el("p", { class: "error-title" }, `The run failed: ${run.error.error}`),
            el("p", { class: "error-detail" }, run.error.detail)) : null,
          run.progress.step > 0 ? liveChart(run) : null),
        section("privacy", "Privacy ledger", privacyLedger(run)));
      updateLiveChart(body.querySelector("#live-tracking"), run, signal);
      main.dataset.state = "ready";
      return;
    }
    await showResults(run);
  }

  function schedule(ms) {
    if (!signal.aborted) timer = setTimeout(load, ms);
  }

  async function showResults(run) {
    const charts = {
      tracking: el("div", { id: "chart-tracking", class: "chart-box" }),
      forecast: el("div", { id: "chart-forecast", class: "chart-box" }),
      temperatures: el("div", { id: "chart-temperatures", class: "chart-box" }),
      noise: el("div", { id: "chart-noise", class: "chart-box" }),
      solver: el("div", { id: "chart-solver", class: "chart-box" }),
    };
    for (const [name, node] of Object.entries(charts)) node.dataset.export = `run_${run.id}_${name}`;
    for (const node of Object.values(charts)) node.append(el("p", { class: "hint" }, "Drawing…"));
    const toc = [["kpis", "Key figures"], ["tracking", "Tracking"], ["forecast", "Forecasts"],
      ["temperatures", "Temperatures"],
      ["noise", "Noise"], ["privacy", "Privacy"], ["solver", "Solver"], ["buildings", "Buildings"],
      ["downloads", "Downloads"], ["publish", "Publish"]];
    const bandNote = el("p", { class: "hint", id: "band-note" });
    setChildren(body,
      el("nav", { class: "toc", "aria-label": "Sections of this run" },
        el("ul", {}, toc.map(([target, label]) => el("li", {}, el("a", { href: `#${target}` }, label))))),
      section("kpis", "Key figures", kpiCards(run)),
      section("tracking", "1 · Tracking", charts.tracking),
      section("forecast", "2 · Forecasts the controller planned on", forecastNote(run),
        charts.forecast),
      section("temperatures", "3 · Indoor temperatures", charts.temperatures, bandNote),
      section("noise", "4 · Privacy noise", charts.noise),
      section("privacy", "5 · Privacy ledger", privacyLedger(run)),
      section("solver", "6 · Solver telemetry", charts.solver),
      violationsSection(run, signal),
      section("downloads", "8 · Downloads", downloads(run)),
      section("publish", "9 · Publish", publishSection(run)));
    let figures;
    try {  // asked only now: a queued, running or cancelled run has no figures (409)
      figures = await api(`/api/runs/${id}/figures`, { signal });
    } catch (err) {
      if (isAborted(err)) return;
      for (const node of Object.values(charts)) setChildren(node, el("p", { class: "error-detail" }, err.message));
      main.dataset.state = "ready";
      return;
    }
    if (!figures.band_from_fleet) {
      bandNote.textContent = "The run's fleet was deleted, so the comfort band is not shown.";
    }
    const f = figures.figures;
    const site = { site: run.site_utc_offset_minutes };  // time axes as the header's switch says
    await Promise.all([
      renderTracking(charts.tracking, f.tracking, site),
      renderForecast(charts.forecast, f.forecast, site),
      renderTemperatures(charts.temperatures, f.temperatures, site),
      renderNoise(charts.noise, f.noise, site),
      renderSolver(charts.solver, f.solver, site),
    ]);
    if (signal.aborted) return;  // left while Plotly drew: the page shown now is another's
    main.dataset.state = "ready";
    main.dataset.charts = "drawn";
    window.dpflexChartsDrawnAt = performance.now();  // read by bench/dashboard_bench.py
    if (location.hash) document.getElementById(location.hash.slice(1))?.scrollIntoView();
  }

  main.dataset.state = "loading";
  await load();
  return () => {
    clearTimeout(timer);
    purgeCharts(body);  // its own charts (a view left while rendering ends after the next began)
  };
}
