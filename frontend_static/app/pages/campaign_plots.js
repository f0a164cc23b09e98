/* A campaign's figures: the Pareto front (objective against objective, the trials that break a
   constraint or were refused greyed, the front joined), the best-so-far curve (uPlot), and the
   parameters in parallel coordinates (SVG, one line per trial, coloured by the first
   objective). Each figure keeps what it draws in window.vsl.campaignPlots[name], for tests. */

import { h } from "../dom.js";
import { plot } from "../plots.js";

const SVG = "http://www.w3.org/2000/svg";
const W = 520, H = 300, PAD = { l: 62, r: 16, t: 14, b: 42 };

function s(tag, attrs = {}, ...children) {
  const el = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, String(v));
  for (const c of children) el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return el;
}

function scale(values, lo, hi) {
  let min = Math.min(...values), max = Math.max(...values);
  if (!Number.isFinite(min)) { min = 0; max = 1; }
  if (min === max) { min -= Math.abs(min) * 0.1 || 1; max += Math.abs(max) * 0.1 || 1; }
  const pad = (max - min) * 0.05;
  return (v) => lo + ((v - (min - pad)) / (max - min + 2 * pad)) * (hi - lo);
}

const fmtTick = (v) => (Math.abs(v) >= 1e4 || (Math.abs(v) < 1e-2 && v !== 0) ? v.toExponential(1) : +v.toPrecision(3));

function axes(svg, xs, ys, xLabel, yLabel, sx, sy) {
  const [x0, x1, y0, y1] = [PAD.l, W - PAD.r, H - PAD.b, PAD.t];
  svg.append(s("line", { x1: x0, y1: y0, x2: x1, y2: y0, class: "axis" }), s("line", { x1: x0, y1: y0, x2: x0, y2: y1, class: "axis" }));
  const ticks = (vals) => { const lo = Math.min(...vals), hi = Math.max(...vals); return [lo, (lo + hi) / 2, hi]; };
  for (const v of xs.length ? ticks(xs) : []) svg.append(s("text", { x: sx(v), y: y0 + 16, "text-anchor": "middle", class: "tick" }, fmtTick(v)));
  for (const v of ys.length ? ticks(ys) : []) svg.append(s("text", { x: x0 - 6, y: sy(v) + 4, "text-anchor": "end", class: "tick" }, fmtTick(v)));
  svg.append(s("text", { x: (x0 + x1) / 2, y: H - 6, "text-anchor": "middle", class: "label" }, xLabel),
    s("text", { x: 14, y: (y0 + y1) / 2, transform: `rotate(-90 14 ${(y0 + y1) / 2})`, "text-anchor": "middle", class: "label" }, yLabel));
}

const label = (o) => `${o.metric}${o.of === "paired" ? " (paired impact)" : ""} — ${o.direction}`;

/** Objective 0 against objective 1 (with one objective: against the trial number). */
export function pareto(container, view) {
  const objectives = view.spec.objectives;
  const two = objectives.length > 1;
  const done = view.trials.filter((t) => t.values);
  const pts = done.map((t) => ({ number: t.number, x: two ? t.values[0] : t.number, y: two ? t.values[1] : t.values[0],
    feasible: t.feasible, best: view.best.includes(t.number) }));
  const sx = scale(pts.map((p) => p.x), PAD.l, W - PAD.r), sy = scale(pts.map((p) => p.y), H - PAD.b, PAD.t);
  const svg = s("svg", { viewBox: `0 0 ${W} ${H}`, class: "campaign-svg", "data-plot": "pareto" });
  axes(svg, pts.map((p) => p.x), pts.map((p) => p.y), two ? label(objectives[0]) : "trial", label(objectives[two ? 1 : 0]), sx, sy);
  const front = pts.filter((p) => p.best).sort((a, b) => a.x - b.x);
  if (two && front.length > 1) svg.append(s("polyline", { class: "front", points: front.map((p) => `${sx(p.x)},${sy(p.y)}`).join(" ") }));
  for (const p of pts) {
    const cls = p.best ? "pt best" : p.feasible ? "pt" : "pt violator";
    const dot = s("circle", { cx: sx(p.x), cy: sy(p.y), r: p.best ? 5 : 4, class: cls, "data-trial": p.number },
      s("title", {}, `trial ${p.number}${p.feasible ? "" : " (breaks a constraint)"}`));
    dot.addEventListener("click", () => { location.hash = `#/campaign/${view.id}?trial=${p.number}`; });
    svg.append(dot);
  }
  window.vsl.campaignPlots.pareto = { points: pts };
  container.append(h("figure", { class: "campaign-figure" }, h("figcaption", {}, two ? "Pareto front (grey: breaks a constraint)" : "Trials (grey: breaks a constraint)"), svg));
}

