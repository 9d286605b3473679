/* The Mission tab: create and start (confirmed), follow the live stream, the timeline and docking attempts,
 * pause, resume, abort, take over (confirmed, with a reason) and hand back. */
import { $, el, fmt, wsUrl } from "./dom.js";
import { API, Auth, HEAVY_TIMEOUT_S, api, fetchWithin } from "./api.js";
import { Alerts, Banners } from "./alerts.js";
import { ACTIVE, ENDED, FINAL } from "./config.js";
import { loadTerrain, notePower, renderFleet } from "./fleet.js";
import { routeSteps } from "./plan.js";
import { state } from "./state.js";
import { gate, renderStatus, renderTelemetryAge } from "./status.js";
import { showTab } from "./tabs.js";

export async function createMission(event) {
  event.preventDefault();
  const planId = Number($("#mission-plan").value);
  if (!planId) { Banners.flash("Plan first, or type a plan number.", "warn"); return; }
  const fleet = $("#mission-fleet").value;
  const fleet_options = fleet === "sim" ? { speed: Number($("#mission-speed").value || 1), seed: Number($("#mission-seed").value || 0) } : {};
  const faults = $("#mission-faults").value.trim();
  if (fleet === "sim" && faults) {
    try { fleet_options.faults = JSON.parse(faults); } catch (err) { Banners.flash(`The simulated faults are not valid JSON: ${err.message}`, "bad"); return; }
  }
  const route = Number($("#mission-route").value || 0);
  const team = fleet === "sim" ? "the simulated team" : "the MAVLink vehicles";
  if (!confirm(`Start plan #${planId}, route of start ${route + 1}, on ${team}? The team moves as soon as it starts.`)) return;
  $("#mission-create").disabled = true;
  try {
    const mission = await api("/missions", { method: "POST", json: { plan_id: planId, route_index: route, fleet, fleet_options, start: true }, timeoutS: HEAVY_TIMEOUT_S });
    await followMission(mission);
  } catch (err) { Banners.flash(`The mission could not start: ${err.message}`, "bad"); }
  finally { gate($("#mission-create")); }
}

export async function followMission(mission, { switchTab = true } = {}) {
  closeStream();
  if (ENDED.has(mission.state)) {
    try { mission = await api(`/missions/${mission.id}`); } catch { /* the list's row will do */ } // its own final modules
  }
  state.mission = mission;
  state.modules.clear();
  state.power.clear();
  state.lastTelemetryAt = null;
  state.serverAwaiting = null;
  state.awaitingReason = null;
  state.docking = [];
  state.linkLost.clear();
  state.reasonFor = null; // another mission: the last one's take-over reason is not this one's
  $("#intervention-reason").value = "";
  Banners.clear("link");
  Banners.clear("awaiting");
  $("#events").replaceChildren();
  state.missionRoute = null;
  state.missionPlan = null;
  loadTerrain(mission.map_id, (path) => fetchWithin(API + path, { headers: Auth.headers() }, HEAVY_TIMEOUT_S)).then(renderFleet).catch(() => {});
  state.missionRouteLoaded = loadMissionRoute(mission);
  await state.missionRouteLoaded;
  const steps = mission.kind === "survey" ? [surveyStep(mission.survey)] : routeSteps(state.missionRoute);
  for (const r of mission.replans || []) steps.splice(r.from_command, Infinity, ...routeSteps(r.route, r.from_state.mode));
  state.commands = Array.from({ length: mission.segments }, (_, k) => ({
    label: steps[k] ? steps[k].label : `command ${k + 1}`, mode: steps[k] ? steps[k].mode : "",
    planned_team_wh: steps[k] ? steps[k].team_wh : 0,
    status: k <= mission.last_completed_segment ? "done" : "pending",
  }));
  for (const m of mission.modules || []) state.modules.set(m.module, m);
  renderMission();
  renderFleet();
  renderTimeline();
  renderDocking();
  refreshDocking();
  if (ENDED.has(mission.state)) await loadPastEvents(mission);
  if (!ENDED.has(mission.state) || mission.state === "interrupted") openStream();
  if (Auth.can("operator")) api("/viewer", { method: "PUT", json: { mission_id: mission.id } }).catch(() => {});
  if (switchTab) showTab("mission");
  announce();
}

