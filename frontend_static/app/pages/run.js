/* One run: summary, links to its queue item, tags and note, CSV download, the plots, and
   "Open in 3D" (link3d.js). An unknown id shows a message. */

import { api, reason } from "../api.js";
import { $, fill, fmt, h } from "../dom.js";
import { linkButton } from "../link3d.js";
import { impactPlots, motionPlots } from "./run_plots.js";

function summary(run) {
  if (run.kind === "motion") {
    return `${run.controller}; max |e| ${fmt(run.tracking_error_max_rad)} rad; ψ = ${fmt(run.tip_deflection_rms_mm)} mm; ` +
      `peak q̇ ${fmt(run.peak_speed_rad_s)} rad/s; peak τ ${fmt(run.peak_torque_nm)} N·m`;
  }
  const w = (run.metrics_extra || {}).hic_window_s || [0, 0];
  return `${run.link_mode}, ${run.covering}, ${fmt(run.impact_speed_m_s, 3)} m/s; ` +
    `HIC15 = ${fmt(run.hic15)} (window ${fmt(w[0] * 1000, 3)}–${fmt(w[1] * 1000, 3)} ms); ` +
    `peak force ${fmt(run.peak_force_n)} N; peak head acceleration ${fmt(run.peak_head_accel_g)} g`;
}

async function downloadCsv(id) {
  const r = await api(`/runs/${id}/series?format=csv`);
  h("a", { download: `run-${id}.csv`, href: URL.createObjectURL(await r.blob()) }).click();
}

export async function showRun(id) {
  window.vsl.ready = false;
  window.vsl.plots = {};
  window.vsl.cursorX = null;
  const c = $("#run-plots");
  fill(c);
  fill($("#run-links"));
  $("#run-summary").textContent = "";
  $("#run-actions").hidden = true;
  let run;
  try { run = await api(`/runs/${id}`); } catch (e) {
    $("#run-title").textContent = `Run ${Number.isFinite(id) ? id : ""}`;
    fill(c, h("p", { class: "error not-found" }, e.status === 404 ? `There is no run ${id}: it may have been deleted, or the address is wrong. `
      : `The run could not be loaded: ${reason(e)}. `, h("a", { href: "#/runs" }, "All runs")));
    window.vsl.ready = true;
    return;
  }
  const decimate = Math.max(1, Math.ceil(run.n_samples / 20000));
  let s;
  try { s = await api(`/runs/${id}/series?decimate=${decimate}`); } catch (e) {
    s = { t_s: [], channels: {}, error: reason(e) };
  }
  window.vsl.series = s;
  window.vsl.run = run;
  $("#run-title").textContent = `Run ${run.id} — ${run.kind}, ${run.status}`;
  $("#run-summary").textContent = summary(run);
  fill($("#run-links"), run.queue_item_id ? h("a", { class: "item-link", href: `#/queue?item=${run.queue_item_id}` }, `queue item ${run.queue_item_id}`) : "",
    run.tags.length ? ` · tags: ${run.tags.join(", ")}` : "", run.note ? ` · note: ${run.note}` : "",
    run.error ? h("span", { class: "error" }, ` · ${run.error}`) : "");
  $("#run-actions").hidden = false;
  $("#run-csv").onclick = () => downloadCsv(id);
  fill($("#run-3d"), linkButton(run));
  fill($("#run-viewer")); // another run's 3D view (and its connection) goes
  $("#run-viewer").hidden = true;
  if (!s.t_s.length) fill(c, h("p", {}, `This run has no stored samples${s.error ? ` (${s.error})` : ""}.`));
  else if (run.kind === "motion") motionPlots(c, run, s);
  else impactPlots(c, run, s);
  window.vsl.ready = true;
}
