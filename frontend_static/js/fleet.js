/* The fleet panel, on every tab: each module's battery (percent, Wh left, time left at its present draw), link,
 * mode and locks, and a warning when the team spends more than its plan. */
import { $, duration, el, fmt } from "./dom.js";
import { Alerts } from "./alerts.js";
import { ENDED } from "./config.js";
import { drawMap2d } from "./map2d.js";
import { state } from "./state.js";

export const ORDER = ["scout", "rover1", "rover2", "rover3", "rover4", "payload"];
/** Energy spent beyond this share of the plan up to the current command raises a warning. */
export const AHEAD_OF_PLAN = 1.2;
const LOW_SOC = 0.25;
const CRITICAL_SOC = 0.15;

/** A module's draw (W) from its successive energy readings (mission seconds), smoothed over a few seconds. */
export function notePower(m) {
  const last = state.power.get(m.module);
  if (last && m.t_s > last.t_s) {
    const w = ((m.energy_used_wh - last.wh) * 3600) / (m.t_s - last.t_s);
    const k = Math.min(1, (m.t_s - last.t_s) / 3);
    state.power.set(m.module, { t_s: m.t_s, wh: m.energy_used_wh, w: last.w === null ? w : last.w + k * (w - last.w) });
  } else if (!last || m.t_s < last.t_s) {
    state.power.set(m.module, { t_s: m.t_s, wh: m.energy_used_wh, w: null });
  }
}

/** Used against planned team energy (Wh) so far: ``commands`` with their ``planned_team_wh``, the index of the
 * command running (or last done), and the energy the modules used. ``ahead`` when the team spent more than
 * ``AHEAD_OF_PLAN`` times its plan through that command, and at least 0.5 Wh more. */
export function energyAgainstPlan(commands, upTo, usedWh) {
  if (!commands.length || upTo === null || upTo === undefined || upTo < 0) return null;
  const planned = commands.slice(0, Math.min(commands.length - 1, upTo) + 1).reduce((sum, c) => sum + (c.planned_team_wh || 0), 0);
  const ratio = planned > 0 ? usedWh / planned : null;
  return { used: usedWh, planned, ratio, ahead: ratio !== null && ratio > AHEAD_OF_PLAN && usedWh - planned > 0.5 };
}

export function renderFleet() {
  drawMap2d();
  const body = $("#fleet tbody");
  const modules = [...state.modules.values()].sort((a, b) => ORDER.indexOf(a.module) - ORDER.indexOf(b.module));
  const m = state.mission;
  if (!modules.length) {
    body.replaceChildren(el("tr", {}, el("td", { colspan: 5, class: "muted", text: m ? "No telemetry yet." : "No mission." })));
    $("#fleet-warning").hidden = true;
    return;
  }
  const live = m && !ENDED.has(m.state);
  body.replaceChildren(...modules.map((x) => fleetRow(x, live)));
  const used = modules.reduce((sum, x) => sum + x.energy_used_wh, 0);
  const against = energyAgainstPlan(state.commands, m ? m.current_segment ?? m.last_completed_segment : null, used);
  // while the team holds (paused, taken over, waiting) it hovers on the spot: not an overrun of the plan. The
  // alert is the server's reserve check, which leaves holds out; this line only shows the figure.
  const ahead = live && m.state === "running" && !m.control && against !== null && against.ahead;
  const warning = $("#fleet-warning");
  warning.hidden = !ahead;
  if (ahead) {
    warning.textContent = `Energy ahead of plan: ${fmt(against.used, 1)} Wh used, ${fmt(against.planned, 1)} Wh planned to the end of this command (${Math.round(100 * against.ratio)} %)`;
  }
}

