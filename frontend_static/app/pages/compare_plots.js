/* Compare's charts: the selected runs' time series overlaid on one time axis [s], and a
   metric against a parameter (numeric: one line per group; an enum: categorical bars from 0). */

import { api } from "../api.js";
import { field, label } from "../registry.js";
import { COLORS, plot, uPlot } from "../plots.js";

export const MAX_OVERLAID = 12;
const G = 9.8; // m/s², as the paper (vsl.safety.G_PAPER)

/* channel → the quantity drawn, its axis label and the factor from SI */
const TRACES = [
  { name: "cmp-angle", channel: "q1_rad", kinds: ["motion"], title: "hub angle", axis: "hub angle q1 [deg]", f: (v) => (v * 180) / Math.PI },
  { name: "cmp-tip", channel: "tip_deflection_m", kinds: ["motion", "impact"], title: "tip deflection", axis: "tip deflection δ_t [mm]", f: (v) => v * 1000 },
  { name: "cmp-accel", channel: "head_accel_m_s2", kinds: ["impact"], title: "head acceleration", axis: "head acceleration |a| [g]", f: (v) => Math.abs(v) / G },
  { name: "cmp-force", channel: "contact_force_n", kinds: ["impact"], title: "contact force", axis: "contact force F [N]", f: (v) => v },
];

const runLabel = (r) => `run ${r.id}: ${r.kind === "motion" ? r.controller : `${r.link_mode}, ${r.covering}, ${r.impact_speed_m_s} m/s`}`;

/** Overlay up to MAX_OVERLAID runs' channels, each trace on the shared time axis t [s]. */
export async function overlays(c, runs) {
  const shown = runs.filter((r) => r.n_samples > 0).slice(0, MAX_OVERLAID);
  const series = new Map(await Promise.all(shown.map(async (r) => {
    const want = TRACES.filter((t) => t.kinds.includes(r.kind) && r.channels.includes(t.channel)).map((t) => t.channel);
    const decimate = Math.max(1, Math.ceil(r.n_samples / 3000));
    return [r.id, await api(`/runs/${r.id}/series?channels=${want.join(",")}&decimate=${decimate}`)];
  })));
  for (const tr of TRACES) {
    const these = shown.filter((r) => series.get(r.id).channels[tr.channel]);
    if (!these.length) continue;
    const tables = these.map((r) => { const s = series.get(r.id); return [s.t_s, s.channels[tr.channel].map(tr.f)]; });
    const data = tables.length === 1 ? tables[0] : uPlot.join(tables);
    plot(c, tr.name, `${tr.title} of ${these.length} run${these.length > 1 ? "s" : ""}`, {
      x: { label: "time t [s]" }, data, sync: "cmp", runIds: these.map((r) => r.id),
      ys: [{ label: tr.axis, series: these.map((r, i) => ({ label: runLabel(r), stroke: COLORS[i % 10] })) }],
    });
  }
  return shown.length;
}

const mean = (xs) => xs.reduce((a, b) => a + b, 0) / xs.length;
const groupKey = (r, by) => by.map((b) => r[b] ?? "–").join(", ");

/** `y` (a metric) against `x` (a parameter) over `runs`, one series per combination of the
    `by` parameters; values of runs at the same x are averaged. Returns false if nothing to draw. */
export function metricPlot(c, name, runs, { y, x, by = [], title, log = false }) {
  const have = runs.filter((r) => r[y] !== null && r[y] !== undefined && r[x] !== null && r[x] !== undefined &&
    (!log || r[y] > 0));
  if (!have.length) return false;
  const xf = field(x) || { type: "number" };
  const groups = [...new Set(have.map((r) => groupKey(r, by)))].sort();
  const categorical = xf.type === "enum" || xf.type === "string";
  const xs = categorical ? (xf.values || []).filter((v) => have.some((r) => r[x] === v))
    : [...new Set(have.map((r) => r[x]))].sort((a, b) => a - b);
  const others = categorical ? [...new Set(have.map((r) => r[x]))].filter((v) => !xs.includes(v)) : [];
  const cats = [...xs, ...others];
  const column = (g) => cats.map((v) => {
    const hit = have.filter((r) => r[x] === v && groupKey(r, by) === g).map((r) => r[y]);
    return hit.length ? mean(hit) : null;
  });
  const bars = categorical && groups.length === 1;
  const count = (v, g) => have.filter((r) => r[x] === v && groupKey(r, by) === g).length;
  const averaged = cats.some((v) => groups.some((g) => count(v, g) > 1));
  const yLabel = label(y);
  plot(c, name, `${title || `${field(y)?.label || y} against ${field(x)?.label || x}`}${averaged ? " (mean of runs at the same value)" : ""}`, {
    x: categorical ? { label: label(x), categories: cats } : { label: label(x) },
    data: [categorical ? cats.map((_v, i) => i) : cats, ...groups.map(column)], sync: `${name}-own`,
    runIds: have.map((r) => r.id),
    ys: [{ label: yLabel, fromZero: bars || (categorical && !log), log: log && !bars, series: groups.map((g, i) => ({
      label: by.length ? `${g}: ${yLabel}` : yLabel, stroke: COLORS[i % COLORS.length], bars,
      points: { show: true, size: 8 }, ...(categorical && !bars ? { paths: () => null } : {}) })) }],
  });
  return true;
}
