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

/** Seconds a request may take before the page stops waiting (the heavy ones, maps and plans, pass their own). */
export const REQUEST_TIMEOUT_S = 15;
/** Plans, comparisons and mission starts compute on a busy pool: minutes on a big site. */
export const HEAVY_TIMEOUT_S = 600;

/** ``fetch`` that gives up after ``timeoutS``: an ApiError 0 then, as when the server cannot be reached. */
export async function fetchWithin(url, init = {}, timeoutS = REQUEST_TIMEOUT_S) {
  const controller = new AbortController();
  const timer = setTimeout(() => controller.abort(), timeoutS * 1000);
  try {
    return await fetch(url, { ...init, signal: controller.signal });
  } catch {
    throw new ApiError(0, controller.signal.aborted ? `no answer from the server within ${timeoutS} s` : "the server cannot be reached");
  } finally { clearTimeout(timer); }
}

export async function api(path, { method = "GET", json, headers: extra = {}, timeoutS = REQUEST_TIMEOUT_S } = {}) {
  const headers = { ...Auth.headers(), ...extra };
  let body;
  if (json !== undefined) { headers["Content-Type"] = "application/json"; body = JSON.stringify(json); }
  let response;
  try {
    response = await fetchWithin(API + path, { method, headers, body }, timeoutS);
  } catch (err) {
    if (err.message === "the server cannot be reached") Connection.lost();
    throw err;
  }
  if (response.status === 401) { Connection.answered(false); return Auth.ask("Your token is not valid any more: log in again."); }
  const text = await response.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = null; }
  Connection.answered(databaseAway(response.status, data));
  if (!response.ok) {
    const message = (data && (data.error || data.detail)) || `${response.status} ${response.statusText}`;
    throw new ApiError(response.status, typeof message === "string" ? message : JSON.stringify(message));
  }
  return data;
}

/** Whether an answer says the server cannot reach its database (``/health`` down, or a 503 that says so). */
function databaseAway(status, data) {
  if (status !== 503 || !data) return false;
  return data.status === "down" || /database/.test(String(data.error || ""));
}

const HEALTH_EVERY_S = 1;
const HEALTH_TIMEOUT_S = 10;
/** How long a question may go unanswered before the server is slow, then lost (commands are disabled). */
export const DEGRADED_AFTER_S = 2;
export const LOST_AFTER_S = 3.5;

/** The server connection, from answers: ``/health`` is asked every second (one question at a time), and any
 * answer counts. A question unanswered for 2 s makes it slow, for 3.5 s lost (a hang shows within 5 s: the next
 * question goes out within 1 s of the last answer); a refused connection makes it
 * lost at once. ``harp:connection`` tells the rest of the page when it is lost or back, ``harp:restarted``
 * when the server that answers is a new process (its ``started_at`` changed). */
export const Connection = {
  up: null,
  level: "connecting", // connected | degraded | lost
  waitingSince: null, // performance.now() of the oldest question not answered yet
  startedAt: null,
  asking: false,
  /** An answer came: the server is there, with its database (``databaseAway`` false) or without. */
  answered(databaseAway) {
    this.waitingSince = null;
    this.show(databaseAway ? "nodb" : "connected");
  },
  lost() { this.show("lost"); },
  silentS() { return this.waitingSince === null ? 0 : (performance.now() - this.waitingSince) / 1000; },
  /** Judge the silence of the question waiting longest (called four times a second). */
  judge() {
    const silent = this.silentS();
    if (silent > LOST_AFTER_S) this.show("lost");
    else if (silent > DEGRADED_AFTER_S && this.level === "connected") this.show("degraded");
    this.renderPill(silent);
  },
  show(level) {
    const was = this.level;
    this.level = level;
    if (level === "lost" && was !== "lost") {
      Banners.show("server", "bad", "Lost contact with the mission-control server. Retrying… Commands cannot be sent until it is back.");
      Alerts.raise("server", "critical", "Lost contact with the mission-control server");
      if (was === "nodb") Alerts.clear("database");
      this.changed(false);
    }
    if (level === "nodb" && was !== "nodb") {
      Banners.show("server", "bad", "The server cannot reach its database. Running missions fly on and their records wait; commands, plans and uploads are refused until it is back.");
      Alerts.raise("database", "critical", "The server cannot reach its database");
      if (was === "lost") Alerts.clear("server");
      this.changed(false);
    }
    if (level === "connected" && was !== "connected") {
      if (was === "lost") { Banners.flash("Connection to the server is back.", "info"); Alerts.clear("server"); }
      if (was === "nodb") { Banners.flash("The server reaches its database again.", "info"); Alerts.clear("database"); }
      Banners.clear("server");
      if (this.up !== true) this.changed(true);
    }
    document.body.dataset.server = level;
    this.renderPill(this.silentS());
  },
  renderPill(silent) {
    const pill = $("#server-status");
    const late = silent >= 1.5 ? ` · ${silent < 10 ? silent.toFixed(1) : Math.round(silent)} s` : "";
    pill.className = `pill ${{ connected: "pill-ok", degraded: "pill-wait", lost: "pill-bad", nodb: "pill-bad" }[this.level] || "pill-wait"}`;
    pill.textContent = { connected: "server: connected", degraded: `server: slow${late}`, lost: `server: LOST${late}`, nodb: "server: NO DATABASE" }[this.level] || "server: connecting…";
    pill.title = { connected: "The server answers", nodb: "The server answers but cannot reach its database" }[this.level] || `No answer from the server for ${silent.toFixed(1)} s`;
  },
  changed(up) {
    this.up = up;
    // stale data is greyed only when the server is silent: without its database, its stream still runs
    document.body.classList.toggle("server-lost", !up && this.level === "lost");
    document.dispatchEvent(new CustomEvent("harp:connection", { detail: { up } }));
  },
  async poll() {
    if (this.asking) return;
    this.asking = true;
    if (this.waitingSince === null) this.waitingSince = performance.now();
    try {
      const health = await api("/health", { timeoutS: HEALTH_TIMEOUT_S });
      if (health && health.started_at) {
        if (this.startedAt !== null && health.started_at !== this.startedAt) document.dispatchEvent(new CustomEvent("harp:restarted"));
        this.startedAt = health.started_at;
      }
    } catch { /* judge() tells how long it is silent */ } finally { this.asking = false; }
  },
  start() {
    setInterval(() => this.poll(), HEALTH_EVERY_S * 1000);
    setInterval(() => this.judge(), 250);
    return this.poll();
  },
};
