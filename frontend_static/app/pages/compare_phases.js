/* Compare's impacts by contact phase, as the paper's Figs. 15–18 read: for each covering
   (rigid, foam) the contact force and the head acceleration over time [ms] from the first
   contact, CSL against VSL, each run's contact phases shaded; the peak force of each phase
   (first and second contact) as bars with their values; and a table of the phases. */

import { fill, fmt, h } from "../dom.js";
import { plot, uPlot } from "../plots.js";
import { groupStyle, IMPACT_GROUPS, impactGroup, spansDecades, WHOLE_IMPACTS } from "./compare_plots.js";

const G = 9.8; // m/s², as the paper (vsl.safety.G_PAPER)
const PHASES = ["first contact", "second contact"];
const QUANTITIES = [
  { key: "force", channel: "contact_force_n", axis: "contact force F [N]", f: (v) => v },
  { key: "accel", channel: "head_accel_m_s2", axis: "head acceleration |a| [g]", f: (v) => Math.abs(v) / G },
];

/** The phases (start, end) [s] of an impact run, on its series' clock (0: the first contact). */
const phasesOf = (r) => ((r.metrics_extra || {}).phases_s || []).slice(0, PHASES.length);

/** The largest value of `ys` at times `t` within [a, b]; null if no sample falls there. */
function peakWithin(t, ys, [a, b]) {
  let m = null;
  for (let i = 0; i < t.length; i++) if (t[i] >= a - 1e-12 && t[i] <= b + 1e-12 && (m === null || ys[i] > m)) m = ys[i];
  return m;
}

/** Per run: its group, phases, and the peak force and acceleration of each phase. */
export function phaseTable(runs, series) {
  return runs.map((r) => {
    const s = series.get(r.id);
    const phases = phasesOf(r);
    const peaks = (q) => phases.map((p) => (s && s.channels[q.channel]
      ? peakWithin(s.t_s, s.channels[q.channel].map(q.f), p) : null));
    return { run: r, group: impactGroup(r), phases, force: peaks(QUANTITIES[0]), accel: peaks(QUANTITIES[1]) };
  });
}

const mean = (xs) => (xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : null);

function shadePhases(rows) {
  return { draw: [(u) => {
    u.ctx.save();
    for (const row of rows) {
      u.ctx.fillStyle = `${groupStyle(row.group, []).stroke}0c`; // faint: the runs of a group overlap
      for (const [a, b] of row.phases) {
        const x1 = u.valToPos(a * 1000, "x", true), x2 = u.valToPos(b * 1000, "x", true);
        u.ctx.fillRect(x1, u.bbox.top, Math.max(1, x2 - x1), u.bbox.height);
      }
    }
    u.ctx.restore();
  }] };
}

function historyPlots(c, rows, series) {
  for (const covering of ["rigid", "foam"]) {
    const these = rows.filter((row) => row.run.covering === covering && series.get(row.run.id));
    if (!these.length) continue;
    const end = Math.max(...these.flatMap((row) => row.phases.map((p) => p[1])), 0.01) + 0.01;
    for (const q of QUANTITIES) {
      const tables = these.map((row) => {
        const s = series.get(row.run.id);
        const keep = s.t_s.map((t) => t >= -0.002 && t <= end);
        const ys = s.channels[q.channel].filter((_v, i) => keep[i]).map(q.f);
        return [s.t_s.filter((_t, i) => keep[i]).map((t) => t * 1000), ys];
      });
      /* a log force axis when the phases' peaks span decades (a second contact a tenth of the
         first); samples at or below a twentieth of the smallest peak are left out (log has no 0) */
      const peaks = these.flatMap((row) => row[q.key]).filter((v) => v !== null);
      const log = q.key === "force" && spansDecades(peaks);
      const floor = log ? Math.min(...peaks) * 0.05 : -Infinity;
      const shown = log ? tables.map(([t, ys]) => [t, ys.map((v) => (v > floor ? v : null))]) : tables;
      const data = shown.length === 1 ? shown[0] : uPlot.join(shown);
      const modes = [...new Set(these.map((row) => row.run.link_mode))].sort().join(" and ");
      plot(c, `cmp-phase-${covering}-${q.key}`, `${covering} covering: ${q.key === "force" ? "contact force" : "head acceleration"}, ${modes} (contact phases shaded)${log ? ", log axis" : ""}`, {
        x: { label: "time from the first contact t [ms]" }, data, sync: `cmp-phase-${covering}`, hooks: shadePhases(these),
        runIds: these.map((row) => row.run.id),
        ys: [{ label: q.axis, log, series: these.map((row) => ({ label: `run ${row.run.id}: ${row.group}, ${row.run.impact_speed_m_s} m/s`,
          stroke: groupStyle(row.group, []).stroke, spanGaps: false, dash: row.run.link_mode === "CSL" ? [6, 3] : undefined })) }],
      });
    }
  }
}

