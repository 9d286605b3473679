/* Replay of a finished mission: play, pause, speed and scrub through its stored frames; the fleet table,
 * timeline, events, autonomy ratio and the 3-D view follow the moment, and the energy and AR curves show up
 * to it. Every moment is a binary search in the frames the server sent once. */
import { $, el, fmt, pct, svgCanvas } from "./dom.js";
import { Auth, api } from "./api.js";
import { ENDED } from "./config.js";
import { renderFleet } from "./fleet.js";
import { pendingCommands, renderTimeline } from "./mission.js";
import { routeSteps } from "./plan.js";
import { state } from "./state.js";
import { renderStatus } from "./status.js";

const replay = { data: null, loading: null, takeovers: [], stages: [null], t: 0, playing: false, lastWall: 0, viewerBusy: false, viewerWanted: null };

export function wireReplay() {
  document.addEventListener("harp:mission", (e) => follow(e.detail).catch(() => {}));
  $("#replay-play").addEventListener("click", () => (replay.playing ? pause() : play()));
  $("#replay-scrub").addEventListener("input", (e) => { pause(); seek(Number(e.target.value)); });
  window.harpReplay = replay; // for tests and the browser console
}

/** A replay is offered for a followed mission once it has ended (an interrupted one may still resume). */
async function follow(mission) {
  const card = $("#replay");
  const replayable = mission && ENDED.has(mission.state) && mission.state !== "interrupted";
  if (!replayable) { pause(); card.hidden = true; replay.data = null; showReplayMode(false); return; }
  // the page announces an ended mission more than once: load its replay once (a second load would jump back
  // to the end while the operator scrubs)
  if ((replay.data && replay.data.mission_id === mission.id) || replay.loading === mission.id) return;
  replay.loading = mission.id;
  let data;
  try {
    data = await api(`/missions/${mission.id}/replay`);
    await state.missionRouteLoaded; // the route the stages of its timeline come from (announced before it is read)
  } catch { card.hidden = true; return; }
  finally { replay.loading = null; }
  if (!state.mission || state.mission.id !== mission.id) return;
  replay.data = data;
  replay.takeovers = takeovers(data.events, data.duration_s);
  replay.stages = commandStages(data.replans);
  const scrub = $("#replay-scrub");
  scrub.max = String(data.duration_s);
  card.hidden = false;
  showReplayMode(true);
  seek(data.duration_s, { view: false }); // as it ended: what the page and the view show already
}

function play() {
  if (!replay.data) return;
  if (replay.t >= replay.data.duration_s) replay.t = 0;
  replay.playing = true;
  replay.lastWall = performance.now();
  $("#replay-play").textContent = "Pause";
  requestAnimationFrame(tick);
}

function pause() {
  replay.playing = false;
  $("#replay-play").textContent = "Play";
}

function tick(now) {
  if (!replay.playing || !replay.data) return;
  const speed = Number($("#replay-speed").value);
  const t = Math.min(replay.data.duration_s, replay.t + ((now - replay.lastWall) / 1000) * speed);
  replay.lastWall = now;
  seek(t);
  if (t >= replay.data.duration_s) pause();
  else requestAnimationFrame(tick);
}

/** The top bar in replay mode: its own colour and badge, its AR and control those of the replayed moment. */
function showReplayMode(on) {
  state.replaying = on;
  document.body.classList.toggle("replay", on);
  $("#mode-badge").hidden = !on;
  renderStatus();
}

/** The last frame at or before ``t`` (binary search). */
function frameAt(t) {
  const times = replay.data.t_s;
  let lo = 0, hi = times.length - 1;
  if (t <= times[0]) return 0;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (times[mid] <= t) lo = mid; else hi = mid - 1;
  }
  return lo;
}

