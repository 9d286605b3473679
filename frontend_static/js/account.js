/* The account dialog (the name in the top bar): log out; for admins, the API tokens: make one (shown once),
 * list them, revoke one. Page sessions are not listed: they end at logout or when their token is revoked. */
import { $, el } from "./dom.js";
import { Auth, api } from "./api.js";
import { Banners } from "./alerts.js";

export function wireAccount() {
  const dialog = $("#account");
  $("#who").addEventListener("click", () => { render().catch(Banners.error); dialog.showModal(); });
  $("#account-close").addEventListener("click", () => dialog.close());
  $("#logout").addEventListener("click", logout);
  $("#token-form").addEventListener("submit", makeToken);
}

async function logout() {
  try { await api("/auth/logout", { method: "POST" }); } catch (err) { Banners.error(err); return; }
  location.reload(); // the login form again
}

async function render() {
  $("#account-who").textContent = Auth.who ? `Logged in as ${Auth.who.name}, role ${Auth.who.role}.` : "";
  $("#token-made").hidden = true;
  const admin = Auth.can("admin");
  $("#tokens").hidden = !admin;
  if (admin) await listTokens();
}

async function listTokens() {
  const tokens = (await api("/tokens")).filter((t) => t.expires_at === null && t.revoked_at === null);
  $("#token-list tbody").replaceChildren(...tokens.map((t) => el("tr", { "data-token": t.id },
    el("td", { text: t.id }), el("td", { text: t.name }), el("td", { text: t.role }),
    el("td", { text: `${t.prefix}…` }), el("td", { text: new Date(t.created_at).toLocaleDateString() }),
    el("td", {}, t.id === Auth.who.token_id ? el("span", { class: "muted", text: "yours" })
      : el("button", { type: "button", class: "secondary", text: "Revoke", onclick: () => revoke(t) })))));
}

async function makeToken(event) {
  event.preventDefault();
  const body = { name: $("#token-name").value.trim(), role: $("#token-role").value };
  try {
    const made = await api("/tokens", { method: "POST", json: body });
    const shown = $("#token-made");
    shown.replaceChildren(`Token for ${made.name} (${made.role}), shown this once: `, el("code", { text: made.token }));
    shown.hidden = false;
    $("#token-name").value = "";
    await listTokens();
  } catch (err) { Banners.flash(`No token made: ${err.message}`, "bad"); }
}

async function revoke(token) {
  if (!confirm(`Revoke the token of ${token.name} (${token.role})? It stops working at once, on every page it opened.`)) return;
  try {
    await api(`/tokens/${token.id}`, { method: "DELETE" });
    await listTokens();
  } catch (err) { Banners.flash(`Not revoked: ${err.message}`, "bad"); }
}