function peakBars(c, rows) {
  const groups = IMPACT_GROUPS.filter((g) => rows.some((row) => row.group === g));
  const known = (row, k) => row.force[k] !== null && row.force[k] !== undefined;
  const values = PHASES.map((_p, k) => groups.map((g) => mean(rows.filter((row) => row.group === g && known(row, k))
    .map((row) => row.force[k]))));
  const shown = PHASES.filter((_p, k) => values[k].some((v) => v !== null));
  const log = spansDecades(values.flat());
  plot(c, "cmp-phase-peaks", `peak contact force of each contact phase${log ? " (log axis)" : ""}${rows.length > groups.length ? " (mean of the group's runs)" : ""}`, {
    x: { label: "link mode, covering", categories: groups }, data: [groups.map((_g, i) => i), ...values.slice(0, shown.length)],
    sync: "cmp-phase-peaks-own", runIds: rows.map((row) => row.run.id),
    ys: [{ label: "peak contact force F [N]", log, fromZero: !log, series: shown.map((p, k) => ({ label: p, bars: true, stroke: ["#1f77b4", "#ff7f0e"][k] })) }],
  });
}

function table(rows) {
  const ms = (s) => fmt(s * 1000, 3);
  return h("table", { class: "phase-table" }, h("tr", {}, ["run", "link mode, covering", "impact speed [m/s]", "phase", "from [ms]", "to [ms]",
    "peak force [N]", "peak head acceleration [g]", "HIC15 of the phase"].map((t) => h("th", {}, t))),
  rows.flatMap((row) => (row.phases.length ? row.phases : [null]).map((p, k) => h("tr", { dataset: { id: row.run.id, phase: k + 1 } },
    h("td", {}, h("a", { href: `#/run/${row.run.id}` }, String(row.run.id))), h("td", {}, row.group), h("td", {}, fmt(row.run.impact_speed_m_s, 3)),
    h("td", {}, p ? PHASES[k] || `contact ${k + 1}` : "no contact"), h("td", {}, p ? ms(p[0]) : "–"), h("td", {}, p ? ms(p[1]) : "–"),
    h("td", {}, p && row.force[k] !== null ? fmt(row.force[k]) : "–"), h("td", {}, p && row.accel[k] !== null ? fmt(row.accel[k]) : "–"),
    h("td", {}, k === 0 && p ? fmt(row.run.hic15_first_phase) : "–")))));
}

/** The per-phase view of the impacts among the fetched runs (none: nothing drawn). */
export function phaseView(c, { shown, series, decimated }) {
  const impacts = shown.filter((r) => r.kind === "impact");
  fill(c);
  if (!impacts.length) return false;
  const rows = phaseTable(impacts, series);
  c.append(h("p", { class: "hint" }, "Each contact phase (the force above zero) of each impact, from its first contact (t = 0). ",
    "CSL dashed, VSL solid; one colour per link mode and covering.",
  decimated ? ` With more than ${WHOLE_IMPACTS} impacts each is drawn from ≈ 1000 of its samples: a phase's peak may be a little low.` : ""));
  historyPlots(c, rows, series);
  peakBars(c, rows);
  c.append(h("div", { class: "table-wrap" }, table(rows)));
  window.vsl.phases = rows.map((row) => ({ id: row.run.id, group: row.group, phases: row.phases, force: row.force,
    accel: row.accel }));
  return true;
}
