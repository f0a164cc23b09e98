/* Safety state on the dashboard: the e-stopped banner (with reset and resume), an unconfirmed
   E-STOP in red, the errors of failed actions, and the paused queue's note on the submit forms.
   rig.js raises "vsl:rig" with each rig status; estop.js calls window.vsl.onEstop. */

import { api, reason } from "./api.js";
import { $, $$, h } from "./dom.js";
import { on } from "./events.js";

const PAUSED_NOTE = "The queue is paused: new items will wait until an operator resumes it.";
let rig = null;
let queue = null;

/** Show a failed action's error until the next success or a dismissal. */
export function fail(what, e) {
  $("#action-error-text").textContent = `${what} failed: ${reason(e)}`;
  $("#action-error").hidden = false;
}

export function succeeded() { $("#action-error").hidden = true; }

/** Run an action; show its error if it fails. Returns its result, or undefined. */
export async function attempt(what, action) {
  try {
    const out = await action();
    succeeded();
    return out;
  } catch (e) {
    fail(what, e);
    return undefined;
  }
}

/** After an E-STOP: nothing to say when the rig confirmed; red, with the reason, otherwise. */
function onEstop(outcome) {
  if (outcome.ok) {
    $("#estop-alert").hidden = true;
    succeeded();
    rig = outcome.status;
    render();
    return;
  }
  const e = outcome.error;
  const text = e.status === 503 ? e.message
    : `${reason(e)}. This E-STOP did not stop the rig; if it must stop, use the hardware stop.`;
  $("#estop-alert-text").textContent = text;
  $("#estop-alert").hidden = false;
  $("#estop-alert").dataset.status = String(e.status ?? "network");
}

function bannerText(estopped, paused) {
  if (estopped) {
    return (rig.connected ? "The rig is stopped (torque off). "
      : "The rig is not connected, so nothing confirms that it stopped: use the hardware stop. ") +
      "The queue is paused: new items will wait until an operator resets the rig and resumes the queue.";
  }
  if (paused) return `${rig && rig.queue_held ? `${rig.queue_held}. ` : ""}New items will wait until an operator resumes the queue.`;
  return "";
}

function render() {
  const estopped = Boolean(rig && rig.estopped);
  const paused = Boolean((queue && queue.paused) || (rig && rig.queue_held));
  window.vsl.queuePaused = paused;
  const banner = $("#safety-banner");
  banner.hidden = !estopped && !paused;
  banner.classList.toggle("estopped", estopped);
  banner.classList.toggle("paused", !estopped && paused);
  document.body.classList.toggle("estopped", estopped);
  $("#banner-title").textContent = estopped ? "E-STOPPED" : (paused ? "Queue paused" : "");
  $("#banner-text").textContent = bannerText(estopped, paused);
  $("#banner-reset").hidden = !estopped;
  for (const form of $$("form.spec")) {
    let note = $(".paused-note", form);
    if (!note) {
      note = h("p", { class: "paused-note" }, PAUSED_NOTE);
      $("button[type=submit]", form).before(note);
    }
    note.hidden = !paused;
  }
}

async function act(what, path) {
  await attempt(what, () => api(path, { method: "POST" }));
  window.vsl.refreshRig();
}

export function initSafety() {
  document.addEventListener("vsl:rig", async (ev) => {
    rig = ev.detail;
    try { queue = await api("/queue"); } catch { /* the rig's queue_held still shows */ }
    render();
  });
  $("#banner-reset").addEventListener("click", () => act("Reset", "/rig/reset"));
  $("#banner-resume").addEventListener("click", () => act("Resume", "/queue/resume"));
  $("#estop-alert-dismiss").addEventListener("click", () => { $("#estop-alert").hidden = true; });
  $("#action-error-dismiss").addEventListener("click", succeeded);
  window.vsl.onEstop = onEstop;
  on("queue", () => window.vsl.refreshRig());  // a pause or an e-stop elsewhere: the banner now, not at the next poll
}