/** Show moment ``t`` (s of mission time) everywhere; ``view``: move the 3-D view there too. */
export function seek(t, { view = true } = {}) {
  const d = replay.data;
  if (!d) return;
  replay.t = Math.max(0, Math.min(d.duration_s, t));
  const k = frameAt(replay.t);
  $("#replay-scrub").value = String(replay.t);
  $("#replay-time").textContent = `${fmt(replay.t, 1)} of ${fmt(d.duration_s, 1)} s`;
  $("#mode-badge").textContent = `REPLAY #${d.mission_id} · ${fmt(replay.t, 1)} s`;
  for (const [name, c] of Object.entries(d.modules)) {
    state.modules.set(name, {
      module: name, t_s: d.t_s[k], position_m: [c.x_m[k], c.y_m[k], c.z_m[k]], yaw_deg: c.yaw_deg[k],
      velocity_mps: [0, 0, 0], mode: d.modes[c.mode[k]], battery_soc: c.battery_soc[k], energy_used_wh: c.energy_used_wh[k],
      link: c.link_ok[k] ? "ok" : "lost", locks: Array.from({ length: name === "payload" ? 4 : name.startsWith("rover") ? 1 : 0 }, (_, b) => !!(c.locks[k] >> b & 1)),
    });
  }
  renderFleet();
  markCommands(replay.t);
  for (const li of document.querySelectorAll("#events li[data-t]")) li.classList.toggle("future", Number(li.dataset.t) > replay.t + 1e-6);
  $("#top-ar").textContent = pct(autonomyAt(replay.t), 2);
  showControl(replay.t);
  drawCurves(k);
  showAlerts(replay.t);
  if (view) moveView(replay.t);
}

/** The alerts raised by ``t``, with what had followed from them by then, as the operator saw them. */
function showAlerts(t) {
  const raised = (replay.data.alerts || []).filter((a) => a.raised_t_s <= t + 1e-6);
  const rows = raised.map((a) => el("li", { class: `alert ${a.level}` },
    el("span", { class: "t", text: `${fmt(a.raised_t_s, 1)} s` }),
    el("span", { class: "lvl", text: a.level === "critical" ? "CRITICAL" : "warning" }),
    el("span", { class: "mod", text: a.module || "team" }),
    el("span", { class: "txt" }, a.text, ...a.consequences.filter((c) => c.t_s <= t + 1e-6)
      .map((c) => el("small", { class: "then", text: `→ ${fmt(c.t_s, 1)} s: ${c.text}` }))),
    el("span", { class: "muted", text: a.acked_by ? `acknowledged by ${a.acked_by}` : "" })));
  $("#replay-alerts").replaceChildren(...(rows.length ? rows : [el("li", { class: "muted", text: "None." })]));
}

/** AR at ``t`` itself (not its frame): 1 - (time held or taken over up to t) / t; at the end, the mission's. */
function autonomyAt(t) {
  if (t <= 0) return 1;
  const held = replay.data.held.reduce((sum, [a, b]) => sum + Math.max(0, Math.min(b, t) - a), 0);
  return 1 - held / t;
}

/** The take-overs of the mission, from its events: who, of what, from when to when. */
function takeovers(events, end) {
  const spans = [];
  for (const ev of events) {
    if (ev.kind === "intervention_begin") spans.push({ start: ev.t_s, end, operator: (ev.data || {}).operator || "operator", module: ev.module });
    if (ev.kind === "intervention_end" && spans.length) spans[spans.length - 1].end = ev.t_s;
  }
  return spans;
}

/** Who held control at ``t``: an operator's take-over, the team holding for one, or autonomy. */
function showControl(t) {
  const box = $("#top-control");
  const taken = replay.takeovers.find((s) => s.start <= t && t < s.end);
  const held = replay.data.held.some(([a, b]) => a <= t && t < b);
  box.textContent = taken ? `${taken.operator} · ${taken.module || "team"}` : held ? "held for operator" : "autonomy";
  box.title = "Who held control at the replayed moment";
  box.classList.toggle("operator", !!taken);
  box.classList.toggle("autonomy", !taken && !held);
}

