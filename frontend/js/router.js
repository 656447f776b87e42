// Real URLs for every view (the server answers each with index.html): history API
// navigation, and one view at a time with its cleanup when left.

const routes = [];
let current = null;
let renderToken = 0;

/** Register `pattern` (e.g. /^\/runs\/(\d+)$/) with `load`, a function returning the view module. */
export function route(pattern, name, load) {
  routes.push({ pattern, name, load });
}

export function navigate(url, { replace = false } = {}) {
  if (replace) history.replaceState({}, "", url);
  else history.pushState({}, "", url);
  return show();
}

export async function show() {
  const token = ++renderToken;
  const main = document.getElementById("main");
  if (current?.cleanup) {
    try { current.cleanup(); } catch { /* a view's cleanup must never block navigation */ }
  }
  current = null;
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
    return;
  }
  const module = await match.r.load();
  if (token !== renderToken) return;
  const context = { params: match.m.slice(1), search: new URLSearchParams(location.search) };
  const view = { cleanup: null };
  current = view;
  try {
    const cleanup = await module.render(main, context, view);
    if (typeof cleanup === "function") view.cleanup = cleanup;
  } catch (err) {
    if (token !== renderToken) return;
    main.replaceChildren();
    const h = document.createElement("h1");
    h.textContent = "This page could not be shown";
    const p = document.createElement("p");
    p.className = "error-detail";
    p.textContent = err?.message || String(err);
    main.append(h, p);
  }
  if (token === renderToken && main.dataset.state === "loading") main.dataset.state = "ready";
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
  window.addEventListener("popstate", () => show());
}
