/* Runs: the filter language, click-to-sort columns chosen from the registry, numbered pages
   with the total count, all of it in the address (runs_url.js); id, status and kind pinned
   while the other columns scroll; selection of runs or of all matching (runs_bulk.js) for
   compare, tags, export and delete; tags and notes edited in place. */

import { api, ApiError } from "../api.js";
import { $, $$, fill, h } from "../dom.js";
import { on } from "../events.js";
import { label, registry } from "../registry.js";
import { allColumns, setShown, shownColumns, valueCell } from "./runs_columns.js";
import { clearSelection, compareSelection, deleteSelection, exportTable, selection, showSelection, tagSelection } from "./runs_bulk.js";
import { hashOf, viewOf } from "./runs_url.js";

const LIMIT = 20;
const PINNED = ["select", "id", "status", "kind"];
const state = { view: viewOf(new URLSearchParams()), asked: 0, count: 0 };

const sortField = () => state.view.sort.replace(/^-/, "");

/** Go to a view: a new history entry (a hashchange shows it), or a reload if it is this one. */
function go(changes) {
  const view = { ...state.view, filter: $("#runs-filter").value.trim(),
    columns: shownColumns(state.view.columns).map((c) => c.name), ...changes };
  const hash = hashOf(view);
  if (hash === location.hash) loadRuns();
  else location.hash = hash;
}

function header(col) {
  const active = col.sortable && sortField() === col.name;
  const arrow = active ? (state.view.sort.startsWith("-") ? " ▼" : " ▲") : "";
  return h("th", { class: col.sortable ? "sortable" : null, dataset: { col: col.name },
    title: col.sortable ? "click to sort" : null,
    onclick: col.sortable ? () => go({ sort: active && !state.view.sort.startsWith("-") ? `-${col.name}` : col.name, page: 1 })
      : null }, col.label, arrow, col.name === "select" ? pageBox() : null);
}

/** The header's box: tick or untick every run of this page. */
function pageBox() {
  return h("input", { type: "checkbox", id: "runs-select-page", title: "select this page", onclick: (ev) => {
    ev.stopPropagation();
    selection.all = false;
    for (const tr of $$("#runs-table tbody tr")) {
      const id = Number(tr.dataset.id);
      if (ev.target.checked) selection.ids.add(id); else selection.ids.delete(id);
      tr.querySelector("input[type=checkbox]").checked = ev.target.checked;
    }
    showSelection();
  } });
}

function row(r, cols) {
  const box = h("input", { type: "checkbox", ".checked": selection.all || selection.ids.has(r.id), onclick: (ev) => {
    ev.stopPropagation();
    if (selection.all) { selection.all = false; selection.ids = new Set($$("#runs-table tbody tr").map((t) => Number(t.dataset.id))); }
    if (ev.target.checked) selection.ids.add(r.id); else selection.ids.delete(r.id);
    showSelection();
  } });
  return h("tr", { class: "clickable", dataset: { id: r.id }, onclick: () => { location.hash = `#/run/${r.id}`; } },
    h("td", {}, box), h("td", {}, h("a", { href: `#/run/${r.id}` }, String(r.id))), h("td", {}, r.status), h("td", {}, r.kind),
    cols.map((c) => h("td", { class: c.name, dataset: { col: c.name } }, valueCell(r, c))));
}

/** A refused filter: every error, each with its position, beside the box; no stale rows. */
function showFilterErrors(e) {
  const errors = (e.errors || []).filter((x) => x.path === "filter");
  $("#runs-filter").classList.toggle("invalid", errors.length > 0);
  fill($("#runs-error"), errors.length > 1 ? `${errors.length} errors in the filter:` : "",
    errors.length ? h("ul", { class: "filter-errors" }, errors.map((x) => h("li", {},
      x.position === null || x.position === undefined ? "" : h("code", { class: "at" }, `@${x.position} `), x.message)))
      : (e instanceof ApiError ? e.message : `could not reach the server (${e.message})`));
  fill($("#runs-table tbody"));
  $("#runs-count").textContent = "";
  $("#runs-page").textContent = "";
  $("#runs-prev").disabled = true; $("#runs-next").disabled = true;
  selection.count = 0;
  showSelection();
}

const fixedColumns = () => [{ name: "select", label: "" }, { name: "id", label: "run", sortable: true },
  { name: "status", label: "status", sortable: true }, { name: "kind", label: "kind", sortable: true }];