function fleetRow(x, live) {
  const soc = Math.max(0, Math.min(1, x.battery_soc));
  const capacity = state.mission && state.mission.battery_wh ? state.mission.battery_wh[x.module] : undefined;
  const left = capacity === undefined ? null : soc * capacity;
  const w = state.power.get(x.module)?.w;
  const timeLeft = left !== null && w && w > 1 ? (3600 * left) / w : null;
  if (live) batteryAlerts(x.module, soc);
  const lost = x.link !== "ok";
  return el("tr", { "data-module": x.module, class: lost ? "lost" : "" },
    el("td", {}, x.module, el("small", { class: "instruments live", text: instruments(x), title: "height above the map's ground, ground speed, heading (map frame: 0° along +x, counter-clockwise, as the plan's headings)" })),
    el("td", { class: `live ${x.mode === "flying" ? "mode-air" : "mode-ground"}`, text: x.mode }),
    el("td", { class: "live" },
      el("span", { class: `battery${soc < LOW_SOC ? " low" : ""}` }, el("div", { style: `width:${(100 * soc).toFixed(0)}%` })),
      `${(100 * soc).toFixed(0)} %`,
      el("small", { text: left === null ? "" : ` ${fmt(left, 0)} Wh${timeLeft === null ? "" : ` · ${duration(timeLeft)}`}`,
        title: "energy left, and the time it lasts at the present draw" })),
    el("td", { class: "live" }, el("span", { class: lost ? "link-lost" : "link-ok", text: lost ? "LOST" : "ok" })),
    el("td", { class: "live" }, x.locks.length ? x.locks.map((on) => el("span", { class: `lock${on ? " on" : ""}`, title: on ? "engaged" : "open" })) : el("span", { class: "muted", text: "–" })));
}

/** "2.1 m AGL · 0.8 m/s · 045°": a module's height above the map's ground (when the map's elevation is
 * loaded), ground speed and heading as the plan states headings (map frame: 0° along +x, counter-clockwise). */
export function instruments(x) {
  const [px, py, pz] = x.position_m;
  const [vx, vy] = x.velocity_mps || [0, 0, 0];
  const ground = groundAt(px, py);
  const heading = ((x.yaw_deg % 360) + 360) % 360;
  const height = ground === null ? "" : `${fmt(pz - ground, 1)} m AGL · `;
  return `${height}${fmt(Math.hypot(vx, vy), 1)} m/s · ${String(Math.round(heading) % 360).padStart(3, "0")}°`;
}

/** The elevation (m) of the map's cell under ``(x, y)``, or null (no map loaded, off the map, unobserved). */
function groundAt(x, y) {
  const t = state.terrain;
  if (!t) return null;
  const i = Math.floor((y - t.origin[1]) / t.resolution);
  const j = Math.floor((x - t.origin[0]) / t.resolution);
  if (i < 0 || j < 0 || i >= t.rows || j >= t.cols) return null;
  const z = t.elevation[i * t.cols + j];
  return Number.isFinite(z) ? z : null;
}

/** The map's elevation as a float32 .npy (any size), for the height above ground of each module. */
export async function loadTerrain(mapId, fetchLayer) {
  if (mapId === null || mapId === undefined || (state.terrain && state.terrain.mapId === mapId)) return;
  const response = await fetchLayer(`/maps/${mapId}/layers/elevation?format=npy`);
  if (!response.ok) return;
  const bytes = await response.arrayBuffer();
  const view = new DataView(bytes);
  const headerLength = view.getUint16(8, true); // .npy version 1: magic (6), version (2), header length (2)
  const header = new TextDecoder().decode(new Uint8Array(bytes, 10, headerLength));
  const shape = /'shape': \((\d+), (\d+)\)/.exec(header);
  if (!shape || !header.includes("'<f4'") || header.includes("'fortran_order': True")) return;
  const origin = (response.headers.get("X-Harp-Origin-M") || "0,0").split(",").map(Number);
  state.terrain = {
    mapId, origin, resolution: Number(response.headers.get("X-Harp-Resolution-M")),
    rows: Number(shape[1]), cols: Number(shape[2]), elevation: new Float32Array(bytes.slice(10 + headerLength)),
  };
}

function batteryAlerts(module, soc) {
  const key = `battery:${state.mission.id}:${module}`;
  if (soc < CRITICAL_SOC) Alerts.raise(key, "critical", `${module} battery at ${(100 * soc).toFixed(0)} %`, { module });
  else if (soc < LOW_SOC) Alerts.raise(key, "warning", `${module} battery at ${(100 * soc).toFixed(0)} %`, { module });
}
