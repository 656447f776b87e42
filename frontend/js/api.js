// The one fetch wrapper of the dashboard: JSON in and out, and every non-2xx answer
// raised as an ApiError whose message says in plain words what the server said.
// Writes carry the session's CSRF token (X-CSRF-Token, from GET /api/session); a 401
// (not signed in, or the session ended) sends the visitor to the sign-in page.
//
// Stale answers are dropped one way only: the request is aborted. Every view gets an
// AbortSignal from the router that aborts when the view is left (context.signal), and a
// request that a newer one replaces (a filter changed, another run or chart picked) takes
// its signal from latestOnly(), which aborts the one before. An aborted request rejects
// with an AbortError (isAborted(err)), also when its answer had already arrived, so a slow
// earlier answer never overwrites a later one.

let serverOffsetMs = 0;

/** Milliseconds to add to the browser's clock to get the server's (from Date headers). */
export function serverNow() {
  return Date.now() + serverOffsetMs;
}

const STATUS_WORDS = {
  400: "The request was refused",
  401: "Not signed in",
  403: "Not allowed",
  429: "Too many requests",
  404: "Not found",
  409: "Not possible right now",
  413: "Too large",
  415: "Wrong kind of file",
  422: "Invalid input",
  500: "The server failed",
  502: "The server is unreachable",
  503: "The server is not ready",
};

export class ApiError extends Error {
  /**
   * @param {number} status HTTP status (0: no answer)
   * @param {object|null} body the server's error body {error, detail, file, row, column, field}
   * @param {string} message the plain-words message
   */
  constructor(status, body, message) {
    super(message);
    this.name = "ApiError";
    this.status = status;
    this.body = body || null;
  }
  get row() { return this.body?.row ?? null; }
  get column() { return this.body?.column ?? null; }
  get field() { return this.body?.field ?? null; }
}

/** The server's error body as one sentence a person can act on. */
export function describeError(status, body, text) {
  const lead = STATUS_WORDS[status] || `The server answered ${status}`;
  if (!body || typeof body !== "object") {
    const snippet = (text || "").trim().slice(0, 300);
    return snippet ? `${lead}: ${snippet}` : `${lead}.`;
  }
  const where = [];
  if (body.file) where.push(`file "${body.file}"`);
  if (body.row !== null && body.row !== undefined) {
    where.push(body.row === 0 ? "the header row" : `row ${body.row} (line ${body.row + 1})`);
  }
  const detail = body.detail || body.error || "no details given";
  // a detail that names its column already ("missing column: 'cop'") is not prefixed again
  if (body.column && !String(detail).includes(`'${body.column}'`)) {
    where.push(`column "${body.column}"`);
  }
  if (body.field && !body.file) where.push(`setting "${body.field}"`);
  return where.length ? `${lead}: ${where.join(", ")}: ${detail}` : `${lead}: ${detail}`;
}

/**
 * Call the API. `json` sends a JSON body, `form` a FormData (`onHeaders(headers)` sees a
 * successful answer's headers); the answer is parsed JSON,
 * text for other content types, or null for 204. Raises ApiError on any non-2xx answer
 * and when the server cannot be reached.
 */
export async function api(path, { method = "GET", json, form, signal, anonymous = false,
                                  onHeaders } = {}) {
  const init = { method, headers: { Accept: "application/json" }, signal,
                 credentials: "same-origin" };
  if (method !== "GET" && method !== "HEAD" && !anonymous) {
    const session = await currentSession();
    if (session.csrf_token) init.headers["X-CSRF-Token"] = session.csrf_token;
  }
  if (json !== undefined) {
    init.body = JSON.stringify(json);
    init.headers["Content-Type"] = "application/json";
  } else if (form !== undefined) {
    init.body = form;
  }
  let response;
  try {
    response = await fetch(path, init);
  } catch (err) {
    if (err.name === "AbortError") throw err;
    throw new ApiError(0, null, `The server did not answer (${err.message}). ` +
      "Check that `dpflex serve` is running and reload the page.");
  }
  const date = response.headers.get("date");
  if (date) {
    const server = Date.parse(date);
    if (!Number.isNaN(server)) serverOffsetMs = server + 500 - Date.now();
  }
  if (!response.ok) {
    const text = await response.text();
    let body = null;
    try { body = JSON.parse(text); } catch { body = null; }
    if (response.status === 401 && !anonymous) toSignIn();
    signal?.throwIfAborted();
    throw new ApiError(response.status, body, describeError(response.status, body, text));
  }
  if (onHeaders) onHeaders(response.headers);  // e.g. a list's X-Total-Count
  if (response.status === 204) return null;
  const type = response.headers.get("content-type") || "";
  const answer = await (type.includes("json") ? response.json() : response.text());
  signal?.throwIfAborted();  // replaced while its body was read: dropped all the same
  return answer;
}

/** True when `err` is the rejection of an aborted request (a left view, a replaced ask). */
export function isAborted(err) {
  return err?.name === "AbortError";
}

/**
 * The signals of requests that replace each other: every call of the returned function
 * aborts the request of the call before and returns the signal for the next one, which
 * `within` (e.g. the view's signal) aborts too; its `drop()` aborts the last one, asking
 * nothing new (what it would answer is no longer shown).
 */
export function latestOnly(within = null) {
  let controller = null;
  const next = () => {
    controller?.abort();
    controller = new AbortController();
    return within ? AbortSignal.any([within, controller.signal]) : controller.signal;
  };
  next.drop = () => { controller?.abort(); controller = null; };
  return next;
}

let sessionPromise = null;

/** Who is signed in (GET /api/session, asked once per page load): {user, organisation,
 * scope, csrf_token, ...}. */
export function currentSession() {
  if (!sessionPromise) {
    sessionPromise = api("/api/session").catch((err) => {
      sessionPromise = null;
      throw err;
    });
  }
  return sessionPromise;
}

let metaPromise = null;

/** The product's enumerations (GET /api/meta, asked once per page load; defined once in
 * the core): controllers, forecasters, mechanisms, run_statuses, roles, key_scopes,
 * audit_actions, ... */
export function meta() {
  if (!metaPromise) {
    metaPromise = api("/api/meta").catch((err) => {
      metaPromise = null;
      throw err;
    });
  }
  return metaPromise;
}

/** Keep `session` (the answer of POST /api/session) as the current one; null forgets it. */
export function rememberSession(session) {
  sessionPromise = session ? Promise.resolve(session) : null;
}

/** Go to the sign-in page, coming back here afterwards. */
export function toSignIn(reason = "") {
  if (location.pathname === "/sign-in") return;
  const next = location.pathname + location.search;
  const params = new URLSearchParams({ next });
  if (reason) params.set("reason", reason);
  location.assign(`/sign-in?${params}`);
}

/** Query string of `params`, arrays repeated: {run_ids: [1, 2]} -> "?run_ids=1&run_ids=2". */
export function query(params) {
  const search = new URLSearchParams();
  for (const [key, value] of Object.entries(params)) {
    if (value === undefined || value === null) continue;
    for (const v of Array.isArray(value) ? value : [value]) search.append(key, String(v));
  }
  const text = search.toString();
  return text ? `?${text}` : "";
}