/** The best feasible value of the first objective after each trial. */
export function bestSoFar(container, view) {
  const o = view.spec.objectives[0];
  const sign = o.direction === "minimize" ? 1 : -1;
  const xs = [], ys = [];
  let best = null;
  for (const t of view.trials) {
    if (t.feasible && (best === null || sign * t.values[0] < sign * best)) best = t.values[0];
    xs.push(t.number);
    ys.push(best);
  }
  window.vsl.campaignPlots.best = { x: xs, y: ys };
  if (!xs.length) return;
  plot(container, "campaign-best", `Best so far: ${o.metric}`, {
    x: { label: "trial" }, ys: [{ label: o.metric, series: [{ label: `best feasible ${o.metric}` }] }],
    data: [xs, ys], sync: "campaign", height: 220,
  });
}

/** One vertical axis per parameter, one line per trial (grey: refused or breaks a constraint). */
export function parallel(container, view) {
  const dims = view.spec.space;
  const trials = view.trials;
  const step = (W - PAD.l - PAD.r) / Math.max(1, dims.length - 1);
  const xAt = (i) => (dims.length === 1 ? W / 2 : PAD.l + i * step);
  const ys = dims.map((d) => {
    if (d.type === "categorical") {
      const n = d.choices.length;
      return (v) => H - PAD.b - (d.choices.indexOf(v) / Math.max(1, n - 1)) * (H - PAD.b - PAD.t);
    }
    const log = d.log ? Math.log : (v) => v;
    return (v) => H - PAD.b - ((log(v) - log(d.low)) / (log(d.high) - log(d.low))) * (H - PAD.b - PAD.t);
  });
  const svg = s("svg", { viewBox: `0 0 ${W} ${H}`, class: "campaign-svg", "data-plot": "parallel" });
  const values = trials.filter((t) => t.feasible).map((t) => t.values[0]);
  const lo = Math.min(...values), hi = Math.max(...values);
  const color = (t) => {
    if (!t.feasible) return null;
    const f = hi > lo ? (t.values[0] - lo) / (hi - lo) : 0.5;
    const good = view.spec.objectives[0].direction === "minimize" ? 1 - f : f;
    return `hsl(${Math.round(240 - 200 * good)}, 70%, 45%)`;
  };
  const lines = [];
  for (const t of trials) {
    const pts = dims.map((d, i) => `${xAt(i)},${ys[i](t.params[d.field])}`);
    const stroke = color(t);
    const el = dims.length === 1
      ? s("circle", { cx: xAt(0), cy: ys[0](t.params[dims[0].field]), r: 4, class: stroke ? "pc dot" : "pc dot violator", style: `fill: ${stroke || "#bbb"}` })
      : s("polyline", { points: pts.join(" "), class: stroke ? "pc" : "pc violator", stroke: stroke || "#bbb" });
    el.append(s("title", {}, `trial ${t.number}: ${dims.map((d) => `${d.field} = ${t.params[d.field]}`).join(", ")}`));
    svg.append(el);
    lines.push({ number: t.number, feasible: t.feasible });
  }
  dims.forEach((d, i) => {
    svg.append(s("line", { x1: xAt(i), y1: PAD.t, x2: xAt(i), y2: H - PAD.b, class: "axis" }),
      s("text", { x: xAt(i), y: H - PAD.b + 16, "text-anchor": "middle", class: "label" }, d.field),
      s("text", { x: xAt(i) + 4, y: PAD.t + 8, class: "tick" }, d.type === "categorical" ? d.choices.at(-1) : fmtTick(d.high)),
      s("text", { x: xAt(i) + 4, y: H - PAD.b - 2, class: "tick" }, d.type === "categorical" ? d.choices[0] : fmtTick(d.low)));
  });
  window.vsl.campaignPlots.parallel = { lines, dims: dims.map((d) => d.field) };
  container.append(h("figure", { class: "campaign-figure" }, h("figcaption", {}, "Parameters (colour: first objective, grey: infeasible)"), svg));
}
