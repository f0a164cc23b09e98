/* Compare's charts: the chosen runs' time series overlaid on one time axis [s], and a metric
   against a parameter (numeric: one line per group, each group its own colour and marker
   shape; an enum: categorical bars from 0 with their values). Axes are logarithmic where the
   values span decades (foam and rigid impacts differ a hundredfold), unless asked otherwise. */

import { api } from "../api.js";
import { field, label } from "../registry.js";
import { COLORS, MARKERS, plot, uPlot } from "../plots.js";

/** Most runs whose time series are fetched and overlaid; the metric charts and the table show
    every chosen run (the server compares at most 500). */
export const MAX_OVERLAID = 30;
const SERIES_IN_FLIGHT = 4; // the server's budget of expensive requests per token (a 429 is retried)
const G = 9.8; // m/s², as the paper (vsl.safety.G_PAPER)
/** An axis is logarithmic by itself when its positive values span this many decades (the largest
    over six times the smallest: on a linear axis the smallest would be flattened to the floor). */
export const LOG_DECADES = 0.8;

/* channel → the quantity drawn, its axis label and the factor from SI */
const TRACES = [
  { name: "cmp-angle", channel: "q1_rad", kinds: ["motion"], title: "hub angle", axis: "hub angle q1 [deg]", f: (v) => (v * 180) / Math.PI },
  { name: "cmp-tip", channel: "tip_deflection_m", kinds: ["motion", "impact"], title: "tip deflection", axis: "tip deflection δ_t [mm]", f: (v) => v * 1000 },
  { name: "cmp-accel", channel: "head_accel_m_s2", kinds: ["impact"], title: "head acceleration", axis: "head acceleration |a| [g]", f: (v) => Math.abs(v) / G },
  { name: "cmp-force", channel: "contact_force_n", kinds: ["impact"], title: "contact force", axis: "contact force F [N]", f: (v) => v, positive: true },
];

/** The impact groups in the paper's order, each with its colour and marker shape everywhere. */
export const IMPACT_GROUPS = ["CSL, rigid", "VSL, rigid", "CSL, foam", "VSL, foam"];

const runLabel = (r) => `run ${r.id}: ${r.kind === "motion" ? r.controller : `${r.link_mode}, ${r.covering}, ${r.impact_speed_m_s} m/s`}`;
export const impactGroup = (r) => `${r.link_mode}, ${r.covering}`;

/** The colour and marker of group `g` among `groups` (the impact groups keep theirs). */
export function groupStyle(g, groups) {
  const k = IMPACT_GROUPS.includes(g) ? IMPACT_GROUPS.indexOf(g) : groups.indexOf(g);
  return { stroke: COLORS[k % COLORS.length], marker: MARKERS[k % MARKERS.length] };
}

/** Whether positive `values` span at least `decades` decades. */
export function spansDecades(values, decades = LOG_DECADES) {
  const pos = values.filter((v) => typeof v === "number" && v > 0);
  return pos.length > 1 && Math.log10(Math.max(...pos) / Math.min(...pos)) >= decades;
}

/** Run `jobs` (functions returning promises), at most `n` at a time; their results in order. */
async function pool(jobs, n) {
  const out = new Array(jobs.length);
  let next = 0;
  const worker = async () => { while (next < jobs.length) { const i = next++; out[i] = await jobs[i](); } };
  await Promise.all(Array.from({ length: Math.min(n, jobs.length) }, worker));
  return out;
}

/** Up to this many impacts are fetched whole (their phases' peaks exact); more are decimated
    to ≈ 1000 samples each (the phase view says so), so that 200 chosen runs draw in < 2 s. */
export const WHOLE_IMPACTS = 16;

/** The series of the runs to overlay: the first MAX_OVERLAID chosen runs with samples (a
    motion decimated to ≈ 3000 points, an impact as WHOLE_IMPACTS says). */
export async function fetchSeries(runs) {
  const shown = runs.filter((r) => r.n_samples > 0).slice(0, MAX_OVERLAID);
  const whole = shown.filter((r) => r.kind === "impact").length <= WHOLE_IMPACTS;
  const got = await pool(shown.map((r) => async () => {
    const want = TRACES.filter((t) => t.kinds.includes(r.kind) && r.channels.includes(t.channel)).map((t) => t.channel);
    const decimate = Math.max(1, Math.ceil(r.n_samples / (r.kind === "impact" ? (whole ? 20000 : 1000) : 3000)));
    return [r.id, await api(`/runs/${r.id}/series?channels=${want.join(",")}&decimate=${decimate}`)];
  }), SERIES_IN_FLIGHT);
  return { shown, series: new Map(got), decimated: !whole };
}

