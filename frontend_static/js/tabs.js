/* The panel's tabs; ``harp:tab`` tells the page which one opened. */

export function showTab(name) {
  for (const b of document.querySelectorAll("#tabs button")) {
    b.classList.toggle("active", b.dataset.tab === name);
    b.setAttribute("aria-selected", String(b.dataset.tab === name));
  }
  for (const t of document.querySelectorAll(".tab")) t.hidden = t.id !== `tab-${name}`;
  document.dispatchEvent(new CustomEvent("harp:tab", { detail: { name } }));
}
