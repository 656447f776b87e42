// Progress of a run: step k of K, elapsed and estimated remaining time, as a bar. The
// remaining time comes from the step times measured while the page watched the run: the
// time the most recent RECENT_STEPS steps took (from the poll that first saw the oldest of
// them to the newest), per step, times the steps left; the shown figure then moves towards
// that estimate by SMOOTHING of the difference per poll while counting down with the clock,
// so that one slow or fast step does not swing it (from 1 min to 3 min and back). It says
// "rough" until ROUGH_BELOW_STEPS steps have been timed. The step times are measured on
// the browser's monotonic clock (performance.now): the server clock (serverNow) is only
// known to the second from Date headers, which would put up to a second of jitter into
// every sub-second poll interval.

import { meta, serverNow } from "./api.js";
import { el, fmtDuration } from "./util.js";

/** The statuses of a run still under way (GET /api/meta: dpflex.core.run_lifecycle). */
export const ACTIVE = new Set((await meta()).active_run_statuses);

export const RECENT_STEPS = 30;
export const ROUGH_BELOW_STEPS = 10;
export const SMOOTHING = 0.3;

/**
 * Remaining seconds from `samples` ([{step, t}], t in ms, in the order seen): the time
 * from the sample that starts the most recent RECENT_STEPS steps (or the first) to the
 * newest, divided by the steps between them, times `stepsLeft`. `measured` is how many
 * steps were timed; `rough` is true below ROUGH_BELOW_STEPS. Null seconds while nothing
 * was timed. One poll's jitter is spread over the whole window instead of one interval.
 */
export function remainingFrom(samples, stepsLeft) {
  const none = { seconds: null, measured: 0, rough: true };
  if (samples.length < 2) return none;
  const first = samples[0];
  const last = samples[samples.length - 1];
  const measured = last.step - first.step;
  if (measured <= 0) return none;
  let from = samples.length - 2;
  while (from > 0 && last.step - samples[from].step < RECENT_STEPS) from -= 1;
  const start = samples[from];
  const secondsPerStep = (last.t - start.t) / 1000 / (last.step - start.step);
  return { seconds: secondsPerStep * stepsLeft, measured, rough: measured < ROUGH_BELOW_STEPS };
}

/**
 * The remaining time to show, from the one shown `previous` seconds ago `dtSeconds` and a
 * new `estimate` [s]: the previous figure counted down by the clock, moved by SMOOTHING of
 * its difference to the estimate (the estimate alone when nothing was shown yet).
 */
export function smoothRemaining(previous, estimate, dtSeconds) {
  if (estimate === null) return null;
  if (previous === null || previous === undefined) return estimate;
  const expected = Math.max(0, previous - dtSeconds);
  return Math.max(0, expected + SMOOTHING * (estimate - expected));
}

const watched = new Map();  // run id -> {samples: [{step, t}], shown, shownAt} seen by this page

function observe(run) {
  let seen = watched.get(run.id);
  if (!seen) { seen = { samples: [], shown: null, shownAt: null }; watched.set(run.id, seen); }
  const { samples } = seen;
  const last = samples[samples.length - 1];
  if (!last || run.progress.step !== last.step) samples.push({ step: run.progress.step, t: performance.now() });
  if (samples.length > 200) samples.splice(0, samples.length - 200);
  return seen;
}

/** Elapsed and estimated remaining seconds of `run` (remaining null when unknown). */
export function timing(run) {
  const started = run.started_at ? Date.parse(run.started_at) : null;
  const finished = run.finished_at ? Date.parse(run.finished_at) : null;
  if (started === null) return { elapsed: null, remaining: null };
  const end = finished ?? serverNow();
  const elapsed = Math.max(0, (end - started) / 1000);
  const { step, steps } = run.progress;
  let estimate = { seconds: null, measured: 0, rough: true };
  if (run.status === "running") {
    const seen = observe(run);
    estimate = remainingFrom(seen.samples, steps - step);
    const now = performance.now();
    const dt = seen.shownAt === null ? null : (now - seen.shownAt) / 1000;
    if (estimate.seconds !== null && dt !== null && dt < 0.2) {
      estimate.seconds = seen.shown;  // the same poll drawn twice (bar and note)
    } else if (estimate.seconds !== null) {
      estimate.seconds = smoothRemaining(seen.shown, estimate.seconds, dt ?? 0);
      seen.shown = estimate.seconds;
      seen.shownAt = now;
    }
  } else {
    watched.delete(run.id);
  }
  const remaining = ACTIVE.has(run.status) ? estimate.seconds : 0;
  return { elapsed, remaining, measured: estimate.measured, rough: estimate.rough };
}

/** A labelled progress bar for `run`. */
export function progressBar(run) {
  const pct = Math.round(100 * run.progress.fraction);
  const { elapsed, remaining, measured, rough } = timing(run);
  const label = `step ${run.progress.step} of ${run.progress.steps}`;
  const times = [];
  if (elapsed !== null) times.push(`elapsed ${fmtDuration(elapsed)}`);
  if (run.status === "running") {
    if (remaining === null) times.push("remaining: estimating (no step timed yet)…");
    else if (rough) times.push(`roughly ${fmtDuration(remaining)} left (rough: ${measured} ${measured === 1 ? "step" : "steps"} timed)`);
    else times.push(`about ${fmtDuration(remaining)} left (from the last steps' times)`);
  } else if (run.status === "queued") {
    times.push("waiting for a worker");
  }
  return el("div", { class: `progress progress-${run.status}` },
    el("div", { class: "bar", role: "progressbar", "aria-valuemin": 0, "aria-valuemax": 100,
      "aria-valuenow": pct, "aria-label": `Run ${run.id} progress: ${label}` },
      el("div", { class: "fill", style: `width: ${pct}%` })),
    el("div", { class: "progress-text" },
      el("span", { class: "steps" }, `${label} · ${pct} %`),
      times.length ? el("span", { class: "times" }, times.join(" · ")) : null));
}
