/* The Map tab: upload a scout cloud (with progress), choose a map, read its quality. */
import { $, el, fmt, pct } from "./dom.js";
import { API, Auth, Connection, api } from "./api.js";
import { Alerts, Banners } from "./alerts.js";
import { restorePlanInputs, savePlanInputs } from "./plan.js";
import { state } from "./state.js";

export async function loadMaps(selectId = null) {
  const { maps } = await api("/maps");
  state.maps = maps;
  const options = () => maps.map((m) => el("option", { value: m.id, text: `#${m.id} ${m.name}` }));
  $("#map-select").replaceChildren(...(maps.length ? [] : [el("option", { value: "", text: "(no maps)" })]), ...options());
  $("#f-map").replaceChildren(el("option", { value: "", text: "any" }), ...options());
  const chosen = selectId ?? state.mapId ?? (maps.length ? maps[maps.length - 1].id : null);
  if (chosen !== null) {
    $("#map-select").value = String(chosen);
    await chooseMap(Number(chosen));
  }
}

/** Show map ``mapId``: its summary, and the goal, starts and plan the operator had for it (each map keeps its own). */
export async function chooseMap(mapId) {
  const record = state.maps.find((m) => m.id === mapId) || (await api(`/maps/${mapId}`));
  if (state.mapId !== null && state.mapId !== mapId) savePlanInputs(state.mapId);
  const changed = state.mapId !== mapId;
  state.mapId = mapId;
  renderMapSummary(record);
  document.dispatchEvent(new CustomEvent("harp:map", { detail: record }));
  if (changed || !state.planInputs.has(mapId)) restorePlanInputs(mapId, record);
  if (Auth.can("operator")) await api("/viewer", { method: "PUT", json: state.plan ? { plan_id: state.plan.id } : { map_id: mapId } });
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
    el("dt", { text: "Heights" }), el("dd", { text: heightsText(m.heights) }),
  );
  const q = m.quality;
  if (q) {
    const source = { classes: "ground class of the file", filter: "SMRF ground filter", none: "every return (no filter)" }[q.ground_source];
    dl.append(
      el("dt", { text: "Ground" }), el("dd", { text: `${source}: ${q.ground_points.toLocaleString()} returns` }),
      el("dt", { text: "Returns per cell" }), el("dd", { text: `median ${fmt(q.returns_per_cell.median, 1)}, 5th percentile ${fmt(q.returns_per_cell.p5, 1)}` }),
      el("dt", { text: "Coverage" }), el("dd", { text: `${pct(q.coverage)} of the scanned area (${pct(q.inferred_fraction)} inferred` + (q.interpolated_fraction ? `, ${pct(q.interpolated_fraction)} interpolated under canopy: no landing there)` : ")") }),
    );
  }
  const box = $("#map-summary");
  box.classList.remove("muted");
  const warnings = (q && q.warnings) || [];
  const list = el("ul", { class: "map-warnings", "aria-label": "map warnings" }, ...warnings.map((w) => el("li", { text: w })));
  box.replaceChildren(dl, ...(warnings.length ? [list] : []));
}

export function uploadMap(event) {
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
  if ($("#upload-geo").value.trim()) form.append("geo_origin", $("#upload-geo").value.trim());
  const survey = $("#upload-survey").value; // the survey whose scout recorded this cloud, if one asked for it
  if (survey) form.append("survey_mission_id", survey);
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
    if (survey) { $("#upload-survey").value = ""; Banners.flash(`Map #${body.id} is survey #${survey}'s map.`, "info"); }
    await loadMaps(body.id);
    const warnings = (body.quality && body.quality.warnings) || [];
    text.textContent = warnings.length ? `map #${body.id} ready, with ${warnings.length} warning(s)` : `map #${body.id} ready`;
    if (warnings.length) Alerts.raise(`map:${body.id}`, "warning", `Map #${body.id}: ${warnings.join(" ")}`);
  };
  xhr.open("POST", `${API}/maps`);
  for (const [k, v] of Object.entries(Auth.headers())) xhr.setRequestHeader(k, v);
  xhr.send(form);
}

/** What the map's heights are: metres, from the file's unit, above the datum its CRS names (or not). */
function heightsText(h) {
  const amsl = amslText(h && h.amsl);
  if (!h || !h.source_crs) return `m, in the cloud's own frame (no CRS)${amsl}`;
  const unit = h.source_unit && h.source_unit !== "metre" ? ` (the file's ${h.source_unit}, in metres)` : "";
  const d = h.vertical_datum;
  const datum = !d || d.kind === "unknown" ? "no vertical datum named" : d.kind === "ellipsoidal" ? `above the ${d.name} ellipsoid` : d.name;
  return `m${unit} · ${h.source_crs} · ${datum}${amsl}`;
}

/** The geo origin's altitude above mean sea level (what PX4 flies by) and above the ellipsoid, where known. */
function amslText(tie) {
  if (!tie) return "";
  if (tie.offset_m === null) return ` · AMSL unknown: ${tie.basis}`;
  const fmt = (v) => (v === null ? "?" : `${v.toFixed(2)} m`);
  return ` · origin ${fmt(tie.origin_alt_amsl_m)} AMSL, ${fmt(tie.origin_alt_ellipsoid_m)} above the ellipsoid`;
}
