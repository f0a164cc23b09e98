/* After a submission, where it was submitted: each item's state and progress as it runs, and
   when it ends its key results (the run's metrics of its kind, from the registry) with a link
   to its run, or its error. Live from the event stream, with a slow poll as a backstop. */

import { api, reason } from "../api.js";
import { $, fill, fmt, h } from "../dom.js";
import { on } from "../events.js";
import { label, ofKind, registry } from "../registry.js";

const SHOWN = 20; // items followed one by one; a larger batch is counted
const POLL_MS = 1500;
const ENDED = new Set(["completed", "failed", "aborted", "interrupted", "cancelled", "refused"]);
const follow = { items: new Map(), total: 0, timer: null };

/** The run's key figures: the metrics of its kind that it has. */
function results(run) {
  const figures = ofKind(registry.metrics, run.kind).filter((m) => run[m.name] !== null && run[m.name] !== undefined);
  return h("dl", { class: "results" }, figures.map((m) => [h("dt", {}, label(m.name)),
    h("dd", { class: "metric", dataset: { metric: m.name } }, fmt(run[m.name], 4))]));
}

function itemRow(it) {
  const link = h("a", { class: "item-link", href: `#/queue?item=${it.id}` }, `item ${it.id}`);
  const runLink = it.run_id ? h("a", { class: "run-link", href: `#/run/${it.run_id}` }, `run ${it.run_id}`) : null;
  const bar = it.state === "running" || it.state === "queued"
    ? h("progress", { max: "100", ".value": 100 * (it.progress || 0) }) : null;
  return h("li", { class: `followed ${it.state}`, dataset: { item: it.id } }, link, " ",
    h("span", { class: "state" }, it.state), " ", bar, runLink ? [" → ", runLink] : null,
    it.error ? h("span", { class: "error" }, ` ${it.error}`) : null, it.run ? results(it.run) : null);
}

function render() {
  const list = [...follow.items.values()];
  const done = list.filter((it) => ENDED.has(it.state)).length;
  const more = follow.total - list.length;
  fill($("#submit-follow"), h("div", { class: "follow" },
    h("p", { class: "follow-summary" }, `${follow.total} item${follow.total === 1 ? "" : "s"} submitted: ` +
      `${done} of ${list.length} ended`),
    h("ul", { class: "follow-items" }, list.map(itemRow)),
    more > 0 ? h("p", { class: "hint" }, `and ${more} more: see the `, h("a", { href: "#/queue" }, "Queue")) : null));
}

async function refresh(id) {
  const it = follow.items.get(id);
  if (!it || (ENDED.has(it.state) && (it.run || !it.run_id))) return;
  try {
    Object.assign(it, await api(`/queue/items/${id}`));
    if (ENDED.has(it.state) && it.run_id && !it.run) it.run = await api(`/runs/${it.run_id}`);
  } catch (e) { it.error = it.error || `could not follow it: ${reason(e)}`; }
}

async function poll() {
  await Promise.all([...follow.items.keys()].map(refresh));
  render();
  const open = [...follow.items.values()].some((it) => !ENDED.has(it.state) || (it.run_id && !it.run));
  clearTimeout(follow.timer);
  if (open) follow.timer = setTimeout(poll, POLL_MS);
}

/** Follow the submitted ``items`` (the API's items, or {id}s of a checked batch). */
export function followItems(items) {
  clearTimeout(follow.timer);
  follow.items = new Map(items.slice(0, SHOWN).map((it) => [it.id, { state: "queued", progress: 0, ...it }]));
  follow.total = items.length;
  render();
  poll();
}

export function initFollow() {
  on("progress", (d) => {
    const it = follow.items.get(d.item_id);
    if (!it || ENDED.has(it.state)) return;
    it.state = "running";
    it.progress = d.percent / 100;
    const bar = $(`#submit-follow li[data-item="${d.item_id}"] progress`);
    if (bar) bar.value = d.percent; else render();
  });
  on("item", (d) => {
    const it = follow.items.get(d.item_id);
    if (!it) return;
    Object.assign(it, { state: d.state, progress: d.progress, run_id: d.run_id, error: d.error });
    if (ENDED.has(d.state)) poll(); else render();
  });
}
