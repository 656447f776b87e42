// Live tracking while a run runs: reference against fleet power up to the last finished
// step (GET /api/runs/{id}/live), redrawn as the progress moves, on an axis spanning the
// whole run.

import { api, isAborted } from "./api.js";
import { renderFigure } from "./charts.js";
import { el, fmtUnit } from "./util.js";

/** The live chart's box for `run` (draw it with updateLiveChart). */
export function liveChart(run) {
  return el("div", { id: "live-tracking", dataset: { run: run.id } },
    el("p", { class: "hint", id: "live-rmse" }, "Tracking so far: drawn once the first step has finished."),
    el("div", { id: "chart-live", class: "chart-box", dataset: { export: `run_${run.id}_tracking_so_far` } }));
}

/**
 * Redraw `box` (from liveChart) when `run` has finished more steps than drawn. At most
 * one request at a time; a step that arrives meanwhile is drawn by the next call.
 * `signal` (the view's) drops the answer once the page is left.
 */
export async function updateLiveChart(box, run, signal = null) {
  if (!box || box.dataset.busy === "1") return;
  const step = run.progress.step;
  if (step === 0 || String(step) === box.dataset.asked) return;
  box.dataset.busy = "1";
  box.dataset.asked = String(step);
  try {
    const live = await api(`/api/runs/${run.id}/live`, { signal });
    if (live.steps_done > 0) {
      // the figure's title says what it is for the run's status (so far, until cancelled...)
      await renderFigure(box.querySelector("#chart-live"), live.figure,
        `${live.figure.layout?.title?.text ?? "Tracking"}: PV, the private reference and the fleet power in kW`,
        { site: run.site_utc_offset_minutes });
      box.dataset.steps = String(live.steps_done);
      const active = run.status === "queued" || run.status === "running";
      box.querySelector("#live-rmse").textContent =
        `${active ? "Tracking so far" : `Tracking until the run ${run.status === "cancelled" ? "was cancelled" : "stopped"}`}: ` +
        // while it runs the step count is the progress bar's alone (the live figure may be
        // a step ahead of it or behind): one figure for "how far", not two that disagree
        (active ? "" : `${live.steps_done} of ${live.steps} steps, `) +
        `RMSE ${fmtUnit(live.rmse_so_far_kw, "kW", 3)} ` +
        (active ? "(fleet power − reference; the final figures come when the run has finished)."
          : "(fleet power − reference; the run has no final figures).");
    }
  } catch (err) {
    if (isAborted(err)) return;
    box.querySelector("#live-rmse").textContent = `Tracking so far: not available (${err.message}).`;
  } finally {
    box.dataset.busy = "";
  }
}