/** The mission's command list before its first re-plan, and after each: the timeline at a moment is the
 * list in effect then (null where the page did not know the route: it keeps its own list). */
function commandStages(replans) {
  if (!state.missionRoute) return [null];
  const stages = [routeSteps(state.missionRoute)];
  for (const r of replans || []) {
    stages.push([...stages[stages.length - 1].slice(0, r.from_command), ...routeSteps(r.route, r.from_state.mode)]);
  }
  return stages;
}

/** Each command's status at ``t``: its last run's, as far as it had got then; the commands are those of the
 * re-plan in effect then. */
function markCommands(t) {
  const runs = new Map();
  for (const s of replay.data.segments) if (s.started_t_s <= t) runs.set(s.index, s);
  const stage = replay.stages[(replay.data.replans || []).filter((r) => r.t_s <= t).length];
  if (stage) state.commands = pendingCommands(stage);
  state.commands.forEach((c, k) => {
    const s = runs.get(k);
    c.status = !s ? "pending" : s.ended_t_s !== null && s.ended_t_s <= t ? (s.state === "succeeded" ? "done" : "failed") : "running";
  });
  renderTimeline();
}

function drawCurves(k) {
  const d = replay.data;
  const W = 420, H = 120, left = 34, right = 34, top = 10, bottom = 18;
  const { svg, add } = svgCanvas(W, H, "Team energy and autonomy ratio up to the replayed moment");
  const tMax = Math.max(1e-9, d.duration_s);
  const eMax = Math.max(1e-9, ...d.team_energy_wh);
  const x = (t) => left + ((W - left - right) * t) / tMax;
  const yE = (v) => top + (H - top - bottom) * (1 - v / eMax);
  const yA = (v) => top + (H - top - bottom) * (1 - v);
  const line = (ys, cls, upTo) => add("polyline", { class: cls, points: d.t_s.slice(0, upTo + 1).map((t, i) => `${x(t).toFixed(1)},${ys(i).toFixed(1)}`).join(" ") });
  line((i) => yE(d.team_energy_wh[i]), "energy", k);
  line((i) => yA(d.autonomy_ratio[i]), "ar", k);
  add("line", { class: "cursor", x1: x(replay.t), x2: x(replay.t), y1: top, y2: H - bottom });
  add("text", { x: left - 4, y: top + 8, "text-anchor": "end" }, `${fmt(eMax, 1)}`);
  add("text", { x: left - 4, y: H - bottom, "text-anchor": "end" }, "0 Wh");
  add("text", { x: W - right + 4, y: top + 8 }, "AR 1");
  add("text", { x: W - right + 4, y: H - bottom }, "0");
  add("text", { x: x(replay.t), y: H - 4, "text-anchor": "middle" }, `${fmt(replay.t, 0)} s`);
  const legend = el("div", { class: "legend" },
    el("span", {}, el("span", { class: "chip", style: "background:#3b8eea" }), `team energy ${fmt(d.team_energy_wh[k])} Wh`),
    el("span", {}, el("span", { class: "chip", style: "background:#e0a030" }), `autonomy ratio ${pct(d.autonomy_ratio[k], 1)}`));
  $("#replay-chart").replaceChildren(svg, legend);
}

/** The 3-D view follows the replay: one request at a time, the latest moment wins. */
async function moveView(t) {
  if (!Auth.can("operator")) return; // the view is shared: moving it is an operator's act
  replay.viewerWanted = t;
  if (replay.viewerBusy) return;
  replay.viewerBusy = true;
  try {
    while (replay.viewerWanted !== null && replay.data) {
      const moment = replay.viewerWanted;
      replay.viewerWanted = null;
      await api("/viewer/replay", { method: "PUT", json: { mission_id: replay.data.mission_id, t_s: moment } });
    }
  } catch { /* the page shows the moment; the view catches up at the next one */ }
  finally { replay.viewerBusy = false; }
}
