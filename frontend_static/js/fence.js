/* The site's geofence on the Map tab: typed as vertex lists, or drawn by clicking the terrain in the 3-D view;
 * saved to the map (PUT /maps/{id}/fence, GeoJSON in the map frame) and drawn by the 3-D view. */
import { $ } from "./dom.js";
import { ApiError, api } from "./api.js";
import { Banners } from "./alerts.js";
import { state } from "./state.js";

// "keep_in" or "keep_out" while the operator draws by clicking; the pick requests go out one after another, so
// arming the next vertex can never arrive after the operator ended the drawing
const drawing = { zone: null, requests: Promise.resolve() };

function armPicking(target) {
  drawing.requests = drawing.requests.then(() => api("/viewer/pick", { method: "POST", json: { target } }))
    .catch((err) => { drawing.zone = null; Banners.error(err); });
  return drawing.requests;
}

export function wireFence() {
  $("#fence-form").addEventListener("submit", saveFence);
  $("#fence-remove").addEventListener("click", removeFence);
  $("#fence-pick-in").addEventListener("click", () => toggleDrawing("keep_in"));
  $("#fence-pick-out").addEventListener("click", () => toggleDrawing("keep_out"));
  document.addEventListener("harp:map", (e) => loadFence(e.detail.id).catch(Banners.error));
  document.addEventListener("harp:fence-pick", (e) => addVertex(e.detail));
}

const r = (v) => Number(v.toFixed(2));
const ringText = (ring) => ring.slice(0, -1).map(([x, y]) => `${r(x)},${r(y)}`).join("; ");

/** Fill the editor with the map's fence (or clear it when the map has none). */
async function loadFence(mapId) {
  let fence = null;
  try { fence = await api(`/maps/${mapId}/fence?frame=map`); } catch (err) { if (!(err instanceof ApiError && err.status === 404)) throw err; }
  const zones = fence ? fence.features : [];
  const keepIn = zones.find((f) => f.properties.zone === "keep_in");
  $("#fence-keep-in").value = keepIn ? ringText(keepIn.geometry.coordinates[0]) : "";
  $("#fence-ceiling").value = keepIn && keepIn.properties.ceiling_m != null ? keepIn.properties.ceiling_m : "";
  $("#fence-keep-out").value = zones.filter((f) => f.properties.zone === "keep_out").map((f) => {
    const c = f.properties.ceiling_m;
    return ringText(f.geometry.coordinates[0]) + (c != null ? ` | ${c}` : "");
  }).join("\n");
  renderSummary(zones);
  $("#fence-form").dataset.map = String(mapId);  // the editor holds this map's fence now
}

function renderSummary(zones) {
  const outs = zones.filter((f) => f.properties.zone === "keep_out");
  const keepIn = zones.find((f) => f.properties.zone === "keep_in");
  $("#fence-summary").textContent = zones.length
    ? `${keepIn ? `Keep-in${keepIn.properties.ceiling_m != null ? ` up to ${keepIn.properties.ceiling_m} m` : ""}` : "No keep-in"}; ${outs.length} keep-out(s). Plans made from now on stay inside.`
    : "No fence on this map.";
}

function parseRing(text, what) {
  const vertices = text.split(";").map((p) => p.trim()).filter(Boolean).map((p) => p.split(",").map(Number));
  if (vertices.length < 3 || vertices.some((v) => v.length !== 2 || v.some((n) => !Number.isFinite(n)))) {
    throw new Error(`${what}: give at least three vertices as x,y; x,y; x,y (m)`);
  }
  return [...vertices, vertices[0]];
}

function feature(zone, ring, ceiling) {
  return { type: "Feature", properties: { zone, ceiling_m: ceiling }, geometry: { type: "Polygon", coordinates: [ring] } };
}

/** The editor's fence as GeoJSON (map frame); throws naming the line that is wrong. */
function fenceFromEditor() {
  const features = [];
  const keepIn = $("#fence-keep-in").value.trim();
  if (keepIn) {
    const ceiling = $("#fence-ceiling").value;
    features.push(feature("keep_in", parseRing(keepIn, "Keep-in"), ceiling === "" ? null : Number(ceiling)));
  }
  $("#fence-keep-out").value.split("\n").map((l) => l.trim()).filter(Boolean).forEach((line, k) => {
    const [ring, ceiling] = line.split("|").map((p) => p.trim());
    const top = ceiling ? Number(ceiling) : null;
    if (top !== null && !(top > 0)) throw new Error(`Keep-out ${k + 1}: the ceiling is metres above ground, more than 0`);
    features.push(feature("keep_out", parseRing(ring, `Keep-out ${k + 1}`), top));
  });
  return { type: "FeatureCollection", frame: "map", features };
}

async function saveFence(event) {
  event.preventDefault();
  if (state.mapId === null) { Banners.flash("Choose the map first.", "warn"); return; }
  let fence;
  try { fence = fenceFromEditor(); } catch (err) { Banners.flash(err.message, "bad"); return; }
  if (!fence.features.length) { Banners.flash("The fence has no zone: type a keep-in or a keep-out, or Remove.", "warn"); return; }
  const button = $("#fence-save");
  button.disabled = true;
  try {
    const saved = await api(`/maps/${state.mapId}/fence`, { method: "PUT", json: fence });
    renderSummary(saved.features);
    Banners.flash(`Fence saved on map #${state.mapId}: plans made from now on stay inside it.`, "info");
  } catch (err) { Banners.flash(`The fence was not saved: ${err.message}`, "bad"); }
  finally { button.disabled = false; }
}

async function removeFence() {
  if (state.mapId === null || !confirm(`Remove the geofence of map #${state.mapId}? Plans made before keep theirs.`)) return;
  try {
    await api(`/maps/${state.mapId}/fence`, { method: "DELETE" });
    await loadFence(state.mapId);
    Banners.flash("Fence removed.", "info");
  } catch (err) { Banners.flash(`The fence was not removed: ${err.message}`, "bad"); }
}

/** Draw mode: each click on the terrain adds a vertex to the keep-in, or to the last keep-out line. */
async function toggleDrawing(zone) {
  drawing.zone = drawing.zone === zone ? null : zone;
  if (drawing.zone === "keep_out") $("#fence-keep-out").value = $("#fence-keep-out").value.replace(/\s*$/, "\n");
  for (const [id, z] of [["#fence-pick-in", "keep_in"], ["#fence-pick-out", "keep_out"]]) {
    $(id).classList.toggle("active", drawing.zone === z);
    $(id).setAttribute("aria-pressed", String(drawing.zone === z));
  }
  await armPicking(drawing.zone ? "fence" : null);
}

async function addVertex(pick) {
  if (!drawing.zone) return;
  const vertex = `${r(pick.x)},${r(pick.y)}`;
  if (drawing.zone === "keep_in") {
    const box = $("#fence-keep-in");
    box.value = box.value.trim() ? `${box.value.trim()}; ${vertex}` : vertex;
  } else {
    const box = $("#fence-keep-out");
    const lines = box.value.replace(/\n$/, "").split("\n");
    const last = lines.pop() || "";
    lines.push(last.trim() ? `${last.trim()}; ${vertex}` : vertex);
    box.value = lines.join("\n");
  }
  if (drawing.zone) await armPicking("fence");  // the next click adds the next vertex
}
