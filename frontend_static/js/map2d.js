/* The 2-D map: the site from above, drawn in this page for this browser alone (the 3-D view is shared).
 * The terrain map itself is the base layer (hill shading of its elevation: no tiles from anywhere), under the
 * geofence, the followed mission's route (ground solid, air dashed), its transitions, start and goal, and the
 * modules with their headings. +y is up, as in the 3-D view. */
import { $ } from "./dom.js";
import { state } from "./state.js";

const MODULE_COLOURS = { scout: "#f0b429", payload: "#e5484d" };
const ROVER_COLOUR = "#2fbf71";
const shade = { terrain: null, image: null };

export function wireMap2d() {
  for (const button of document.querySelectorAll("#view-switch button")) {
    button.addEventListener("click", () => showView(button.dataset.view));
  }
  new ResizeObserver(() => drawMap2d()).observe($("#view"));
}

/** Show the 3-D view or the 2-D map in the view pane (this browser only). */
export function showView(which) {
  const flat = which === "2d";
  $("#map2d").hidden = !flat;
  $("#viewer").hidden = flat;
  $("#view-hint").hidden = flat;
  for (const button of document.querySelectorAll("#view-switch button")) button.setAttribute("aria-pressed", String(button.dataset.view === which));
  if (flat) drawMap2d();
}

/** Redraw, when shown: the terrain's shading is computed once per map, the rest each time (a few hundred
 * shapes). */
export function drawMap2d() {
  const canvas = $("#map2d");
  if (canvas.hidden) return;
  const t = state.terrain;
  const box = canvas.getBoundingClientRect();
  const ratio = window.devicePixelRatio || 1;
  canvas.width = Math.max(1, Math.round(box.width * ratio));
  canvas.height = Math.max(1, Math.round(box.height * ratio));
  const g = canvas.getContext("2d");
  g.setTransform(ratio, 0, 0, ratio, 0, 0);
  g.fillStyle = "#111";
  g.fillRect(0, 0, box.width, box.height);
  if (!t) {
    g.fillStyle = "#8d96a5";
    g.font = "13px system-ui, sans-serif";
    g.textAlign = "center";
    g.fillText("The followed mission's site is drawn here once its map is loaded.", box.width / 2, box.height / 2);
    canvas.dataset.drawn = "no map";
    return;
  }
  const width = t.cols * t.resolution, height = t.rows * t.resolution;
  const scale = Math.min((box.width - 24) / width, (box.height - 24) / height);
  const left = (box.width - scale * width) / 2, top = (box.height - scale * height) / 2;
  const px = (x) => left + (x - t.origin[0]) * scale;
  const py = (y) => top + (t.origin[1] + height - y) * scale; // +y up
  g.imageSmoothingEnabled = scale * t.resolution < 2;
  g.drawImage(shading(t), left, top, scale * width, scale * height);
  const drawn = { fence: drawFence(g, px, py), route: drawRoute(g, px, py), modules: drawModules(g, px, py, scale) };
  drawScale(g, box, scale);
  canvas.dataset.drawn = JSON.stringify(drawn);
}

/** Hill shading of the elevation, light from the north-west, tinted by height; unobserved cells dark slate. */
function shading(t) {
  if (shade.terrain === t) return shade.image;
  const { rows, cols, elevation: z, resolution: r } = t;
  let lo = Infinity, hi = -Infinity;
  for (const v of z) if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  const image = new ImageData(cols, rows);
  const at = (i, j) => z[Math.min(rows - 1, Math.max(0, i)) * cols + Math.min(cols - 1, Math.max(0, j))];
  for (let i = 0; i < rows; i++) {
    for (let j = 0; j < cols; j++) {
      const v = z[i * cols + j];
      const k = 4 * ((rows - 1 - i) * cols + j); // image rows run down, map rows up
      if (!Number.isFinite(v)) { image.data.set([44, 52, 64, 255], k); continue; }
      const dx = ((at(i, j + 1) || v) - (at(i, j - 1) || v)) / (2 * r);
      const dy = ((at(i + 1, j) || v) - (at(i - 1, j) || v)) / (2 * r);
      const light = Math.max(0, Math.min(1, 0.75 + 0.6 * (-dx * 0.7071 + dy * 0.7071) / Math.hypot(1, dx, dy)));
      const h = hi > lo ? (v - lo) / (hi - lo) : 0.5;
      image.data.set([(90 + 90 * h) * light, (110 + 60 * h) * light, (80 + 30 * h) * light, 255], k);
    }
  }
  const off = document.createElement("canvas");
  off.width = cols;
  off.height = rows;
  off.getContext("2d").putImageData(image, 0, 0);
  shade.terrain = t;
  shade.image = off;
  return off;
}

