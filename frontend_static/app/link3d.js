/* "Open in 3D": load a run in the 3D view at the plots' cursor time (POST /viewer/replay), then
   keep the two on one timeline: moving the plots' cursor posts the time, and polling
   GET /viewer/replay moves the cursor when the 3D view's time changes. */

import { api, post, reason } from "./api.js";
import { h } from "./dom.js";

const POLL_MS = 400;
const link = { run: null, timer: null, sentT: null, seenT: null, lastPost: 0 };

/** The cursor time [s] of the run page's plots (impact plots draw milliseconds). */
function cursorTime() {
  const u = Object.values(window.vsl.plots)[0];
  if (!u || u.cursor.idx === null || u.cursor.idx === undefined) return null;
  const x = u.data[0][u.cursor.idx];
  return link.run && link.run.kind === "impact" ? x / 1000 : x;
}

function moveCursor(tS) {
  const plots = Object.values(window.vsl.plots);
  if (!plots.length) return;
  const u = plots[0];
  const x = link.run.kind === "impact" ? tS * 1000 : tS;
  u.setCursor({ left: u.valToPos(x, "x"), top: u.bbox.height / (2 * devicePixelRatio) });
  window.vsl.cursorT = tS;
}

function status(text, error = false) {
  const el = document.querySelector("#link3d-state");
  if (el) { el.textContent = text; el.classList.toggle("error", error); }
}

async function send(tS) {
  link.sentT = tS;
  link.lastPost = Date.now();
  try {
    await post("/viewer/replay", { run_id: link.run.id, t_s: tS, speed: 1, playing: false });
    status(`linked: the 3D view follows the cursor (t = ${tS.toFixed(4)} s)`);
  } catch (e) { status(`3D view: ${reason(e)}`, true); }
}

async function poll() {
  if (!link.run || document.querySelector("#page-run").hidden || (window.vsl.run && window.vsl.run.id !== link.run.id)) { stop(); return; }
  try {
    const r = await api("/viewer/replay");
    const mine = r.clients.find((c) => c.run_id === link.run.id);
    const moved = mine && mine.t_s !== link.seenT && Math.abs(mine.t_s - (link.sentT ?? -1)) > 1e-9;
    if (moved && Date.now() - link.lastPost > POLL_MS) {
      link.seenT = mine.t_s;
      moveCursor(mine.t_s);
      status(`linked: the 3D view is at t = ${mine.t_s.toFixed(4)} s`);
    } else if (mine) link.seenT = mine.t_s;
  } catch { /* the next poll */ }
  link.timer = setTimeout(poll, POLL_MS);
}

function stop() { clearTimeout(link.timer); link.run = null; }

/** Watch the plots' cursor: each move posts the time (at most every 100 ms). */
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

/** The "Open in 3D" button of a run page. */
export function linkButton(run) {
  const open = async () => {
    stop();
    link.run = run;
    const t = cursorTime() ?? 0;
    await send(t);
    link.seenT = t;
    attach();
    poll();
  };
  return [h("button", { id: "open-3d", onclick: open, title: "load this run in the 3D view at the cursor's time" }, "Open in 3D"),
    " ", h("span", { id: "link3d-state" }), " ", h("a", { href: "#/view", target: "_blank" }, "3D view page")];
}
