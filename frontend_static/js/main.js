/* HARP Mission Control page: plain JavaScript modules, no build step. Everything goes through the REST and
 * WebSocket API under /api/v1 (and the 3-D view at /viser). This module wires the parts and starts the page. */
import { $, el } from "./dom.js";
import { wireAccount } from "./account.js";
import { wireMap2d } from "./map2d.js";
import { Auth, Connection, api } from "./api.js";
import { Alerts, Banners, wireAlerts } from "./alerts.js";
import { loadMissions } from "./analysis.js";
import { ACTIVE, loadServerConfig } from "./config.js";
import { wireFence } from "./fence.js";
import { renderFleet } from "./fleet.js";
import { SHORTCUTS, wireKeys } from "./keys.js";
import { chooseMap, loadMaps, uploadMap } from "./maps.js";
import {
  changeGoal, createMission, followMission, missionAction, refreshMission, renderMission, sendReason, refreshAlerts, toggleIntervention, watchNewMissions, watchStream, wireHold,
} from "./mission.js";
import { ViewerEvents, addStartRow, renderPlanStatus, showPlan, startPicking, submitPlan } from "./plan.js";
import { state } from "./state.js";
import { gateStaticControls, renderTelemetryAge } from "./status.js";
import { wireReplay } from "./replay.js";
import { wireSurvey } from "./survey.js";
import { showTab } from "./tabs.js";

function wire() {
  for (const b of document.querySelectorAll("#tabs button")) b.addEventListener("click", () => showTab(b.dataset.tab));
  document.addEventListener("harp:tab", (e) => { if (e.detail.name === "analysis") loadMissions().catch(Banners.error); });
  document.addEventListener("harp:connection", (event) => {
    gateStaticControls(); renderMission(); renderTelemetryAge();
    if (event.detail.up) refreshMission().catch(() => {});
  });
  document.addEventListener("harp:restarted", reconnectViewer);
  $("#upload-form").addEventListener("submit", uploadMap);
  $("#map-select").addEventListener("change", (e) => e.target.value && chooseMap(Number(e.target.value)).catch(Banners.error));
  $("#add-start").addEventListener("click", () => { addStartRow(); renderPlanStatus(); });
  $("#pick-goal").addEventListener("click", () => startPicking("goal"));
  $("#pick-start").addEventListener("click", () => startPicking("start"));
  $("#plan-form").addEventListener("submit", submitPlan);
  $("#mission-form").addEventListener("submit", createMission);
  $("#btn-pause").addEventListener("click", () => missionAction("pause"));
  $("#btn-resume").addEventListener("click", () => missionAction("resume"));
  $("#btn-abort").addEventListener("click", () => missionAction("abort"));
  $("#goal-change").addEventListener("submit", changeGoal);
  const takeOver = wireHold($("#intervention-button"), "t", toggleIntervention);
  $("#intervention-reason").addEventListener("keydown", (e) => { if (e.key === "Enter") { e.preventDefault(); sendReason(); } });
  $("#intervention-reason").addEventListener("change", sendReason);
  $("#filter-form").addEventListener("submit", (e) => loadMissions(e).catch(Banners.error));
  $("#viewer").addEventListener("error", () => Banners.show("viewer", "warn", "The 3-D view could not be loaded."));
  for (const list of document.querySelectorAll("[data-keys]")) {
    list.replaceChildren(...SHORTCUTS.map(([key, what]) => el("li", {}, el("kbd", { text: key }), ` ${what}`)));
  }
  wireAlerts();
  wireAccount();
  wireMap2d();
  Alerts.serverAck = (id) => api(`/alerts/${id}/ack`, { method: "POST" });
  Alerts.canAck = () => Auth.can("operator");
  wireKeys({ T: takeOver });
  wireSurvey();
  wireFence();
  wireReplay();
}

/** The server came back as a new process (restarted): the 3-D view's session is gone with it, so load it
 * again; the view-events socket and the mission stream reconnect by themselves. A server that was only slow
 * keeps its view. */
function reconnectViewer() {
  const frame = $("#viewer");
  frame.src = frame.src;
  refreshMission().catch(() => {});
  if (state.mission && Auth.can("operator")) api("/viewer", { method: "PUT", json: { mission_id: state.mission.id } }).catch(() => {});
}

/** ``fn`` for a timer: not started again while its last call waits (a hung server is asked once, not 30 times). */
function single(fn) {
  let busy = false;
  return async () => {
    if (busy) return;
    busy = true;
    try { await fn(); } catch { /* the connection pill and banners say what is wrong */ } finally { busy = false; }
  };
}

async function main() {
  $("#login-form").addEventListener("submit", (event) => {
    event.preventDefault();
    Auth.login($("#login-token").value.trim());
  });
  if (!(await Auth.check())) return Auth.ask();
  wire();
  await loadServerConfig();
  gateStaticControls();
  renderMission();
  renderFleet();
  await Connection.start();
  setInterval(single(() => (state.mission && ACTIVE.has(state.mission.state) ? refreshMission() : null)), 1000);
  setInterval(() => { renderTelemetryAge(); watchStream(); }, 500);
  setInterval(single(watchNewMissions), 5000);
  setInterval(single(refreshAlerts), 2000);
  ViewerEvents.open();
  try { await loadMaps(); } catch (err) { Banners.error(err); }
  try {
    const { missions } = await api("/missions?limit=5");
    const live = missions.find((m) => ACTIVE.has(m.state));
    if (live) await followMission(live);
  } catch { /* nothing to resume watching */ }
  window.harp = { state, api, followMission, showPlan, Connection }; // for tests and the browser console
}

main().catch(Banners.error);
