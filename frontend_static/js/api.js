/* The REST API under /api/v1: requests, the logged-in caller and the server connection.
 *
 * The page logs in once; the server keeps the token in an HttpOnly cookie, which every request, WebSocket,
 * download and the 3-D view's iframe then carry. Scripts use Authorization: Bearer. */
import { $ } from "./dom.js";
import { Alerts, Banners } from "./alerts.js";

export const API = "/api/v1";
const ROLES = ["viewer", "analyst", "operator", "admin"];

export class ApiError extends Error {
  constructor(status, message) { super(message); this.status = status; }
}

export const Auth = {
  token: null,
  who: null, // {name, role, token_id}
  headers() { return this.token ? { Authorization: `Bearer ${this.token}` } : {}; },
  /** Whether the caller's role is ``role`` or a higher one (what the server checks too). */
  can(role) { return !!this.who && ROLES.indexOf(this.who.role) >= ROLES.indexOf(role); },
  async check() {
    const response = await fetch(`${API}/auth/me`, { headers: this.headers() });
    if (response.status === 401) return false;
    this.who = await response.json();
    $("#who").textContent = `${this.who.name} (${this.who.role})`;
    document.body.dataset.role = this.who.role;
    return true;
  },
  ask(message) {
    const dialog = $("#login");
    $("#login-error").textContent = message || "";
    if (!dialog.open) dialog.showModal();
    return new Promise(() => {}); // the page reloads once logged in
  },
  async login(token) {
    const response = await fetch(`${API}/auth/login`, {
      method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify({ token }),
    });
    if (!response.ok) {
      const data = await response.json().catch(() => ({}));
      $("#login-error").textContent = data.error || `${response.status} ${response.statusText}`;
      return;
    }
    location.reload();
  },
};

export async function api(path, { method = "GET", json } = {}) {
  const headers = { ...Auth.headers() };
  let body;
  if (json !== undefined) { headers["Content-Type"] = "application/json"; body = JSON.stringify(json); }
  let response;
  try {
    response = await fetch(API + path, { method, headers, body });
  } catch {
    Connection.lost();
    throw new ApiError(0, "the server cannot be reached");
  }
  Connection.ok();
  if (response.status === 401) return Auth.ask("Your token is not valid any more: log in again.");
  const text = await response.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = null; }
  if (!response.ok) {
    const message = (data && (data.error || data.detail)) || `${response.status} ${response.statusText}`;
    throw new ApiError(response.status, typeof message === "string" ? message : JSON.stringify(message));
  }
  return data;
}

/** The server connection: health polled every 4 s; commands are disabled while it is lost (``harp:connection``
 * tells the rest of the page). */
export const Connection = {
  up: null,
  ok() {
    if (this.up === false) {
      Banners.flash("Connection to the server is back.", "info");
      Alerts.clear("server");
    }
    if (this.up !== true) this.changed(true);
    Banners.clear("server");
    const pill = $("#server-status");
    pill.className = "pill pill-ok";
    pill.textContent = "server: connected";
  },
  lost() {
    if (this.up !== false) {
      Banners.show("server", "bad", "Lost contact with the mission-control server. Retrying… Commands cannot be sent until it is back.");
      Alerts.raise("server", "critical", "Lost contact with the mission-control server");
      this.changed(false);
    }
    const pill = $("#server-status");
    pill.className = "pill pill-bad";
    pill.textContent = "server: LOST";
  },
  changed(up) {
    this.up = up;
    document.body.classList.toggle("server-lost", !up);
    document.dispatchEvent(new CustomEvent("harp:connection", { detail: { up } }));
  },
  async poll() {
    try { await api("/health"); } catch { /* lost() already said so */ }
  },
};
