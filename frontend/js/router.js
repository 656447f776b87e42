// Real URLs for every view (the server answers each with index.html): history API
// navigation, and one view at a time with its cleanup when left. Each view gets an
// AbortSignal (context.signal) that aborts when it is left, so its requests still on
// their way are dropped (api.js). Every view names the page (document.title, from its
// main heading) and, when it was navigated to, takes the focus to that heading.

const routes = [];
let current = null;

const SITE = "dpflex";

/** Register `pattern` (e.g. /^\/runs\/(\d+)$/) with `load`, a function returning the view module. */
export function route(pattern, name, load) {
  routes.push({ pattern, name, load });
}

export function navigate(url, { replace = false } = {}) {
  if (replace) history.replaceState({}, "", url);
  else history.pushState({}, "", url);
  return show({ focus: true });
}

/** The view's end: its requests aborted, its cleanup run (now, or when its render ends). */
function leave(view) {
  if (!view) return;
  view.controller.abort();
  view.left = true;
  if (view.cleanup) {
    try { view.cleanup(); } catch { /* a view's cleanup must never block navigation */ }
    view.cleanup = null;
  }
}

/** The element an address's #fragment names, if any. */
function sectionOf(hash) {
  try {
    return document.getElementById(decodeURIComponent(hash.slice(1)));
  } catch {
    return null;  // a malformed escape names nothing
  }
}

/**
 * The page's title from the main heading (its data-title when the heading holds more than
 * the page's name, e.g. a run's status badge), and the focus on that heading when `focus`.
 */
function announce(main, focus) {
  const h1 = main.querySelector("h1");
  const name = h1 ? (h1.dataset.title || h1.textContent).replace(/\s+/g, " ").trim() : "";
  document.title = name ? `${name} · ${SITE}` : SITE;
  if (!focus || !h1) return;
  if (location.hash && sectionOf(location.hash)) return;  // an address with a section: the view scrolls there
  if (!h1.hasAttribute("tabindex")) h1.setAttribute("tabindex", "-1");
  h1.focus();
}

/** Show the view of the address; `focus` (a navigation, not the first load or a redraw)
 * takes the focus to its heading. */
export async function show({ focus = false } = {}) {
  leave(current);
  const view = { controller: new AbortController(), cleanup: null, left: false };
  current = view;
  const { signal } = view.controller;
  const main = document.getElementById("main");
  const path = location.pathname.replace(/\/+$/, "") || "/";
  const match = routes.map((r) => ({ r, m: path.match(r.pattern) })).find((x) => x.m);
  for (const link of document.querySelectorAll("[data-nav]")) {
    const active = match && link.dataset.nav === match.r.name;
    if (active) link.setAttribute("aria-current", "page");
    else link.removeAttribute("aria-current");
  }
  main.dataset.view = match ? match.r.name : "not-found";
  main.dataset.state = "loading";
  if (!match) {
    main.replaceChildren();
    const h = document.createElement("h1");
    h.textContent = "Page not found";
    const p = document.createElement("p");
    const runs = document.createElement("a");
    runs.href = "/runs";
    runs.textContent = "runs";
    p.append("No page at this address. Go to the ", runs, ".");
    main.append(h, p);
    main.dataset.state = "ready";
    announce(main, focus);
    return;
  }
  const module = await match.r.load();
  if (signal.aborted) return;
  const context = { params: match.m.slice(1), search: new URLSearchParams(location.search), signal };
  try {
    const cleanup = await module.render(main, context, view);
    if (typeof cleanup === "function") {
      if (view.left) cleanup();  // left while it rendered: ended at once
      else view.cleanup = cleanup;
    }
  } catch (err) {
    if (signal.aborted) return;
    main.replaceChildren();
    const h = document.createElement("h1");
    h.textContent = "This page could not be shown";
    const p = document.createElement("p");
    p.className = "error-detail";
    p.textContent = err?.message || String(err);
    main.append(h, p);
  }
  if (signal.aborted) return;
  if (main.dataset.state === "loading") main.dataset.state = "ready";
  announce(main, focus);
}

/** Follow same-origin links inside the app without a page load. */
export function installLinks() {
  document.addEventListener("click", (event) => {
    if (event.defaultPrevented || event.button !== 0 || event.metaKey || event.ctrlKey ||
        event.shiftKey || event.altKey) return;
    const a = event.target.closest?.("a[href]");
    if (!a || a.hasAttribute("download") || a.target) return;
    const url = new URL(a.href, location.href);
    if (url.origin !== location.origin) return;
    if (url.pathname.startsWith("/api/") || url.pathname.startsWith("/docs") ||
        url.pathname.startsWith("/vendor/")) return;
    if (url.pathname === location.pathname && url.search === location.search && url.hash) return;
    event.preventDefault();
    navigate(url.pathname + url.search + url.hash);
  });
  window.addEventListener("popstate", () => show({ focus: true }));
}
