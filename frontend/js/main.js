// The dashboard's entry point: routes, links, the error banner, the health line, the
// time-zone switch (UTC or site) and who is signed in (an anonymous visitor is sent to
// the sign-in page; admins see the Users and Audit log entries).

import { api, currentSession, rememberSession } from "./api.js";
import { loadPlotly } from "./charts.js";
import { installNotice } from "./notice.js";
import { installLinks, route, show } from "./router.js";
import { setTimeZonePreference, timeZonePreference } from "./util.js";

route(/^\/$/, "runs", () => import("./runs.js"));
route(/^\/runs$/, "runs", () => import("./runs.js"));
route(/^\/runs\/(\d+)$/, "runs", () => import("./runpage.js"));
route(/^\/new-run$/, "new-run", () => import("./newrun.js"));
route(/^\/fleets$/, "fleets", () => import("./fleets.js"));
route(/^\/fleets\/(\d+)$/, "fleets", () => import("./buildings.js"));
route(/^\/profiles$/, "profiles", () => import("./profiles.js"));
route(/^\/compare$/, "compare", () => import("./compare.js"));
route(/^\/live$/, "live", () => import("./livesession.js"));
route(/^\/live\/(\d+)$/, "live", () => import("./livesession.js"));
route(/^\/sign-in$/, "sign-in", () => import("./signin.js"));
route(/^\/account$/, "account", () => import("./account.js"));
route(/^\/users$/, "users", () => import("./users.js"));
route(/^\/audit$/, "audit", () => import("./audit.js"));

async function health() {
  const node = document.getElementById("health");
  try {
    const h = await api("/api/health");
    node.textContent = `server ${h.status} · v${h.version}`;
    node.className = "health ok";
  } catch (err) {
    node.textContent = `server problem: ${err.message}`;
    node.className = "health bad";
  }
}

async function account() {
  const node = document.getElementById("account");
  if (location.pathname === "/sign-in") return;
  const session = await currentSession();  // a 401 goes to the sign-in page
  const signOut = document.createElement("button");
  signOut.type = "button";
  signOut.id = "sign-out";
  signOut.className = "link-button";
  signOut.textContent = "Sign out";
  signOut.addEventListener("click", async () => {
    await api("/api/session", { method: "DELETE" });
    rememberSession(null);
    location.assign("/sign-in?reason=signed-out");
  });
  const who = document.createElement("span");
  who.id = "account-email";
  who.textContent = `${session.user.email} · ${session.organisation.name} · ${session.user.role}`;
  node.replaceChildren(who, " ", signOut);
  for (const item of document.querySelectorAll("[data-admin]")) item.hidden = session.scope !== "admin";
}

function timeZoneSwitch() {
  const button = document.getElementById("time-zone");
  const label = () => {
    const site = timeZonePreference() === "site";
    button.textContent = site ? "Times: site" : "Times: UTC";
    button.setAttribute("aria-pressed", String(site));
    button.setAttribute("aria-label", site ? "Times are shown in each site's time; switch to UTC"
      : "Times are shown in UTC; switch to each site's time");
  };
  label();
  button.addEventListener("click", () => {
    setTimeZonePreference(timeZonePreference() === "site" ? "utc" : "site");
    label();
    show();  // the view again, every time in the chosen zone
  });
}

installNotice();
installLinks();
timeZoneSwitch();
account().catch(() => { /* a 401 has already sent the visitor to the sign-in page */ });
show();
health();
loadPlotly().catch(() => { /* said where a chart is drawn */ });
