/* The queue: the live items (from the events stream) with progress, move up and down, cancel,
   pause/resume/abort/clear; below, the finished items (pages/history.js). State words are the
   API's own. */

import { api, post } from "../api.js";
import { $, fill, h } from "../dom.js";
import { on } from "../events.js";
import { registry } from "../registry.js";
import { attempt } from "../safety.js";
import { actions, loadHistory, showItem, specSummary } from "./history.js";

const COMPILING_AFTER_MS = 1500;
const runningSince = new Map(); // item id → when this page first saw it running at 0 %
const compiling = new Map(); // item id → the worker's "compiling the simulator" message
let items = [];
let timer = null;

const visible = () => !$("#page-queue").hidden;

/* The worker says "compiling the simulator" (progress stage "compiling") when the first run of a
   kind compiles; a page opened after that notice sees a running item at 0 % for a while. */
function progressCell(it) {
  if (it.state !== "running") return h("td", { class: "progress-none" }, "–");  // not started
  const waiting = it.state === "running" && it.progress === 0 && runningSince.has(it.id) &&
    Date.now() - runningSince.get(it.id) > COMPILING_AFTER_MS;
  const note = compiling.get(it.id);
  const message = note ? "compiling the simulator…"
    : (waiting ? "waiting for the first samples (the first run of a kind compiles the simulator)…" : "");
  const bar = h("progress", { max: "100", dataset: { item: it.id }, title: note || null });
  if (!message) bar.value = 100 * it.progress;  // no value: an indeterminate (moving) bar
  return h("td", {}, bar, message ? h("span", { class: "progress-note" }, ` ${message}`) : null,
    it.run_id ? [" ", h("a", { class: "run-link", href: `#/run/${it.run_id}` }, `run ${it.run_id}`)] : null);
}

function move(it, position) {
  return () => attempt("Move", () => post(`/queue/items/${it.id}/move`, { position })).then(loadQueue);
}

function row(it, nQueued) {
  const buttons = [];
  if (it.state === "queued") {
    buttons.push(h("button", { class: "up", title: "move up", disabled: it.position <= 1, onclick: move(it, it.position - 1) }, "↑"),
      h("button", { class: "down", title: "move down", disabled: it.position >= nQueued, onclick: move(it, it.position + 1) }, "↓"),
      h("button", { class: "cancel", onclick: () => attempt("Cancel", () => post(`/queue/items/${it.id}/cancel`)).then(loadQueue) }, "cancel"));
  }
  return h("tr", { dataset: { item: it.id } },
    h("td", {}, h("a", { href: `#/queue?item=${it.id}` }, String(it.id))),
    h("td", { class: "state" }, it.state),
    h("td", {}, it.position ?? "–"), h("td", {}, it.kind), progressCell(it), h("td", {}, specSummary(it.spec)),
    h("td", {}, buttons, actions(it)));
}

function render() {
  const now = Date.now();
  for (const it of items) {
    if (it.state === "running" && it.progress === 0) { if (!runningSince.has(it.id)) runningSince.set(it.id, now); }
    else runningSince.delete(it.id);
  }
  const nQueued = items.filter((it) => it.state === "queued").length;
  fill($("#queue-table tbody"), items.map((it) => row(it, nQueued)));
}

/** The queue's state as the API says it (`GET /queue/items`, one snapshot with its items):
    paused, running an item, starting one, or idle. */
export function queueStateText(q) {
  const running = q.running_item_ids || [];
  const what = q.paused ? "paused"
    : running.length ? `running item ${running.join(", ")}`
      : q.queued ? "starting the next item" : "idle";
  return `${what} · ${q.queued} queued`;
}

let asked = 0; // the newest request: an older answer arriving later is dropped

export async function loadQueue() {
  const mine = ++asked;
  const list = await api("/queue/items");
  if (mine !== asked) return;
  $("#queue-state").textContent = queueStateText(list);
  items = list.items;
  render();
}

function onProgress(data) {
  const was = compiling.has(data.item_id);
  if (data.stage === "compiling") compiling.set(data.item_id, data.message);
  else compiling.delete(data.item_id);
  const it = items.find((x) => x.id === data.item_id);
  if (!it) return;
  if (it.state !== "running") { loadQueue(); return; }  // it started since: read the queue again
  it.progress = data.percent / 100;
  if (data.percent > 0) runningSince.delete(it.id);
  const bar = $(`#queue-table progress[data-item="${data.item_id}"]`);
  if (bar && bar.hasAttribute("value") && !compiling.has(it.id) && !was) bar.value = data.percent;
  else render();
}

export function initQueue() {
  for (const [id, path, what] of [["#pause", "/queue/pause", "Pause"], ["#resume", "/queue/resume", "Resume"],
    ["#abort", "/queue/abort", "Abort"], ["#clear", "/queue/clear", "Clear"]]) {
    $(id).addEventListener("click", async () => {
      await attempt(what, () => post(path));
      loadQueue();
      window.vsl.refreshRig();
    });
  }
  on("progress", onProgress);
  let pending = null;
  const refresh = () => {
    clearTimeout(pending);
    pending = setTimeout(() => { if (visible()) { loadQueue(); loadHistory(true); } }, 100);
  };
  on("item", refresh);
  on("queue", refresh);
}

export async function showQueue(params) {
  $("#queue-states").textContent = registry.states.queue.join(" · ");
  clearInterval(timer);
  timer = setInterval(() => { if (visible()) render(); else clearInterval(timer); }, 1000);
  await Promise.all([loadQueue(), loadHistory(true)]);
  await showItem(params.get("item"));
}
