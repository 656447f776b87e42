// Users (/users, admins only): the organisation's users with role, created, last sign-in
// and state; create one (e-mail, role, a first password the admin passes on); change a
// role; delete a user (their sessions and keys end with them). The API keeps the last
// admin (409) and answers 403 to anyone else, said here as "admins only".

import { api, currentSession, isAborted, latestOnly, meta } from "./api.js";
import { showError } from "./notice.js";
import { dataTable } from "./table.js";
import { confirmButton, el, fmtDate, setChildren } from "./util.js";

const ROLE_WORDS = { viewer: "reads runs, fleets and profiles",
                     operator: "also uploads, runs, cancels and deletes",
                     admin: "also manages users, keys, the budget and reads the audit log" };

/** The "admins only" answer of an admin page (shown on a 403). */
export function adminsOnly(main, title, session, what) {
  setChildren(main, el("h1", {}, title),
    el("div", { class: "warn-box", id: "admins-only", role: "alert" },
      el("p", {}, el("strong", {}, "Admins only. "),
        `${what} of ${session.organisation.name} are for its admins; you are signed in as `,
        `${session.user.email} (${session.user.role}${session.via === "key" ? ", with a key" : ""}).`),
      el("p", {}, "Ask an admin of your organisation, or go back to the ",
        el("a", { href: "/runs" }, "runs"), ".")));
  main.dataset.state = "ready";
}

export async function render(main, { signal }) {
  const [session, { roles }] = await Promise.all([currentSession(), meta()]);
  const ask = latestOnly(signal);  // a refresh after a change replaces one still on its way
  let users;
  try {
    users = await api("/api/users", { signal: ask() });
  } catch (err) {
    if (err.status === 403) { adminsOnly(main, "Users", session, "The users"); return; }
    throw err;
  }
  const list = el("div", { id: "user-list" });
  const made = el("div", { id: "user-created", "aria-live": "polite" });
  const formError = el("p", { class: "error-detail", id: "user-error", role: "alert" });
  const email = el("input", { type: "email", id: "user-email", name: "email", required: "",
    maxlength: "320", autocomplete: "off" });
  const role = el("select", { id: "user-role", name: "role" },
    roles.map((r) => el("option", { value: r }, `${r}: ${ROLE_WORDS[r] ?? r}`)));
  role.value = "operator";
  const password = el("input", { type: "password", id: "user-password", name: "password",
    required: "", minlength: "10", autocomplete: "new-password" });
  const form = el("form", { id: "user-form", class: "signin-form" },
    el("label", { for: "user-email" }, "E-mail"), email,
    el("label", { for: "user-role" }, "Role"), role,
    el("label", { for: "user-password" }, "First password (at least 10 characters)"), password,
    el("p", { class: "hint" }, "Pass it on by a safe channel; they change it under Account."),
    el("button", { type: "submit", class: "primary" }, "Create user"), formError);

  setChildren(main,
    el("h1", {}, "Users"),
    el("p", { class: "lede" }, `The users of ${session.organisation.name}. A role change `,
      "caps the user's API keys at once; deleting a user ends their sessions and keys. ",
      "Last sign-in comes from the ", el("a", { href: "/audit?action=sign_in" }, "audit log"), "."),
    list,
    el("section", { "aria-labelledby": "new-user-h" },
      el("h2", { id: "new-user-h" }, "New user"), form, made));

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    formError.textContent = "";
    try {
      const user = await api("/api/users", { method: "POST", json: {
        email: email.value.trim(), role: role.value, password: password.value } });
      setChildren(made, el("p", { class: "notice-inline", id: "user-created-note" },
        `Created ${user.email} (${user.role}). They sign in with this e-mail and the first `,
        "password you chose."));
      form.reset();
      role.value = "operator";
      await refresh();
    } catch (err) {
      formError.textContent = err.message;
    }
  });

  async function refresh() {
    try {
      renderUsers(await api("/api/users", { signal: ask() }));
    } catch (err) {
      if (isAborted(err)) return;
      setChildren(list, el("p", { class: "error-detail" }, err.message));
    }
  }

  function roleControl(u) {
    const me = u.id === session.user.id;
    const select = el("select", { "aria-label": `Role of ${u.email}`, dataset: { role: u.id },
      disabled: me, title: me ? "your own role: another admin changes it" : null },
    roles.map((r) => el("option", { value: r }, r)));
    select.value = u.role;
    select.addEventListener("change", async () => {
      select.disabled = true;
      try {
        await api(`/api/users/${u.id}`, { method: "PATCH", json: { role: select.value } });
      } catch (err) {
        showError(err);
      }
      await refresh();
    });
    return select;
  }

  function renderUsers(rows) {
    const me = (u) => u.id === session.user.id;
    setChildren(list, dataTable(rows, [
      { head: "e-mail", rowHeader: true,
        cell: (u) => [u.email, me(u) ? el("span", { class: "hint" }, " (you)") : null] },
      { head: "role", cell: roleControl },
      { head: "created", cell: (u) => fmtDate(u.created_at) },
      { head: "last sign-in", class: "last-sign-in",
        cell: (u) => (u.last_sign_in_at ? fmtDate(u.last_sign_in_at) : "never") },
      { head: "state", class: "state", cell: (u) => (u.has_password ? "password set"
        : "no password yet (a one-time link or a key only)") },
      { head: "actions", cell: (u) => (me(u) ? "" : confirmButton("Delete", "Confirm delete", async () => {
        try {
          await api(`/api/users/${u.id}`, { method: "DELETE" });
        } catch (err) {
          showError(err);
        }
        await refresh();
      }, { "aria-label": `Delete user ${u.email}` })) },
    ], { id: "users-table", row: (u) => ({ dataset: { user: u.id, email: u.email } }) }));
  }

  renderUsers(users);
  main.dataset.state = "ready";
}
