/* New experiment: the motion and impact forms (prefilled with the paper's values, the planned
   duration and the safe velocity limit before submitting), and the sweep form (a batch; its
   field list is the chosen kind's numbers, from the OpenAPI document). */

import { post } from "../api.js";
import { $, $$, fill, h } from "../dom.js";
import { field, label } from "../registry.js";
import { followBatch } from "./submit_batch.js";
import { initDesign, showDesign } from "./submit_design.js";
import { followItems, initFollow } from "./submit_follow.js";

let sweepFields = null; // kind → the fields a sweep may vary (the OpenAPI document's x-sweep-fields)

/** The spec of a form: dotted names nest (gains.kp), degrees become radians. */
export function readForm(form) {
  const spec = { kind: form.dataset.kind };
  for (const el of form.elements) {
    if (!el.name) continue;
    let value = el.type === "checkbox" ? el.checked : el.value;
    if (el.type === "number") value = el.value === "" ? null : Number(el.value);
    if (el.dataset.list === "number") value = el.value.split(",").filter((x) => x.trim()).map(Number);
    let name = el.name;
    if (name === "target_angle_deg") { name = "target_angle_rad"; value = value === null ? null : (value * Math.PI) / 180; }
    const parts = name.split(".");
    let obj = spec;
    while (parts.length > 1) { const p = parts.shift(); obj = obj[p] = obj[p] || {}; }
    obj[parts[0]] = value;
  }
  return spec;
}

/** The API's (or the form's own) errors next to the fields they name. */
export function showErrors(form, err) {
  for (const el of $$(".field-error", form)) el.remove();
  for (const el of $$(".invalid", form)) el.classList.remove("invalid");
  $(".form-error", form).textContent = err ? err.message : "";
  if (!err) return;
  for (const e of err.errors || []) {
    const path = e.path.replace(/^(items\.\d+|base)\./, "").replace("target_angle_rad", "target_angle_deg")
      .replace(/\.\d+$/, ""); // stiffness_levels_n_per_m.0: the list's own field
    const input = $(`[name="${path}"]`, form);
    if (!input) continue;
    input.classList.add("invalid");
    input.after(h("span", { class: "field-error" }, e.message));
  }
}

async function previewMotion() {
  const s = readForm($("#form-motion"));
  try {
    const p = await post("/plan", { target_angle_rad: s.target_angle_rad, v_max_rad_s: s.v_max_rad_s,
      a_max_rad_s2: s.a_max_rad_s2, j_max_rad_s3: s.j_max_rad_s3 });
    $("#motion-preview").textContent = `planned duration ${p.duration_s.toFixed(3)} s (profile ${p.profile}); ` +
      `safe velocity limit ${p.velocity_limit_rad_s.toFixed(3)} rad/s` +
      (p.within_limit ? "" : " — VC exceeds it: the server will refuse this");
  } catch (e) { $("#motion-preview").textContent = e.message; }
}

async function loadSweepFields() {
  const r = await fetch("/api/v1/openapi.json");
  if (!r.ok) throw new Error(`the API's OpenAPI document: ${r.status} ${r.statusText}`);
  sweepFields = (await r.json()).components.schemas.SweepSpec.properties.field["x-sweep-fields"];
}

/** The field list of the sweep form: the chosen experiment's numbers, the current one kept. */
function showSweepFields() {
  const form = $("#form-sweep");
  const select = form.elements.field;
  const names = sweepFields[form.elements.base.value] || [];
  const keep = names.includes(select.value) ? select.value : names[0];
  fill(select, names.map((n) => h("option", { value: n }, field(n) ? `${n} — ${label(n)}` : n)));
  select.value = keep;
}

/** The sweep as the server expands it (POST /sweeps/expand): values and validated specs. */
function expandSweep(form) {
  const sw = readForm(form);
  return post("/sweeps/expand", { base: readForm($(`#form-${sw.base}`)), field: sw.field, start: sw.start,
    stop: sw.stop, step: sw.step });
}

let previews = 0; // an older preview's answer arriving late must not overwrite a newer one

async function previewSweep() {
  const form = $("#form-sweep");
  const mine = ++previews;
  try {
    const x = await expandSweep(form);
    if (mine !== previews) return;
    showErrors(form, null);
    $("#sweep-preview").textContent = `${x.count} item${x.count === 1 ? "" : "s"}: ${x.field} = ${x.values.join(", ")}`;
  } catch (e) {
    if (mine !== previews) return;
    $("#sweep-preview").textContent = "";
    showErrors(form, e);
  }
}

async function submit(form) {
  let items;
  const button = form.querySelector("button[type=submit]");
  button.disabled = true;
  /* the interlock simulates every spec before it is queued: the server's first check of a
     kind compiles the simulator (numba), which takes a while once */
  const slow = setTimeout(() => fill($("#submitted"), h("span", { class: "checking" },
    "checking with the safety interlock… (the server's first check of each kind compiles the simulator: up to a minute, once)")), 700);
  try {
    if (form.dataset.kind === "sweep") {
      const answer = await post("/queue/batch", { items: (await expandSweep(form)).items });
      items = answer.items || (await followBatch(answer)).map((id) => ({ id }));
    } else {
      items = [await post("/queue/items", readForm(form))];
    }
  } finally {
    clearTimeout(slow);
    button.disabled = false;
    const note = $("#submitted .checking");
    if (note) note.remove();
  }
  showErrors(form, null);
  fill($("#submitted"), "queued item(s) ",
    items.map((it, i) => [i ? ", " : "", h("a", { href: `#/queue?item=${it.id}` }, String(it.id))]),
    window.vsl.queuePaused ? " — the queue is paused: they wait until an operator resumes it" : "");
  followItems(items);
}

export function initSubmit() {
  initFollow();
  initDesign(readForm);
  for (const tab of $$(".tab")) {
    tab.addEventListener("click", () => {
      for (const t of $$(".tab")) t.classList.toggle("active", t === tab);
      for (const f of $$("form.spec")) f.hidden = f.dataset.kind !== tab.dataset.form;
    });
  }
  $("#form-motion").addEventListener("input", previewMotion);
  $("#form-sweep [name=base]").addEventListener("change", () => { if (sweepFields) showSweepFields(); });
  $("#form-sweep").addEventListener("change", previewSweep);
  for (const form of $$("form.spec")) {
    form.addEventListener("submit", async (ev) => {
      ev.preventDefault();
      try { await submit(form); } catch (e) { showErrors(form, e); }
    });
  }
}

export async function showSubmit() {
  previewMotion();
  if (!sweepFields) await loadSweepFields();
  showSweepFields();
  showDesign(sweepFields);
}
