/* HARP Mission Control page: plain JavaScript, no build step. Everything goes through the REST and
 * WebSocket API under /api/v1 (and the 3-D view at /viser). */
"use strict";

const API = "/api/v1";
const ROUTE_COLORS = ["#e61e1e", "#00d7e6", "#fad700", "#e63ce6", "#28c83c", "#ff8c00"];
const PLATFORM_NAMES = { harp: "HARP", monolithic: "Monolithic", aerial: "Aerial-only", ground: "Ground-only" };
const PHASE_NAMES = {
  ground: "ground", undock: "undock", formation_flight: "formation flight", dock: "dock", starting: "starting",
};
/* The mission state machine, as the server defines it (GET /missions/states, loaded at start): ACTIVE states
 * are executed now; ENDED ones have no live run here (final, or interrupted until someone resumes it). */
const ACTIVE = new Set();
const ENDED = new Set();

async function loadStates() {
  const machine = await api("/missions/states");
  machine.active.forEach((s) => ACTIVE.add(s));
  machine.states.filter((s) => !ACTIVE.has(s) && s !== "created").forEach((s) => ENDED.add(s));
}

/* ---- authentication: the page logs in once; the server keeps the token in an HttpOnly cookie, which every
 * request, WebSocket, download and the 3-D view's iframe then carry. Scripts use Authorization: Bearer. ---- */
const Auth = {
  token: null,
  who: null,
  headers() { return this.token ? { Authorization: `Bearer ${this.token}` } : {}; },
  async check() {
    const response = await fetch(`${API}/auth/me`, { headers: this.headers() });
    if (response.status === 401) return false;
    this.who = await response.json();
    const badge = document.getElementById("who");
    if (badge) badge.textContent = `${this.who.name} (${this.who.role})`;
    return true;
  },
  ask(message) {
    const dialog = document.getElementById("login");
    document.getElementById("login-error").textContent = message || "";
    if (!dialog.open) dialog.showModal();
    return new Promise(() => {}); // the page reloads once logged in
  },
  async login(token) {
    const response = await fetch(`${API}/auth/login`, {
      method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify({ token }),
    });
    if (!response.ok) {
      const data = await response.json().catch(() => ({}));
      document.getElementById("login-error").textContent = data.error || `${response.status} ${response.statusText}`;
      return;
    }
    location.reload();
  },
};

/* ---- small helpers ------------------------------------------------------------------------------------------ */
const $ = (sel, root = document) => root.querySelector(sel);
const el = (tag, attrs = {}, ...children) => {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") node.className = v;
    else if (k === "text") node.textContent = v;
    else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (v !== null && v !== undefined && v !== false) node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return node;
};
const fmt = (v, digits = 2, unit = "") => (v === null || v === undefined || Number.isNaN(v) ? "–" : `${Number(v).toFixed(digits)}${unit}`);
const pct = (v, digits = 1) => (v === null || v === undefined ? "–" : `${(100 * v).toFixed(digits)} %`);
const wsUrl = (path) => `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}${path}`;

class ApiError extends Error {
  constructor(status, message) { super(message); this.status = status; }
}

async function api(path, { method = "GET", json } = {}) {
  const headers = { ...Auth.headers() };
  let body;
  if (json !== undefined) { headers["Content-Type"] = "application/json"; body = JSON.stringify(json); }
  let response;
  try {
    response = await fetch(API + path, { method, headers, body });
  } catch (err) {
    Connection.lost();
    throw new ApiError(0, "the server cannot be reached");
  }
  Connection.ok();
  if (response.status === 401) return Auth.ask("Your token is not valid any more: log in again.");
  const text = await response.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = null; }
  if (!response.ok) {
    const message = (data && (data.error || data.detail)) || `${response.status} ${response.statusText}`;
    throw new ApiError(response.status, typeof message === "string" ? message : JSON.stringify(message));
  }
  return data;
}

