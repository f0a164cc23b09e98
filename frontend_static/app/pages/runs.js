/* Runs: the filter language, click-to-sort columns chosen from the registry, previous/next
   pages with the total count, selection for compare, tags and notes edited in place. */

import { api } from "../api.js";
import { $, fill, h } from "../dom.js";
import { on } from "../events.js";
import { label, registry } from "../registry.js";
import { allColumns, setShown, shownColumns, valueCell } from "./runs_columns.js";

const LIMIT = 20;
const state = { sort: "-id", cursors: [null], page: 0, count: 0, selected: new Set(), asked: 0 };

const sortField = () => state.sort.replace(/^-/, "");

function header(col) {
  const active = col.sortable && sortField() === col.name;
  const arrow = active ? (state.sort.startsWith("-") ? " ▼" : " ▲") : "";
  return h("th", { class: col.sortable ? "sortable" : null, dataset: { col: col.name },
    title: col.sortable ? "click to sort" : null,
    onclick: col.sortable ? () => {
      state.sort = active && !state.sort.startsWith("-") ? `-${col.name}` : col.name;
      loadRuns(true);
    } : null }, col.label, arrow);
}

function row(r, cols) {
  const box = h("input", { type: "checkbox", ".checked": state.selected.has(r.id), onclick: (ev) => {
    ev.stopPropagation();
    if (ev.target.checked) state.selected.add(r.id); else state.selected.delete(r.id);
    showSelection();
  } });
  return h("tr", { class: "clickable", dataset: { id: r.id }, onclick: () => { location.hash = `#/run/${r.id}`; } },
    h("td", {}, box), h("td", {}, h("a", { href: `#/run/${r.id}` }, String(r.id))), h("td", {}, r.status), h("td", {}, r.kind),
    cols.map((c) => h("td", { class: c.name, dataset: { col: c.name } }, valueCell(r, c))));
}

function showSelection() {
  const n = state.selected.size;
  $("#runs-compare").disabled = n === 0;
  $("#runs-compare").textContent = n ? `Compare ${n} selected` : "Compare selected";
}

export async function loadRuns(reset = true) {
  if (reset) { state.cursors = [null]; state.page = 0; }
  const params = new URLSearchParams({ filter: $("#runs-filter").value, sort: state.sort, limit: String(LIMIT) });
  const cursor = state.cursors[state.page];
  if (cursor) params.set("cursor", cursor);
  const mine = ++state.asked; // an older answer arriving late must not overwrite a newer one
  let page;
  try { page = await api(`/runs?${params}`); } catch (e) {
    if (mine === state.asked) $("#runs-error").textContent = e.message;
    return;
  }
  if (mine !== state.asked) return;
  $("#runs-error").textContent = "";
  state.cursors[state.page + 1] = page.next_cursor;
  state.count = page.count;
  const pages = Math.max(1, Math.ceil(page.count / LIMIT));
  $("#runs-count").textContent = `${page.count} run${page.count === 1 ? "" : "s"}`;
  $("#runs-page").textContent = `page ${state.page + 1} of ${pages}`;
  $("#runs-prev").disabled = state.page === 0;
  $("#runs-next").disabled = !page.next_cursor;
  const cols = shownColumns();
  const fixed = [{ name: "select", label: "" }, { name: "id", label: "run", sortable: true },
    { name: "status", label: "status", sortable: true }, { name: "kind", label: "kind", sortable: true }];
  fill($("#runs-table thead"), h("tr", {}, [...fixed, ...cols].map(header)));
  fill($("#runs-table tbody"), page.items.map((r) => row(r, cols)));
  showSelection();
  const item = cols.find((c) => c.name === "queue_item");
  if (item && page.items.length) await fillItems(page.items, item);
}

/** The queue item column: a list of runs does not carry it, compare does (one query). */
async function fillItems(rows, col) {
  let withItems;
  try { withItems = await api(`/runs/compare?ids=${rows.map((r) => r.id).join(",")}`); } catch { return; }
  for (const r of withItems) {
    const td = $(`#runs-table tr[data-id="${r.id}"] td.queue_item`);
    if (td) fill(td, col.cell(r));
  }
}

function chooser() {
  const shown = new Set(shownColumns().map((c) => c.name));
  const boxes = allColumns().map((c) => h("label", { class: "col-choice" },
    h("input", { type: "checkbox", name: c.name, ".checked": shown.has(c.name), onchange: () => {
      setShown(boxes.filter((b) => b.querySelector("input").checked).map((b) => b.querySelector("input").name));
      loadRuns(false);
    } }), ` ${c.label}`));
  fill($("#runs-columns"), boxes);
}

/** The kinds of run, in the registry's order (every kind produces some metric). */
const kinds = () => [...new Set(registry.metrics.flatMap((m) => m.kinds || []))];

function filterHelp() {
  const fields = [...registry.parameters, ...registry.metrics].map((f) => h("li", {}, h("code", {}, f.name), ` — ${label(f.name)}`,
    f.values ? `: ${f.values.map((v) => `'${v}'`).join(", ")}` : "", f.kinds ? ` (${f.kinds.join(", ")})` : ""));
  fill($("#runs-help-fields"), fields,
    h("li", {}, h("code", {}, "status"), `: ${registry.states.run.map((v) => `'${v}'`).join(", ")}`),
    h("li", {}, h("code", {}, "kind"), `: ${kinds().map((k) => `'${k}'`).join(", ")}; `, h("code", {}, "tag = 'name'"), "; ",
      h("code", {}, "created_at >= '2026-12-01'")));
}

export function initRuns() {
  $("#runs-form").addEventListener("submit", (ev) => { ev.preventDefault(); loadRuns(true); });
  $("#runs-next").addEventListener("click", () => { if (state.cursors[state.page + 1]) { state.page += 1; loadRuns(false); } });
  $("#runs-prev").addEventListener("click", () => { if (state.page > 0) { state.page -= 1; loadRuns(false); } });
  $("#runs-compare").addEventListener("click", () => {
    location.hash = `#/compare?ids=${[...state.selected].sort((a, b) => a - b).join(",")}`;
  });
  $("#runs-compare-filter").addEventListener("click", () => {
    location.hash = `#/compare?filter=${encodeURIComponent($("#runs-filter").value)}`;
  });
  $("#runs-clear-selection").addEventListener("click", () => { state.selected.clear(); loadRuns(false); });
  on("item", (d) => {
    const editing = document.activeElement && document.activeElement.closest("#runs-table");
    if (!["queued", "running"].includes(d.state) && !$("#page-runs").hidden && state.page === 0 && !editing) loadRuns(false);
  });
}

export function showRuns() {
  chooser();
  filterHelp();
  return loadRuns(true);
}
