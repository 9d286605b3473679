/* What the page tells the operator.
 *
 * Banners: the state of things now (server lost, the team asks for an operator), shown while true.
 * Alerts: every warning and fault, kept until the operator acknowledges it (also across a reload), with its
 * time, module and an unread count; a critical one flashes the alert button and beeps until acknowledged. */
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
    try { localStorage.setItem(STORE, JSON.stringify(this.items)); } catch { /* storage full or off: keep in memory */ }
  },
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
    if (alert) alert.acked = true;
    this.save();
    this.render();
  },
  ackAll() {
    this.items.forEach((a) => { a.acked = true; });
    this.save();
    this.render();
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
    el("span", { class: "txt", text: a.text + (a.cleared ? ` (cleared ${new Date(a.cleared).toLocaleTimeString()})` : "") }),
    a.acked ? el("span", { class: "muted", text: "acknowledged" }) : el("button", { type: "button", text: "Acknowledge", onclick: () => this.ack(a.id) })));
    list.replaceChildren(...(rows.length ? rows : [el("li", { class: "muted", text: "No alerts." })]));
    Alarm.set(critical);
  },
};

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
