/* What the server defines and the page must not copy: the mission state machine (GET /missions/states) and
 * the 3-D view's colours (GET /viewer/palette), loaded once at start. */
import { api } from "./api.js";

/** ACTIVE states are executed now; ENDED ones have no live run (final, or interrupted until resumed). */
export const ACTIVE = new Set();
export const ENDED = new Set();
export const STARTABLE = new Set();
/** FINAL states are never left (completed, failed, aborted). */
export const FINAL = new Set();
export const PALETTE = { routes: ["#e61e1e"], cost_to_go: [], elevation: [], infeasible: "#969696", goal: "#ffffff" };

export const routeColor = (k) => PALETTE.routes[k % PALETTE.routes.length];

export async function loadServerConfig() {
  const [machine, palette] = await Promise.all([api("/missions/states"), api("/viewer/palette").catch(() => null)]);
  machine.active.forEach((s) => ACTIVE.add(s));
  machine.states.filter((s) => !ACTIVE.has(s) && s !== "created").forEach((s) => ENDED.add(s));
  (machine.startable || []).forEach((s) => STARTABLE.add(s));
  (machine.final || []).forEach((s) => FINAL.add(s));
  if (palette) Object.assign(PALETTE, palette);
}
