/* The runs table's columns: every metric and parameter of the registry, a few of the run's own
   fields, tags and note (editable in place), and the queue item; which are shown is kept in
   localStorage. */

import { api, reason } from "../api.js";
import { fmt, h } from "../dom.js";
import { label, registry } from "../registry.js";

const KEY = "vsl_runs_columns";
const DEFAULT = ["controller", "link_mode", "covering", "impact_speed_m_s", "hic15", "peak_force_n",
  "tip_deflection_rms_mm", "tracking_error_max_rad", "tags", "note", "queue_item"];
const OWN = [
  { name: "created_at", label: "created", sortable: true, cell: (r) => new Date(r.created_at).toLocaleString() },
  { name: "duration_s", label: "duration [s]", sortable: true },
  { name: "n_samples", label: "samples", sortable: true },
  { name: "rig_mode", label: "rig", sortable: true },
];

/** Every column that can be shown: {name, label, sortable, cell(run) → node or text}. */
export function allColumns() {
  const seen = new Set();
  const out = [];
  const add = (c) => { if (!seen.has(c.name)) { seen.add(c.name); out.push(c); } };
  for (const f of [...registry.parameters, ...registry.metrics]) {
    add({ name: f.name, label: label(f.name), sortable: true });
  }
  for (const c of OWN) add(c);
  add({ name: "tags", label: "tags", cell: (r, onSaved) => editable(r, "tags", onSaved) });
  add({ name: "note", label: "note", cell: (r, onSaved) => editable(r, "note", onSaved) });
  add({ name: "queue_item", label: "queue item", cell: (r) => (r.queue_item_id
    ? h("a", { href: `#/queue?item=${r.queue_item_id}`, class: "item-link" }, `item ${r.queue_item_id}`) : "–") });
  return out;
}

/** The columns of `names` (an address's), else the remembered ones, else the default. */
export function shownColumns(names = null) {
  if (!Array.isArray(names)) {
    try { names = JSON.parse(localStorage.getItem(KEY)); } catch { names = null; }
  }
  const all = allColumns();
  return (Array.isArray(names) ? names : DEFAULT).map((n) => all.find((c) => c.name === n)).filter(Boolean);
}

export function setShown(names) { localStorage.setItem(KEY, JSON.stringify(names)); }

export function valueCell(run, col) {
  if (col.cell) return col.cell(run);
  const v = run[col.name];
  return typeof v === "number" ? fmt(v, 4) : (v ?? "–");
}

const shownValue = (run, what) => (what === "tags" ? run.tags.join(", ") : run.note || "");

/** A tags or note cell: click to edit, Enter (or leaving the field) saves with PATCH, Escape
    cancels; an error stays in the cell. */
function editable(run, what, onSaved) {
  const td = h("span", { class: `editable ${what}`, title: `click to edit the ${what}`, dataset: { id: run.id } },
    shownValue(run, what) || "…");
  td.addEventListener("click", (ev) => {
    ev.stopPropagation();
    if (td.querySelector("input")) return;
    const input = h("input", { ".value": shownValue(run, what), size: what === "note" ? 30 : 18,
      placeholder: what === "tags" ? "tag, tag" : "note" });
    let done = false;
    const save = async () => {
      if (done) return;
      done = true;
      const body = what === "tags" ? { tags: input.value.split(",").map((t) => t.trim()).filter(Boolean) } : { note: input.value };
      try {
        const updated = await api(`/runs/${run.id}`, { method: "PATCH", json: body });
        document.querySelector("#runs-error").textContent = "";
        Object.assign(run, updated);
        td.replaceChildren(shownValue(run, what) || "…");
        if (onSaved) onSaved(run);
      } catch (e) {
        td.replaceChildren(shownValue(run, what) || "…", h("span", { class: "field-error", title: reason(e) }, " ✗ not saved"));
        document.querySelector("#runs-error").textContent = `Run ${run.id}'s ${what} not saved: ${reason(e)}`;
      }
    };
    input.addEventListener("keydown", (k) => {
      if (k.key === "Enter") { k.preventDefault(); save(); }
      if (k.key === "Escape") { done = true; td.replaceChildren(shownValue(run, what) || "…"); }
    });
    input.addEventListener("blur", save);
    input.addEventListener("click", (e) => e.stopPropagation());
    td.replaceChildren(input);
    input.focus();
  });
  return td;
}