/** The route the mission executes, into state.missionRoute (null for a survey, or a plan that cannot be read). */
async function loadMissionRoute(mission) {
  if (mission.plan_id === null) return;
  try {
    const plan = state.plan && state.plan.id === mission.plan_id ? state.plan : await api(`/plans/${mission.plan_id}`);
    if (state.mission === mission) { state.missionRoute = plan.routes[mission.route_index]; state.missionPlan = plan; }
  } catch { /* the timeline lists the commands by number */ }
}

const surveyStep = (s) => ({ label: `survey: ${s.lines} line(s) at ${fmt(s.altitude_m, 1)} m, ${fmt(s.flight_length_m, 0)} m`, mode: "air", team_wh: 0 });

/** Tell the parts of the page that follow the mission (the survey's result card) what it is now. */
const announce = () => document.dispatchEvent(new CustomEvent("harp:mission", { detail: state.mission }));

/** A past mission's stored events, in the event list as they were streamed. */
async function loadPastEvents(mission) {
  let body;
  try { body = await api(`/missions/${mission.id}/events?limit=300`); } catch { return; }
  if (!state.mission || state.mission.id !== mission.id) return;
  for (const ev of body.events) addEvent(ev.t_s, describeEvent(ev), eventClass(ev.kind));
  if (body.more) addEvent(null, "older events: in the mission's export", "muted");
}

/** The mission ended while the page was not listening (a stream opened late, or dropped): the stored events
 * are the whole story. */
async function showStoredEvents(mission) {
  if (mission.state === "completed") state.commands.forEach((c) => { if (c.status !== "failed") c.status = "done"; });
  for (const m of mission.modules || []) state.modules.set(m.module, m); // a single read's final modules
  renderTimeline();
  renderFleet();
  $("#events").replaceChildren();
  await loadPastEvents(mission);
}

const eventClass = (kind) => (kind.includes("fail") || ["fault_raised", "collision", "fence_breach"].includes(kind) ? "bad" : kind.startsWith("intervention") ? "op" : "");

function openStream() {
  const mission = state.mission;
  if (!mission) return;
  state.streamWanted = true;
  const socket = new WebSocket(wsUrl(`${API}/missions/${mission.id}/stream`));
  state.stream = socket;
  state.lastStreamAt = performance.now();
  socket.onopen = () => { state.lastStreamAt = performance.now(); Banners.clear("stream"); };
  socket.onmessage = (e) => { state.lastStreamAt = performance.now(); onStreamMessage(JSON.parse(e.data)); };
  socket.onclose = () => {
    if (state.stream !== socket) return;
    state.stream = null;
    if (state.streamWanted && state.mission && !ENDED.has(state.mission.state)) {
      Banners.show("stream", "warn", "The live mission stream dropped; reconnecting…");
      setTimeout(() => { if (state.streamWanted && !state.stream) openStream(); }, 1500);
    }
    refreshMission().catch(() => {});
  };
}

/** Seconds of a silent stream (the server sends a heartbeat every 2 s) before the page drops it and opens a
 * new one: a half-open connection after a network change never closes by itself. */
const STREAM_SILENT_S = 6;

/** Called twice a second: a live mission's stream that has gone silent is reopened. */
export function watchStream() {
  const socket = state.stream;
  if (!socket || socket.readyState !== WebSocket.OPEN) return;
  if ((performance.now() - state.lastStreamAt) / 1000 <= STREAM_SILENT_S) return;
  Banners.show("stream", "warn", `The live mission stream is silent (${STREAM_SILENT_S} s): reconnecting…`);
  state.stream = null; // its close may wait for a peer that is gone: do not wait for its onclose
  socket.close();
  setTimeout(() => { if (state.streamWanted && !state.stream) openStream(); }, 500);
}

function closeStream() {
  state.streamWanted = false;
  if (state.stream) { const s = state.stream; state.stream = null; s.close(); }
  Banners.clear("stream");
}

