/* DOM helpers: build nodes in code (no HTML strings), find them, and format numbers. */

/** `h("td", {class: "num", onclick: f}, "text", child)`: an element with attributes, event
    handlers (on…), properties (`.name` keys, e.g. `{".value": 3}`) and children. */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === null || value === undefined || value === false) continue;
    if (key.startsWith("on") && typeof value === "function") el.addEventListener(key.slice(2), value);
    else if (key.startsWith(".")) el[key.slice(1)] = value;
    else if (key === "dataset") Object.assign(el.dataset, value);
    else el.setAttribute(key, value === true ? "" : String(value));
  }
  append(el, children);
  return el;
}

function append(el, children) {
  for (const c of children.flat(Infinity)) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : String(c));
  }
}

export const $ = (sel, root = document) => root.querySelector(sel);
export const $$ = (sel, root = document) => [...root.querySelectorAll(sel)];
export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/** Replace an element's children. */
export function fill(el, ...children) {
  el.replaceChildren();
  append(el, children);
  return el;
}

/** A number to `digits` significant digits, "–" for null. */
export function fmt(v, digits = 4) {
  if (v === null || v === undefined || Number.isNaN(Number(v))) return "–";
  const x = Number(v);
  if (Number.isInteger(x) && Math.abs(x) < 1e6) return String(x);
  return String(Number(x.toPrecision(digits)));
}

/** A pressure [Pa] as kPa with sane digits: 78.3 kPa, 0.42 kPa, 0 kPa (no 7.74e-8). */
export function kPa(pa) {
  if (pa === null || pa === undefined) return "–";
  const k = pa / 1000;
  if (Math.abs(k) < 0.005) return "0";
  return Math.abs(k) >= 10 ? k.toFixed(1) : k.toFixed(2);
}
