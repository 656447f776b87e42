// Sign-in page: e-mail and password -> POST /api/session (sets the HttpOnly session
// cookie), then on to where the visitor was going.

import { api, rememberSession } from "./api.js";
import { el, setChildren } from "./util.js";

const REASONS = {
  "signed-out": "You are signed out.",
  "password-changed": "Your password was changed: sign in again with the new one.",
  "password-set": "Your password is set: sign in with your e-mail and it.",
};

function keysRevoked(search) {
  // what the password change answered: how many of your API keys it revoked
  const raw = search.get("keys_revoked");
  if (raw === null || !/^\d+$/.test(raw)) return "";
  const n = Number(raw);
  return n === 0 ? " No API key was revoked."
    : ` ${n} API key${n === 1 ? " was" : "s were"} revoked.`;
}

function safeNext(next) {
  // only a page of this dashboard (no open redirect): the URL parser resolves `next` the way
  // the browser will (a backslash, tab or newline after the first "/" makes another host), and the
  // result is kept only when its origin is this dashboard's
  if (!next) return "/runs";
  let target;
  try {
    target = new URL(next, location.origin);
  } catch {
    return "/runs";
  }
  if (target.origin !== location.origin || !next.startsWith("/")
      || target.pathname.startsWith("/sign-in")) {
    return "/runs";
  }
  return target.pathname + target.search + target.hash;
}

export async function render(main, { search }) {
  document.body.classList.add("signed-out");
  const email = el("input", { type: "email", id: "signin-email", name: "email",
                              autocomplete: "username", required: "" });
  const password = el("input", { type: "password", id: "signin-password", name: "password",
                                 autocomplete: "current-password", required: "" });
  const error = el("p", { class: "error-detail", id: "signin-error", role: "alert" });
  const submit = el("button", { type: "submit", class: "primary" }, "Sign in");
  const form = el("form", { class: "signin-form", id: "signin-form" },
    el("label", { for: "signin-email" }, "E-mail"), email,
    el("label", { for: "signin-password" }, "Password"), password,
    submit, error);
  const reason = REASONS[search.get("reason")];
  setChildren(main,
    el("h1", {}, "Sign in"),
    reason ? el("p", { class: "hint", id: "signin-reason" }, reason + keysRevoked(search)) : "",
    form,
    el("p", { class: "hint" }, "No account yet? On a new installation `dpflex serve` prints a ",
      "one-time sign-in link; an administrator can also create users with ",
      el("code", {}, "dpflex users create"), "."));
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    error.textContent = "";
    submit.disabled = true;
    try {
      const session = await api("/api/session", {
        method: "POST", anonymous: true,
        json: { email: email.value, password: password.value },
      });
      rememberSession(session);
      location.assign(safeNext(search.get("next")));
    } catch (err) {
      error.textContent = err.message;
      password.value = "";
      password.focus();
    } finally {
      submit.disabled = false;
    }
  });
  email.focus();
  return () => document.body.classList.remove("signed-out");
}
