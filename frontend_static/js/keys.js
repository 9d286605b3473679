/* Keyboard shortcuts for the operator's hot actions (listed on the page under "Keys"). A shortcut never fires
 * while the operator types in a field, and a disabled control stays disabled. */
import { $ } from "./dom.js";
import { Alerts } from "./alerts.js";

export const SHORTCUTS = [
  ["P", "pause the mission", "#btn-pause"],
  ["R", "resume the mission", "#btn-resume"],
  ["T", "take over (hold) / hand back", "#intervention-button"],
  ["A", "acknowledge every alert", null],
  ["?", "show or hide these keys", null],
];

function typing(target) {
  return target instanceof HTMLElement && (target.isContentEditable || ["INPUT", "TEXTAREA", "SELECT"].includes(target.tagName));
}

/** ``holds``: key -> {start, cancel} of a control that acts only while its key is held (take over). */
export function wireKeys(holds = {}) {
  document.addEventListener("keyup", (event) => holds[event.key.toUpperCase()]?.cancel(event.timeStamp));
  document.addEventListener("keydown", (event) => {
    if (event.ctrlKey || event.metaKey || event.altKey || typing(event.target) || $("#login").open) return;
    const key = event.key.toUpperCase();
    if (holds[key]) { event.preventDefault(); if (!event.repeat) holds[key].start(event.timeStamp); return; }
    if (key === "?") { $("#keys").hidden = !$("#keys").hidden; event.preventDefault(); return; }
    if (key === "A") { Alerts.ackAll(); event.preventDefault(); return; }
    const shortcut = SHORTCUTS.find(([k, , selector]) => k === key && selector);
    if (!shortcut) return;
    const button = $(shortcut[2]);
    if (!button.disabled) { event.preventDefault(); button.click(); }
  });
}
