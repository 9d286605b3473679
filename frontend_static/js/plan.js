/* The Plan tab: goal and starts (kept per map), plan and compare the platforms, the route table, picking goal
 * and starts in the 3-D view. */
import { $, el, fmt, wsUrl } from "./dom.js";
import { API, Auth, HEAVY_TIMEOUT_S, api } from "./api.js";
import { Banners } from "./alerts.js";
import { PLATFORM_NAMES, heightProfile, renderEnergyChart } from "./charts.js";
import { routeColor } from "./config.js";
import { state } from "./state.js";

/* ---- goal and starts, per map ---------------------------------------------------------------------------- */
export function addStartRow(x = "", y = "") {
  const index = document.querySelectorAll(".start-row").length;
  const row = el("div", { class: "start-row" },
    el("span", { class: "chip", style: `background:${routeColor(index)}` }),
    el("span", { class: "muted n", text: `${index + 1}` }),
    el("input", { type: "number", step: "0.01", class: "sx", value: x === "" ? "" : Number(x).toFixed(2), "aria-label": `start ${index + 1} x`, required: true }),
    el("input", { type: "number", step: "0.01", class: "sy", value: y === "" ? "" : Number(y).toFixed(2), "aria-label": `start ${index + 1} y`, required: true }),
    el("button", { type: "button", text: "×", title: "Remove this start", onclick: () => { row.remove(); renumberStarts(); renderPlanStatus(); } }),
    el("span", { class: "why" }),
  );
  row.querySelectorAll("input").forEach((input) => input.addEventListener("input", renderPlanStatus));
  $("#starts").append(row);
  return row;
}

function renumberStarts() {
  document.querySelectorAll(".start-row").forEach((row, k) => {
    row.querySelector(".chip").style.background = routeColor(k);
    row.querySelector(".n").textContent = `${k + 1}`;
  });
}

const startRows = () => [...document.querySelectorAll(".start-row")];
const rowXY = (r) => [Number(r.querySelector(".sx").value), Number(r.querySelector(".sy").value)];

/** Keep map ``mapId``'s goal, starts and plan, to bring them back when the operator returns to it. */
export function savePlanInputs(mapId) {
  const goal = $("#goal-x").value === "" ? null : [Number($("#goal-x").value), Number($("#goal-y").value)];
  state.planInputs.set(mapId, { goal, starts: startRows().map(rowXY), plan: state.plan, compare: state.compare });
}

/** Map ``mapId``'s own goal, starts and plan; a map seen first gets a suggested goal and start inside it. */
export function restorePlanInputs(mapId, record) {
  const saved = state.planInputs.get(mapId);
  startRows().forEach((r) => r.remove());
  state.plan = saved ? saved.plan : null;
  state.compare = saved ? saved.compare : null;
  state.routeShown = 0;
  if (saved) {
    $("#goal-x").value = saved.goal ? saved.goal[0].toFixed(2) : "";
    $("#goal-y").value = saved.goal ? saved.goal[1].toFixed(2) : "";
    saved.starts.forEach(([x, y]) => addStartRow(x, y));
  } else {
    const [rows, cols] = record.shape;
    const [x0, y0] = record.origin;
    $("#goal-x").value = (x0 + cols * record.resolution * 0.9).toFixed(2);
    $("#goal-y").value = (y0 + rows * record.resolution * 0.5).toFixed(2);
    addStartRow(x0 + cols * record.resolution * 0.08, y0 + rows * record.resolution * 0.2);
    state.planInputs.set(mapId, { goal: null, starts: [], plan: null, compare: null });
  }
  if (state.compare) renderEnergyChart(state.compare);
  else $("#energy-chart").replaceChildren(document.createTextNode("Plan to compare the platforms."));
  if (state.plan) showPlan(state.plan, { draw: false });
  else { renderRouteTabs(); fillRouteSelect(null); }
  renderPlanStatus();
}

