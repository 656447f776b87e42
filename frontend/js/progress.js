// Progress of a run: step k of K, elapsed and estimated remaining time, as a bar. The
// remaining time comes from the step times measured while the page watched the run (the
// median time per step over the recent steps, times the steps left), and says when it is
// rough: until ROUGH_BELOW_STEPS steps have been timed. The step times are measured on
// the browser's monotonic clock (performance.now): the server clock (serverNow) is only
// known to the second from Date headers, which would put up to a second of jitter into
// every sub-second poll interval (estimates jumping from 10 s to 0.2 s and back).

import { serverNow } from "./api.js";
import { el, fmtDuration } from "./util.js";

export const ACTIVE = new Set(["queued", "running"]);

export const RECENT_STEPS = 30;
export const ROUGH_BELOW_STEPS = 10;

/**
 * Remaining seconds from `samples` ([{step, t}], t in ms, in the order seen): each pair
 * of samples whose step grew gives a measured time per step; the median over the most
 * recent RECENT_STEPS steps times `stepsLeft`. `measured` is how many steps were timed;
 * `rough` is true below ROUGH_BELOW_STEPS. Null seconds while nothing was timed.
 */
export function remainingFrom(samples, stepsLeft) {
  const perStep = [];  // [seconds per step, steps it covers], newest last
  for (let i = 1; i < samples.length; i += 1) {
    const steps = samples[i].step - samples[i - 1].step;
    if (steps > 0) perStep.push([(samples[i].t - samples[i - 1].t) / 1000 / steps, steps]);
  }
  let measured = 0;
  const recent = [];
  for (let i = perStep.length - 1; i >= 0 && measured < RECENT_STEPS; i -= 1) {
    recent.push(perStep[i]);
    measured += perStep[i][1];
  }
  if (!recent.length) return { seconds: null, measured: 0, rough: true };
  recent.sort((a, b) => a[0] - b[0]);  // weighted median: each sample counts its steps
  let seen = 0;
  let median = recent[recent.length - 1][0];
  for (const [secondsPerStep, steps] of recent) {
    seen += steps;
    if (seen >= measured / 2) { median = secondsPerStep; break; }
  }
  const all = perStep.reduce((n, [, steps]) => n + steps, 0);
  return { seconds: median * stepsLeft, measured: all, rough: all < ROUGH_BELOW_STEPS };
}

const watched = new Map();  // run id -> [{step, t}] seen by this page

function observe(run) {
  let samples = watched.get(run.id);
  if (!samples) { samples = []; watched.set(run.id, samples); }
  const last = samples[samples.length - 1];
  if (!last || run.progress.step !== last.step) samples.push({ step: run.progress.step, t: performance.now() });
  if (samples.length > 200) samples.splice(0, samples.length - 200);
  return samples;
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
  if (run.status === "running") estimate = remainingFrom(observe(run), steps - step);
  else watched.delete(run.id);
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