function onStreamMessage(msg) {
  switch (msg.type) {
    case "snapshot": {
      const ended = ENDED.has(msg.state) && !ENDED.has(state.mission.state); // it ended before we joined
      const { type, telemetry, mission_id, ...run } = msg; // without the stored record (the database away): the run's own state
      Object.assign(state.mission, msg.mission || run);
      if (ended) refreshMission().then(() => showStoredEvents(state.mission)).catch(() => {});
      if (msg.phase) state.mission.phase = msg.phase;
      if (msg.telemetry) onTelemetry(msg.telemetry);
      if (msg.current_segment !== undefined && msg.current_segment !== null) markCommand(msg.current_segment, "running");
      renderMission();
      break;
    }
    case "telemetry": onTelemetry(msg.data); break;
    case "segment":
      state.mission.phase = msg.phase;
      state.mission.current_segment = msg.index;
      markCommand(msg.index, "running");
      renderMission();
      break;
    case "event": onEvent(msg.data); break;
    case "alert": Alerts.upsert(msg.data); break;
    case "state": onState(msg); break;
    default: break;
  }
}

function onState(msg) {
  const m = state.mission;
  m.state = msg.state;
  if (ENDED.has(msg.state)) {
    if (msg.state === "completed") state.commands.forEach((c) => { if (c.status !== "failed") c.status = "done"; });
    state.linkLost.clear();
    Banners.clear("link");
    Banners.clear("awaiting");
    m.phase = msg.state;
    state.streamWanted = false;
  }
  addEvent(msg.t_s, `mission ${msg.state}${msg.failure ? `: ${msg.failure.message}` : ""}`, msg.state === "failed" ? "bad" : "");
  renderMission();
  renderTimeline();
  refreshMission().catch(() => {});
}

function markCommand(index, status) {
  state.commands.forEach((c, k) => {
    if (k < index && c.status !== "failed") c.status = "done";
    if (k === index) c.status = status;
  });
  renderTimeline();
}

function onTelemetry(frame) {
  for (const m of frame.modules || []) { state.modules.set(m.module, m); notePower(m); }
  state.mission.mission_time_s = frame.t_s;
  state.lastTelemetryAt = performance.now();
  const lost = [...state.modules.values()].filter((m) => m.link !== "ok").map((m) => m.module);
  if (lost.join(",") !== [...state.linkLost].join(",")) {
    state.linkLost = new Set(lost); // the alert is the server's; the banner says it while it lasts
    if (lost.length) Banners.show("link", "bad", `Link lost to ${lost.join(", ")}: the team holds. Take over if it does not come back.`);
    else Banners.clear("link");
  }
  const now = performance.now();
  if (now - state.lastModuleRender > 250) { state.lastModuleRender = now; renderFleet(); renderClock(); renderTelemetryAge(); }
}

function onEvent(ev) {
  const kind = ev.kind;
  const data = ev.data || ev; // an executor's event relayed from another worker carries its fields at the top
  const m = state.mission;
  if (kind === "docking_attempt") {
    refreshDocking();
    addEvent(ev.t_s, `docking attempt ${data.attempt}: touchdown error ${fmt(data.touchdown_error_m, 3)} m, ${data.outcome}`, data.success ? "" : "bad");
    return;
  }
  const idx = m.current_segment;
  if ((kind === "segment_completed" || kind === "segment_failed") && idx !== null && idx !== undefined && state.commands[idx]) {
    state.commands[idx].status = kind === "segment_completed" ? "done" : "failed";
    renderTimeline();
  }
  if (kind === "replanned") onReplanned(data); // the alerts of all these are the server's (stream "alert")
  if (kind === "survey_map_ready") {
    Banners.flash(`Survey #${m.id}: map #${data.map_id} is ready to plan on (Mission tab).`, "info");
    refreshMission().catch(() => {});
  }
  if (kind === "intervention_requested") {
    m.awaiting_operator = true;
    state.awaitingReason = data.message || data.reason || ev.reason;
    Banners.show("awaiting", "warn", awaitingText(state.awaitingReason));
    renderMission();
  }
  addEvent(ev.t_s, describeEvent(ev), eventClass(kind));
}

const awaitingText = (reason) => `The team is holding and asks for an operator: ${reason || "a command failed"}. Take over, fix it, then hand back.`;

/** The server's word on whether the team waits for an operator (the event comes first; the flag follows). */
function onAwaiting(awaiting, wasAwaiting) {
  if (awaiting) Banners.show("awaiting", "warn", awaitingText(state.awaitingReason));
  else if (wasAwaiting) Banners.clear("awaiting");
}

const why = (reason) => ({ docking_failed: "docking failed", operator_hand_back: "handed back", goal_changed: "new goal", object_reported: "object reported" })[reason] || reason;

/** Timeline entries, not yet run, for route steps (``routeSteps``). */
export const pendingCommands = (steps) => steps.map((s) => ({ label: s.label, mode: s.mode, planned_team_wh: s.team_wh, status: "pending" }));

