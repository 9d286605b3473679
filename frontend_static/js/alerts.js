/* What the page tells the operator.
 *
 * Banners: the state of things now (server lost, the team asks for an operator), shown while true.
 * Alerts: every warning and fault, kept until acknowledged, with its time, module and an unread count; a
 * critical one flashes the alert button and beeps until acknowledged. A mission's alerts are the server's:
 * one per root cause with what followed from it, acknowledged through the API and the same on every console.
 * The page keeps its own only for what the server cannot say (the server itself lost, a low battery seen
 * here), in this browser's storage. */
import { $, el } from "./dom.js";

export const Banners = {
  show(key, level, text, { dismiss = false } = {}) {
    let node = document.getElementById(`banner-${key}`);
    if (!node) {
      node = el("div", { id: `banner-${key}`, role: "alert" });
      $("#banners").append(node);
    }
    node.className = `banner ${level}`;
    node.replaceChildren(el("span", { text }));
    if (dismiss) node.append(el("button", { text: "dismiss", onclick: () => node.remove() }));
  },
  clear(key) { document.getElementById(`banner-${key}`)?.remove(); },
  flash(text, level = "info") {
    this.show("flash", level, text, { dismiss: true });
    clearTimeout(this._flashTimer);
    this._flashTimer = setTimeout(() => this.clear("flash"), 6000);
  },
  error(err) { this.flash(err instanceof Error ? err.message : String(err), "bad"); },
};

const STORE = "harp.alerts";
const KEEP = 200;

export const Alerts = {
  items: [], // {id, key, level: "critical" | "warning", module, text, at (ms), cleared (ms), acked}
  nextId: 1,

  load() {
    try { this.items = JSON.parse(localStorage.getItem(STORE) || "[]"); } catch { this.items = []; }
    this.nextId = 1 + Math.max(0, ...this.items.map((a) => a.id));
    this.render();
  },
  save() {
    this.items = this.items.slice(-KEEP);
    const local = this.items.filter((a) => !a.server);
    try { localStorage.setItem(STORE, JSON.stringify(local)); } catch { /* storage full or off: keep in memory */ }
  },
  /** Acknowledges a server's alert, and whether this caller may (set by main.js: the API module imports this one). */
  serverAck: async () => {},
  canAck: () => false,
  acking: new Set(), // ids of server alerts whose acknowledgement is on its way
  /** The server's alerts of mission ``missionId``, as it holds them now. */
  sync(missionId, alerts) {
    const fresh = new Map(alerts.map((a) => [a.id, a]));
    this.items = this.items.filter((a) => !(a.server && a.mission === missionId && fresh.has(a.server)));
    for (const a of alerts) this.items.push({ ...fromServer(a), acked: a.acked_by !== null || this.acking.has(a.id) });
    this.items.sort((a, b) => a.at - b.at);
    this.render();
  },
  /** One alert the server raised or changed (from the mission stream). */
  upsert(alert) { this.sync(alert.mission_id, [alert]); },
  /** Raise the alert ``key``: once per occurrence of its condition. While the condition lasts (not cleared), the
   * alert's text follows it until acknowledged, and an acknowledged one stays quiet; once cleared, it can come
   * back as a new alert. */
  raise(key, level, text, { module = null } = {}) {
    const last = this.items.findLast((a) => a.key === key);
    if (last && !last.cleared) {
      if (last.acked || (last.text === text && (last.level === level || level !== "critical"))) return;
      last.text = text;
      if (level === "critical") last.level = level;
    } else {
      this.items.push({ id: this.nextId++, key, level, module, text, at: Date.now(), cleared: null, acked: false });
    }
    this.save();
    this.render();
  },
  /** The condition behind ``key`` is over: the alert stays until acknowledged, marked as cleared. */
  clear(key) {
    const open = this.items.findLast((a) => a.key === key && !a.cleared);
    if (!open) return;
    open.cleared = Date.now();
    this.save();
    this.render();
  },
  ack(id) {
    const alert = this.items.find((a) => a.id === id);
    if (!alert) return;
    if (alert.server) {
      if (alert.acked || !this.canAck()) return;
      const id = alert.server;
      this.acking.add(id); // a poll answered before the acknowledgement lands does not bring it back
      this.serverAck(id).then((fresh) => { this.acking.delete(id); if (fresh) this.upsert(fresh); })
        .catch(() => { this.acking.delete(id); alert.acked = false; this.render(); });
    }
    alert.acked = true; // shown at once; for a server's alert its answer says who acknowledged it
    this.save();
    this.render();
  },
  ackAll() {
    this.items.filter((a) => !a.acked).forEach((a) => this.ack(a.id));
  },
  unread() { return this.items.filter((a) => !a.acked); },

  render() {
    const unread = this.unread();
    const critical = unread.some((a) => a.level === "critical");
    const bell = $("#alert-bell");
    if (!bell) return;
    $("#alert-count").textContent = String(unread.length);
    bell.classList.toggle("unread", unread.length > 0);
    bell.classList.toggle("critical", critical);
    bell.title = unread.length ? `${unread.length} alert(s) to acknowledge (A acknowledges all)` : "No alerts to acknowledge";
    const list = $("#alert-list");
    const rows = [...this.items].reverse().slice(0, 60).map((a) => el("li", {
      class: `alert ${a.level}${a.acked ? " acked" : ""}`, "data-alert": a.id, "data-key": a.key,
    },
    el("span", { class: "t", text: new Date(a.at).toLocaleTimeString() }),
    el("span", { class: "lvl", text: a.level === "critical" ? "CRITICAL" : "warning" }),
    el("span", { class: "mod", text: a.module || "team" }),
    el("span", { class: "txt" }, a.text + (a.cleared ? " (cleared)" : ""),
      ...(a.consequences || []).map((c) => el("small", { class: "then", text: `→ ${c.t_s.toFixed(1)} s: ${c.text}` }))),
    a.acked ? el("span", { class: "muted", text: a.ackedBy ? `acknowledged by ${a.ackedBy}` : "acknowledged" })
      : a.server && !this.canAck() ? el("span", { class: "muted", text: "for an operator", title: "An operator acknowledges the team's alerts, for every console" })
        : el("button", { type: "button", text: "Acknowledge", onclick: () => this.ack(a.id) })));
    list.replaceChildren(...(rows.length ? rows : [el("li", { class: "muted", text: "No alerts." })]));
    Alarm.set(critical);
  },
};

