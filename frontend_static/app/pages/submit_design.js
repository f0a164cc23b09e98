/* The sweep designer: several factors of one experiment, each a range, a list or (for random
   and Latin hypercube sampling) bounds; before anything is queued, the server's dry run
   (POST /sweeps/preview) shows the item count, the total planned duration and each cell's
   interlock verdict; a design with a refused cell cannot be submitted. */

import { post, reason } from "../api.js";
import { $, $$, fill, fmt, h } from "../dom.js";
import { field, label } from "../registry.js";
import { followBatch } from "./submit_batch.js";
import { followItems } from "./submit_follow.js";

const DEFAULTS = {
  impact: [{ field: "impact_speed_m_s", mode: "range", start: 0.2, stop: 0.4, step: 0.2, low: 0.1, high: 0.5 },
    { field: "force_threshold_n", mode: "list", values: "2, 5", low: 2, high: 10 }],
  motion: [{ field: "k_max_n_per_m", mode: "list", values: "300, 3900", low: 300, high: 3900 },
    { field: "v_max_rad_s", mode: "list", values: "0.5, 1", low: 0.3, high: 1 }],
  excitation: [{ field: "v_max_rad_s", mode: "list", values: "0.5, 1", low: 0.3, high: 1 }],
};
const design = { fields: {}, factors: [], readForm: null, asked: 0, preview: null, timer: null };
const form = () => $("#form-design");

/** "2 min 5 s", "12.3 s": a planned duration for a person. */
export function duration(s) {
  if (!Number.isFinite(s)) return "∞";
  if (s < 120) return `${fmt(s, 3)} s`;
  const m = Math.floor(s / 60);
  return m < 120 ? `${m} min ${Math.round(s - 60 * m)} s` : `${fmt(s / 3600, 3)} h`;
}

const number = (v) => (v === "" || v === null || v === undefined ? null : Number(v));

/** The design as POST /sweeps/preview takes it, from the form and the factor rows. */
function readDesign() {
  const f = form();
  const base = f.elements.base.value;
  const method = f.elements.method.value;
  const factors = design.factors.map((x) => {
    if (method !== "grid") return { field: x.field, low: number(x.low), high: number(x.high) };
    if (x.mode === "list") {
      return { field: x.field, values: String(x.values).split(",").map((v) => v.trim()).filter(Boolean).map(Number) };
    }
    return { field: x.field, start: number(x.start), stop: number(x.stop), step: number(x.step) };
  });
  const out = { base: design.readForm($(`#form-${base}`)), method, factors };
  if (method !== "grid") Object.assign(out, { samples: number(f.elements.samples.value), seed: number(f.elements.seed.value) });
  return out;
}

function input(x, i, name, attrs = {}) {
  return h("label", {}, name, h("input", { name, dataset: { factor: i }, ".value": x[name] ?? "", size: attrs.size || 7,
    oninput: (ev) => { x[name] = ev.target.value; schedule(); } }));
}

function factorRow(x, i) {
  const names = design.fields[form().elements.base.value] || [];
  const method = form().elements.method.value;
  const select = h("select", { name: "field", dataset: { factor: i }, onchange: (ev) => { x.field = ev.target.value; schedule(); } },
    names.map((n) => h("option", { value: n, ".selected": n === x.field }, field(n) ? `${n} — ${label(n)}` : n)));
  const mode = method === "grid" ? h("select", { name: "mode", dataset: { factor: i }, onchange: (ev) => { x.mode = ev.target.value; renderFactors(); schedule(); } },
    h("option", { value: "range", ".selected": x.mode !== "list" }, "range"), h("option", { value: "list", ".selected": x.mode === "list" }, "list")) : null;
  const values = method !== "grid" ? [input(x, i, "low"), input(x, i, "high")]
    : (x.mode === "list" ? [input(x, i, "values", { size: 24 })] : [input(x, i, "start"), input(x, i, "stop"), input(x, i, "step")]);
  return h("div", { class: "factor", dataset: { factor: i } }, h("b", {}, `factor ${i + 1}`), select, mode, values,
    h("button", { type: "button", class: "remove-factor", disabled: design.factors.length === 1,
      onclick: () => { design.factors.splice(i, 1); renderFactors(); schedule(); } }, "remove"));
}

function renderFactors() {
  const names = design.fields[form().elements.base.value] || [];
  for (const x of design.factors) if (!names.includes(x.field)) x.field = names[0];
  fill($("#design-factors"), design.factors.map(factorRow));
  form().elements.samples.closest("label").hidden = form().elements.method.value === "grid";
  form().elements.seed.closest("label").hidden = form().elements.method.value === "grid";
}