/** The executor re-planned: the commands from its first one on are the new route's. */
function onReplanned(data) {
  const steps = routeSteps(data.route, data.from_state.mode);
  state.commands.splice(data.from_command, Infinity, ...pendingCommands(steps));
  renderTimeline();
}

function describeEvent(ev) {
  const d = ev.data || ev;
  const what = d.command ? ` ${d.command.replace("_", " ")}` : "";
  switch (ev.kind) {
    case "segment_started": return `started${what}`;
    case "segment_completed": return `completed${what}`;
    case "segment_failed": return `FAILED${what}: ${d.failure ? d.failure.message : ""}`;
    case "fault_raised": return `fault${ev.module ? ` on ${ev.module}` : ""}: ${d.message || d.code || ""}`;
    case "collision": return `COLLISION: ${ev.module} hit something standing at ${fmt(d.obstacle[0])}, ${fmt(d.obstacle[1])} m`;
    case "fence_breach": return `FENCE: ${ev.module} ${d.reason}`;
    case "intervention_requested": return `intervention requested: ${d.message || d.reason || ev.reason || ""}`;
    case "mission_resumed": return `resumed at command ${(d.from_segment || 0) + 1}${chargeText(d.battery_soc)}`;
    case "replanned": return `re-planned (${why(d.reason)}): ${fmt(d.old_remaining_team_wh)} → ${fmt(d.new_remaining_team_wh)} Wh to go, in ${fmt(d.compute_ms, 0)} ms`;
    case "replan_failed": return `no re-plan (${why(d.reason)}): ${d.why}`;
    case "survey_map_ready": return `map #${d.map_id} made from the scout's scan (${(d.points || 0).toLocaleString()} points)`;
    case "survey_map_failed": return `no map from the scan: ${d.message}`;
    case "survey_cloud_awaited": return d.message;
    case "object_reported": return `object reported at (${fmt(d.box[0])}, ${fmt(d.box[1])}) .. (${fmt(d.box[2])}, ${fmt(d.box[3])}) m, ${fmt(d.height_m)} m high: ${fmt(d.team_energy_wh)} Wh round it`;
    case "goal_changed": return `goal changed to (${fmt(d.goal[0])}, ${fmt(d.goal[1])}) m: ${fmt(d.team_energy_wh)} Wh from there`;
    default: return ev.kind.replaceAll("_", " ") + (ev.module ? ` (${ev.module})` : "");
  }
}

/** ", lowest charge rover2 41 %": the module a resumed mission's batteries are lowest on. */
function chargeText(soc) {
  const low = Object.entries(soc || {}).sort((a, b) => a[1] - b[1])[0];
  return low ? `, lowest charge ${low[0]} ${Math.round(100 * low[1])} %` : "";
}

function addEvent(t, text, cls = "") {
  const list = $("#events");
  const stamp = t === undefined || t === null ? {} : { "data-t": String(t) };
  list.prepend(el("li", { class: cls, ...stamp }, el("span", { class: "t", text: t === undefined || t === null ? "" : `${Number(t).toFixed(1)} s` }), text));
  while (list.children.length > 200) list.lastChild.remove();
}

export async function refreshMission() {
  if (!state.mission) return;
  const fresh = await api(`/missions/${state.mission.id}`);
  if (!state.mission || fresh.id !== state.mission.id) return; // another mission is followed now
  // an answer the server sent before the mission ended, read after the stream said so: older than the page
  if (FINAL.has(state.mission.state) && !FINAL.has(fresh.state)) return;
  const wasAwaiting = state.serverAwaiting === fresh.id;
  const telemetryT = state.mission.mission_time_s;
  const justEnded = ENDED.has(fresh.state) && !ENDED.has(state.mission.state);
  Object.assign(state.mission, fresh);
  if (justEnded) await showStoredEvents(fresh);
  if (state.lastTelemetryAt !== null) state.mission.mission_time_s = Math.max(telemetryT, fresh.mission_time_s);
  state.serverAwaiting = fresh.awaiting_operator ? fresh.id : null;
  onAwaiting(fresh.awaiting_operator, wasAwaiting);
  if (fresh.awaiting_operator !== wasAwaiting || fresh.phase === "dock" || ENDED.has(fresh.state)) refreshDocking();
  renderMission();
  if (ENDED.has(fresh.state) || fresh.kind === "survey") announce();
}

