/* uPlot charts with a label (quantity [unit]) on every axis, optional second y axes, categorical
   bars (with their values written on them), log axes with readable ticks, marker shapes per
   series (shown in the legend too), a shared cursor, and PNG downloads that carry the title, the
   legend and the run ids. A chart is tall enough for its longest y label. Each chart is kept in
   window.vsl.plots[name] (its .data is what it draws), for tests. */

import uPlot from "/vendor/uplot/uPlot.esm.js";
import { h } from "./dom.js";

/** Every y axis's width [CSS px]: the same on every chart, so that stacked charts line up. */
export const AXIS_SIZE = 60;

export const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
  "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"];

/** Marker shapes, in the order groups get them, and the glyph the legend shows for each. */
export const MARKERS = ["circle", "square", "triangle", "diamond", "down", "cross"];
export const GLYPHS = { circle: "●", square: "■", triangle: "▲", diamond: "◆", down: "▼", cross: "✚" };

function polygon(p, x, y, r, corners) {
  corners.forEach(([dx, dy], i) => (i ? p.lineTo(x + dx * r, y + dy * r) : p.moveTo(x + dx * r, y + dy * r)));
  p.closePath();
}

const SHAPES = {
  circle: (p, x, y, r) => { p.moveTo(x + r, y); p.arc(x, y, r, 0, 2 * Math.PI); },
  square: (p, x, y, r) => p.rect(x - 0.85 * r, y - 0.85 * r, 1.7 * r, 1.7 * r),
  triangle: (p, x, y, r) => polygon(p, x, y, r, [[0, -1.15], [1, 0.75], [-1, 0.75]]),
  down: (p, x, y, r) => polygon(p, x, y, r, [[0, 1.15], [1, -0.75], [-1, -0.75]]),
  diamond: (p, x, y, r) => polygon(p, x, y, r, [[0, -1.2], [1, 0], [0, 1.2], [-1, 0]]),
  cross: (p, x, y, r) => { const w = r / 3; p.rect(x - r, y - w, 2 * r, 2 * w); p.rect(x - w, y - r, 2 * w, 2 * r); },
};

/** uPlot's points path builder for a marker `shape` (uPlot itself draws circles only). */
function markerPaths(shape) {
  return (u, si, i0, i1) => {
    const s = u.series[si], xs = u.data[0], ys = u.data[si];
    const r = (s.points.size / 2) * uPlot.pxRatio;
    const p = new Path2D();
    for (let i = i0; i <= i1; i++) {
      if (ys[i] === null || ys[i] === undefined || xs[i] === null) continue;
      SHAPES[shape](p, u.valToPos(xs[i], "x", true), u.valToPos(ys[i], s.scale, true), r);
    }
    return { stroke: p, fill: p, clip: null, flags: 3 };
  };
}

/** uPlot's paths builder for bars of a categorical x (0, 1, …), moved by `shift` categories and
    `width` categories wide, standing on the bottom of the y scale (0, or a log axis's floor). */
function barPaths(shift, width) {
  return (u, si, i0, i1) => {
    const s = u.series[si], xs = u.data[0], ys = u.data[si];
    const unit = Math.abs(u.valToPos(1, "x", true) - u.valToPos(0, "x", true)) * width;
    const base = u.valToPos(u.scales[s.scale].min, s.scale, true);
    const p = new Path2D();
    for (let i = i0; i <= i1; i++) {
      if (ys[i] === null || ys[i] === undefined) continue;
      const x = u.valToPos(xs[i] + shift, "x", true), y = u.valToPos(ys[i], s.scale, true);
      p.rect(x - unit / 2, y, unit, base - y);
    }
    return { stroke: p, fill: p, clip: null, flags: 3 };
  };
}

/** A log axis's tick label: 1e-4 → "1e-4", 0.02 → "0.02", 3000 → "3000". uPlot's default
    keeps three decimals, so every tick below 0.0005 read "0". */
export function logTick(v) {
  if (v === null || v === undefined) return "";
  const a = Math.abs(v);
  if (a === 0) return "0";
  if (a >= 1e-3 && a < 1e5) return String(Number(v.toPrecision(3)));
  return Number(v.toPrecision(2)).toExponential().replace("e+", "e");
}

/** A value written on a bar: three significant digits. */
export const barValue = (v) => logTick(v);

function yScale(axis) {
  if (axis.log) { /* whole decades, so that the ends are labelled and a bar's floor is a decade down */
    const decade = (v, round) => 10 ** round(Math.log10(v));
    return { distr: 3, log: 10, range: (_u, min, max) => [decade(min, Math.floor), decade(max, Math.ceil)] };
  }
  if (!axis.fromZero) return {};
  return { range: (_u, _min, max) => [0, max > 0 ? max * 1.1 : 1] };
}

