/* "Open in 3D": load a run in the 3D view at the plots' cursor time (POST /viewer/replay; a
   browser that signs in to the view within two minutes opens it too), then keep plots and 3D on
   one timeline: moving the plots' cursor posts the time, and polling GET /viewer/replay moves
   the cursor when the 3D view's time changes (its slider, or play). Times are the run's clock
   in seconds, as the series count them; impact plots draw milliseconds. */

import { api, post, reason } from "./api.js";
import { $, fill, h } from "./dom.js";

const POLL_MS = 400;
const link = { run: null, timer: null, sentT: null, seenT: null, lastPost: 0, tolerance: 0 };

const scale = () => ((link.run || window.vsl.run || {}).kind === "impact" ? 1000 : 1); // plot x per s

function firstPlot() { return Object.values(window.vsl.plots)[0]; }

/** The cursor time [s] of the run page's plots, or null. */
export function cursorTime() {
  const x = window.vsl.cursorX;
  return x === null || x === undefined || !firstPlot() ? null : x / scale();
}

/** Put the (shared) plot cursor at `tS`. */
function moveCursor(tS) {
  for (const u of Object.values(window.vsl.plots)) {
    u.setCursor({ left: u.valToPos(tS * scale(), "x"), top: u.bbox.height / (2 * devicePixelRatio) });
  }
  window.vsl.cursorT = tS;
}

function status(text, error = false) {
  const el = $("#link3d-state");
  if (el) { el.textContent = text; el.classList.toggle("error", error); }
}

async function send(tS) {
  link.sentT = tS;
  link.lastPost = Date.now();
  try {
    const r = await post("/viewer/replay", { run_id: link.run.id, t_s: tS, speed: 1, playing: false });
    const n = r.clients.length;
    status(n ? `linked to ${n} 3D view${n > 1 ? "s" : ""} at t = ${tS.toFixed(4)} s`
      : `t = ${tS.toFixed(4)} s; no 3D view signed in yet: paste the ticket into the view below`);
  } catch (e) { status(`3D view: ${reason(e)}`, true); }
}

function stillHere() {
  return link.run && !$("#page-run").hidden && window.vsl.run && window.vsl.run.id === link.run.id;
}

async function poll() {
  if (!stillHere()) { stop(); return; }
  try {
    const mine = (await api("/viewer/replay")).clients.find((c) => c.run_id === link.run.id);
    if (mine) {
      const moved = mine.t_s !== link.seenT && Math.abs(mine.t_s - (link.sentT ?? Infinity)) > link.tolerance;
      if (!moved) link.seenT = mine.t_s;
      else if (Date.now() - link.lastPost > POLL_MS) { // not the echo of our own post
        link.seenT = mine.t_s;
        link.sentT = mine.t_s;
        moveCursor(mine.t_s);
        status(`linked: the 3D view is at t = ${mine.t_s.toFixed(4)} s${mine.playing ? " (playing)" : ""}`);
      }
    }
  } catch { /* the next poll */ }
  link.timer = setTimeout(poll, POLL_MS);
}

function stop() { clearTimeout(link.timer); link.run = null; }

/** Each move of the plots' cursor posts its time (at most every 100 ms). */
function attach() {
  let pending = null;
  for (const u of Object.values(window.vsl.plots)) {
    u.over.addEventListener("mousemove", () => {
      if (!link.run || pending) return;
      pending = setTimeout(() => {
        pending = null;
        const t = cursorTime();
        if (t !== null) { window.vsl.cursorT = t; send(t); }
      }, 100);
    });
  }
}

/** The 3D view beside the plots, with a ticket to paste into it. */
async function embed() {
  const box = $("#run-viewer");
  box.hidden = false;
  const v = await api("/viewer");
  if (!v.enabled) { fill(box, h("p", {}, "The 3D viewer is disabled on this server.")); return; }
  let ticket;
  try { ticket = await post("/viewer/ticket"); } catch (e) { fill(box, h("p", { class: "error" }, `no ticket: ${reason(e)}`)); return; }
  const frame = box.querySelector("iframe") || h("iframe", { id: "run-viewer-frame", title: "3D view of this run", src: v.url });
  fill(box, h("p", { class: "hint" }, "Ticket for this browser's 3D view (single use, valid ", String(Math.round(ticket.expires_in_s)),
    " s): ", h("code", { id: "run-viewer-ticket" }, ticket.ticket), " — paste it into the view's ", h("b", {}, "ticket"),
    " field and press ", h("b", {}, "Open"), "; the view opens at this run and time. A view already signed in follows at once."), frame);
}

/** The "Open in 3D" button of a run page. */
export function linkButton(run) {
  const open = async () => {
    stop();
    link.run = run;
    link.tolerance = 1.5 / (run.sample_rate_hz || 1000);
    const t = cursorTime() ?? 0;
    window.vsl.cursorT = t;
    await send(t);
    link.seenT = null;
    attach();
    poll();
    await embed();
  };
  return [h("button", { id: "open-3d", onclick: open, title: "load this run in the 3D view at the cursor's time" }, "Open in 3D"),
    " ", h("span", { id: "link3d-state" })];
}
