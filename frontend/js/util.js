// Small DOM and formatting helpers shared by the views.

/** Create an element: el("p", {class: "x", onclick: fn}, "text", child, ...). */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key.startsWith("on") && typeof value === "function") {
      node.addEventListener(key.slice(2).toLowerCase(), value);
    } else if (key === "class") {
      node.className = value;
    } else if (key === "dataset") {
      Object.assign(node.dataset, value);
    } else if (value === true) {
      node.setAttribute(key, "");
    } else {
      node.setAttribute(key, String(value));
    }
  }
  append(node, children);
  return node;
}

function append(node, children) {
  for (const child of children.flat(Infinity)) {
    if (child === undefined || child === null || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
}

/** Replace the content of `node` with `children`. */
export function setChildren(node, ...children) {
  node.replaceChildren();
  append(node, children);
  return node;
}

/** A number with `digits` significant decimals; "–" for null/NaN. */
export function fmt(value, digits = 2) {
  if (value === null || value === undefined || Number.isNaN(Number(value))) return "–";
  const v = Number(value);
  if (!Number.isFinite(v)) return v > 0 ? "∞" : "−∞";
  if (v !== 0 && Math.abs(v) < 10 ** -digits) return v.toExponential(1);
  return v.toLocaleString("en-US", { maximumFractionDigits: digits, minimumFractionDigits: 0 });
}

/** A value with its unit, e.g. fmtUnit(3.2, "kW") -> "3.2 kW". */
export function fmtUnit(value, unit, digits = 2) {
  const text = fmt(value, digits);
  return text === "–" ? text : `${text} ${unit}`;
}

/** Seconds as "1 h 02 min", "3 min 05 s", "42 s", "9.5 s". */
export function fmtDuration(seconds) {
  if (seconds === null || seconds === undefined || !Number.isFinite(seconds)) return "–";
  // round once, to what is shown, before splitting: 179.6 s is "3 min 00 s", never "2 min 60 s"
  const tenths = Math.round(Math.max(0, seconds) * 10) / 10;
  if (tenths < 10) return `${tenths.toFixed(1)} s`;
  const s = Math.round(tenths);
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${String(s % 60).padStart(2, "0")} s`;
  const m = Math.round(s / 60);
  return `${Math.floor(m / 60)} h ${String(m % 60).padStart(2, "0")} min`;
}

const TIME_ZONE_KEY = "dpflex.time-zone";

/** Where times are shown: "utc" (the default) or "site" (each site's own UTC offset, from
 * its profile), as remembered in this browser. */
export function timeZonePreference() {
  try {
    return localStorage.getItem(TIME_ZONE_KEY) === "site" ? "site" : "utc";
  } catch {
    return "utc";  // storage refused (private mode): UTC
  }
}

/** Remember `zone` ("utc" or "site") in this browser. */
export function setTimeZonePreference(zone) {
  try {
    localStorage.setItem(TIME_ZONE_KEY, zone === "site" ? "site" : "utc");
  } catch { /* not remembered; this page still switches */ }
}

/** The UTC offset an ISO 8601 string carries [min] ("Z" is 0); null when it has none. */
export function isoOffsetMinutes(iso) {
  const m = typeof iso === "string" && iso.match(/(Z|([+-])(\d{2}):?(\d{2}))$/i);
  if (!m || !/T|\d \d/.test(iso)) return null;
  if (m[1].toUpperCase() === "Z") return 0;
  return (m[2] === "-" ? -1 : 1) * (Number(m[3]) * 60 + Number(m[4]));
}

/** An offset in minutes as "UTC-05:00", "UTC+05:30", "UTC+00:00". */
export function fmtOffset(minutes) {
  const sign = minutes < 0 ? "-" : "+";
  const abs = Math.abs(Math.round(minutes));
  return `UTC${sign}${String(Math.floor(abs / 60)).padStart(2, "0")}:${String(abs % 60).padStart(2, "0")}`;
}

/**
 * The one rule for times on the dashboard: every time says its zone. An ISO date-time (or
 * a Date) as "2026-07-11 14:03 UTC"; `seconds` adds them. With `site` (the site's UTC
 * offset in minutes, or "own" for a timestamp that carries its site's offset, as a
 * profile's do) and the site preference chosen (the header's switch), the site's time:
 * "2026-07-11 09:03 UTC-05:00 (site)". A time with no known site stays in UTC.
 */
export function fmtDate(iso, { seconds = false, site = null } = {}) {
  if (!iso) return "–";
  const d = iso instanceof Date ? iso : new Date(iso);
  if (Number.isNaN(d.getTime())) return String(iso);
  const offset = site === "own" ? isoOffsetMinutes(iso) : site;
  const local = timeZonePreference() === "site" && Number.isFinite(offset);
  const shown = local ? new Date(d.getTime() + offset * 60000) : d;
  const pad = (n) => String(n).padStart(2, "0");
  return `${shown.getUTCFullYear()}-${pad(shown.getUTCMonth() + 1)}-${pad(shown.getUTCDate())} ` +
    `${pad(shown.getUTCHours())}:${pad(shown.getUTCMinutes())}` +
    (seconds ? `:${pad(shown.getUTCSeconds())}` : "") +
    (local ? ` ${fmtOffset(offset)} (site)` : " UTC");
}

/** A count with its noun: plural(1, "step") -> "1 step", plural(3, "step") -> "3 steps". */
export function plural(n, one, many = `${one}s`) {
  return `${fmt(n, 0)} ${Number(n) === 1 ? one : many}`;
}

/** A button that asks for a second click before doing `action` (no blocking dialog). */
export function confirmButton(label, confirmLabel, action, attrs = {}) {
  let armed = false;
  let timer = null;
  const button = el("button", { type: "button", class: "danger", ...attrs }, label);
  const ariaLabel = attrs["aria-label"];
  const disarm = () => {
    armed = false;
    button.textContent = label;
    button.classList.remove("armed");
    if (ariaLabel) button.setAttribute("aria-label", ariaLabel);
  };
  button.addEventListener("click", async () => {
    if (!armed) {
      armed = true;
      button.textContent = confirmLabel;
      button.classList.add("armed");
      if (ariaLabel) button.setAttribute("aria-label", `${confirmLabel} (${ariaLabel})`);
      timer = setTimeout(disarm, 5000);
      return;
    }
    clearTimeout(timer);
    button.disabled = true;
    try {
      await action();
    } finally {
      button.disabled = false;
      disarm();
    }
  });
  return button;
}

/** A status badge. */
export function badge(text, kind = text) {
  return el("span", { class: `badge badge-${kind}` }, text);
}

/** Debounce `fn` by `ms`. */
export function debounce(fn, ms) {
  let timer = null;
  return (...args) => {
    clearTimeout(timer);
    timer = setTimeout(() => fn(...args), ms);
  };
}