export function renderMission() {
  const m = state.mission;
  renderStatus();
  const active = !!m && ACTIVE.has(m.state);
  gate($("#btn-pause"), !!m && m.state === "running", "Pause needs a running mission");
  const resumable = !!m && ((m.state === "paused" && !m.open_intervention) || m.state === "interrupted");
  gate($("#btn-resume"), resumable, m && m.open_intervention ? "Hand back first: an operator holds control" : "Resume needs a paused or interrupted mission");
  gate($("#btn-abort"), active, "Abort needs a mission in progress");
  gate($("#btn-goal"), active, "A goal changes in flight only: the mission must be in progress");
  const button = $("#intervention-button");
  const label = button.querySelector(".label");
  if (m && m.open_intervention) {
    label.textContent = "HAND BACK";
    button.classList.replace("takeover", "handback");
    button.dataset.title = "End the intervention: autonomy continues (T)";
  } else {
    label.textContent = "TAKE OVER";
    button.classList.replace("handback", "takeover");
    button.dataset.title = `Hold for ${HOLD_MS / 1000} s to take the team over from autonomy: it pauses and the intervention is timed (hold T)`;
  }
  gate(button, active, "Take over needs a mission in progress");
  renderPending();
  const phase = m ? m.phase || (ENDED.has(m.state) ? m.state : "–") : "–";
  for (const li of document.querySelectorAll("#phase-strip li")) {
    li.classList.toggle("now", li.dataset.phase === phase);
    li.classList.toggle("done", phase === "completed");
  }
  renderClock();
}

function renderClock() {
  const m = state.mission;
  $("#mission-clock").textContent = m ? `mission time ${fmt(m.mission_time_s, 1)} s · segment ${m.current_segment === null || m.current_segment === undefined ? "–" : m.current_segment + 1} of ${m.segments}` : "";
}

export function renderTimeline() {
  const list = $("#timeline");
  if (!state.commands.length) { list.replaceChildren(el("li", { class: "muted", text: "No mission yet." })); return; }
  list.replaceChildren(...state.commands.map((c, k) => el("li", { "data-status": c.status },
    el("span", { class: `status ${c.status}`, text: c.status }),
    el("span", { class: `mode-${c.mode}`, text: `${k + 1}. ${c.label}` }))));
}

/** Docking attempts as recorded by the server (a live view that missed an event still shows them all). */
async function refreshDocking() {
  const m = state.mission;
  if (!m || !Auth.can("analyst")) return;
  let response;
  try {
    response = await fetchWithin(`${API}/exports/docking_attempts?format=jsonl&mission_id=${m.id}`, { headers: Auth.headers() });
  } catch { return; }
  if (!response.ok || !state.mission || state.mission.id !== m.id) return;
  const rows = (await response.text()).split("\n").filter((l) => l.trim()).map((l) => JSON.parse(l)).map((r) => r.row || r);
  state.docking = rows.map((r) => ({ ...r, outcome: r.success ? "docked" : r.touchdown_error_m >= 0.15 ? "miss" : "locks" }));
  renderDocking();
}

function renderDocking() {
  const body = $("#docking tbody");
  if (!state.docking.length) { body.replaceChildren(el("tr", {}, el("td", { colspan: 4, class: "muted", text: "None yet." }))); return; }
  body.replaceChildren(...state.docking.map((d, k) => el("tr", { title: `attempt ${d.attempt} of its dock command, at ${fmt(d.t_s, 1)} s` },
    el("td", { text: k + 1 }),
    el("td", { class: "num", text: `${fmt(d.touchdown_error_m, 3)} m` }),
    el("td", {}, (d.locks_engaged || []).map((on) => el("span", { class: `lock${on ? " on" : ""}` }))),
    el("td", { class: d.success ? "link-ok" : "link-lost", text: d.outcome || (d.success ? "docked" : "failed") }))));
}