/* ---- alerts ---------------------------------------------------------------------------------------------- */
const Banners = {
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

/* ---- the server connection: health polling, a clear message when it is lost ------------------------------------ */
const Connection = {
  up: null,
  ok() {
    if (this.up === false) Banners.flash("Connection to the server is back.", "info");
    this.up = true;
    Banners.clear("server");
    const pill = $("#server-status");
    pill.className = "pill pill-ok";
    pill.textContent = "server: connected";
  },
  lost() {
    if (this.up !== false) {
      Banners.show("server", "bad", "Lost contact with the mission-control server. Retrying… Commands cannot be sent until it is back.");
    }
    this.up = false;
    const pill = $("#server-status");
    pill.className = "pill pill-bad";
    pill.textContent = "server: LOST";
  },
  async poll() {
    try { await api("/health"); } catch { /* lost() already said so */ }
  },
};

/* ---- application state ------------------------------------------------------------------------------------ */
const state = {
  maps: [],
  mapId: null,
  plan: null, // PlanRead
  compare: null,
  routeShown: 0,
  mission: null, // MissionRead
  missionRoute: null, // the route dict the mission executes
  stream: null,
  streamWanted: false,
  commands: [], // {label, mode, status}
  modules: new Map(),
  docking: [],
  lastModuleRender: 0,
  linkLost: new Set(),
  selectedAnalysis: null,
};

/* ---- tabs ------------------------------------------------------------------------------------------------ */
function showTab(name) {
  for (const b of document.querySelectorAll("#tabs button")) b.classList.toggle("active", b.dataset.tab === name);
  for (const t of document.querySelectorAll(".tab")) t.hidden = t.id !== `tab-${name}`;
  if (name === "analysis") loadMissions().catch(Banners.error);
}

/* ==== Maps ================================================================================================= */
async function loadMaps(selectId = null) {
  const { maps } = await api("/maps");
  state.maps = maps;
  const select = $("#map-select");
  const filter = $("#f-map");
  select.replaceChildren(...(maps.length ? [] : [el("option", { value: "", text: "(no maps)" })]),
    ...maps.map((m) => el("option", { value: m.id, text: `#${m.id} ${m.name}` })));
  filter.replaceChildren(el("option", { value: "", text: "any" }), ...maps.map((m) => el("option", { value: m.id, text: `#${m.id} ${m.name}` })));
  const chosen = selectId ?? state.mapId ?? (maps.length ? maps[maps.length - 1].id : null);
  if (chosen !== null) {
    select.value = String(chosen);
    await chooseMap(Number(chosen));
  }
}

async function chooseMap(mapId) {
  const record = state.maps.find((m) => m.id === mapId) || (await api(`/maps/${mapId}`));
  state.mapId = mapId;
  renderMapSummary(record);
  if (!$("#goal-x").value) suggestGoalAndStart(record);
  if (!state.plan || state.plan.map_id !== mapId) {
    state.plan = null;
    await api("/viewer", { method: "PUT", json: { map_id: mapId } });
  }
}

function renderMapSummary(m) {
  const [rows, cols] = m.shape;
  const width = cols * m.resolution;
  const height = rows * m.resolution;
  const dl = el("dl", {},
    el("dt", { text: "Name" }), el("dd", { text: m.name }),
    el("dt", { text: "Size" }), el("dd", { text: `${fmt(width, 1)} × ${fmt(height, 1)} m (${rows} × ${cols} cells of ${m.resolution} m)` }),
    el("dt", { text: "Points" }), el("dd", { text: m.points_used !== null ? `${m.points_used.toLocaleString()} used of ${(m.points_in ?? m.points_used).toLocaleString()}` : "–" }),
    el("dt", { text: "Observed" }), el("dd", { text: pct(m.observed_fraction) }),
    el("dt", { text: "Obstacles" }), el("dd", { text: pct(m.obstacle_fraction) }),
    el("dt", { text: "Unsafe landing" }), el("dd", { text: pct(m.unsafe_landing_fraction) }),
    el("dt", { text: "Elevation" }), el("dd", { text: `${fmt(m.elevation.min)} to ${fmt(m.elevation.max)} m` }),
    el("dt", { text: "Origin" }), el("dd", { text: `x ${fmt(m.origin[0])} m, y ${fmt(m.origin[1])} m` + (m.geo_origin ? ` · ${m.geo_origin.lat_deg.toFixed(6)}°, ${m.geo_origin.lon_deg.toFixed(6)}°` : "") }),
  );
  const q = m.quality;
  if (q) {
    const source = { classes: "ground class of the file", filter: "SMRF ground filter", none: "every return (no filter)" }[q.ground_source];
    dl.append(
      el("dt", { text: "Ground" }), el("dd", { text: `${source}: ${q.ground_points.toLocaleString()} returns` }),
      el("dt", { text: "Returns per cell" }), el("dd", { text: `median ${fmt(q.returns_per_cell.median, 1)}, 5th percentile ${fmt(q.returns_per_cell.p5, 1)}` }),
      el("dt", { text: "Coverage" }), el("dd", { text: `${pct(q.coverage)} of the scanned area (${pct(q.inferred_fraction)} inferred)` }),
    );
  }
  const box = $("#map-summary");
  box.classList.remove("muted");
  const warnings = (q && q.warnings) || [];
  const list = el("ul", { class: "map-warnings", "aria-label": "map warnings" }, ...warnings.map((w) => el("li", { text: w })));
  box.replaceChildren(dl, ...(warnings.length ? [list] : []));
}

function suggestGoalAndStart(m) {
  const [rows, cols] = m.shape;
  const x0 = m.origin[0], y0 = m.origin[1];
  $("#goal-x").value = (x0 + cols * m.resolution * 0.9).toFixed(2);
  $("#goal-y").value = (y0 + rows * m.resolution * 0.5).toFixed(2);
  if (!document.querySelector(".start-row")) addStartRow(x0 + cols * m.resolution * 0.08, y0 + rows * m.resolution * 0.2);
}

function uploadMap(event) {
  event.preventDefault();
  const file = $("#upload-file").files[0];
  if (!file) { Banners.flash("Choose a point-cloud file first.", "warn"); return; }
  const form = new FormData();
  form.append("file", file);
  form.append("resolution", $("#upload-resolution").value.trim() || "0.1");
  form.append("ground_filter", $("#upload-ground-filter").checked ? "true" : "false");
  for (const [field, id] of [["ground_cell_m", "cell"], ["ground_slope", "slope"], ["ground_window_m", "window"],
    ["ground_threshold_m", "threshold"], ["ground_scalar", "scalar"]]) {
    const value = $(`#upload-smrf-${id}`).value;
    if (value !== "") form.append(field, value);
  }
  if ($("#upload-name").value.trim()) form.append("name", $("#upload-name").value.trim());
  const xhr = new XMLHttpRequest();
  const bar = $("#upload-bar");
  const text = $("#upload-text");
  $("#upload-progress").hidden = false;
  bar.classList.remove("busy");
  bar.style.width = "0%";
  text.textContent = "0 %";
  xhr.upload.onprogress = (e) => {
    if (!e.lengthComputable) return;
    const p = Math.round((100 * e.loaded) / e.total);
    bar.style.width = `${p}%`;
    text.textContent = `${p} % of ${(e.total / 2 ** 20).toFixed(1)} MiB`;
  };
  xhr.upload.onload = () => { bar.classList.add("busy"); text.textContent = "uploaded; building the terrain map…"; };
  xhr.onerror = () => { Connection.lost(); text.textContent = "upload failed: the server cannot be reached"; };
  xhr.onload = async () => {
    bar.classList.remove("busy");
    let body = null;
    try { body = JSON.parse(xhr.responseText); } catch { body = null; }
    if (xhr.status !== 201) {
      bar.style.width = "0%";
      text.textContent = `upload refused: ${(body && body.error) || xhr.status}`;
      Banners.flash(`Map upload failed: ${(body && body.error) || xhr.statusText}`, "bad");
      return;
    }
    bar.style.width = "100%";
    $("#goal-x").value = "";
    document.querySelectorAll(".start-row").forEach((r) => r.remove());
    await loadMaps(body.id);
    const warnings = (body.quality && body.quality.warnings) || [];
    text.textContent = warnings.length ? `map #${body.id} ready, with ${warnings.length} warning(s)` : `map #${body.id} ready`;
    if (warnings.length) Banners.flash(`Map #${body.id}: ${warnings[0]}`, "warn");
  };
  xhr.open("POST", `${API}/maps`);
  for (const [k, v] of Object.entries(Auth.headers())) xhr.setRequestHeader(k, v);
  xhr.send(form);
}

/* ==== Plan ================================================================================================= */
function addStartRow(x = "", y = "") {
  const index = document.querySelectorAll(".start-row").length;
  const row = el("div", { class: "start-row" },
    el("span", { class: "chip", style: `background:${ROUTE_COLORS[index % ROUTE_COLORS.length]}` }),
    el("span", { class: "muted", text: `${index + 1}` }),
    el("input", { type: "number", step: "0.01", class: "sx", value: x === "" ? "" : Number(x).toFixed(2), "aria-label": `start ${index + 1} x`, required: true }),
    el("input", { type: "number", step: "0.01", class: "sy", value: y === "" ? "" : Number(y).toFixed(2), "aria-label": `start ${index + 1} y`, required: true }),
    el("button", { type: "button", text: "×", title: "Remove this start", onclick: () => { row.remove(); renumberStarts(); } }),
  );
  $("#starts").append(row);
  return row;
}

function renumberStarts() {
  document.querySelectorAll(".start-row").forEach((row, k) => {
    row.querySelector(".chip").style.background = ROUTE_COLORS[k % ROUTE_COLORS.length];
    row.querySelector(".muted").textContent = `${k + 1}`;
  });
}

function planInputs() {
  const goal = [Number($("#goal-x").value), Number($("#goal-y").value)];
  const starts = [...document.querySelectorAll(".start-row")].map((r) => [Number(r.querySelector(".sx").value), Number(r.querySelector(".sy").value)]);
  const params = {};
  const lattice = {};
  const energy = {};
  if ($("#p-min-leg").value !== "") lattice.min_flight_leg_m = Number($("#p-min-leg").value);
  if ($("#p-max-legs").value !== "") lattice.max_flight_legs = Number($("#p-max-legs").value);
  if ($("#p-air-speed").value !== "") energy.air_speed_m_s = Number($("#p-air-speed").value);
  const extra = $("#p-json").value.trim();
  if (extra) {
    let parsed;
    try { parsed = JSON.parse(extra); } catch (err) { throw new Error(`The parameter overrides are not valid JSON: ${err.message}`); }
    Object.assign(params, parsed);
  }
  if (Object.keys(lattice).length) params.lattice = { ...(params.lattice || {}), ...lattice };
  if (Object.keys(energy).length) params.energy = { ...(params.energy || {}), ...energy };
  return { goal, starts, params, platform: $("#platform").value };
}

async function submitPlan(event) {
  event.preventDefault();
  if (state.mapId === null) { Banners.flash("Choose a map first.", "warn"); return; }
  let inputs;
  try { inputs = planInputs(); } catch (err) { Banners.error(err); return; }
  if (!inputs.starts.length) { Banners.flash("Add at least one start.", "warn"); return; }
  const status = $("#plan-status");
  $("#plan-button").disabled = true;
  status.textContent = "planning…";
  try {
    // One comparison plans all four platforms on the same inputs (each kept as a plan); the chosen one is shown.
    const compare = await api("/plans/compare", { method: "POST", json: { map_id: state.mapId, goal: inputs.goal, starts: inputs.starts, params: inputs.params } });
    state.compare = compare;
    const plan = compare.platforms.find((p) => p.platform === inputs.platform) || compare.platforms[0];
    renderEnergyChart(compare);
    await showPlan(plan);
    const feasible = plan.routes.filter((r) => r.feasible).length;
    status.textContent = `plan #${plan.id} (${PLATFORM_NAMES[plan.platform]}): ${feasible} of ${plan.routes.length} starts reach the goal`;
  } catch (err) {
    status.textContent = "";
    Banners.flash(err.status === 404 || err.status === 405 ? "Planning is not available on this server." : `Planning failed: ${err.message}`, "bad");
  } finally {
    $("#plan-button").disabled = false;
  }
}

async function showPlan(plan, { draw = true } = {}) {
  state.plan = plan;
  state.routeShown = Math.min(state.routeShown, plan.routes.length - 1);
  if (state.routeShown < 0) state.routeShown = 0;
  $("#mission-plan").value = plan.id;
  fillRouteSelect(plan);
  renderRouteTabs();
  if (draw) await api("/viewer", { method: "PUT", json: { plan_id: plan.id } });
}

function fillRouteSelect(plan) {
  const select = $("#mission-route");
  select.replaceChildren(...plan.routes.map((r, k) => el("option", { value: k, text: `${k + 1}${r.feasible ? "" : " (infeasible)"}`, disabled: !r.feasible })));
  const firstFeasible = plan.routes.findIndex((r) => r.feasible);
  if (firstFeasible >= 0) select.value = String(firstFeasible);
}

/** The commands a route executes, in order (as fleet.commands.commands_from_route builds them). */
function routeSteps(route) {
  const steps = [];
  if (!route || !route.feasible) return steps;
  let mode = "ground";
  let used = 0;
  const take = (kind) => {
    const t = route.transitions[used++];
    steps.push({ kind, mode: "transition", label: `${kind} at (${fmt(t?.x)}, ${fmt(t?.y)}) m, heading ${fmt(t?.heading_deg, 0)}°`, transition: t });
  };
  route.segments.forEach((s, k) => {
    if (s.mode !== mode) { take(s.mode === "air" ? "undock" : "dock"); mode = s.mode; }
    steps.push({ kind: s.mode === "ground" ? "drive_assembled" : "fly_formation", mode: s.mode, segment: s, index: k,
      label: `${s.mode === "ground" ? "drive assembled" : "formation flight"} ${fmt(s.length_m)} m` });
  });
  if (mode === "air") take("dock");
  return steps;
}

function renderRouteTabs() {
  const plan = state.plan;
  const tabs = $("#route-tabs");
  if (!plan) { tabs.replaceChildren(); return; }
  tabs.replaceChildren(...plan.routes.map((r, k) => el("button", {
    type: "button", class: k === state.routeShown ? "active" : "",
    onclick: () => { state.routeShown = k; renderRouteTabs(); },
  }, el("span", { class: "chip", style: `background:${ROUTE_COLORS[k % ROUTE_COLORS.length]}` }), `start ${k + 1}`)));
  renderRouteTable(plan.routes[state.routeShown], state.routeShown);
}

function renderRouteTable(route, k) {
  const box = $("#route-table");
  box.classList.remove("muted");
  if (!route) { box.replaceChildren(); return; }
  if (!route.feasible) {
    box.replaceChildren(el("p", { class: "link-lost", text: `Start ${k + 1} (${fmt(route.start[0])}, ${fmt(route.start[1])}) m: infeasible — ${route.reason || "no route to the goal"}` }));
    return;
  }
  const rows = routeSteps(route).map((s, n) => el("tr", {},
    el("td", { class: "num", text: n + 1 }),
    el("td", { class: `mode-${s.mode}`, text: s.segment ? s.segment.mode : s.kind }),
    el("td", { text: s.label }),
    el("td", { class: "num", text: s.segment ? fmt(s.segment.team_energy_wh) : "" }),
    el("td", { class: "num", text: s.segment ? fmt(s.segment.payload_energy_wh) : "" })));
  const table = el("table", { class: "grid-table" },
    el("thead", {}, el("tr", {}, el("th", { class: "num", text: "#" }), el("th", { text: "Mode" }), el("th", { text: "Step" }),
      el("th", { class: "num", text: "Team Wh" }), el("th", { class: "num", text: "Payload Wh" }))),
    el("tbody", {}, rows),
    el("tfoot", {}, el("tr", {}, el("td", {}), el("td", { text: "total" }),
      el("td", { text: `ground ${fmt(route.ground_length_m)} m · air ${fmt(route.air_length_m)} m · ${route.transitions.length} transitions` }),
      el("td", { class: "num", text: fmt(route.team_energy_wh) }), el("td", { class: "num", text: fmt(route.payload_energy_wh) }))));
  box.replaceChildren(table);
}

/** An SVG of W x H user units and a helper that appends an element to it. */
function svgCanvas(W, H, label) {
  const ns = "http://www.w3.org/2000/svg";
  const svg = document.createElementNS(ns, "svg");
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  svg.setAttribute("role", "img");
  svg.setAttribute("aria-label", label);
  const add = (tag, attrs, text) => {
    const n = document.createElementNS(ns, tag);
    for (const [k, v] of Object.entries(attrs)) n.setAttribute(k, v);
    if (text !== undefined) n.textContent = text;
    svg.append(n);
    return n;
  };
  return { svg, add, ns };
}

/** Planned against executed team energy per phase of a mission; each executed bar says its ratio. */
function phaseChart(byPhase) {
  const phases = ["ground", "undock", "flight", "dock"].filter((k) => byPhase[k]);
  const W = 420, H = 190, left = 40, bottom = 30, top = 22;
  const values = phases.flatMap((k) => [byPhase[k].planned_team_wh, byPhase[k].executed_team_wh, byPhase[k].planned_at_attempts_team_wh || 0]);
  const maxValue = Math.max(1e-9, ...values);
  const { svg, add } = svgCanvas(W, H, "Planned and executed team energy per phase");
  const plotH = H - bottom - top;
  const y = (v) => top + plotH * (1 - v / maxValue);
  add("line", { x1: left, y1: top + plotH, x2: W - 6, y2: top + plotH, class: "axis" });
  add("text", { x: left - 4, y: 11, "text-anchor": "end" }, "Wh");
  for (const f of [0, 0.5, 1]) add("text", { x: left - 4, y: y(f * maxValue) + 4, "text-anchor": "end" }, (f * maxValue).toFixed(1));
  const group = (W - left - 10) / Math.max(1, phases.length);
  let retried = false;
  phases.forEach((k, i) => {
    const p = byPhase[k];
    const gx = left + 8 + i * group, bw = (group - 22) / 2;
    add("text", { x: gx + bw, y: H - bottom + 15, "text-anchor": "middle" }, k);
    [[p.planned_team_wh, "#7b8799", "planned"], [p.executed_team_wh, "#3b8eea", "executed"]].forEach(([v, color, what], b) => {
      const bx = gx + b * (bw + 4);
      add("rect", { x: bx, y: y(v), width: bw, height: top + plotH - y(v), fill: color, "data-phase": k, "data-series": what, "data-value": v });
      const label = what === "executed" && p.team_ratio !== null ? `${fmt(v)} (${pct(p.team_ratio, 0)})` : fmt(v);
      add("text", { x: bx + bw / 2, y: y(v) - 3, "text-anchor": "middle" }, label);
    });
    // a dock that retried (or captured at once) against its price at the attempts it took
    const at = p.planned_at_attempts_team_wh;
    if (at !== undefined && at !== null && Math.abs(at - p.planned_team_wh) > 1e-6) {
      add("line", { x1: gx - 2, x2: gx + 2 * bw + 6, y1: y(at), y2: y(at), class: "at-attempts", "data-phase": k, "data-value": at });
      retried = true;
    }
  });
  const legend = el("div", { class: "legend" },
    el("span", {}, el("span", { class: "chip", style: "background:#7b8799" }), "planned"),
    el("span", {}, el("span", { class: "chip", style: "background:#3b8eea" }), "executed (of plan)"),
    ...(retried ? [el("span", {}, el("span", { class: "chip dashed" }), "planned at the docking attempts flown")] : []));
  return el("div", { class: "chart", id: "phase-chart" }, svg, legend);
}

/** Grouped bars of the mean payload and team energy per platform; an infeasible platform says so. */
function renderEnergyChart(compare) {
  const platforms = compare.platforms;
  const W = 420, H = 210, left = 40, bottom = 34, top = 22;
  const feasible = (p) => p.mean_payload_energy_wh !== null && p.mean_payload_energy_wh !== undefined;
  const maxValue = Math.max(1e-9, ...platforms.filter(feasible).flatMap((p) => [p.mean_payload_energy_wh, p.mean_team_energy_wh]));
  const { svg, add, ns } = svgCanvas(W, H, "Payload and team energy per platform");
  const defs = document.createElementNS(ns, "defs");
  defs.innerHTML = '<pattern id="hatch" width="6" height="6" patternUnits="userSpaceOnUse" patternTransform="rotate(45)"><rect width="6" height="6" fill="#2a2f38"/><line x1="0" y1="0" x2="0" y2="6" stroke="#6b7280" stroke-width="2"/></pattern>';
  svg.append(defs);
  const plotH = H - bottom - top;
  const y = (v) => top + plotH * (1 - v / maxValue);
  add("line", { x1: left, y1: top + plotH, x2: W - 6, y2: top + plotH, class: "axis" });
  add("line", { x1: left, y1: top, x2: left, y2: top + plotH, class: "axis" });
  for (const f of [0, 0.5, 1]) add("text", { x: left - 4, y: y(f * maxValue) + 4, "text-anchor": "end" }, (f * maxValue).toFixed(1));
  add("text", { x: left - 4, y: 11, "text-anchor": "end" }, "Wh");
  const group = (W - left - 10) / platforms.length;
  platforms.forEach((p, k) => {
    const gx = left + 8 + k * group;
    const bw = (group - 22) / 2;
    const name = PLATFORM_NAMES[p.platform] || p.platform;
    add("text", { x: gx + bw, y: H - bottom + 15, "text-anchor": "middle", "font-weight": p.platform === "harp" ? "700" : "400" }, name);
    if (!feasible(p)) {
      const reason = (p.routes.find((r) => !r.feasible) || {}).reason;
      const r = add("rect", { x: gx, y: top + plotH * 0.35, width: 2 * bw + 4, height: plotH * 0.65, fill: "url(#hatch)", stroke: "#6b7280" });
      r.setAttribute("data-infeasible", p.platform);
      add("text", { x: gx + bw + 2, y: top + plotH * 0.62, "text-anchor": "middle", "font-weight": "700" }, "infeasible");
      add("title", {}, `${name}: ${reason || "no feasible route"}`);
      return;
    }
    const bars = [[p.mean_payload_energy_wh, p.platform === "harp" ? "#3b8eea" : "#7b8799"], [p.mean_team_energy_wh, p.platform === "harp" ? "#9cc7f7" : "#b6bfcc"]];
    bars.forEach(([v, color], b) => {
      const bx = gx + b * (bw + 4);
      add("rect", { x: bx, y: y(v), width: bw, height: top + plotH - y(v), fill: color, "data-platform": p.platform, "data-value": v });
      add("text", { x: bx + bw / 2, y: y(v) - 3, "text-anchor": "middle" }, fmt(v));
    });
  });
  const legend = el("div", { class: "legend" },
    el("span", {}, el("span", { class: "chip", style: "background:#3b8eea" }), "payload module energy (mean of starts)"),
    el("span", {}, el("span", { class: "chip", style: "background:#9cc7f7" }), "whole team"));
  $("#energy-chart").classList.remove("muted");
  $("#energy-chart").replaceChildren(svg, legend);
}

/* ---- picking in the 3-D view ------------------------------------------------------------------------------ */
async function startPicking(target) {
  try {
    await api("/viewer/pick", { method: "POST", json: { target } });
    Banners.flash(`Click the terrain in the 3-D view to ${target === "goal" ? "set the goal" : "add a start"}.`, "info");
  } catch (err) { Banners.error(err); }
}

async function onPick(pick) {
  if (pick.target === "goal") {
    $("#goal-x").value = pick.x.toFixed(2);
    $("#goal-y").value = pick.y.toFixed(2);
    Banners.flash(`Goal set to (${pick.x.toFixed(2)}, ${pick.y.toFixed(2)}) m. Plan to see the routes.`, "info");
    return;
  }
  const row = addStartRow(pick.x, pick.y);
  const plan = state.plan;
  if (!plan) { Banners.flash(`Start added at (${pick.x.toFixed(2)}, ${pick.y.toFixed(2)}) m. Plan to see its route.`, "info"); return; }
  try {
    const route = await api(`/plans/${plan.id}/starts`, { method: "POST", json: { start: [pick.x, pick.y] } });
    const fresh = await api(`/plans/${plan.id}`).catch(() => ({ ...plan, starts: [...plan.starts, [pick.x, pick.y]], routes: [...plan.routes, route] }));
    state.routeShown = fresh.routes.length - 1;
    await showPlan(fresh);
    Banners.flash(route.feasible ? `Start ${fresh.routes.length}: ${fmt(route.payload_energy_wh)} Wh payload, ${fmt(route.team_energy_wh)} Wh team.` : `Start ${fresh.routes.length} cannot reach the goal: ${route.reason}`, route.feasible ? "info" : "warn");
  } catch (err) {
    if (err.status === 422) { row.remove(); renumberStarts(); }
    Banners.flash(`That start cannot be used: ${err.message}`, "bad");
  }
}

const ViewerEvents = {
  socket: null,
  open() {
    const socket = new WebSocket(wsUrl(`${API}/viewer/events`));
    this.socket = socket;
    socket.onmessage = (e) => {
      const msg = JSON.parse(e.data);
      if (msg.type === "pick") onPick(msg);
    };
    socket.onclose = () => { this.socket = null; setTimeout(() => this.open(), 2000); };
  },
};

/* ==== Mission ============================================================================================== */
async function createMission(event) {
  event.preventDefault();
  const planId = Number($("#mission-plan").value);
  if (!planId) { Banners.flash("Plan first, or type a plan number.", "warn"); return; }
  const fleet = $("#mission-fleet").value;
  const fleet_options = fleet === "sim" ? { speed: Number($("#mission-speed").value || 1), seed: Number($("#mission-seed").value || 0) } : {};
  const faults = $("#mission-faults").value.trim();
  if (fleet === "sim" && faults) {
    try { fleet_options.faults = JSON.parse(faults); } catch (err) { Banners.flash(`The simulated faults are not valid JSON: ${err.message}`, "bad"); return; }
  }
  $("#mission-create").disabled = true;
  try {
    const mission = await api("/missions", { method: "POST", json: { plan_id: planId, route_index: Number($("#mission-route").value || 0), fleet, fleet_options, start: true } });
    await followMission(mission);
  } catch (err) { Banners.flash(`The mission could not start: ${err.message}`, "bad"); }
  finally { $("#mission-create").disabled = false; }
}

async function followMission(mission, { switchTab = true } = {}) {
  closeStream();
  state.mission = mission;
  state.modules.clear();
  state.docking = [];
  state.linkLost.clear();
  Banners.clear("link");
  Banners.clear("awaiting");
  $("#events").replaceChildren();
  state.missionRoute = null;
  try {
    const plan = state.plan && state.plan.id === mission.plan_id ? state.plan : await api(`/plans/${mission.plan_id}`);
    state.missionRoute = plan.routes[mission.route_index];
  } catch { state.missionRoute = null; }
  const steps = routeSteps(state.missionRoute);
  state.commands = Array.from({ length: mission.segments }, (_, k) => ({
    label: steps[k] ? steps[k].label : `command ${k + 1}`, mode: steps[k] ? steps[k].mode : "", status: k <= mission.last_completed_segment ? "done" : "pending",
  }));
  state.awaitingReason = null;
  renderMission();
  renderTimeline();
  renderDocking();
  refreshDocking();
  if (!ENDED.has(mission.state) || mission.state === "interrupted") openStream();
  api("/viewer", { method: "PUT", json: { mission_id: mission.id } }).catch(() => {});
  if (switchTab) showTab("mission");
}

function openStream() {
  const mission = state.mission;
  if (!mission) return;
  state.streamWanted = true;
  const socket = new WebSocket(wsUrl(`${API}/missions/${mission.id}/stream`));
  state.stream = socket;
  socket.onopen = () => Banners.clear("stream");
  socket.onmessage = (e) => onStreamMessage(JSON.parse(e.data));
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

function closeStream() {
  state.streamWanted = false;
  if (state.stream) { const s = state.stream; state.stream = null; s.close(); }
  Banners.clear("stream");
}

function onStreamMessage(msg) {
  switch (msg.type) {
    case "snapshot":
      if (msg.mission) Object.assign(state.mission, msg.mission);
      else Object.assign(state.mission, msg);
      if (msg.phase) state.mission.phase = msg.phase;
      if (msg.telemetry) onTelemetry(msg.telemetry);
      if (msg.current_segment !== undefined && msg.current_segment !== null) markCommand(msg.current_segment, "running");
      renderMission();
      break;
    case "telemetry": onTelemetry(msg.data); break;
    case "segment":
      state.mission.phase = msg.phase;
      state.mission.current_segment = msg.index;
      markCommand(msg.index, "running");
      renderMission();
      break;
    case "event": onEvent(msg.data); break;
    case "state":
      state.mission.state = msg.state;
      if (ENDED.has(msg.state)) {
        if (msg.state === "completed") state.commands.forEach((c) => { if (c.status !== "failed") c.status = "done"; });
        state.linkLost.clear();
        Banners.clear("link");
        Banners.clear("awaiting");
        state.mission.phase = msg.state;
        state.streamWanted = false;
      }
      addEvent(msg.t_s, `mission ${msg.state}${msg.failure ? `: ${msg.failure.message}` : ""}`, msg.state === "failed" ? "bad" : "");
      renderMission();
      renderTimeline();
      refreshMission().catch(() => {});
      break;
    default: break;
  }
}

function markCommand(index, status) {
  state.commands.forEach((c, k) => {
    if (k < index && c.status !== "failed") c.status = "done";
    if (k === index) c.status = status;
  });
  renderTimeline();
}

function onTelemetry(frame) {
  for (const m of frame.modules || []) state.modules.set(m.module, m);
  state.mission.mission_time_s = frame.t_s;
  const lost = [...state.modules.values()].filter((m) => m.link !== "ok").map((m) => m.module);
  const key = lost.join(",");
  if (key !== [...state.linkLost].join(",")) {
    state.linkLost = new Set(lost);
    if (lost.length) Banners.show("link", "bad", `Link lost to ${lost.join(", ")}: the team holds. Take over if it does not come back.`);
    else Banners.clear("link");
  }
  const now = performance.now();
  if (now - state.lastModuleRender > 250) { state.lastModuleRender = now; renderModules(); renderClock(); }
}

function onEvent(ev) {
  const kind = ev.kind;
  const data = ev.data || {};
  if (kind === "docking_attempt") {
    refreshDocking();
    addEvent(ev.t_s, `docking attempt ${data.attempt}: touchdown error ${fmt(data.touchdown_error_m, 3)} m, ${data.outcome}`, data.success ? "" : "bad");
    return;
  }
  if (kind === "segment_completed") {
    const idx = state.mission.current_segment;
    if (idx !== null && idx !== undefined && state.commands[idx]) { state.commands[idx].status = "done"; renderTimeline(); }
  }
  if (kind === "segment_failed") {
    const idx = state.mission.current_segment;
    if (idx !== null && idx !== undefined && state.commands[idx]) { state.commands[idx].status = "failed"; renderTimeline(); }
  }
  if (kind === "intervention_requested") {
    state.mission.awaiting_operator = true;
    state.awaitingReason = data.reason || ev.reason;
    showAwaiting(state.awaitingReason);
    renderMission();
  }
  const text = describeEvent(ev);
  addEvent(ev.t_s, text, kind.includes("fail") || kind === "fault_raised" ? "bad" : kind.startsWith("intervention") ? "op" : "");
}

function showAwaiting(reason) {
  Banners.show("awaiting", "warn", `The team is holding and asks for an operator: ${reason || "a command failed"}. Take over, fix it, then hand back.`);
}

function describeEvent(ev) {
  const d = ev.data || {};
  const what = d.command ? ` ${d.command.replace("_", " ")}` : "";
  switch (ev.kind) {
    case "segment_started": return `started${what}`;
    case "segment_completed": return `completed${what}`;
    case "segment_failed": return `FAILED${what}: ${d.failure ? d.failure.message : ""}`;
    case "fault_raised": return `fault${ev.module ? ` on ${ev.module}` : ""}: ${d.message || d.code || ""}`;
    case "intervention_requested": return `intervention requested: ${d.reason || ev.reason || ""}`;
    default: return ev.kind.replaceAll("_", " ") + (ev.module ? ` (${ev.module})` : "");
  }
}

function addEvent(t, text, cls = "") {
  const list = $("#events");
  list.prepend(el("li", { class: cls }, el("span", { class: "t", text: t === undefined || t === null ? "" : `${Number(t).toFixed(1)} s` }), text));
  while (list.children.length > 200) list.lastChild.remove();
}

async function refreshMission() {
  if (!state.mission) return;
  const fresh = await api(`/missions/${state.mission.id}`);
  const wasAwaiting = !!state.mission.awaiting_operator;
  Object.assign(state.mission, fresh);
  if (fresh.awaiting_operator) showAwaiting(state.awaitingReason);
  else Banners.clear("awaiting");
  if (fresh.awaiting_operator !== wasAwaiting || fresh.phase === "dock" || ENDED.has(fresh.state)) refreshDocking();
  renderMission();
}

function renderMission() {
  const m = state.mission;
  $("#top-mission").textContent = m ? `#${m.id}` : "none";
  $("#top-state").textContent = m ? m.state : "–";
  $("#top-state").className = `state state-${m ? m.state : ""}`;
  const phase = m ? m.phase || (ENDED.has(m.state) ? m.state : "–") : "–";
  $("#top-phase").textContent = PHASE_NAMES[phase] || phase;
  $("#top-ar").textContent = m && m.autonomy_ratio !== null && m.autonomy_ratio !== undefined ? pct(m.autonomy_ratio, 2) : "–";
  const active = !!m && ACTIVE.has(m.state);
  $("#btn-pause").disabled = !(m && m.state === "running");
  $("#btn-resume").disabled = !(m && m.state === "paused" && !m.open_intervention);
  $("#btn-abort").disabled = !active;
  const button = $("#intervention-button");
  button.disabled = !active;
  if (m && m.open_intervention) {
    button.textContent = "HAND BACK";
    button.className = "big handback";
    button.title = "End the intervention: autonomy continues";
  } else {
    button.textContent = "TAKE OVER";
    button.className = "big takeover";
    button.title = "Take the team over from autonomy (pauses it and starts timing the intervention)";
  }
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

function renderModules() {
  const body = $("#modules tbody");
  const order = ["scout", "rover1", "rover2", "rover3", "rover4", "payload"];
  const modules = [...state.modules.values()].sort((a, b) => order.indexOf(a.module) - order.indexOf(b.module));
  if (!modules.length) return;
  body.replaceChildren(...modules.map((m) => {
    const soc = Math.max(0, Math.min(1, m.battery_soc));
    return el("tr", { "data-module": m.module },
      el("td", { text: m.module }),
      el("td", { class: m.mode === "flying" ? "mode-air" : "mode-ground", text: m.mode }),
      el("td", {}, el("span", { class: `battery${soc < 0.25 ? " low" : ""}` }, el("div", { style: `width:${(100 * soc).toFixed(0)}%` })), `${(100 * soc).toFixed(0)} %`),
      el("td", {}, el("span", { class: m.link === "ok" ? "link-ok" : "link-lost", text: m.link === "ok" ? "ok" : "LOST" })),
      el("td", {}, m.locks.length ? m.locks.map((on) => el("span", { class: `lock${on ? " on" : ""}`, title: on ? "engaged" : "open" })) : el("span", { class: "muted", text: "–" })),
      el("td", { class: "num", text: `${fmt(m.energy_used_wh)} Wh` }));
  }));
}

function renderTimeline() {
  const list = $("#timeline");
  if (!state.commands.length) { list.replaceChildren(el("li", { class: "muted", text: "No mission yet." })); return; }
  list.replaceChildren(...state.commands.map((c, k) => el("li", { "data-status": c.status },
    el("span", { class: `status ${c.status}`, text: c.status }),
    el("span", { class: `mode-${c.mode}`, text: `${k + 1}. ${c.label}` }))));
}

/** Docking attempts as recorded by the server (a live view that missed an event still shows them all). */
async function refreshDocking() {
  const m = state.mission;
  if (!m) return;
  let response;
  try {
    response = await fetch(`${API}/exports/docking_attempts?format=jsonl&mission_id=${m.id}`, { headers: Auth.headers() });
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

async function missionAction(action) {
  const m = state.mission;
  if (!m) return;
  if (action === "abort" && !confirm(`Abort mission #${m.id}? The team comes to a safe stop.`)) return;
  try {
    const fresh = await api(`/missions/${m.id}/${action}`, { method: "POST" });
    Object.assign(state.mission, fresh);
    renderMission();
  } catch (err) { Banners.flash(`${action} failed: ${err.message}`, "bad"); }
}

async function toggleIntervention() {
  const m = state.mission;
  if (!m) return;
  const reasonInput = $("#intervention-reason");
  const begin = !m.open_intervention;
  const reason = reasonInput.value.trim();
  if (begin && !reason) {
    reasonInput.focus();
    Banners.flash("Say why you take over (the reason is logged with the intervention).", "warn");
    return;
  }
  const button = $("#intervention-button");
  button.disabled = true;
  try {
    const module = $("#intervention-module").value || null;
    await api(`/missions/${m.id}/interventions`, { method: "POST", json: { action: begin ? "begin" : "end", reason: begin ? reason : "", module: begin ? module : null } });
    if (!begin) reasonInput.value = "";
    addEvent(state.mission.mission_time_s, begin ? `operator took over: ${reason}` : "operator handed back", "op");
    await refreshMission();
  } catch (err) { Banners.flash(`${begin ? "Take over" : "Hand back"} failed: ${err.message}`, "bad"); }
  finally { renderMission(); }
}

/** A mission started elsewhere (another operator, a REST client) is followed when none is being watched. */
async function watchNewMissions() {
  if (state.mission && ACTIVE.has(state.mission.state)) return;
  const { missions } = await api("/missions?state=running&limit=1");
  if (missions.length && (!state.mission || missions[0].id !== state.mission.id)) {
    await followMission(missions[0], { switchTab: false });
    Banners.flash(`Mission #${missions[0].id} is running: shown in the Mission tab.`, "info");
  }
}

/* ==== Analysis ============================================================================================= */
async function loadMissions(event) {
  if (event) event.preventDefault();
  const q = new URLSearchParams();
  if ($("#f-state").value) q.set("state", $("#f-state").value);
  if ($("#f-map").value) q.set("map_id", $("#f-map").value);
  if ($("#f-since").value) q.set("since", new Date($("#f-since").value).toISOString());
  if ($("#f-until").value) q.set("until", new Date($("#f-until").value).toISOString());
  const { missions } = await api(`/missions${q.toString() ? `?${q}` : ""}`);
  const body = $("#missions tbody");
  if (!missions.length) { body.replaceChildren(el("tr", {}, el("td", { colspan: 6, class: "muted", text: "No missions match." }))); return; }
  body.replaceChildren(...missions.map((m) => el("tr", {
    "data-mission": m.id, class: state.selectedAnalysis === m.id ? "selected" : "",
    onclick: () => showMetrics(m),
  },
  el("td", { text: m.id }),
  el("td", { text: new Date(m.created_at).toLocaleString() }),
  el("td", { text: m.state }),
  el("td", { text: `#${m.plan_id}/${m.route_index + 1}` }),
  el("td", { class: "num", text: pct(m.autonomy_ratio) }),
  el("td", { class: "num", text: `${fmt(m.mission_time_s, 1)} s` }))));
}

async function showMetrics(m) {
  state.selectedAnalysis = m.id;
  for (const tr of document.querySelectorAll("#missions tbody tr")) tr.classList.toggle("selected", Number(tr.dataset.mission) === m.id);
  $("#metrics-title").textContent = `mission #${m.id} (${m.state})`;
  const downloads = $("#downloads");
  downloads.replaceChildren(...["csv", "jsonl", "mcap"].map((f) => el("a", {
    href: `${API}/missions/${m.id}/export?format=${f}`, download: "", "data-format": f, text: `Download ${f.toUpperCase()}`,
  })), el("button", { type: "button", class: "secondary", text: "Watch", onclick: () => followMission(m) }));
  const box = $("#metrics");
  try {
    const { metrics } = await api(`/missions/${m.id}/metrics`);
    box.classList.remove("muted");
    box.replaceChildren(metricsList(metrics));
  } catch (err) {
    box.replaceChildren(el("span", { class: "muted", text: `No metrics: ${err.message}` }));
  }
}

function metricsList(x) {
  const dl = el("dl");
  const add = (k, v) => dl.append(el("dt", { text: k }), el("dd", { text: v }));
  add("Autonomy ratio", pct(x.autonomy_ratio, 2));
  if (x.autonomy_ratio_by_module) add("AR by module", Object.entries(x.autonomy_ratio_by_module).map(([k, v]) => `${k} ${pct(v, 1)}`).join(" · "));
  add("Mission time", `${fmt(x.mission_time_s, 1)} s`);
  add("Interventions", `${x.interventions ?? "–"} (${fmt(x.intervention_time_s, 1)} s); the team asked ${x.interventions_requested ?? 0} time(s), ${x.interventions_requested_by_system ?? 0} answered by a take-over`);
  add("Mean time between interventions", x.mean_time_between_interventions_s === null ? "–" : `${fmt(x.mean_time_between_interventions_s, 1)} s`);
  const d = x.docking;
  if (d) {
    const e = d.touchdown_error_m || {};
    add("Docking", `${d.successes} of ${d.attempts} attempts (${pct(d.success_rate)})`);
    add("Touchdown error", e.mean === null || e.mean === undefined ? "–" : `${fmt(e.mean, 3)} ± ${fmt(e.std, 3)} m (max ${fmt(e.max, 3)} m)`);
  }
  if (x.by_mode) add("By mode", Object.entries(x.by_mode).map(([k, v]) => `${k}: ${fmt(v.distance_m, 1)} m, ${fmt(v.duration_s, 0)} s, ${fmt(v.energy_wh)} Wh`).join(" · "));
  if (x.energy) add("Team energy planned / executed", `${fmt(x.energy.planned_team_wh)} / ${fmt(x.energy.executed_team_wh)} Wh (payload ${fmt(x.energy.planned_payload_wh)} / ${fmt(x.energy.executed_payload_wh)} Wh)`);
  const raw = el("details", {}, el("summary", { text: "all figures (JSON)" }), el("pre", { text: JSON.stringify(x, null, 1) }));
  const phases = x.energy_by_phase && x.energy_by_phase.by_phase;
  return el("div", {}, dl, ...(phases && Object.keys(phases).length ? [phaseChart(phases)] : []), raw);
}

/* ==== start-up ============================================================================================== */
function wire() {
  for (const b of document.querySelectorAll("#tabs button")) b.addEventListener("click", () => showTab(b.dataset.tab));
  $("#upload-form").addEventListener("submit", uploadMap);
  $("#map-select").addEventListener("change", (e) => e.target.value && chooseMap(Number(e.target.value)).catch(Banners.error));
  $("#add-start").addEventListener("click", () => addStartRow());
  $("#pick-goal").addEventListener("click", () => startPicking("goal"));
  $("#pick-start").addEventListener("click", () => startPicking("start"));
  $("#plan-form").addEventListener("submit", submitPlan);
  $("#mission-form").addEventListener("submit", createMission);
  $("#btn-pause").addEventListener("click", () => missionAction("pause"));
  $("#btn-resume").addEventListener("click", () => missionAction("resume"));
  $("#btn-abort").addEventListener("click", () => missionAction("abort"));
  $("#intervention-button").addEventListener("click", toggleIntervention);
  $("#filter-form").addEventListener("submit", (e) => loadMissions(e).catch(Banners.error));
  $("#viewer").addEventListener("error", () => Banners.show("viewer", "warn", "The 3-D view could not be loaded."));
}

async function main() {
  document.getElementById("login-form").addEventListener("submit", (event) => {
    event.preventDefault();
    Auth.login(document.getElementById("login-token").value.trim());
  });
  if (!(await Auth.check())) return Auth.ask();
  wire();
  await loadStates();
  await Connection.poll();
  setInterval(() => Connection.poll(), 4000);
  setInterval(() => { if (state.mission && ACTIVE.has(state.mission.state)) refreshMission().catch(() => {}); }, 1000);
  setInterval(() => watchNewMissions().catch(() => {}), 5000);
  ViewerEvents.open();
  try { await loadMaps(); } catch (err) { Banners.error(err); }
  try {
    const { missions } = await api("/missions?limit=5");
    const live = missions.find((m) => ACTIVE.has(m.state));
    if (live) await followMission(live);
  } catch { /* nothing to resume watching */ }
  window.harp = { state, api, followMission, showPlan }; // for tests and the browser console
}

document.addEventListener("DOMContentLoaded", () => { main().catch(Banners.error); });
