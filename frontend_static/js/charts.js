/* Charts of the page, as SVG: planned against executed energy per phase, the platforms' energy. */
import { $, el, fmt, pct, svgCanvas } from "./dom.js";

export const PLATFORM_NAMES = { harp: "HARP", monolithic: "Monolithic", aerial: "Aerial-only", ground: "Ground-only" };

/** Planned against executed team energy per phase of a mission; each executed bar says its ratio. */
export function phaseChart(byPhase) {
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
export function renderEnergyChart(compare) {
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

/** An air leg's height profile: its altitude over the distance flown, above the top of what stands within the
 * formation's reach (olive) and the ground (brown), from the segment's points and its ``below`` profile. */
export function heightProfile(segment, n) {
  const pts = segment.points;
  const below = segment.below || pts.map(() => [null, null]);
  const dist = [0];
  for (let i = 1; i < pts.length; i++) dist.push(dist[i - 1] + Math.hypot(pts[i][0] - pts[i - 1][0], pts[i][1] - pts[i - 1][1]));
  const heights = [...pts.map((p) => p[2]), ...below.flat().filter((v) => v !== null)];
  const low = Math.min(...heights), high = Math.max(...heights);
  const W = 420, H = 150, left = 44, bottom = 26, top = 14;
  const { svg, add } = svgCanvas(W, H, `Height profile of flight leg ${n}`);
  const total = Math.max(1e-9, dist[dist.length - 1]);
  const span = Math.max(0.5, high - low);
  const x = (d) => left + (W - left - 8) * (d / total);
  const y = (z) => top + (H - bottom - top) * (1 - (z - low) / span);
  const line = (values, cls) => {
    const d = values.map((z, i) => (z === null ? null : `${x(dist[i]).toFixed(1)},${y(z).toFixed(1)}`)).filter(Boolean).join(" ");
    if (d) add("polyline", { points: d, class: cls, fill: "none" });
  };
  const tops = below.map((b) => b[1]);
  const area = tops.map((z, i) => (z === null ? null : `${x(dist[i]).toFixed(1)},${y(z).toFixed(1)}`)).filter(Boolean);
  if (area.length > 1) add("polygon", { points: [...area, `${x(total)},${y(low)}`, `${x(0)},${y(low)}`].join(" "), class: "profile-top" });
  line(below.map((b) => b[0]), "profile-ground");
  line(pts.map((p) => p[2]), "profile-flight");
  add("line", { x1: left, y1: H - bottom, x2: W - 8, y2: H - bottom, class: "axis" });
  add("text", { x: left - 4, y: y(high) + 4, "text-anchor": "end" }, `${fmt(high, 1)} m`);
  add("text", { x: left - 4, y: y(low) + 4, "text-anchor": "end" }, `${fmt(low, 1)} m`);
  add("text", { x: W - 8, y: H - 8, "text-anchor": "end" }, `${fmt(total, 1)} m flown`);
  const clear = pts.map((p, i) => (below[i][1] === null ? Infinity : p[2] - below[i][1]));
  const least = Math.min(...clear);
  const legend = el("div", { class: "legend" },
    el("span", {}, el("span", { class: "chip", style: "background:#3b8eea" }), "flight"),
    el("span", {}, el("span", { class: "chip", style: "background:#8a9a5b" }), "top of what stands under the formation"),
    el("span", {}, el("span", { class: "chip", style: "background:#8b5a2b" }), "ground"),
    el("span", { "data-least-clearance": Number.isFinite(least) ? least.toFixed(3) : "" }, Number.isFinite(least) ? `least clearance ${fmt(least, 2)} m` : ""));
  return el("figure", { class: "profile", "data-leg": n }, el("figcaption", { text: `Flight leg ${n}: ${fmt(segment.length_m, 1)} m` }), svg, legend);
}