function planInputs() {
  const goal = [Number($("#goal-x").value), Number($("#goal-y").value)];
  const starts = startRows().map(rowXY);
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

/* ---- planning ------------------------------------------------------------------------------------------- */
export async function submitPlan(event) {
  event.preventDefault();
  if (state.mapId === null) { Banners.flash("Choose a map first.", "warn"); return; }
  let inputs;
  try { inputs = planInputs(); } catch (err) { Banners.error(err); return; }
  if (!inputs.starts.length) { Banners.flash("Add at least one start.", "warn"); return; }
  const mapId = state.mapId;
  $("#plan-button").disabled = true;
  $("#plan-status").textContent = "planning…";
  try {
    // One comparison plans all four platforms on the same inputs (each kept as a plan); the chosen one is shown.
    const compare = await api("/plans/compare", { method: "POST", json: { map_id: mapId, goal: inputs.goal, starts: inputs.starts, params: inputs.params }, timeoutS: HEAVY_TIMEOUT_S });
    if (state.mapId !== mapId) return; // the operator moved to another map meanwhile
    state.compare = compare;
    renderEnergyChart(compare);
    await showPlan(compare.platforms.find((p) => p.platform === inputs.platform) || compare.platforms[0]);
  } catch (err) {
    $("#plan-status").textContent = "";
    Banners.flash(err.status === 404 || err.status === 405 ? "Planning is not available on this server." : `Planning failed: ${err.message}`, "bad");
  } finally {
    $("#plan-button").disabled = !Auth.can("operator");
    renderPlanStatus();
  }
}

export async function showPlan(plan, { draw = true } = {}) {
  state.plan = plan;
  state.routeShown = Math.max(0, Math.min(state.routeShown, plan.routes.length - 1));
  $("#mission-plan").value = plan.id;
  fillRouteSelect(plan);
  renderRouteTabs();
  markStarts(plan);
  renderPlanStatus();
  if (draw && Auth.can("operator")) await api("/viewer", { method: "PUT", json: { plan_id: plan.id } });
}

/** The plan's status line, always about the starts on the form now. */
export function renderPlanStatus() {
  const plan = state.plan;
  const status = $("#plan-status");
  if (!plan) { status.textContent = ""; return; }
  const feasible = plan.routes.filter((r) => r.feasible).length;
  const planned = new Set(plan.starts.map((s) => `${s[0].toFixed(2)},${s[1].toFixed(2)}`));
  const waiting = startRows().filter((r) => !planned.has(rowXY(r).map((v) => v.toFixed(2)).join(","))).length;
  status.textContent = `plan #${plan.id} (${PLATFORM_NAMES[plan.platform]}): ${feasible} of ${plan.routes.length} starts reach the goal`
    + (waiting ? `; ${waiting} start(s) on the form not planned yet: plan again` : "");
}

/** Each start row says whether its route reaches the goal, and why not. */
function markStarts(plan) {
  startRows().forEach((row, k) => {
    const route = plan.routes[k];
    const bad = route && !route.feasible;
    row.classList.toggle("infeasible", !!bad);
    row.title = bad ? route.reason || "no route to the goal" : "";
    row.querySelector(".why").textContent = bad ? "cannot reach the goal" : "";
  });
}

function fillRouteSelect(plan) {
  const select = $("#mission-route");
  if (!plan) { select.replaceChildren(el("option", { value: 0, text: "1" })); return; }
  select.replaceChildren(...plan.routes.map((r, k) => el("option", { value: k, text: `${k + 1}${r.feasible ? "" : " (infeasible)"}`, disabled: !r.feasible })));
  const firstFeasible = plan.routes.findIndex((r) => r.feasible);
  if (firstFeasible >= 0) select.value = String(firstFeasible);
}

/** The commands a route executes, in order (as fleet.commands.commands_from_route builds them), each with its
 * planned energy (a transition's own, a segment's own). */
/** The commands a route executes, as the server makes them (fleet.commands.commands_from_route); a route
 * re-planned in flight may start in the air (``startMode``). */
export function routeSteps(route, startMode = "ground") {
  const steps = [];
  if (!route || !route.feasible) return steps;
  let mode = startMode;
  let used = 0;
  const take = (kind) => {
    const t = route.transitions[used++] || {};
    steps.push({ kind, mode: "transition", transition: t, team_wh: t.team_energy_wh, payload_wh: t.payload_energy_wh,
      label: `${kind} at (${fmt(t.x)}, ${fmt(t.y)}) m, heading ${fmt(t.heading_deg, 0)}°` });
  };
  route.segments.forEach((s, k) => {
    if (s.mode !== mode) { take(s.mode === "air" ? "undock" : "dock"); mode = s.mode; }
    steps.push({ kind: s.mode === "ground" ? "drive_assembled" : "fly_formation", mode: s.mode, segment: s, index: k,
      team_wh: s.team_energy_wh, payload_wh: s.payload_energy_wh,
      label: `${s.mode === "ground" ? "drive assembled" : "formation flight"} ${fmt(s.length_m)} m` });
  });
  if (mode === "air") take("dock");
  return steps;
}

function renderRouteTabs() {
  const plan = state.plan;
  const tabs = $("#route-tabs");
  if (!plan) { tabs.replaceChildren(); $("#route-table").replaceChildren(document.createTextNode("No plan yet.")); return; }
  tabs.replaceChildren(...plan.routes.map((r, k) => el("button", {
    type: "button", class: `${k === state.routeShown ? "active" : ""}${r.feasible ? "" : " infeasible"}`,
    title: r.feasible ? "" : r.reason || "no route to the goal",
    onclick: () => { state.routeShown = k; renderRouteTabs(); },
  }, el("span", { class: "chip", style: `background:${routeColor(k)}` }), `start ${k + 1}`)));
  renderRouteTable(plan.routes[state.routeShown], state.routeShown);
}

function renderRouteTable(route, k) {
  const box = $("#route-table");
  box.classList.remove("muted");
  if (!route) { box.replaceChildren(); return; }
  if (!route.feasible) {
    box.replaceChildren(el("p", { class: "infeasible-reason", text: `Start ${k + 1} (${fmt(route.start[0])}, ${fmt(route.start[1])}) m cannot reach the goal: ${route.reason || "no route"}` }));
    return;
  }
  const rows = routeSteps(route).map((s, n) => el("tr", { "data-kind": s.kind },
    el("td", { class: "num", text: n + 1 }),
    el("td", { class: `mode-${s.mode}`, text: s.segment ? s.segment.mode : s.kind }),
    el("td", { text: s.label }),
    el("td", { class: "num", text: fmt(s.team_wh) }),
    el("td", { class: "num", text: fmt(s.payload_wh) })));
  const table = el("table", { class: "grid-table" },
    el("thead", {}, el("tr", {}, el("th", { class: "num", text: "#" }), el("th", { text: "Mode" }), el("th", { text: "Step" }),
      el("th", { class: "num", text: "Team Wh" }), el("th", { class: "num", text: "Payload Wh" }))),
    el("tbody", {}, rows),
    el("tfoot", {}, el("tr", {}, el("td", {}), el("td", { text: "total" }),
      el("td", { text: `ground ${fmt(route.ground_length_m)} m · air ${fmt(route.air_length_m)} m · ${route.transitions.length} transitions` }),
      el("td", { class: "num", text: fmt(route.team_energy_wh) }), el("td", { class: "num", text: fmt(route.payload_energy_wh) }))));
  const legs = route.segments.filter((s) => s.mode === "air");
  const profiles = legs.length ? el("div", { class: "profiles" }, el("h4", { text: "Height profiles of the flight legs" }), ...legs.map((s, n) => heightProfile(s, n + 1))) : "";
  box.replaceChildren(table, profiles);
}

/* ---- picking in the 3-D view ------------------------------------------------------------------------------ */
export async function startPicking(target) {
  try {
    await api("/viewer/pick", { method: "POST", json: { target } });
    setPicking(target);
    Banners.flash(`Click the terrain in the 3-D view to ${target === "goal" ? "set the goal" : "add a start"}.`, "info");
  } catch (err) { Banners.error(err); }
}

/** Show which pick mode is armed (the button stays pressed until the click arrives). */
function setPicking(target) {
  state.picking = target;
  for (const [id, t] of [["#pick-goal", "goal"], ["#pick-start", "start"]]) {
    $(id).classList.toggle("active", target === t);
    $(id).setAttribute("aria-pressed", String(target === t));
  }
}

async function onPick(pick) {
  setPicking(null);
  if (pick.target === "fence") { document.dispatchEvent(new CustomEvent("harp:fence-pick", { detail: pick })); return; }
  if (pick.target === "goal") {
    $("#goal-x").value = pick.x.toFixed(2);
    $("#goal-y").value = pick.y.toFixed(2);
    Banners.flash(`Goal set to (${pick.x.toFixed(2)}, ${pick.y.toFixed(2)}) m. Plan to see the routes.`, "info");
    renderPlanStatus();
    return;
  }
  const row = addStartRow(pick.x, pick.y);
  const plan = state.plan;
  if (!plan) { renderPlanStatus(); Banners.flash(`Start added at (${pick.x.toFixed(2)}, ${pick.y.toFixed(2)}) m. Plan to see its route.`, "info"); return; }
  try {
    const route = await api(`/plans/${plan.id}/starts`, { method: "POST", json: { start: [pick.x, pick.y] }, timeoutS: HEAVY_TIMEOUT_S });
    const fresh = await api(`/plans/${plan.id}`).catch(() => ({ ...plan, starts: [...plan.starts, [pick.x, pick.y]], routes: [...plan.routes, route] }));
    state.routeShown = fresh.routes.length - 1;
    await showPlan(fresh);
    Banners.flash(route.feasible ? `Start ${fresh.routes.length}: ${fmt(route.payload_energy_wh)} Wh payload, ${fmt(route.team_energy_wh)} Wh team.` : `Start ${fresh.routes.length} cannot reach the goal: ${route.reason}`, route.feasible ? "info" : "warn");
  } catch (err) {
    if (err.status === 422) { row.remove(); renumberStarts(); }
    renderPlanStatus();
    Banners.flash(`That start cannot be used: ${err.message}`, "bad");
  }
}

/** The shared 3-D view's changes and this operator's picks; a change another operator made is said. */
export const ViewerEvents = {
  socket: null,
  open() {
    const socket = new WebSocket(wsUrl(`${API}/viewer/events`));
    this.socket = socket;
    socket.onmessage = (e) => {
      const msg = JSON.parse(e.data);
      if (msg.type === "pick") onPick(msg);
      if (msg.type === "view") onViewChange(msg);
    };
    socket.onclose = () => { this.socket = null; setTimeout(() => this.open(), 2000); };
  },
};

function onViewChange(view) {
  if (state.picking && !view.pick_target) setPicking(null);
  const by = view.by;
  if (!by || !Auth.who || by.token_id === Auth.who.token_id) return;
  const what = view.mission_id ? `mission #${view.mission_id}` : view.plan_id ? `plan #${view.plan_id}` : `map #${view.map_id}`;
  const notice = $("#view-notice");
  notice.textContent = `${by.name} changed the shared 3-D view to ${what}`;
  notice.hidden = false;
  clearTimeout(onViewChange.timer);
  onViewChange.timer = setTimeout(() => { notice.hidden = true; }, 15000);
}
