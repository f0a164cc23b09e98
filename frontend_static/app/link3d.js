/* "Open in 3D": one click opens the 3D view beside the plots, signed in and showing this run at
   the plots' cursor. The view's address carries a single-use ticket (POST /viewer/ticket →
   view_url; spent as the view connects, a reload needs a new click). Then plots and 3D are one
   timeline, pushed both ways: the plots' cursor and the run page's controls (play / pause,
   ±1 sample, speed) post to /viewer/replay, and the view's state comes back on the stream
   GET /viewer/replay/events at each of its frames, which moves the plots' cursor. The status
   line says what the embedded view is really doing. Times are the run's clock in seconds, as
   the series count them; impact plots draw milliseconds. */

import { API, api, post, reason, session } from "./api.js";
import { $, fill, h } from "./dom.js";

export const SPEEDS = [0.001, 0.01, 0.1, 0.5, 1, 2];
const link = { run: null, tag: null, clientId: null, state: null, want: null, sending: false, hovering: false,
  stream: null, generation: 0 };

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

function stillHere(run) {
  return link.run === run && !$("#page-run").hidden && window.vsl.run && window.vsl.run.id === run.id;
}

/** Tell the view to show `changes` over its state (no t_s: where the view is, not where this
    page last heard it was); the stream reports what the view did. */
async function command(changes) {
  const s = link.state || {};
  const body = { run_id: link.run.id, t_s: null, speed: s.speed ?? 1, playing: s.playing ?? false,
    client_id: link.clientId, ...changes };
  try { await post("/viewer/replay", body); } catch (e) { status(`3D view: ${reason(e)}`, true); }
}

/** Move the view to the plots' cursor: one post in flight, the latest time sent next. */
async function seek(tS) {
  link.want = tS;
  if (link.sending) return;
  link.sending = true;
  try {
    while (link.want !== null && link.run) {
      const t = link.want;
      link.want = null;
      window.vsl.cursorSentAt = { t_s: t, at: performance.timeOrigin + performance.now() };
      await command({ t_s: t, playing: false });
    }
  } finally { link.sending = false; }
}

function describe(mine) {
  const run = link.run;
  if (mine.run_id !== run.id) return `the 3D view (browser ${mine.client_id}) shows run ${mine.run_id ?? "none"}, not this one`;
  const force = mine.contact_force_n === null || mine.contact_force_n === undefined ? ""
    : mine.contact_force_n > 0 ? ` · contact F = ${mine.contact_force_n.toPrecision(3)} N` : " · no contact";
  return `linked: the 3D view (browser ${mine.client_id}) is at t = ${mine.t_s.toFixed(6)} s, ` +
    `${mine.playing ? `playing at ×${mine.speed}` : "paused"}${force}`;
}

/** One state of the stream: the embedded view's (found by its ticket's tag). */
function onStates(clients) {
  const mine = clients.find((c) => c.ticket_tag === link.tag);
  window.vsl.view3d = mine || null;
  if (!mine) {
    link.state = null;
    enable(false);
    if (link.clientId !== null) status("the 3D view signed out or disconnected: press Open in 3D to open it again", true);
    else status("opening the 3D view: waiting for it to sign in…");
    return;
  }
  link.clientId = mine.client_id;
  link.state = mine;
  enable(true);
  const play = $("#tl-play");
  if (play) play.textContent = mine.playing ? "Pause" : "Play";
  const speed = $("#tl-speed");
  if (speed && Number(speed.value) !== mine.speed && SPEEDS.includes(mine.speed)) speed.value = String(mine.speed);
  status(describe(mine));
  if (mine.run_id === link.run.id && (!link.hovering || mine.playing)) moveCursor(mine.t_s);
  /* every state received, with the plots' cursor after it (tests and the benchmark read it) */
  const log = window.vsl.timeline || (window.vsl.timeline = []);
  if (log.length >= 20000) log.splice(0, 10000);
  log.push({ sample_index: mine.sample_index, t_s: mine.t_s, cursor_t_s: window.vsl.cursorT, playing: mine.playing,
    contact_force_n: mine.contact_force_n, at: performance.timeOrigin + performance.now() });
}