export async function loadRuns() {
  const view = state.view;
  const params = new URLSearchParams({ filter: view.filter, sort: view.sort, limit: String(LIMIT),
    offset: String((view.page - 1) * LIMIT) });
  const mine = ++state.asked; // an older answer arriving late must not overwrite a newer one
  let page;
  try { page = await api(`/runs?${params}`); } catch (e) {
    if (mine === state.asked) showFilterErrors(e);
    return;
  }
  if (mine !== state.asked) return;
  fill($("#runs-error"));
  $("#runs-filter").classList.remove("invalid");
  state.count = page.count;
  if (selection.filter !== view.filter) clearSelection();
  Object.assign(selection, { count: page.count, filter: view.filter });
  const pages = Math.max(1, Math.ceil(page.count / LIMIT));
  $("#runs-count").textContent = `${page.count} run${page.count === 1 ? "" : "s"}`;
  $("#runs-page").textContent = `page ${view.page} of ${pages}`;
  $("#runs-prev").disabled = view.page <= 1;
  $("#runs-next").disabled = view.page >= pages;
  const cols = shownColumns(view.columns);
  fill($("#runs-table thead"), h("tr", {}, [...fixedColumns(), ...cols].map(header)));
  fill($("#runs-table tbody"), page.items.map((r) => row(r, cols)));
  pin();
  showSelection();
  const item = cols.find((c) => c.name === "queue_item");
  if (item && page.items.length) await fillItems(page.items, item);
}

/** id, status and kind stay in place while the other columns scroll sideways. */
function pin() {
  const ths = $$("#runs-table thead th").slice(0, PINNED.length);
  let left = 0;
  ths.forEach((th, i) => {
    for (const cell of $$(`#runs-table tr > :nth-child(${i + 1})`)) {
      cell.classList.add("pinned");
      cell.classList.toggle("pinned-last", i === PINNED.length - 1);
      cell.style.left = `${left}px`;
    }
    left += th.getBoundingClientRect().width;
  });
  scrollCue();
}

/** "more columns →" while the table is wider than its box and not scrolled to its end. */
function scrollCue() {
  const wrap = $("#runs-wrap");
  const more = wrap.scrollWidth - wrap.clientWidth - wrap.scrollLeft > 1;
  wrap.classList.toggle("more-right", more);
  wrap.classList.toggle("scrolled", wrap.scrollLeft > 0);
  $("#runs-scroll-hint").hidden = wrap.scrollWidth <= wrap.clientWidth + 1;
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
  const shown = new Set(shownColumns(state.view.columns).map((c) => c.name));
  const boxes = allColumns().map((c) => h("label", { class: "col-choice" },
    h("input", { type: "checkbox", name: c.name, ".checked": shown.has(c.name), onchange: () => {
      const names = boxes.filter((b) => b.querySelector("input").checked).map((b) => b.querySelector("input").name);
      setShown(names);
      go({ columns: names });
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

/** The export's columns: the table's, as the export names them. */
const exportColumns = () => ["id", "status", "kind",
  ...shownColumns(state.view.columns).map((c) => (c.name === "queue_item" ? "queue_item_id" : c.name))];

export function initRuns() {
  $("#runs-form").addEventListener("submit", (ev) => { ev.preventDefault(); go({ page: 1 }); });
  $("#runs-next").addEventListener("click", () => go({ page: state.view.page + 1 }));
  $("#runs-prev").addEventListener("click", () => go({ page: Math.max(1, state.view.page - 1) }));
  $("#runs-compare").addEventListener("click", compareSelection);
  $("#runs-compare-filter").addEventListener("click", () => {
    location.hash = `#/compare?filter=${encodeURIComponent($("#runs-filter").value)}`;
  });
  $("#runs-clear-selection").addEventListener("click", () => { clearSelection(); loadRuns(); });
  $("#runs-select-all").addEventListener("click", () => { selection.all = true; loadRuns(); });
  $("#runs-tag-add").addEventListener("click", () => tagSelection(true, loadRuns));
  $("#runs-tag-remove").addEventListener("click", () => tagSelection(false, loadRuns));
  $("#runs-delete").addEventListener("click", () => deleteSelection(loadRuns));
  $("#runs-export-csv").addEventListener("click", () => exportTable("csv", state.view, exportColumns()));
  $("#runs-export-parquet").addEventListener("click", () => exportTable("parquet", state.view, exportColumns()));
  $("#runs-wrap").addEventListener("scroll", scrollCue, { passive: true });
  window.addEventListener("resize", () => { if (!$("#page-runs").hidden) scrollCue(); });
  on("item", (d) => {
    const editing = document.activeElement && document.activeElement.closest("#runs-table");
    if (!["queued", "running"].includes(d.state) && !$("#page-runs").hidden && state.view.page === 1 && !editing) loadRuns();
  });
}

/** The view of the address: its columns (else the remembered ones), filter, sort and page;
    an address's columns are shown, not remembered (choosing columns remembers them). */
export function showRuns(params = new URLSearchParams()) {
  state.view = viewOf(params);
  $("#runs-filter").value = state.view.filter;
  chooser();
  filterHelp();
  return loadRuns();
}