function xOptions(x) {
  if (!x.categories) return { scale: { time: false }, axis: {} };
  const n = x.categories.length;
  return {
    scale: { time: false, range: () => [-0.5, n - 0.5] },
    axis: { splits: () => x.categories.map((_c, i) => i), values: (_u, splits) => splits.map((i) => x.categories[i] ?? "") },
  };
}

function seriesOptions(s, scale, i, nBars) {
  const color = s.stroke || COLORS[i % COLORS.length];
  const out = { spanGaps: true, ...s, scale, stroke: color };
  delete out.marker;
  if (s.marker) {
    out.vslMarker = s.marker;
    out.points = { show: true, size: 10, width: 1, fill: color, stroke: "#fff", ...(s.points || {}), paths: markerPaths(s.marker) };
  }
  if (s.bars) {
    /* several bar series stand side by side in each category (grouped bars) */
    const width = 0.7 / nBars, shift = ((s.barIndex || 0) - (nBars - 1) / 2) * width;
    delete out.bars;
    Object.assign(out, { paths: barPaths(shift, nBars > 1 ? width * 0.9 : 0.6), fill: `${color}55`, points: { show: false },
      vslBarShift: shift });
  }
  return out;
}

/** Write each bar's value above it (or inside it, near its top, if it reaches the top). */
function barLabels(u) {
  const labels = [];
  const g = u.ctx;
  g.save();
  g.font = `${11 * uPlot.pxRatio}px sans-serif`;
  g.textAlign = "center";
  g.fillStyle = "#111";
  u.series.forEach((s, si) => {
    if (si === 0 || !s.vslBars || s.show === false) return;
    u.data[si].forEach((v, i) => {
      if (v === null || v === undefined) return;
      const x = u.valToPos(u.data[0][i] + (s.vslBarShift || 0), "x", true);
      const y = u.valToPos(v, s.scale, true);
      const text = barValue(v);
      g.fillText(text, x, Math.max(u.bbox.top + 12 * uPlot.pxRatio, y - 4 * uPlot.pxRatio));
      labels.push({ series: si, index: i, text });
    });
  });
  g.restore();
  u.vslMeta.barLabels = labels;
}

/** Make the chart taller if a y label is longer than the plotting area it runs along (it was
    cut: "tip deflection RMS ψ [mm"), measured in the font uPlot draws it in. */
function fitLabels(u) {
  const g = document.createElement("canvas").getContext("2d");
  let need = 0;
  for (const a of u.axes) {
    if (!a.label || (a.side !== 1 && a.side !== 3)) continue;
    g.font = Array.isArray(a.labelFont) ? a.labelFont[0] : a.labelFont;
    need = Math.max(need, g.measureText(a.label).width / uPlot.pxRatio + 12);
  }
  const have = u.bbox.height / uPlot.pxRatio;
  if (need > have) u.setSize({ width: u.width, height: Math.ceil(u.height + need - have) });
}

/** Draw a chart titled `title` into `container`: x = {label, categories?}, ys = [{label, scale?, fromZero?, log?,
    series: [{label, stroke?, dash?, bars?, points?}]}] (the 2nd axis goes on the right),
    data = [xs, ...one array per series in order]; alignRight: leave a right axis's width
    free on a chart with one y axis, to line up with charts that have two. */
export function plot(container, name, title, { x, ys, data, hooks = {}, sync = "run", runIds = [], height = 230, alignRight = false }) {
  const div = h("div", { class: "plot", dataset: { plot: name } });
  container.append(div);
  const xo = xOptions(x);
  const scales = { x: xo.scale };
  const axes = [{ label: x.label, ...xo.axis }];
  const series = [{ label: x.label }];
  const nBars = ys.reduce((n, a) => n + a.series.filter((s) => s.bars).length, 0);
  let barIndex = 0;
  ys.forEach((axis, k) => {
    const scale = axis.scale || (k === 0 ? "y" : `y${k}`);
    scales[scale] = yScale(axis);
    const color = ys.length > 1 ? { stroke: axis.series[0].stroke } : {};
    const ticks = axis.log ? { values: (_u, splits) => splits.map(logTick) } : {};
    axes.push({ scale, label: axis.label, side: k === 0 ? 3 : 1, grid: { show: k === 0 }, size: AXIS_SIZE,
      ...color, ...ticks });
    for (const s of axis.series) {
      const o = seriesOptions({ ...s, barIndex: s.bars ? barIndex : 0 }, scale, series.length - 1, nBars);
      if (s.bars) { o.vslBars = true; barIndex += 1; }
      series.push(o);
    }
  });
  /* a blank right axis as wide as a real one, so that this chart's plotting area lines up
     with charts of the same group (sync) that have a second y axis */
  if (alignRight && ys.length === 1) {
    axes.push({ scale: axes[1].scale, side: 1, size: AXIS_SIZE, grid: { show: false }, ticks: { show: false },
      values: () => [], label: "" });
  }
  /* the cursor's last x stays known after the mouse leaves (e.g. to press "Open in 3D") */
  const remember = (v) => {
    if (v.cursor.idx !== null && v.cursor.idx !== undefined) window.vsl.cursorX = v.data[0][v.cursor.idx];
  };
  const draw = nBars ? [...(hooks.draw || []), barLabels] : hooks.draw;
  const legend = series.slice(1).map((s) => ({ label: s.label, color: s.stroke, marker: s.vslMarker }));
  const meta = { name, title, runIds, legend };
  const u = new uPlot({
    title, width: Math.max(320, Math.min(900, (container.clientWidth || 900) - 10)), height,
    cursor: { sync: { key: sync } }, scales, axes, series,
    hooks: { ...hooks, ...(draw ? { draw } : {}), setCursor: [...(hooks.setCursor || []), remember],
      init: [...(hooks.init || []), (v) => { v.vslMeta = meta; }], ready: [...(hooks.ready || []), fitLabels] },
  }, data, div);
  u.vslMeta = meta;
  legendGlyphs(u);
  div.append(h("button", { class: "png", onclick: () => downloadPng(u) }, "PNG"));
  window.vsl.plots[name] = u;
  return u;
}

