/* The Analysis tab: missions with filters, a mission's metrics and energy by phase, log downloads. */
import { $, el, fmt, pct } from "./dom.js";
import { API, api } from "./api.js";
import { phaseChart } from "./charts.js";
import { followMission } from "./mission.js";
import { state } from "./state.js";

export async function loadMissions(event) {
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
  el("td", { text: m.kind === "survey" ? `survey of map #${m.map_id}` : `#${m.plan_id}/${m.route_index + 1}` }),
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
  add("Autonomy ratio", `${pct(x.autonomy_ratio, 2)} (1 − time taken over or held for an operator / mission time, after MOSAIC)`);
  if (x.autonomy_ratio_by_module) add("AR by module", Object.entries(x.autonomy_ratio_by_module).map(([k, v]) => `${k} ${pct(v, 1)}`).join(" · "));
  add("Mission time", `${fmt(x.mission_time_s, 1)} s`);
  add("Interventions", `${x.interventions ?? "–"} (${fmt(x.intervention_time_s, 1)} s taken over, ${fmt(x.held_for_operator_s, 1)} s held for an operator); the team asked ${x.interventions_requested ?? 0} time(s), ${x.interventions_requested_by_system ?? 0} answered by a take-over`);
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