/** Overlay the fetched runs' channels, each trace on the shared time axis t [s]; impacts in
    their group's colour. The force on a log axis when its peaks span decades (a sample at or below a
    hundredth of the smallest peak is left out there: log has no 0). */
export function overlays(c, { shown, series }, log = "auto") {
  for (const tr of TRACES) {
    const these = shown.filter((r) => series.get(r.id).channels[tr.channel]);
    if (!these.length) continue;
    let tables = these.map((r) => { const s = series.get(r.id); return [s.t_s, s.channels[tr.channel].map(tr.f)]; });
    const peaks = tables.map(([, ys]) => ys.reduce((m, v) => (v > m ? v : m), 0));
    const useLog = tr.positive && (log === "log" || (log === "auto" && spansDecades(peaks)));
    if (useLog) {
      const floor = Math.min(...peaks.filter((p) => p > 0)) * 1e-2;
      tables = tables.map(([t, ys]) => [t, ys.map((v) => (v > floor ? v : null))]);
    }
    const data = tables.length === 1 ? tables[0] : uPlot.join(tables);
    const groups = [...new Set(these.filter((r) => r.kind === "impact").map(impactGroup))];
    plot(c, tr.name, `${tr.title} of ${these.length} run${these.length > 1 ? "s" : ""}${useLog ? " (log axis)" : ""}`, {
      x: { label: "time t [s]" }, data, sync: "cmp", runIds: these.map((r) => r.id),
      ys: [{ label: tr.axis, log: useLog, series: these.map((r, i) => ({ label: runLabel(r),
        stroke: r.kind === "impact" ? groupStyle(impactGroup(r), groups).stroke : COLORS[i % 10], spanGaps: false })) }],
    });
  }
}

const mean = (xs) => xs.reduce((a, b) => a + b, 0) / xs.length;
const groupKey = (r, by) => by.map((b) => r[b] ?? "–").join(", ");

/** `y` (a metric) against `x` (a parameter) over `runs`, one series per combination of the
    `by` parameters, each with its own colour and marker; values of runs at the same x are
    averaged. `log`: "auto" (log where the values span LOG_DECADES), "log" or "linear".
    Returns false if nothing to draw. */
export function metricPlot(c, name, runs, { y, x, by = [], title, log = "auto" }) {
  const known = runs.filter((r) => r[y] !== null && r[y] !== undefined && r[x] !== null && r[x] !== undefined);
  const xf = field(x) || { type: "number" };
  const categorical = xf.type === "enum" || xf.type === "string";
  const groups0 = [...new Set(known.map((r) => groupKey(r, by)))];
  const bars = categorical && groups0.length === 1;
  const wantLog = log === "log" || (log === "auto" && spansDecades(known.map((r) => r[y])));
  const useLog = wantLog && known.some((r) => r[y] > 0);
  const have = useLog ? known.filter((r) => r[y] > 0) : known;
  if (!have.length) return false;
  const groups = [...new Set(have.map((r) => groupKey(r, by)))].sort((a, b) => {
    const ia = IMPACT_GROUPS.indexOf(a), ib = IMPACT_GROUPS.indexOf(b);
    return ia >= 0 && ib >= 0 ? ia - ib : a < b ? -1 : a > b ? 1 : 0;
  });
  const xs = categorical ? (xf.values || []).filter((v) => have.some((r) => r[x] === v))
    : [...new Set(have.map((r) => r[x]))].sort((a, b) => a - b);
  const others = categorical ? [...new Set(have.map((r) => r[x]))].filter((v) => !xs.includes(v)) : [];
  const cats = [...xs, ...others];
  const column = (g) => cats.map((v) => {
    const hit = have.filter((r) => r[x] === v && groupKey(r, by) === g).map((r) => r[y]);
    return hit.length ? mean(hit) : null;
  });
  const count = (v, g) => have.filter((r) => r[x] === v && groupKey(r, by) === g).length;
  const averaged = cats.some((v) => groups.some((g) => count(v, g) > 1));
  const yLabel = label(y);
  plot(c, name, `${title || `${field(y)?.label || y} against ${field(x)?.label || x}`}${averaged ? " (mean of runs at the same value)" : ""}${useLog ? " (log axis)" : ""}`, {
    x: categorical ? { label: label(x), categories: cats } : { label: label(x) },
    data: [categorical ? cats.map((_v, i) => i) : cats, ...groups.map(column)], sync: `${name}-own`,
    runIds: have.map((r) => r.id),
    ys: [{ label: yLabel, fromZero: bars || (categorical && !useLog), log: useLog, series: groups.map((g) => ({
      label: by.length ? `${g}: ${yLabel}` : yLabel, bars, ...(bars ? { stroke: COLORS[0] } : groupStyle(g, groups)),
      ...(categorical && !bars ? { paths: () => null } : {}) })) }],
  });
  return true;
}