/** The API's errors beside the factor inputs they name (factors.1.step → factor 2's step). */
function showErrors(err) {
  for (const el of $$(".field-error", form())) el.remove();
  for (const el of $$(".invalid", form())) el.classList.remove("invalid");
  $("#design-error").textContent = err ? reason(err) : "";
  for (const e of (err && err.errors) || []) {
    const m = /^factors\.(\d+)(?:\.(\w+))?/.exec(e.path || "");
    const el = m ? $(`[data-factor="${m[1]}"][name="${m[2] || "field"}"]`, form()) || $(`.factor[data-factor="${m[1]}"]`, form())
      : $(`[name="${e.path}"]`, form());
    if (!el) continue;
    el.classList.add("invalid");
    el.after(h("span", { class: "field-error" }, e.message));
  }
}

function showPreview(p) {
  const refused = p.refused;
  fill($("#design-summary"), h("b", { class: "count" }, `${p.count} item${p.count === 1 ? "" : "s"}`),
    ` · total planned duration `, h("b", { class: "total-duration" }, duration(p.total_duration_s)), " · ",
    refused ? h("span", { class: "error" }, `${refused} of ${p.count} refused by the interlock: nothing is queued until they change`)
      : "every cell passes the interlock");
  fill($("#design-cells thead"), h("tr", {}, h("th", {}, "#"), p.fields.map((n) => h("th", {}, label(n))),
    h("th", {}, "duration [s]"), h("th", {}, "interlock")));
  fill($("#design-cells tbody"), p.cells.map((c) => h("tr", { class: c.accepted ? "accepted" : "refused", dataset: { cell: c.index } },
    h("td", {}, String(c.index + 1)), p.fields.map((n) => h("td", {}, fmt(c.values[n], 6))), h("td", {}, fmt(c.duration_s, 4)),
    h("td", { class: "verdict" }, c.accepted ? "✓ accepted" : c.errors.map((e) => e.message).join("; ")))));
  $("#design-submit").disabled = refused > 0;
}

function clearPreview() {
  design.preview = null;
  fill($("#design-summary"));
  fill($("#design-cells thead"));
  fill($("#design-cells tbody"));
  $("#design-submit").disabled = true;
}

async function previewDesign() {
  const mine = ++design.asked; // an older answer arriving late must not overwrite a newer one
  $("#design-summary").textContent = "checking every cell with the interlock…";
  try {
    const p = await post("/sweeps/preview", readDesign());
    if (mine !== design.asked) return;
    showErrors(null);
    design.preview = p;
    showPreview(p);
  } catch (e) {
    if (mine !== design.asked) return;
    clearPreview();
    showErrors(e);
  }
}

function schedule() {
  clearTimeout(design.timer);
  $("#design-submit").disabled = true;
  design.timer = setTimeout(previewDesign, 300);
}

async function submitDesign() {
  const p = design.preview;
  if (!p || p.refused) return;
  $("#design-submit").disabled = true;
  try {
    const answer = await post("/queue/batch", { items: p.items });
    const items = answer.items || (await followBatch(answer)).map((id) => ({ id }));
    fill($("#submitted"), "queued item(s) ", items.map((it, i) => [i ? ", " : "", h("a", { href: `#/queue?item=${it.id}` }, String(it.id))]));
    followItems(items);
  } catch (e) { showErrors(e); } finally { $("#design-submit").disabled = !design.preview || design.preview.refused > 0; }
}

function reset() {
  design.factors = (DEFAULTS[form().elements.base.value] || DEFAULTS.impact).map((x) => ({ ...x }));
  renderFactors();
  schedule();
}

/** `readForm(form)`: the spec of an experiment's form (the design's base). */
export function initDesign(readForm) {
  design.readForm = readForm;
  for (const tab of $$(".tab")) tab.addEventListener("click", () => { form().hidden = tab.dataset.form !== "design"; });
  form().elements.base.addEventListener("change", reset);
  form().elements.method.addEventListener("change", () => { renderFactors(); schedule(); });
  for (const name of ["samples", "seed"]) form().elements[name].addEventListener("input", schedule);
  $("#design-add").addEventListener("click", () => {
    const names = design.fields[form().elements.base.value] || [];
    const free = names.find((n) => !design.factors.some((x) => x.field === n)) || names[0];
    design.factors.push({ field: free, mode: "list", values: "", low: "", high: "" });
    renderFactors();
  });
  form().addEventListener("submit", (ev) => { ev.preventDefault(); submitDesign(); });
}

/** `fields`: kind → the numbers a design may vary (the OpenAPI document's x-sweep-fields). */
export function showDesign(fields) {
  design.fields = fields;
  if (!design.factors.length) reset(); else { renderFactors(); schedule(); }
}