/** A server's alert as the panel lists it: ``server`` is its id, ``at`` when it was raised. */
function fromServer(a) {
  return {
    id: `s${a.id}`, server: a.id, mission: a.mission_id, key: a.key, level: a.level, module: a.module, text: a.text,
    consequences: a.consequences, at: a.raised_at ? Date.parse(a.raised_at) : Date.now(),
    cleared: a.cleared_t_s === null ? null : a.cleared_t_s, acked: a.acked_by !== null, ackedBy: a.acked_by,
  };
}

/** A beep every two seconds while a critical alert waits (only once the operator has used the page: browsers
 * allow sound after a user gesture). */
const Alarm = {
  on: false,
  timer: null,
  context: null,
  set(on) {
    if (on === this.on) return;
    this.on = on;
    clearInterval(this.timer);
    if (on) this.timer = setInterval(() => this.beep(), 2000);
  },
  unlock() {
    if (this.context || !window.AudioContext) return;
    try { this.context = new AudioContext(); } catch { this.context = null; }
  },
  beep() {
    const ctx = this.context;
    if (!ctx || ctx.state !== "running") return;
    const osc = ctx.createOscillator();
    const gain = ctx.createGain();
    osc.frequency.value = 880;
    gain.gain.setValueAtTime(0.15, ctx.currentTime);
    gain.gain.exponentialRampToValueAtTime(0.001, ctx.currentTime + 0.25);
    osc.connect(gain).connect(ctx.destination);
    osc.start();
    osc.stop(ctx.currentTime + 0.25);
  },
};

export function wireAlerts() {
  document.addEventListener("pointerdown", () => Alarm.unlock(), { once: true });
  $("#alert-bell").addEventListener("click", () => { $("#alert-panel").hidden = !$("#alert-panel").hidden; });
  $("#alert-ack-all").addEventListener("click", () => Alerts.ackAll());
  $("#alert-close").addEventListener("click", () => { $("#alert-panel").hidden = true; });
  Alerts.load();
}
