// Account: your API keys (list, create: the key is shown once, revoke), your password
// (changing it ends every session of yours, this one too), the organisation's privacy
// budget, its compressor defaults and its PV sources (admins set them).

import { api, currentSession, isAborted, latestOnly, meta, rememberSession } from "./api.js";
import { compressorPanel } from "./compressor.js";
import { showError } from "./notice.js";
import { budgetPanel, sourcesPanel } from "./releases.js";
import { dataTable } from "./table.js";
import { confirmButton, el, fmtDate, setChildren } from "./util.js";

export async function render(main, { search, signal } = {}) {
  const [session, names] = await Promise.all([currentSession(), meta()]);
  const askKeys = latestOnly(signal);  // a refresh after a change replaces one still on its way
  // a first password (signed in with the one-time link) replaces none, so it revokes no key
  const firstPassword = !session.user.has_password;
  const scopes = names.key_scopes[session.user.role] || ["read"];
  const list = el("div", { id: "key-list" }, el("p", { class: "hint" }, "Loading keys…"));
  const shown = el("div", { id: "new-key", "aria-live": "polite" });
  const scope = el("select", { id: "key-scope", name: "scope" },
    ...scopes.map((s) => el("option", { value: s }, s)));
  const expires = el("input", { type: "number", id: "key-expires", min: "1", max: "3650",
                                placeholder: "never" });
  const label = el("input", { type: "text", id: "key-label", maxlength: "200" });
  const create = el("form", { id: "key-form", class: "row" },
    el("label", { for: "key-scope" }, "Scope"), scope,
    el("label", { for: "key-expires" }, "Expires after (days)"), expires,
    el("label", { for: "key-label" }, "Label"), label,
    el("button", { type: "submit", class: "primary" }, "Create key"));
  const current = el("input", { type: "password", id: "password-current",
                                autocomplete: "current-password" });
  const next = el("input", { type: "password", id: "password-new", autocomplete: "new-password",
                             minlength: "10", required: "" });
  const revokeKeys = el("input", { type: "checkbox", id: "password-revoke-keys" });
  const passwordError = el("p", { class: "error-detail", id: "password-error", role: "alert" });
  const passwordForm = el("form", { id: "password-form", class: "signin-form" },
    session.user.has_password ? [el("label", { for: "password-current" }, "Current password"),
      current] : el("p", { class: "hint" }, "You have no password yet (you signed in with a ",
      "one-time link): set one to sign in with your e-mail next time."),
    el("label", { for: "password-new" }, "New password (at least 10 characters)"), next,
    firstPassword ? "" : el("label", { class: "check" }, revokeKeys,
      " Also revoke all my API keys (tick this if someone else may have known the old ",
      "password: a key they made would outlive it; unticked, your scripts keep running)"),
    el("button", { type: "submit" }, firstPassword ? "Set password" : "Change password"),
    passwordError);
  const prompt = firstPassword ? el("p", { class: "notice-inline", id: "set-password-prompt" },
    "Welcome. Set a password first (",
    el("a", { href: "#password-h" }, "below"),
    "): the one-time link does not work twice, and without a password you cannot sign in ",
    "again once this session ends.") : "";

  setChildren(main,
    el("h1", {}, "Account"),
    el("p", { class: "lede" }, `${session.user.email}, ${session.user.role} of `,
      `${session.organisation.name}.`),
    prompt,
    el("section", { "aria-labelledby": "keys-h" },
      el("h2", { id: "keys-h" }, "API keys"),
      el("p", { class: "hint" }, "Scripts send a key as ",
        el("code", {}, "Authorization: Bearer dpf_…"), ". A key is shown once, when it is ",
        "created; only its hash is stored."),
      create, shown, list),
    el("section", { id: "budget", "aria-labelledby": "budget-h" },
      el("h2", { id: "budget-h" }, `Privacy budget of ${session.organisation.name}`),
      budgetPanel(session)),
    el("section", { id: "compressor", "aria-labelledby": "compressor-h" },
      el("h2", { id: "compressor-h" }, `Compressor defaults of ${session.organisation.name}`),
      compressorPanel(session)),
    el("section", { id: "sources", "aria-labelledby": "sources-h" },
      el("h2", { id: "sources-h" }, "PV sources"),
      sourcesPanel(session)),
    el("section", { "aria-labelledby": "password-h" },
      el("h2", { id: "password-h" }, "Password"),
      el("p", { class: "hint" }, "Changing it signs you out everywhere."), passwordForm));
  if (firstPassword && search && search.get("welcome")) next.focus();

  create.addEventListener("submit", async (event) => {
    event.preventDefault();
    try {
      const body = { scope: scope.value };
      if (expires.value) body.expires_days = Number(expires.value);
      if (label.value.trim()) body.label = label.value.trim();
      const key = await api("/api/keys", { method: "POST", json: body });
      const code = el("code", { id: "new-key-value" }, key.key);
      setChildren(shown, el("p", { class: "notice-inline" },
        "Your new key (copy it now: it is not shown again): "), code);
      refresh();
    } catch (err) {
      showError(err);
    }
  });

  passwordForm.addEventListener("submit", async (event) => {
    event.preventDefault();
    passwordError.textContent = "";
    try {
      const changed = await api("/api/users/me/password", { method: "POST", json: {
        current_password: current.value || null, new_password: next.value,
        revoke_api_keys: firstPassword ? false : revokeKeys.checked } });
      rememberSession(null);
      const reason = firstPassword ? "password-set" : "password-changed";
      location.assign(`/sign-in?reason=${reason}&keys_revoked=${changed.api_keys_revoked}`);
    } catch (err) {
      passwordError.textContent = err.message;
    }
  });

  async function refresh() {
    try {
      renderKeys(await api("/api/keys", { signal: askKeys() }));
    } catch (err) {
      if (isAborted(err)) return;
      setChildren(list, el("p", { class: "error-detail" }, err.message));
    }
  }

  function renderKeys(keys) {
    if (!keys.length) {
      setChildren(list, el("p", { class: "hint" }, "No keys yet."));
      return;
    }
    setChildren(list, dataTable(keys, [
      { head: "Key", cell: (k) => el("code", {}, `dpf_${k.id}_…`) },
      { head: "Scope", cell: (k) => k.scope },
      { head: "Label", cell: (k) => k.label || "" },
      { head: "User", cell: (k) => k.user_email },
      { head: "Created", cell: (k) => fmtDate(k.created_at) },
      { head: "Expires", cell: (k) => (k.expires_at ? fmtDate(k.expires_at) : "never") },
      { head: "Last used", cell: (k) => (k.last_used_at ? fmtDate(k.last_used_at) : "not yet") },
      { head: "State", cell: (k) => (k.revoked_at ? `revoked ${fmtDate(k.revoked_at)}`
        : k.active ? "active" : "expired") },
      { head: "", cell: (k) => (k.active ? confirmButton("Revoke", "Really revoke?", async () => {
        await api(`/api/keys/${k.id}`, { method: "DELETE" });
        refresh();
      }, { "data-revoke": k.id }) : "") },
    ], { id: "keys-table", row: (k) => ({ dataset: { key: k.id } }) }));
  }

  refresh();
}