/** The legend's marker of a series with a marker shape shows that shape, in its colour. */
function legendGlyphs(u) {
  u.root.querySelectorAll(".u-legend .u-series").forEach((row, i) => {
    const s = u.series[i];
    const el = row.querySelector(".u-marker");
    if (!s || !s.vslMarker || !el) return;
    Object.assign(el.style, { border: "none", background: "none", color: s.stroke, width: "auto", height: "auto",
      fontSize: "16px", lineHeight: "1", verticalAlign: "middle" });
    el.textContent = GLYPHS[s.vslMarker];
    el.dataset.marker = s.vslMarker;
  });
}

/** The chart as a PNG with its title above, its legend and the run ids below. */
export function composePng(u) {
  const { title, runIds } = u.vslMeta;
  const src = u.ctx.canvas;
  const legend = u.vslMeta.legend.filter((_s, i) => u.series[i + 1].show !== false);
  const rows = Math.ceil(legend.length / 3);
  const scale = src.width / u.width;
  const W = src.width, top = 34 * scale, bottom = (22 * rows + 30) * scale;
  const c = document.createElement("canvas");
  c.width = W; c.height = src.height + top + bottom;
  const g = c.getContext("2d");
  g.fillStyle = "#fff"; g.fillRect(0, 0, c.width, c.height);
  g.fillStyle = "#111"; g.font = `bold ${16 * scale}px sans-serif`;
  g.fillText(title, 10 * scale, 22 * scale);
  g.drawImage(src, 0, top);
  g.font = `${13 * scale}px sans-serif`;
  legend.forEach((s, i) => {
    const x0 = (10 + (i % 3) * 290) * scale, y0 = top + src.height + (8 + 22 * Math.floor(i / 3)) * scale;
    g.fillStyle = s.color;
    if (s.marker) { const p = new Path2D(); SHAPES[s.marker](p, x0 + 9 * scale, y0 + 6 * scale, 6 * scale); g.fill(p); }
    else g.fillRect(x0, y0 + 4 * scale, 18 * scale, 4 * scale);
    g.fillStyle = "#111"; g.fillText(s.label, x0 + 24 * scale, y0 + 11 * scale);
  });
  g.fillStyle = "#444";
  const ids = runIds.length ? `run${runIds.length > 1 ? "s" : ""} ${runIds.join(", ")}` : "";
  g.fillText(`VSL Lab · ${ids}`, 10 * scale, c.height - 10 * scale);
  return { canvas: c, legend: legend.map((s) => s.label), runIds, title };
}

function downloadPng(u) {
  const { canvas, runIds } = composePng(u);
  const prefix = runIds.length === 1 ? `run-${runIds[0]}` : `runs-${runIds.slice(0, 5).join("-")}`;
  h("a", { download: `${prefix}-${u.vslMeta.name}.png`, href: canvas.toDataURL("image/png") }).click();
}

/** Shade [t1, t2] on a chart's x scale (e.g. the HIC window). */
export function shade(t1, t2, color = "rgba(255, 80, 0, 0.15)") {
  return { draw: [(u) => {
    const x1 = u.valToPos(t1, "x", true), x2 = u.valToPos(t2, "x", true);
    u.ctx.save(); u.ctx.fillStyle = color;
    u.ctx.fillRect(x1, u.bbox.top, x2 - x1, u.bbox.height); u.ctx.restore();
  }] };
}

export { uPlot };
