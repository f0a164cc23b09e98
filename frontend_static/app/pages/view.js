/* The 3D view page: the embedded viser viewer, and the single-use ticket that lets this browser
   into it (the viewer shows runs and the live state only to a browser the API has authorised).
   A fresh ticket is fetched before the shown one expires, while the page is open. */

import { api, post } from "../api.js";
import { $ } from "../dom.js";

let renewal = null;

async function newTicket() {
  clearTimeout(renewal);
  try {
    const t = await post("/viewer/ticket");
    $("#view-ticket-code").textContent = t.ticket;
    $("#view-ticket-ttl").textContent = String(Math.round(t.expires_in_s));
    $("#view-ticket-state").textContent = "";
    $("#view-ticket").hidden = false;
    renewal = setTimeout(() => {
      if (!$("#page-view").hidden) newTicket();
      else $("#view-ticket-state").textContent = "expired: press New ticket";
    }, Math.max(1, t.expires_in_s * 0.9) * 1000);
  } catch (e) {
    $("#view-ticket-state").textContent = `no ticket: ${e.message}`;
    $("#view-ticket").hidden = false;
  }
}

export async function showView() {
  const v = await api("/viewer");
  if (!v.enabled) { $("#view-note").textContent = "The 3D viewer is disabled on this server."; return; }
  $("#view-note").textContent = `viser at ${v.url} (display only; it cannot move the rig)`;
  if ($("#viewer").src !== v.url + "/") $("#viewer").src = v.url;
  await newTicket();
}

export function initView() {
  $("#view-ticket-new").addEventListener("click", newTicket);
  $("#view-ticket-copy").addEventListener("click", async () => {
    try {
      await navigator.clipboard.writeText($("#view-ticket-code").textContent);
      $("#view-ticket-state").textContent = "copied";
    } catch { $("#view-ticket-state").textContent = "select the ticket and copy it"; }
  });
}
