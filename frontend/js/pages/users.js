// Users (admins only): the accounts with role and state; add a user, change a role, disable
// or re-enable an account, end a user's sessions (log them out everywhere), reset a password
// (to one the admin types, or a one-time link the user opens to set their own). The backend enforces the rules (no self-demotion or -disable,
// the last enabled admin stays); the page disables what it already knows is refused.

import { del, get, patch, post } from "../api.js";
import { field, fmtTime, h, toast } from "../ui.js";

const ROLES = ["viewer", "operator", "admin"];

export async function render(root, ctx) {
  root.append(h("h1", {}, "Users"));
  if (!ctx.me || ctx.me.role !== "admin") {
    root.append(h("p", { class: "empty" }, `Only admins manage users; you are ${ctx.me ? ctx.me.role : "not logged in"}.`));
    return null;
  }
  const msg = h("p", { id: "users-msg", role: "status", "aria-live": "polite" });
  const tableSlot = h("div", { class: "table-wrap" });
  const resetSlot = h("div", { id: "reset-slot" });
  root.append(addForm(reload), msg, tableSlot, resetSlot);

  function say(text, kind) {
    msg.textContent = text;
    msg.className = kind === "error" ? "error" : "ok";
  }

  async function reload() {
    let users;
    try { users = await get("/api/auth/users"); } catch (e) { say(e.message, "error"); return; }
    tableSlot.replaceChildren(table(users));
  }

  async function change(name, body, done) {
    try {
      const u = await patch(`/api/auth/users/${encodeURIComponent(name)}`, body);
      say(done(u), "ok");
    } catch (e) { say(`${name}: ${e.message}`, "error"); }
    await reload();
  }

  function table(users) {
    const admins = users.filter((u) => u.role === "admin" && !u.disabled).length;
    return h("table", { class: "data users", id: "users" },
      h("caption", {}, `${users.length} accounts`),
      h("thead", {}, h("tr", {}, ["User", "Role", "State", "Password", "Created", "Actions"].map((c) => h("th", { scope: "col" }, c)))),
      h("tbody", {}, users.map((u) => row(u, admins))));
  }

  function row(u, admins) {
    const self = u.username === ctx.me.username;
    const lastAdmin = u.role === "admin" && !u.disabled && admins <= 1;
    // Why the role and disable controls are off for this row (null: allowed).
    const why = self ? "your own account" : lastAdmin ? "the last enabled admin" : null;
    const roleSel = h("select", { "aria-label": `Role of ${u.username}`, disabled: why !== null },
      ROLES.map((r) => h("option", { value: r, selected: r === u.role }, r)));
    roleSel.addEventListener("change", () => change(u.username, { role: roleSel.value },
      (x) => `${x.username} is ${x.role} now (from their next request).`));
    const toggle = u.disabled
      ? h("button", { type: "button", onclick: () => change(u.username, { disabled: false },
        (x) => `${x.username} enabled: they can log in again.`) }, "Enable")
      : h("button", { type: "button", class: "danger", disabled: why !== null,
        onclick: () => change(u.username, { disabled: true },
          (x) => `${x.username} disabled: their sessions ended and they cannot log in.`) }, "Disable");
    toggle.setAttribute("aria-label", `${toggle.textContent} ${u.username}`);
    const reset = h("button", { type: "button", disabled: self, "aria-label": `Reset password of ${u.username}`,
      onclick: () => showReset(u) }, "Reset password");
    const logout = h("button", { type: "button", disabled: self, "aria-label": `End the sessions of ${u.username}`,
      onclick: async () => {
        try { say((await del(`/api/auth/users/${encodeURIComponent(u.username)}/sessions`)).message, "ok"); }
        catch (e) { say(`${u.username}: ${e.message}`, "error"); }
      } }, "End sessions");
    return h("tr", { "data-user": u.username, class: u.disabled ? "disabled-user" : "" },
      h("th", { scope: "row" }, u.username, self ? h("span", { class: "tag" }, "you") : null),
      h("td", {}, roleSel),
      h("td", { class: "user-state" }, u.disabled ? h("span", { class: "tag off" }, "disabled") : "active"),
      h("td", {}, u.password_set ? "set" : h("span", { class: "hint" }, "not set (waits for a one-time link)")),
      h("td", {}, fmtTime(u.created_at)),
      h("td", {}, h("div", { class: "row-actions" }, toggle, logout, reset), h("small", { class: "why" }, why || "")));
  }

  function showReset(u) {
    const pw = h("input", { type: "password", autocomplete: "new-password", minlength: 8, id: "reset-pw" });
    const out = h("div", { class: "reset-result", role: "status" });
    const form = h("form", { class: "card narrow", "aria-labelledby": "reset-title" },
      h("h2", { id: "reset-title" }, `Reset the password of ${u.username}`),
      h("p", { class: "hint" }, "Ends their sessions at once. Type a new password, or leave it empty to get a one-time link with which they set their own (it works once)."),
      field("New password (empty: one-time link)", pw),
      h("div", { class: "form-actions" }, h("button", { type: "submit", class: "primary" }, "Reset password"),
        h("button", { type: "button", class: "link", onclick: () => resetSlot.replaceChildren() }, "Close")),
      out);
    form.addEventListener("submit", async (ev) => {
      ev.preventDefault();
      out.replaceChildren();
      const body = pw.value ? { new_password: pw.value } : {};
      try {
        const r = await post(`/api/auth/users/${encodeURIComponent(u.username)}/password`, body);
        pw.value = "";
        out.append(h("p", { class: "ok" }, r.message));
        if (r.login_url) {
          // The backend builds it from the address this console was opened with.
          const link = h("input", { readonly: true, value: r.login_url, class: "mono", id: "reset-link",
            size: 60, onfocus: (e) => e.target.select() });
          out.append(field(`One-time link for ${u.username}`, link, "give it to them; it logs them in once and asks for a new password"),
            h("button", { type: "button", onclick: async () => {
              try { await navigator.clipboard.writeText(r.login_url); toast("Link copied", "ok"); }
              catch { link.select(); toast("Select the link and copy it (Ctrl+C)", "warn"); }
            } }, "Copy link"));
        }
      } catch (e) { out.append(h("p", { class: "error" }, e.message)); }
      await reload();
    });
    resetSlot.replaceChildren(form);
    pw.focus();
  }

  await reload();
  return null;
}

function addForm(reload) {
  const name = h("input", { id: "new-username", autocomplete: "off", required: true, pattern: "[A-Za-z0-9_.\\-]{1,64}" });
  const role = h("select", { id: "new-role" }, ROLES.map((r) => h("option", { value: r, selected: r === "operator" }, r)));
  const pw = h("input", { id: "new-password", type: "password", autocomplete: "new-password", minlength: 8, required: true });
  const err = h("p", { class: "error", role: "alert" });
  const form = h("form", { class: "card", "aria-labelledby": "add-title" },
    h("h2", { id: "add-title" }, "Add a user"),
    h("div", { class: "form-grid" }, field("User name", name, "letters, digits, _ . -"), field("Role", role),
      field("Password", pw, "at least 8 characters")),
    h("button", { type: "submit", class: "primary" }, "Add user"), err);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    err.textContent = "";
    try {
      const u = await post("/api/auth/users", { username: name.value.trim(), password: pw.value, role: role.value });
      toast(`${u.username} added (${u.role})`, "ok");
      name.value = ""; pw.value = "";
      await reload();
    } catch (e) { err.textContent = e.message; }
  });
  return form;
}
