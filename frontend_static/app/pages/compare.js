/* Compare the runs the user chose: #/compare?ids=1,2,3 (from the runs table's checkboxes) or
   #/compare?filter=… (every run it matches); the address can be shared. */

import { api, reason } from "../api.js";
import { $, fill, fmt, h } from "../dom.js";
import { label, registry } from "../registry.js";
import { fetchSeries, MAX_OVERLAID, metricPlot, overlays } from "./compare_plots.js";
import { phaseView } from "./compare_phases.js";

function query(params) {
  if (params.get("ids")) return { ids: params.get("ids") };
  if (params.has("filter")) return { filter: params.get("filter") };
  return null;
}

function runsTable(runs) {
  const has = (f) => runs.some((r) => r[f.name] !== null && r[f.name] !== undefined);
  const cols = [...registry.parameters, ...registry.metrics].filter(has);
  return [h("tr", {}, h("th", {}, "run"), h("th", {}, "kind"), h("th", {}, "status"), cols.map((f) => h("th", {}, label(f.name)))),
    runs.map((r) => h("tr", { dataset: { id: r.id } }, h("td", {}, h("a", { href: `#/run/${r.id}` }, String(r.id))), h("td", {}, r.kind),
      h("td", {}, r.status), cols.map((f) => h("td", {}, typeof r[f.name] === "number" ? fmt(r[f.name]) : (r[f.name] ?? "–")))))];
}

function chooser(c, runs) {
  const opt = (f) => h("option", { value: f.name }, label(f.name));
  const ySel = h("select", { name: "y" }, registry.metrics.map(opt));
  const xSel = h("select", { name: "x" }, registry.parameters.map(opt));
  const bySel = h("select", { name: "by" }, h("option", { value: "" }, "no grouping"),
    registry.parameters.filter((p) => p.type === "enum").map(opt));
  const out = h("div", { class: "custom-plot" });
  const draw = () => {
    fill(out);
    const ok = metricPlot(out, "cmp-custom", runs, { y: ySel.value, x: xSel.value, by: bySel.value ? [bySel.value] : [] });
    if (!ok) out.append(h("p", { class: "hint" }, "None of these runs has both values."));
  };
  for (const s of [ySel, xSel, bySel]) s.addEventListener("change", draw);
  c.append(h("h3", {}, "Your plot"), h("p", { class: "chooser" }, "plot ", ySel, " against ", xSel, " grouped by ", bySel), out);
  const has = (name) => runs.some((r) => r[name] !== null && r[name] !== undefined);
  ySel.value = (registry.metrics.find((m) => has(m.name)) || registry.metrics[0]).name;
  xSel.value = (registry.parameters.find((p) => p.type !== "enum" && has(p.name)) || registry.parameters[0]).name;
  draw();
}

export async function showCompare(params) {
  window.vsl.ready = false;
  window.vsl.plots = {};
  const c = fill($("#compare-plots"));
  fill($("#compare-table"));
  const q = query(params);
  $("#compare-filter").value = q && q.filter !== undefined ? q.filter : "";
  if (!q) {
    $("#compare-note").textContent = "Select runs in the Runs table and press Compare, or give a filter above.";
    window.vsl.ready = true;
    return;
  }
  let runs;
  try { runs = await api(`/runs/compare?${new URLSearchParams(q)}`); } catch (e) {
    $("#compare-note").textContent = `Nothing to compare: ${reason(e)}`;
    window.vsl.ready = true;
    return;
  }
  window.vsl.compared = runs;
  const motions = runs.filter((r) => r.kind === "motion"), impacts = runs.filter((r) => r.kind === "impact");
  const withSamples = runs.filter((r) => r.n_samples > 0).length;
  const capped = withSamples > MAX_OVERLAID;
  $("#compare-note").textContent = `${runs.length} run${runs.length === 1 ? "" : "s"} (${motions.length} motion, ${impacts.length} impact) ` +
    (q.ids ? `selected: ${runs.map((r) => r.id).join(", ")}` : `matching the filter ${q.filter || "(none: every run)"}`);
  const cap = h("p", { id: "compare-cap", class: capped ? "warning" : "hint" }, capped
    ? `The time series and the phases show the first ${MAX_OVERLAID} of these ${withSamples} runs with samples (at most ${MAX_OVERLAID} are overlaid): choose fewer runs to see the others' curves. The metric charts and the table below show all ${runs.length}.`
    : `The time series of all ${withSamples} run${withSamples === 1 ? "" : "s"} with samples.`);
  fill($("#compare-table"), runsTable(runs));
  const series = h("div", { class: "compare-series" });
  const phases = h("div", { class: "compare-phases" });
  const metrics = h("div", { class: "compare-metrics" });
  const scaleSel = h("select", { id: "compare-scale" }, h("option", { value: "auto" }, "logarithmic where values span decades"),
    h("option", { value: "linear" }, "linear"), h("option", { value: "log" }, "logarithmic"));
  scaleSel.value = window.vsl.compareScale || "auto";
  c.append(h("h3", {}, "Time series"), cap, series);
  if (impacts.length) c.append(h("h3", {}, "Impacts by contact phase"), phases);
  c.append(h("h3", {}, "Metrics against parameters"), h("label", { class: "hint" }, "metric axes: ", scaleSel, " (bars of a controller stay linear from 0)"), metrics);
  let fetched = null;
  const drawSeries = () => {
    for (const name of Object.keys(window.vsl.plots)) {
      if (name.startsWith("cmp-phase") || ["cmp-angle", "cmp-tip", "cmp-accel", "cmp-force"].includes(name)) { window.vsl.plots[name].destroy(); delete window.vsl.plots[name]; }
    }
    fill(series);
    overlays(series, fetched, scaleSel.value);
    phaseView(phases, fetched);
  };
  const drawMetrics = () => {
    for (const name of ["cmp-psi", "cmp-hic", "cmp-peakforce"]) { if (window.vsl.plots[name]) window.vsl.plots[name].destroy(); delete window.vsl.plots[name]; }
    fill(metrics);
    const log = scaleSel.value;
    if (motions.length) metricPlot(metrics, "cmp-psi", motions, { y: "tip_deflection_rms_mm", x: "controller", title: "tip deflection RMS ψ per controller" });
    if (impacts.length) {
      const by = ["link_mode", "covering"];
      metricPlot(metrics, "cmp-hic", impacts, { y: "hic15", x: "impact_speed_m_s", by, log, title: "HIC15 against impact speed, by link mode and covering" });
      metricPlot(metrics, "cmp-peakforce", impacts, { y: "peak_force_n", x: "impact_speed_m_s", by, log, title: "peak contact force against impact speed, by link mode and covering" });
    }
  };
  scaleSel.addEventListener("change", () => {
    window.vsl.compareScale = scaleSel.value;
    drawMetrics();
    if (fetched) drawSeries();
  });
  drawMetrics();
  chooser(c, runs);
  try {
    fetched = await fetchSeries(runs);
    drawSeries();
  } catch (e) { series.append(h("p", { class: "error" }, `time series: ${reason(e)}`)); }
  window.vsl.ready = true;
}

export function initCompare() {
  $("#compare-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    location.hash = `#/compare?filter=${encodeURIComponent($("#compare-filter").value)}`;
  });
}
