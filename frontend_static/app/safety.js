/* Safety state on the dashboard: the e-stopped banner (with reset and resume), an unconfirmed
   E-STOP in red, the errors of failed actions, and the paused queue's note on the submit forms.
   app.js raises "vsl:rig" with each rig status and calls window.vsl.onEstop after an E-STOP. */

const $ = (sel) => document.querySelector(sel);
const api = (path, opts) => window.vsl.api(path, opts);
const PAUSED_NOTE = "The queue is paused: new items will wait until an operator resumes it.";
let rig = null;
let queue = null;

function reason(e) {
  if (e.status === undefined) return `could not reach the server (${e.message})`;
  return `${e.message} (HTTP ${e.status})`;
}

/** Show a failed action's error until the next success or a dismissal. */
export function fail(what, e) {
  $("#action-error-text").textContent = `${what} failed: ${reason(e)}`;
  $("#action-error").hidden = false;
}

function succeeded() { $("#action-error").hidden = true; }

/** After an E-STOP: nothing to say when the rig confirmed; red, with the reason, otherwise. */
export function onEstop(outcome) {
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

function render() {
  const estopped = Boolean(rig && rig.estopped);
  const paused = Boolean((queue && queue.paused) || (rig && rig.queue_held));
  window.vsl.queuePaused = paused;
  const banner = $("#safety-banner");
  banner.hidden = !estopped && !paused;
  banner.classList.toggle("estopped", estopped);
  banner.classList.toggle("paused", !estopped && paused);
  document.body.classList.toggle("estopped", estopped);
  if (estopped) {
    $("#banner-title").textContent = "E-STOPPED";
    $("#banner-text").textContent = (rig.connected ? "The rig is stopped (torque off). "
      : "The rig is not connected, so nothing confirms that it stopped: use the hardware stop. ") +
      "The queue is paused: new items will wait until an operator resets the rig and resumes the queue.";
  } else if (paused) {
    $("#banner-title").textContent = "Queue paused";
    $("#banner-text").textContent = (rig && rig.queue_held ? `${rig.queue_held}. ` : "") +
      "New items will wait until an operator resumes the queue.";
  }
  $("#banner-reset").hidden = !estopped;
  for (const form of document.querySelectorAll("form.spec")) {
    let note = form.querySelector(".paused-note");
    if (!note) {
      note = document.createElement("p");
      note.className = "paused-note";
      note.textContent = PAUSED_NOTE;
      form.querySelector("button[type=submit]").insertAdjacentElement("beforebegin", note);
    }
    note.hidden = !paused;
  }
}

async function act(what, path) {
  try {
    await api(path, { method: "POST" });
    succeeded();
  } catch (e) { fail(what, e); }
  window.vsl.refreshRig();
}

document.addEventListener("vsl:rig", async (ev) => {
  rig = ev.detail;
  try { queue = await api("/queue"); } catch { /* the rig's queue_held still shows */ }
  render();
});
$("#banner-reset").addEventListener("click", () => act("Reset", "/rig/reset"));
$("#banner-resume").addEventListener("click", () => act("Resume", "/queue/resume"));
$("#estop-alert-dismiss").addEventListener("click", () => { $("#estop-alert").hidden = true; });
$("#action-error-dismiss").addEventListener("click", succeeded);
window.vsl.fail = fail;
window.vsl.onEstop = onEstop;