export async function missionAction(action) {
  const m = state.mission;
  if (!m || state.pending.has(action)) return;
  if (action === "abort" && !confirm(`Abort mission #${m.id}? The team comes to a safe stop.`)) return;
  const interrupted = action === "resume" && m.state === "interrupted"; // the server stopped: start it again
  if (interrupted && !confirm(`Resume mission #${m.id} from command ${m.last_completed_segment + 2}? The team moves as soon as it starts.`)) return;
  try {
    const fresh = await sendCommand(action, `/missions/${m.id}/${interrupted ? "start" : action}`);
    if (state.mission && state.mission.id === fresh.id) Object.assign(state.mission, fresh);
    renderMission();
    if (interrupted) openStream();
  } catch (err) { Banners.flash(`${action} failed: ${err.message}`, "bad"); }
}

/** Seconds one try of an operator command may take, and how long the page keeps trying before it gives up. */
const COMMAND_TRY_S = 8;
const COMMAND_GIVE_UP_S = 20;
const PENDING_TEXT = { pause: "Pausing…", resume: "Resuming…", abort: "Aborting…", intervention: "SENDING…", goal: "Changing…" };
const IDLE_TEXT = { pause: "Pause", resume: "Resume", abort: "Abort", goal: "Change goal" };
const COMMAND_BUTTON = { pause: "#btn-pause", resume: "#btn-resume", abort: "#btn-abort", intervention: "#intervention-button", goal: "#btn-goal" };

/** An id for one command, made here: the server answers a repeat of it as the first (Idempotency-Key). Not
 * crypto.randomUUID, which a page served over plain http on a LAN does not have. */
function commandKey() {
  const bytes = crypto.getRandomValues(new Uint8Array(16));
  return Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
}

/** Send operator command ``action`` once: it shows as pending until answered and cannot be sent again
 * meanwhile; a try the server does not answer is repeated with the same key, which the server runs once. */
export async function sendCommand(action, path, json) {
  if (state.pending.has(action)) throw new Error(`${action} is already on its way`);
  const key = commandKey();
  state.pending.set(action, key);
  renderPending();
  const giveUp = performance.now() + COMMAND_GIVE_UP_S * 1000;
  try {
    for (;;) {
      try {
        return await api(path, { method: "POST", json, headers: { "Idempotency-Key": key }, timeoutS: COMMAND_TRY_S });
      } catch (err) {
        if (err.status !== 0) throw err; // the server answered: its word stands
        if (performance.now() > giveUp) throw new Error(`no answer from the server in ${COMMAND_GIVE_UP_S} s; check the mission's state before sending it again`);
        await new Promise((resolve) => setTimeout(resolve, 1000));
      }
    }
  } finally {
    state.pending.delete(action);
    renderMission();
  }
}

/** Commands on their way: their buttons say so and stay disabled. */
function renderPending() {
  for (const [action, selector] of Object.entries(COMMAND_BUTTON)) {
    const button = $(selector);
    const waiting = state.pending.has(action);
    button.classList.toggle("pending", waiting);
    button.setAttribute("aria-busy", waiting ? "true" : "false");
    if (!waiting) { if (IDLE_TEXT[action]) setLabel(button, IDLE_TEXT[action]); continue; } // take over: renderMission's
    setLabel(button, PENDING_TEXT[action]);
    button.disabled = true;
    button.title = "Sent: waiting for the server's answer (it is sent once, whatever the wait)";
  }
}

function setLabel(button, text) { (button.querySelector(".label") || button).textContent = text; }

/** A new goal in flight: the server searches again and says what the new route costs, or why not. */
export async function changeGoal(event) {
  event.preventDefault();
  const m = state.mission;
  if (!m) return;
  const goal = [Number($("#goal-change-x").value), Number($("#goal-change-y").value)];
  try {
    const done = await sendCommand("goal", `/missions/${m.id}/goal`, { goal });
    Banners.flash(`New goal (${fmt(goal[0])}, ${fmt(goal[1])}) m: ${fmt(done.team_energy_wh)} Wh from here, taken from command ${done.applies_from_command + 1}`, "info");
  } catch (err) { Banners.flash(`Goal not changed: ${err.message}`, "bad"); }
}

/** How long TAKE OVER is held before it takes over: one press, no dialog, no accident. */
export const HOLD_MS = 800;

/** Take over (held ``HOLD_MS``) or hand back (a press). The reason may come before or after: once taken
 * over, what the operator types in the reason field is logged with the intervention. */
