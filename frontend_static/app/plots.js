/* uPlot charts with a label (quantity [unit]) on every axis, optional second y axes, categorical
   bars, a shared cursor, and PNG downloads that carry the title, the legend and the run ids.
   Each chart is kept in window.vsl.plots[name] (its .data is what it draws), for tests. */

import uPlot from "/vendor/uplot/uPlot.esm.js";
import { h } from "./dom.js";

/** Every y axis's width [CSS px]: the same on every chart, so that stacked charts line up. */
export const AXIS_SIZE = 60;

export const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
  "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"];

function yScale(axis) {
  if (axis.log) return { distr: 3, log: 10 };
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

function seriesOptions(s, scale, i) {
  const color = s.stroke || COLORS[i % COLORS.length];
  const out = { spanGaps: true, ...s, scale, stroke: color };
  if (s.bars) {
    delete out.bars;
    Object.assign(out, { paths: uPlot.paths.bars({ size: [0.6, 80] }), fill: `${color}55`, points: { show: false } });
  }
  return out;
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
  ys.forEach((axis, k) => {
    const scale = axis.scale || (k === 0 ? "y" : `y${k}`);
    scales[scale] = yScale(axis);
    const color = ys.length > 1 ? { stroke: axis.series[0].stroke } : {};
    axes.push({ scale, label: axis.label, side: k === 0 ? 3 : 1, grid: { show: k === 0 }, size: AXIS_SIZE, ...color });
    for (const s of axis.series) series.push(seriesOptions(s, scale, series.length - 1));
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
  const u = new uPlot({
    title, width: Math.max(320, Math.min(900, (container.clientWidth || 900) - 10)), height,
    cursor: { sync: { key: sync } }, scales, axes, series,
    hooks: { ...hooks, setCursor: [...(hooks.setCursor || []), remember] },
  }, data, div);
  u.vslMeta = { name, title, runIds, legend: series.slice(1).map((s) => ({ label: s.label, color: s.stroke })) };
  div.append(h("button", { class: "png", onclick: () => downloadPng(u) }, "PNG"));
  window.vsl.plots[name] = u;
  return u;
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
    g.fillRect(x0, y0 + 4 * scale, 18 * scale, 4 * scale);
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
