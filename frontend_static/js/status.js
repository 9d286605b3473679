/* The status bar, read at a glance: the mission's state in colour, its phase, who is in control and since when,
 * how old the last telemetry is (stale values grey out), and commands that match the caller's role and the
 * server connection. */
import { $, duration, pct } from "./dom.js";
import { Auth, Connection } from "./api.js";
import { ENDED } from "./config.js";
import { state } from "./state.js";

export const STALE_S = 3.0;
const PHASE_NAMES = {
  ground: "ground", undock: "undock", formation_flight: "formation flight", dock: "dock", starting: "starting",
};

/** Enable ``node`` when ``ok`` and the caller's role and the connection allow it; a disabled control says why. */
export function gate(node, ok = true, why = "", role = node.dataset.role || "operator") {
  let reason = ok ? "" : why;
  if (!Auth.can(role)) reason = `Needs the ${role} role: you are logged in as ${Auth.who ? Auth.who.role : "nobody"}.`;
  else if (Connection.up === false) {
    reason = Connection.level === "nodb"
      ? "The server cannot reach its database: commands cannot be sent until it is back."
      : "The server is lost: commands cannot be sent until it is back.";
  }
  node.disabled = reason !== "";
  if (reason) node.title = reason;
  else if (node.dataset.title) node.title = node.dataset.title;
  node.classList.toggle("role-locked", !Auth.can(role));
}

/** The controls that need only a role and the server (the mission's own buttons gate themselves). */
export function gateStaticControls() {
  for (const node of document.querySelectorAll("[data-role]")) {
    if (!node.dataset.title) node.dataset.title = node.title || "";
    if (!("missionControl" in node.dataset)) gate(node);
  }
}

export function renderStatus() {
  const m = state.mission;
  const top = $("#top-state");
  const wanted = !!m && m.awaiting_operator && m.state === "paused" && !m.control;
  top.textContent = m ? (wanted ? "paused: needs operator" : m.state) : "–";
  top.dataset.state = m ? (wanted ? "awaiting" : m.state) : "";
  $("#top-mission").textContent = m ? `#${m.id}` : "none";
  const phase = m ? m.phase || (ENDED.has(m.state) ? m.state : "–") : "–";
  $("#top-phase").textContent = PHASE_NAMES[phase] || phase;
  if (!state.replaying) { // a replay shows its moment's AR and control (replay.js)
    $("#top-ar").textContent = m && m.autonomy_ratio !== null && m.autonomy_ratio !== undefined ? pct(m.autonomy_ratio, 2) : "–";
    renderControl();
  }
  renderTelemetryAge();
}

function renderControl() {
  const m = state.mission;
  const box = $("#top-control");
  const control = m && !ENDED.has(m.state) ? m.control : null;
  box.classList.toggle("operator", !!control);
  box.classList.toggle("autonomy", !!m && !control && !m.awaiting_operator && !ENDED.has(m.state));
  if (!m || ENDED.has(m.state)) { box.textContent = "–"; box.title = "No mission in progress"; return; }
  box.classList.toggle("wanted", !control && !!m.awaiting_operator);
  if (!control && m.awaiting_operator) { box.textContent = "needs operator"; box.title = "The team holds and waits for an operator to take over"; return; }
  if (!control && m.state === "paused") {
    box.textContent = `paused by ${m.paused_by || "an operator"}`;
    box.title = "An operator paused the mission: the team holds until someone resumes it";
    box.classList.add("operator");
    return;
  }
  if (!control) { box.textContent = "autonomy"; box.title = "The team runs on its own"; return; }
  const since = Math.max(0, (m.mission_time_s || 0) - control.since_t_s);
  box.textContent = `${control.operator}${control.module ? ` · ${control.module}` : " · team"} · ${duration(since)}`;
  box.title = `${control.operator} holds control of ${control.module || "the whole team"} since mission time ${control.since_t_s.toFixed(1)} s: ${control.reason}`;
}

/** Last telemetry's age; after ``STALE_S`` of silence on a live mission its values grey out. */
export function renderTelemetryAge() {
  const m = state.mission;
  const live = !!m && !ENDED.has(m.state);
  const age = state.lastTelemetryAt === null ? null : (performance.now() - state.lastTelemetryAt) / 1000;
  // without its database the server still streams the team: only silence (or a lost server) makes it stale
  const stale = live && (age === null || age > STALE_S || Connection.level === "lost");
  document.body.classList.toggle("stale", stale);
  const box = $("#top-telemetry");
  if (state.replaying) { box.textContent = "replay"; box.classList.remove("stale"); box.title = "A replay of stored telemetry"; return; }
  box.textContent = !m ? "–" : age === null ? "no telemetry yet" : `${age < 10 ? age.toFixed(1) : Math.round(age)} s ago`;
  box.classList.toggle("stale", stale);
  box.title = stale ? "No fresh telemetry: the values shown are old" : "Age of the last telemetry frame";
}