function drawFence(g, px, py) {
  const fence = state.missionPlan && state.missionPlan.fence;
  if (!fence || !fence.features) return 0;
  for (const f of fence.features) {
    const ring = f.geometry && f.geometry.coordinates && f.geometry.coordinates[0];
    if (!ring) continue;
    g.beginPath();
    ring.forEach(([x, y], k) => (k ? g.lineTo(px(x), py(y)) : g.moveTo(px(x), py(y))));
    g.closePath();
    const keepIn = f.properties && f.properties.zone === "keep_in";
    g.strokeStyle = keepIn ? "#f0b429" : "#e5484d";
    g.lineWidth = 2;
    g.setLineDash(keepIn ? [8, 4] : []);
    g.stroke();
    if (!keepIn) { g.fillStyle = "rgba(229, 72, 77, .18)"; g.fill(); }
  }
  g.setLineDash([]);
  return fence.features.length;
}

function drawRoute(g, px, py) {
  const route = state.missionRoute;
  if (!route || !route.feasible) return 0;
  for (const s of route.segments) {
    g.beginPath();
    s.points.forEach((p, k) => (k ? g.lineTo(px(p[0]), py(p[1])) : g.moveTo(px(p[0]), py(p[1]))));
    g.strokeStyle = s.mode === "air" ? "#7aa7ff" : "#c9a36b";
    g.lineWidth = 3;
    g.setLineDash(s.mode === "air" ? [7, 5] : []);
    g.stroke();
  }
  g.setLineDash([]);
  for (const t of route.transitions) marker(g, px(t.x), py(t.y), t.kind === "undock" ? "U" : "D", "#1c2027", "#fff");
  marker(g, px(route.start[0]), py(route.start[1]), "S", "#2fbf71", "#042");
  const goal = state.missionPlan && state.missionPlan.goal;
  if (goal) marker(g, px(goal[0]), py(goal[1]), "G", "#e5484d", "#fff");
  return route.segments.length;
}

function marker(g, x, y, text, fill, ink) {
  g.beginPath();
  g.arc(x, y, 8, 0, 2 * Math.PI);
  g.fillStyle = fill;
  g.fill();
  g.strokeStyle = "#000";
  g.lineWidth = 1;
  g.stroke();
  g.fillStyle = ink;
  g.font = "bold 10px system-ui, sans-serif";
  g.textAlign = "center";
  g.textBaseline = "middle";
  g.fillText(text, x, y + 0.5);
}

/** Each module as a triangle pointing along its yaw (counter-clockwise from +x), with its name. */
function drawModules(g, px, py, scale) {
  const modules = [...state.modules.values()];
  const size = Math.max(7, Math.min(16, 0.6 * scale));
  for (const m of modules) {
    const [x, y] = m.position_m;
    const a = (m.yaw_deg * Math.PI) / 180;
    const cx = px(x), cy = py(y);
    const tip = (angle, r) => [cx + r * Math.cos(angle), cy - r * Math.sin(angle)];
    g.beginPath();
    g.moveTo(...tip(a, size));
    g.lineTo(...tip(a + 2.5, size * 0.7));
    g.lineTo(...tip(a - 2.5, size * 0.7));
    g.closePath();
    g.fillStyle = m.link === "ok" ? MODULE_COLOURS[m.module] || ROVER_COLOUR : "#777";
    g.fill();
    g.strokeStyle = "#000";
    g.stroke();
    g.fillStyle = "#e6e9ee";
    g.font = "11px system-ui, sans-serif";
    g.textAlign = "left";
    g.fillText(m.module, cx + size, cy - size);
  }
  return modules.length;
}

function drawScale(g, box, scale) {
  const metres = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000].find((m) => m * scale >= 60) || 1000;
  const x = 14, y = box.height - 14;
  g.strokeStyle = "#e6e9ee";
  g.lineWidth = 2;
  g.beginPath();
  g.moveTo(x, y);
  g.lineTo(x + metres * scale, y);
  g.stroke();
  g.fillStyle = "#e6e9ee";
  g.font = "11px system-ui, sans-serif";
  g.textAlign = "left";
  g.fillText(`${metres} m · +y up`, x, y - 6);
}
