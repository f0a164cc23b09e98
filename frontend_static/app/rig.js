/* The rig panel: mode, connection, stiffness, pressure, the HIC-derived VC limit, reset. */

import { api, session } from "./api.js";
import { $, fmt, kPa, sleep } from "./dom.js";
import { attempt } from "./safety.js";

export async function refreshRig() {
  const s = await api("/rig");
  $("#rig-mode").textContent = s.mode;
  $("#rig-connected").textContent = s.connected ? "yes" : "no";
  $("#rig-k").textContent = s.k_link_n_per_m === null ? "–" : fmt(s.k_link_n_per_m, 4);
  $("#rig-p").textContent = kPa(s.pressure_pa);
  $("#rig-vc").textContent = fmt(s.velocity_limit_rad_s);
  $("#rig-state").textContent = s.estopped ? "E-STOPPED — reset to continue" : (s.busy ? "running" : "idle");
  document.dispatchEvent(new CustomEvent("vsl:rig", { detail: s }));
  return s;
}

let generation = 0;

export async function pollRig() {
  const mine = ++generation;
  while (session.token && mine === generation) {
    try { await refreshRig(); } catch { /* shown on the next poll */ }
    await sleep(1000);
  }
}

export function initRig() {
  window.vsl.refreshRig = () => refreshRig().catch(() => {});
  $("#reset").addEventListener("click", async () => {
    await attempt("Reset", () => api("/rig/reset", { method: "POST" }));
    window.vsl.refreshRig();
  });
}