export async function toggleIntervention() {
  const m = state.mission;
  if (!m || state.pending.has("intervention")) return;
  const reasonInput = $("#intervention-reason");
  const begin = !m.open_intervention;
  const reason = reasonInput.value.trim();
  const module = $("#intervention-module").value || null;
  try {
    const row = await sendCommand("intervention", `/missions/${m.id}/interventions`, { action: begin ? "begin" : "end", reason: begin ? reason : "", module: begin ? module : null });
    state.reasonFor = begin ? row.id : null;
    state.reasonSent = begin ? reason : "";
    if (!begin) reasonInput.value = "";
    else if (!reason) { reasonInput.classList.add("wanted"); reasonInput.placeholder = "Why? Type it and press Enter: it is logged with the take-over"; }
    addEvent(state.mission.mission_time_s, begin ? `${Auth.who.name} took over${reason ? `: ${reason}` : ""}` : `${Auth.who.name} handed back`, "op");
    await refreshMission();
  } catch (err) { Banners.flash(`${begin ? "Take over" : "Hand back"} failed: ${err.message}`, "bad"); }
  finally { renderMission(); }
}

/** The reason of the open take-over, given after it (Enter or leaving the field). */
export async function sendReason() {
  const m = state.mission;
  const input = $("#intervention-reason");
  const reason = input.value.trim();
  if (!m || !m.open_intervention || state.reasonFor !== m.open_intervention || !reason || reason === state.reasonSent) return;
  try {
    await api(`/missions/${m.id}/interventions/${m.open_intervention}`, { method: "PATCH", json: { reason } });
    state.reasonSent = reason;
    input.classList.remove("wanted");
    input.placeholder = "Reason (now or after)";
    Banners.flash("Reason logged with the take-over.", "info");
    refreshMission().catch(() => {});
  } catch (err) { Banners.flash(`The reason was not logged: ${err.message}`, "bad"); }
}

/** Press and hold ``button`` (pointer, or the key ``key``) for ``HOLD_MS`` to run ``act``; a press that is
 * let go sooner does nothing but say how. A hand back needs no hold. */
export function wireHold(button, key, act) {
  let timer = null;
  let since = 0; // the press's own time stamp: a busy page may handle the release before the timer
  const needsHold = () => button.classList.contains("takeover");
  const fire = () => { clearTimeout(timer); timer = null; button.classList.remove("holding"); act(); };
  const start = (stamp = performance.now()) => {
    if (button.disabled || timer !== null) return;
    if (!needsHold()) { act(); return; }
    since = stamp;
    button.classList.add("holding");
    timer = setTimeout(fire, HOLD_MS);
  };
  const cancel = (stamp = performance.now()) => {
    if (timer === null) return;
    if (stamp - since >= HOLD_MS) { fire(); return; } // held long enough: the timer was only late
    clearTimeout(timer);
    timer = null;
    button.classList.remove("holding");
    Banners.flash(`Hold TAKE OVER (or the key ${key.toUpperCase()}) for ${HOLD_MS / 1000} s to take over.`, "warn");
  };
  button.addEventListener("pointerdown", (e) => {
    if (e.button !== 0) return;
    button.setPointerCapture(e.pointerId); // the bar's text may move under a finger that holds still
    start(e.timeStamp);
  });
  for (const type of ["pointerup", "pointercancel"]) button.addEventListener(type, (e) => cancel(e.timeStamp));
  button.addEventListener("keydown", (e) => { if ((e.key === " " || e.key === "Enter") && !e.repeat) { e.preventDefault(); start(e.timeStamp); } });
  button.addEventListener("keyup", (e) => { if (e.key === " " || e.key === "Enter") cancel(e.timeStamp); });
  return { start, cancel };
}

/** The followed mission's alerts as the server keeps them (acknowledgements from other consoles too). */
export async function refreshAlerts() {
  const m = state.mission;
  if (!m) return;
  const { alerts } = await api(`/alerts?mission_id=${m.id}&limit=100`);
  if (state.mission && state.mission.id === m.id) Alerts.sync(m.id, alerts);
}

/** A mission started elsewhere (another operator, a REST client) is followed when none is being watched. */
export async function watchNewMissions() {
  if (state.mission && ACTIVE.has(state.mission.state)) return;
  const { missions } = await api("/missions?limit=5"); // running or paused: one that waits for an operator too
  const live = missions.find((m) => ACTIVE.has(m.state));
  if (live && (!state.mission || live.id !== state.mission.id)) {
    await followMission(live, { switchTab: false });
    Banners.flash(`Mission #${live.id} is ${live.state}: shown in the Mission tab.`, "info");
  }
}
