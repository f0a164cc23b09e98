/* The runs table's selection and what it acts on: runs ticked one by one, or "all N
   matching" the filter (every page); compare, tags, export and delete (admins) of either. */

import { API, post, reason, session } from "../api.js";
import { $, fill, h } from "../dom.js";

/** ids: the ticked runs; all: every run the filter matches (then ids is ignored). */
export const selection = { ids: new Set(), all: false, count: 0, filter: "" };
export const COMPARE_MAX = 500; // GET /runs/compare's own bound

export function clearSelection() { selection.ids.clear(); selection.all = false; }

/** The buttons' words: what is selected and what each action will reach. */
export function showSelection() {
  const n = selection.all ? selection.count : selection.ids.size;
  const what = selection.all ? `all ${n} matching` : `${n} selected`;
  $("#runs-compare").disabled = n === 0;
  $("#runs-compare").textContent = n ? `Compare ${what}` : "Compare selected";
  $("#runs-selection").textContent = selection.all ? `All ${n} runs matching the filter are selected.`
    : (n ? `${n} run${n === 1 ? "" : "s"} selected.` : "");
  const all = $("#runs-select-all");
  all.hidden = selection.all || selection.count === 0;
  all.textContent = `Select all ${selection.count} matching`;
  for (const b of [$("#runs-tag-add"), $("#runs-tag-remove")]) b.disabled = n === 0;
  const del = $("#runs-delete");
  del.hidden = Boolean(session.me) && session.me.role !== "admin"; // the API refuses others (403)
  del.disabled = n === 0;
  del.textContent = n ? `Delete ${what}` : "Delete";
}

/** What an action reaches: {filter} for all matching, else {ids}. */
const target = () => (selection.all ? { filter: selection.filter } : { ids: [...selection.ids].sort((a, b) => a - b) });

export function compareSelection() {
  if (selection.all) {
    if (selection.count > COMPARE_MAX) {
      $("#runs-bulk-status").textContent = `Compare takes at most ${COMPARE_MAX} runs; the filter matches ` +
        `${selection.count}: narrow the filter.`;
      return;
    }
    location.hash = `#/compare?filter=${encodeURIComponent(selection.filter)}`;
    return;
  }
  location.hash = `#/compare?ids=${target().ids.join(",")}`;
}

/** Add or remove the tag in the box on the selection (POST /runs/tags), then `done()`. */
export async function tagSelection(add, done) {
  const tag = $("#runs-tag").value.trim();
  const status = $("#runs-bulk-status");
  if (!tag) { status.textContent = "Type a tag to add or remove (letters, digits, '_', '.', '-')."; return; }
  try {
    const r = await post("/runs/tags", { ...target(), add: add ? [tag] : [], remove: add ? [] : [tag] });
    status.textContent = `${add ? "Tagged" : "Untagged"} ${r.count} run${r.count === 1 ? "" : "s"} '${tag}'.`;
    done();
  } catch (e) { status.textContent = `Tags not changed: ${reason(e)}`; }
}

/** Delete the selection (POST /runs/delete) once the user confirms the count, then `done()`. */
export async function deleteSelection(done) {
  const n = selection.all ? selection.count : selection.ids.size;
  const status = $("#runs-bulk-status");
  if (!n || !confirm(`Delete ${n} run${n === 1 ? "" : "s"} and their time series? This cannot be undone.`)) return;
  try {
    const r = await post("/runs/delete", target());
    clearSelection();
    status.textContent = `Deleted ${r.deleted} run${r.deleted === 1 ? "" : "s"}.`;
    done();
  } catch (e) { status.textContent = `Nothing deleted: ${reason(e)}`; }
}

/** Download every run the filter matches (GET /runs/export) as CSV or Parquet, in the
    table's order with its columns. */
export async function exportTable(format, view, columns) {
  const status = $("#runs-bulk-status");
  const q = new URLSearchParams({ format, filter: view.filter, sort: view.sort, columns: columns.join(",") });
  fill(status, `exporting ${format.toUpperCase()}…`);
  try {
    const r = await fetch(`${API}/runs/export?${q}`, { headers: { Authorization: `Bearer ${session.token}` } });
    if (!r.ok) {
      const body = await r.json().catch(() => ({ message: r.statusText }));
      throw Object.assign(new Error(body.message), { status: r.status, errors: body.errors || [] });
    }
    const total = r.headers.get("X-Total-Count");
    const url = URL.createObjectURL(await r.blob());
    const a = h("a", { href: url, download: `runs.${format}` });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10_000);
    fill(status, `exported ${total} run${total === "1" ? "" : "s"} as ${format.toUpperCase()}`);
  } catch (e) { fill(status, `Export failed: ${reason(e)}`); }
}