/** Read the timeline stream while this run's page is shown (fetch: the token goes in a header). */
async function listen(run, generation) {
  while (stillHere(run) && generation === link.generation) {
    const controller = new AbortController();
    link.stream = controller;
    try {
      const r = await fetch(`${API}/viewer/replay/events`, { headers: { Authorization: `Bearer ${session.token}` },
        signal: controller.signal });
      if (!r.ok) { status(`3D view: the timeline stream answered HTTP ${r.status}`, true); return; }
      const reader = r.body.getReader();
      const dec = new TextDecoder();
      let buf = "";
      for (;;) {
        const { value, done } = await reader.read();
        if (done || !stillHere(run) || generation !== link.generation) break;
        buf += dec.decode(value, { stream: true });
        let i;
        while ((i = buf.indexOf("\n\n")) >= 0) {
          const block = buf.slice(0, i);
          buf = buf.slice(i + 2);
          const data = block.split("\n").find((l) => l.startsWith("data: "));
          if (block.includes("event: replay") && data) onStates(JSON.parse(data.slice(6)).clients);
        }
      }
    } catch { /* reconnect below */ }
    if (!stillHere(run) || generation !== link.generation) break;
    await new Promise((done) => setTimeout(done, 500));
  }
  if (link.stream) link.stream.abort();
}

function stop() {
  link.generation += 1;
  if (link.stream) link.stream.abort();
  Object.assign(link, { run: null, tag: null, clientId: null, state: null, want: null, stream: null });
}

/** Moving the plots' cursor moves the view (while the mouse is over a plot, it holds the cursor). */
function attach() {
  for (const u of Object.values(window.vsl.plots)) {
    if (u.vslLinked) continue;
    u.vslLinked = true;
    u.over.addEventListener("mouseenter", () => { link.hovering = true; });
    u.over.addEventListener("mouseleave", () => { link.hovering = false; });
    u.over.addEventListener("mousemove", () => {
      const t = cursorTime();
      if (link.run && t !== null) { window.vsl.cursorT = t; seek(t); }
    });
  }
}

function enable(on) {
  for (const el of document.querySelectorAll("#timeline button, #timeline select")) el.disabled = !on;
}

/** The run page's timeline controls (they drive the 3D view; both show the same time). */
function controls() {
  const step = (k) => command({ step: k, playing: false });
  const speed = h("select", { id: "tl-speed", title: "replay speed (replay time per wall-clock time)",
    onchange: () => command({ speed: Number(speed.value) }) },
  SPEEDS.map((v) => h("option", { value: String(v) }, `×${v}`)));
  speed.value = "1";
  return h("span", { id: "timeline", class: "timeline" },
    h("button", { id: "tl-back", title: "one sample back", onclick: () => step(-1) }, "−1 sample"), " ",
    h("button", { id: "tl-play", onclick: () => command({ playing: !(link.state && link.state.playing) }) }, "Play"), " ",
    h("button", { id: "tl-fwd", title: "one sample on", onclick: () => step(1) }, "+1 sample"), " ", speed);
}

/** The 3D view beside the plots, opened signed in (the ticket is in its address). */
async function embed(ticket) {
  const box = $("#run-viewer");
  box.hidden = false;
  const frame = h("iframe", { id: "run-viewer-frame", title: "3D view of this run", src: ticket.view_url });
  fill(box, h("div", { class: "timeline-bar" }, $("#timeline"), $("#link3d-state")),
    h("p", { class: "hint" }, "The 3D view opened signed in with a single-use ticket (valid ",
      String(Math.round(ticket.expires_in_s)), " s, spent as it connected): reloading the view needs ",
      h("b", {}, "Open in 3D"), " again."), frame);
}

/** The "Open in 3D" button of a run page, its timeline controls and its status. */
export function linkButton(run) {
  const open = async () => {
    stop();
    link.run = run;
    const generation = link.generation;
    status("opening the 3D view…");
    const v = await api("/viewer");
    if (!v.enabled) { status("The 3D viewer is disabled on this server.", true); return; }
    let ticket;
    try { ticket = await post("/viewer/ticket"); } catch (e) { status(`no ticket for the 3D view: ${reason(e)}`, true); return; }
    link.tag = ticket.tag;
    const t = cursorTime() ?? 0;
    window.vsl.cursorT = t;
    /* every browser of this token, and the one about to sign in, opens the run at t */
    try { await post("/viewer/replay", { run_id: run.id, t_s: t, speed: 1, playing: false }); } catch (e) {
      status(`3D view: ${reason(e)}`, true);
      return;
    }
    attach();
    $("#timeline").hidden = false;
    listen(run, generation);
    await embed(ticket);
  };
  const tl = controls();
  tl.hidden = true;
  return [h("button", { id: "open-3d", onclick: open, title: "open the 3D view of this run at the cursor's time" }, "Open in 3D"),
    " ", tl, " ", h("span", { id: "link3d-state" })];
}
