/* Survey missions: the scout flies an area of the chosen map; its scan becomes a new map, which the page then
 * offers to plan on (a MAVLink scout's cloud is uploaded for it, linked to its survey). */
import { $, el, fmt, pct } from "./dom.js";
import { HEAVY_TIMEOUT_S, api } from "./api.js";
import { Banners } from "./alerts.js";
import { loadMaps } from "./maps.js";
import { followMission } from "./mission.js";
import { state } from "./state.js";
import { showTab } from "./tabs.js";

/** Wire the survey form; the area follows the chosen map, the result card the followed mission. */
export function wireSurvey() {
  $("#survey-form").addEventListener("submit", flySurvey);
  document.addEventListener("harp:map", (e) => fillSurveyArea(e.detail));
  document.addEventListener("harp:mission", (e) => renderSurveyResult(e.detail).catch(() => {}));
}

/** The area field's default: the chosen map's whole extent. */
function fillSurveyArea(m) {
  const [rows, cols] = m.shape;
  const [x0, y0] = m.origin;
  const x1 = x0 + cols * m.resolution;
  const y1 = y0 + rows * m.resolution;
  const r = (v) => Number(v.toFixed(2));
  $("#survey-area").value = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]].map(([x, y]) => `${r(x)},${r(y)}`).join("; ");
}

function parseArea(text) {
  const vertices = text.split(";").map((p) => p.trim()).filter(Boolean).map((p) => p.split(",").map(Number));
  if (vertices.length < 3 || vertices.some((v) => v.length !== 2 || v.some((n) => !Number.isFinite(n)))) {
    throw new Error("give at least three vertices as x,y; x,y; x,y (m)");
  }
  return vertices;
}

async function flySurvey(event) {
  event.preventDefault();
  if (state.mapId === null) { Banners.flash("Choose the map to survey first.", "warn"); return; }
  let polygon;
  try { polygon = parseArea($("#survey-area").value); } catch (err) { Banners.flash(`Survey area: ${err.message}`, "bad"); return; }
  const fleet = $("#survey-fleet").value;
  const spacing = $("#survey-spacing").value;
  const height = spacing ? { line_spacing_m: Number(spacing) } : { altitude_m: Number($("#survey-altitude").value) };
  const body = {
    kind: "survey", map_id: state.mapId, polygon, ...height,
    overlap: Number($("#survey-overlap").value), speed_mps: Number($("#survey-speed").value), fleet,
    raise_altitude: $("#survey-raise").checked,
    fleet_options: fleet === "sim" ? { speed: Number($("#survey-sim-speed").value || 1) } : {}, start: true,
  };
  if (!confirm(`Fly the scout's survey of map #${state.mapId} on ${fleet === "sim" ? "the simulated scout" : "the MAVLink scout"}? It takes off as soon as it starts.`)) return;
  $("#survey-button").disabled = true;
  try { await followMission(await api("/missions", { method: "POST", json: body, timeoutS: HEAVY_TIMEOUT_S })); }
  catch (err) { Banners.flash(`The survey could not start: ${err.message}`, "bad"); }
  finally { $("#survey-button").disabled = false; }
}

/** What a followed survey has come to: its map, ready to plan on; or the cloud it waits for. */
async function renderSurveyResult(mission) {
  const box = $("#survey-result");
  if (!mission || mission.kind !== "survey") { box.hidden = true; return; }
  const s = mission.survey;
  const raised = s.altitude_raised_from_m != null ? ` (raised from ${fmt(s.altitude_raised_from_m, 1)} m over what stands there)` : "";
  const head = el("h3", { text: `Survey #${mission.id}: ${s.lines} line(s) at ${fmt(s.altitude_m, 1)} m${raised}, ${fmt(s.flight_length_m, 0)} m of flight, ${fmt(s.energy_wh)} Wh planned` });
  box.hidden = false;
  if (mission.result_map_id) {
    let made = null;
    try { made = await api(`/maps/${mission.result_map_id}`); } catch { made = null; }
    const q = made && made.quality;
    box.replaceChildren(head, el("p", { text: `Map #${mission.result_map_id} made from the scout's scan` + (q ? `: coverage ${pct(q.coverage)}, ${fmt(q.returns_per_cell.median, 0)} returns per cell` : "") }),
      el("button", { type: "button", class: "primary", id: "survey-plan", text: `Plan on map #${mission.result_map_id}`, onclick: () => planOn(mission.result_map_id) }));
  } else if (mission.state === "completed") {
    box.replaceChildren(head, el("p", { text: "The scout keeps its cloud on board: upload it to make this survey's map." }),
      el("button", { type: "button", class: "primary", id: "survey-upload", text: "Upload the scout's cloud", onclick: () => uploadFor(mission.id) }));
  } else {
    box.replaceChildren(head, el("p", { class: "muted", text: mission.state === "running" ? "The scout is flying its lines; its map follows the landing." : `Survey ${mission.state}.` }));
  }
}

async function planOn(mapId) {
  await loadMaps(mapId);
  showTab("plan");
  Banners.flash(`Map #${mapId} from the survey is chosen: set the goal and starts, then plan.`, "info");
}

function uploadFor(missionId) {
  $("#upload-survey").value = String(missionId);
  showTab("map");
  $("#upload-file").focus();
  Banners.flash(`The next cloud uploaded is linked to survey #${missionId}.`, "info");
}
