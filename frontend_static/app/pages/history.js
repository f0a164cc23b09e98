/* Finished queue items (GET /queue/history) with links to their runs, one item's page
   (#/queue?item=12), and resubmit / edit-and-resubmit. */

import { api, ApiError, post, reason } from "../api.js";
import { $, fill, fmt, h } from "../dom.js";
import { ofKind, registry } from "../registry.js";
import { attempt } from "../safety.js";

const PAGE = 20;
let older = null; // the before_id of the next page

/** "controller PDESO · impact speed 0.31 m/s": a spec's registry parameters, briefly. */
export function specSummary(spec) {
  return ofKind(registry.parameters, spec.kind).filter((p) => spec[p.name] !== undefined && spec[p.name] !== null && p.name !== "seed")
    .map((p) => `${p.label} ${typeof spec[p.name] === "number" ? fmt(spec[p.name]) : spec[p.name]}${p.unit ? ` ${p.unit}` : ""}`)
    .join(" · ");
}

/** Queue the item's spec again, or `spec` (an edited one) instead. */
const resubmit = (it, spec) => post(`/queue/items/${it.id}/resubmit`, spec || undefined);

function editor(it) {
  const text = h("textarea", { class: "spec-json", rows: 14, cols: 70, spellcheck: "false" }, JSON.stringify(it.spec, null, 2));
  const error = h("p", { class: "error form-error" });
  const submit = async () => {
    let spec;
    try { spec = JSON.parse(text.value); } catch (e) { error.textContent = `not JSON: ${e.message}`; return; }
    try {
      const made = await resubmit(it, spec);
      location.hash = `#/queue?item=${made.id}`;
    } catch (e) {
      error.textContent = e instanceof ApiError ? reason(e) : e.message;
    }
  };
  return h("div", { class: "spec-editor" }, h("p", {}, `Edit item ${it.id}'s spec and submit it as a new item:`), text,
    h("div", {}, h("button", { class: "submit-edited", onclick: submit }, "Submit edited"),
      h("button", { onclick: (ev) => ev.target.closest(".spec-editor").remove() }, "close")), error);
}

/** Resubmit and edit-and-resubmit buttons for an item. */
export function actions(it) {
  return [
    h("button", { class: "resubmit", title: "queue the same spec again", onclick: async () => {
      const made = await attempt("Resubmit", () => resubmit(it, null));
      if (made) location.hash = `#/queue?item=${made.id}`;
    } }, "resubmit"),
    h("button", { class: "edit", title: "edit the spec, then queue it", onclick: () => {
      const box = $("#queue-item");
      box.hidden = false;
      for (const old of box.querySelectorAll(".spec-editor")) old.remove();
      box.append(editor(it));
      box.scrollIntoView();
    } }, "edit…"),
  ];
}

const runLink = (it) => (it.run_id ? h("a", { class: "run-link", href: `#/run/${it.run_id}` }, `run ${it.run_id}`) : "–");
const when = (t) => (t ? new Date(t).toLocaleString() : "–");

function historyRow(it) {
  return h("tr", { dataset: { item: it.id } }, h("td", {}, h("a", { href: `#/queue?item=${it.id}` }, String(it.id))),
    h("td", { class: "state" }, it.state), h("td", {}, it.kind), h("td", {}, specSummary(it.spec)),
    h("td", {}, when(it.finished_at)), h("td", {}, runLink(it)), h("td", { class: "error" }, it.error || ""),
    h("td", {}, actions(it)));
}

export async function loadHistory(reset) {
  const params = new URLSearchParams({ limit: String(PAGE) });
  if (!reset && older) params.set("before_id", String(older));
  const page = await api(`/queue/history?${params}`);
  const body = $("#history-table tbody");
  if (reset) fill(body);
  body.append(...page.items.map(historyRow));
  older = page.items.length === PAGE ? page.items[page.items.length - 1].id : null;
  $("#history-older").hidden = older === null;
}

/** One item: its state, spec, run and error, with resubmit and edit. */
export async function showItem(id) {
  const box = $("#queue-item");
  if (!id) { box.hidden = true; return; }
  box.hidden = false;
  let it;
  try { it = await api(`/queue/items/${Number(id)}`); } catch (e) {
    fill(box, h("p", { class: "error" }, `Queue item ${id}: ${reason(e)}`));
    return;
  }
  fill(box, h("h3", {}, `Item ${it.id}`, " ", h("span", { class: "state" }, it.state)),
    h("p", {}, `${it.kind} · submitted by ${it.submitted_by} ${when(it.created_at)} · finished ${when(it.finished_at)} · `, runLink(it)),
    it.error ? h("p", { class: "error" }, it.error) : null,
    h("pre", { class: "spec" }, JSON.stringify(it.spec, null, 2)), h("div", {}, actions(it)));
}

export function initHistory() {
  $("#history-older").addEventListener("click", () => loadHistory(false));
}
