/* Calibrations of the rig model: start one from a run filter (#/calibrations), follow it, and
   inspect one (#/calibration/3): the parameter table with standard errors beside the previous
   calibration, what could not be identified, and measured-against-model plots per channel with
   residuals per channel beside its noise level. The page says what its ids are, what making one
   active does, and why a channel can fit worse. An operator makes one active: the interlock and
   the simulated rig then use it. The page says when a calibration is wrong: its lack-of-fit
   verdict (residual against sensor noise, per channel) and its prediction of held-out runs
   beside the nominal model's; the lab refuses to activate one that fails either, and the page
   offers to force it, saying why. */

import { api, post, reason } from "../api.js";
import { $, fill, fmt, h } from "../dom.js";
import { plot } from "../plots.js";
import { attempt } from "../safety.js";

const CHANNELS = {
  q1_rad: { label: "hub angle q1", unit: "rad", scale: 1 },
  q1_dot_rad_s: { label: "hub velocity q̇1", unit: "rad/s", scale: 1 },
  torque_nm: { label: "motor torque τ", unit: "N·m", scale: 1 },
  tip_deflection_m: { label: "tip deflection δ_t", unit: "mm", scale: 1e3 },
};
let fittable = [];
let follow = null;

/* what the page's numbers are, and what making one active changes */
const IDS_HELP = ["Each calibration has an id (#3). Its ", h("b", {}, "runs"), " are the ids of the stored runs it was ",
  "fitted to (re-simulated on candidate models), its ", h("b", {}, "queue item"), " the worker's job that did the fit. ",
  "Every run records in ", h("code", {}, "calibration_id"), " the calibration its safety prediction and simulated plant ",
  "used (none: the nominal model), so ", h("code", {}, "calibration_id = 3"), " on the Runs page finds them."];
const ACTIVATE_HELP = ["Making a calibration ", h("b", {}, "active"), " (an operator) makes its model the rig's: from the ",
  "next submission the safety interlock predicts every experiment's peak speed and stability with it, and the ",
  "simulated rig runs its plant. Runs already stored do not change. One calibration is active at a time; ",
  "\"back to the nominal model\" undoes it."];
const RESIDUAL_HELP = ["The fit minimises every channel at once, each weighted by 1/σ, its noise level (estimated ",
  "from the residuals, so that no channel's unit decides). A channel can therefore end ", h("b", {}, "worse"),
  " than on the nominal model when the other channels gain more: the parameters that explain, say, the torque ",
  "shift the angle a little. A calibrated residual near σ (ratio ≈ 1) is as close as the measurements allow; well ",
  "above 1, the model lacks something that channel shows."];
const help = (id, parts) => h("p", { class: "hint", id }, parts.map((x) => (x instanceof Node ? x.cloneNode(true) : x)));

function statusCell(c, activeId) {
  return h("td", { class: `state-${c.status}` }, c.status, c.id === activeId ? h("b", { class: "active-mark" }, " (active)") : null);
}

function listRow(c, activeId) {
  const canActivate = c.status === "completed" && c.id !== activeId;
  return h("tr", { dataset: { id: c.id } },
    h("td", {}, h("a", { href: `#/calibration/${c.id}` }, String(c.id))), statusCell(c, activeId),
    h("td", {}, c.run_ids.map((id, i) => [i ? ", " : "", h("a", { href: `#/run/${id}` }, String(id))])),
    h("td", {}, c.fit.join(", ")), h("td", {}, c.created_by), h("td", {}, new Date(c.created_at).toLocaleString()),
    h("td", {}, canActivate ? h("button", { class: "activate", onclick: () => activate(c.id) }, "make active") : null));
}

async function activate(id) {
  if (await attempt("Activate", () => post(`/calibrations/${id}/activate`))) showCalibrations();
}

async function forceActivate(c) {
  const why = c.activation_problems.join("\n\n");
  if (!window.confirm(`Calibration ${c.id} is not to be trusted:\n\n${why}\n\nMake it the rig's model anyway? (audited)`)) return;
  if (await attempt("Activate (forced)", () => post(`/calibrations/${c.id}/activate?force=true`))) showCalibration(c.id);
}

async function deactivate() {
  if (await attempt("Deactivate", () => post("/calibrations/deactivate"))) showCalibrations();
}

function form() {
  const boxes = fittable.map((p) => h("label", { class: "fit-choice" },
    h("input", { type: "checkbox", name: "fit", value: p.name, checked: p.default }), ` ${p.name} `,
    h("span", { class: "hint" }, `(nominal ${fmt(p.nominal)})`)));
  const filter = h("input", { id: "cal-filter", size: 60, value: "kind = 'excitation'" });
  const note = h("input", { id: "cal-note", size: 40, placeholder: "optional note" });
  const holdout = h("input", { id: "cal-holdout", size: 30, placeholder: "default: the last run" });
  const error = h("p", { id: "cal-error", class: "error form-error" });
  const submit = async (ev) => {
    ev.preventDefault();
    error.textContent = "";
    const fit = [...ev.target.querySelectorAll("input[name=fit]:checked")].map((b) => b.value);
    try {
      const held = holdout.value.trim();
      const body = { filter: filter.value, fit, note: note.value || null };
      if (held) body.holdout_run_ids = held === "none" ? [] : held.split(/[\s,]+/).map(Number);
      const made = await post("/calibrations", body);
      location.hash = `#/calibration/${made.id}`;
    } catch (e) {
      error.textContent = reason(e);
    }
  };
  return h("form", { id: "cal-form", onsubmit: submit },
    h("p", {}, "Runs (completed motion or excitation runs, at most 20): ", filter),
    h("p", { class: "hint" }, "Excitation runs (New experiment → kind excitation) separate inertia, friction and the link mode best; PD runs fit most closely."),
    h("fieldset", {}, h("legend", {}, "parameters to fit"), boxes),
    h("p", {}, "Held out of the fit, to score it (run ids, or none): ", holdout),
    h("p", {}, note, " ", h("button", { type: "submit" }, "Calibrate")), error);
}

export async function showCalibrations() {
  if (!fittable.length) fittable = await api("/calibrations/parameters");
  const listed = await api("/calibrations?limit=100");
  const activeNote = listed.active_id === null
    ? h("p", { id: "cal-active" }, "The rig's nominal model is in use (Table 1 and the documented assumptions).")
    : h("p", { id: "cal-active" }, "Calibration ", h("a", { href: `#/calibration/${listed.active_id}` }, String(listed.active_id)),
      " is the rig's model: the interlock predicts with it and the simulated rig runs its plant. ",
      h("button", { id: "cal-deactivate", onclick: deactivate }, "back to the nominal model"));
  fill($("#calibrations"), activeNote, help("cal-ids-help", IDS_HELP), help("cal-activate-help", ACTIVATE_HELP), form(),
    h("h3", {}, `Calibrations (${listed.count})`),
    h("div", { class: "table-wrap" }, h("table", { id: "cal-table" },
      h("tr", {}, ["id", "status", "runs", "fit", "by", "created", ""].map((t) => h("th", {}, t))),
      listed.items.map((c) => listRow(c, listed.active_id)))));
}

function paramTable(c) {
  const res = c.result || {};
  const prev = c.previous || { estimates: {}, stderr: {} };
  const pm = (v, e) => (v === undefined ? "–" : `${fmt(v, 5)}${e === undefined ? "" : ` ± ${fmt(e, 2)}`}`);
  return h("table", { id: "cal-params" },
    h("tr", {}, ["parameter", "nominal (start)", `previous${c.previous ? ` (#${c.previous.id})` : ""}`, "estimate ± stderr", "change"].map((t) => h("th", {}, t))),
    c.fit.map((name) => {
      const est = (res.estimates || {})[name];
      const why = (res.not_identifiable || {})[name];
      const start = (res.initial || {})[name];
      return h("tr", { dataset: { name } }, h("td", {}, name), h("td", { class: "num" }, fmt(start, 5)),
        h("td", { class: "num" }, pm(prev.estimates[name], prev.stderr[name])),
        why ? h("td", { class: "not-identifiable", colspan: 2 }, `not identifiable: ${why}`)
          : [h("td", { class: "num estimate" }, pm(est, (res.stderr || {})[name])),
            h("td", { class: "num" }, start ? `${fmt(100 * (est / start - 1), 3)} %` : "–")]);
    }));
}

function verdict(c) {
  const res = c.result || {};
  if (res.lack_of_fit === undefined) return h("p", { id: "cal-verdict", class: "hint" }, "This calibration was made before fits were judged: no verdict.");
  const ratios = res.noise_ratio || {};
  return h("div", { id: "cal-verdict", class: res.lack_of_fit ? "error" : "" },
    h("p", {}, h("b", {}, res.lack_of_fit ? "Lack of fit: the model cannot explain these runs." : "No lack of fit: the residuals are at the sensors' noise."),
      ` Test: ${res.lack_of_fit_test}.`),
    h("table", { id: "cal-noise" },
      h("tr", {}, ["channel", "residual / noise σ", "σ"].map((t) => h("th", {}, t))),
      Object.keys(ratios).map((ch) => {
        const info = CHANNELS[ch] || { label: ch, unit: "", scale: 1 };
        const r = ratios[ch];
        return h("tr", { dataset: { channel: ch }, class: r !== null && r > 2 ? "error" : "" }, h("td", {}, info.label),
          h("td", { class: "num" }, r === null ? "not judged" : `${fmt(r, 3)}×`),
          h("td", { class: "num" }, `${fmt(res.noise_sigma[ch] * info.scale)} ${info.unit}`));
      })),
    (res.warnings || []).length ? h("ul", { id: "cal-warnings" }, res.warnings.map((w) => h("li", {}, w))) : null);
}

function holdoutTable(res) {
  const hold = res.holdout;
  if (!hold) return h("p", { id: "cal-holdout-score", class: "hint" }, "No run was held out: the calibration is judged only on the runs it was fitted to.");
  return h("div", { id: "cal-holdout-score", class: hold.worse_than_nominal ? "error" : "" },
    h("p", {}, `Held-out run(s) ${hold.run_ids.join(", ")}, which the fit never saw: `,
      h("b", {}, hold.worse_than_nominal ? `predicted worse than by the nominal model on ${hold.worse_channels.join(", ")}.` : "predicted at least as well as by the nominal model.")),
    h("table", {}, h("tr", {}, ["channel", "prediction RMS, nominal", "prediction RMS, calibrated"].map((t) => h("th", {}, t))),
      Object.keys(hold.rms_calibrated).map((ch) => {
        const info = CHANNELS[ch] || { label: ch, unit: "", scale: 1 };
        const v = (x) => `${fmt(x * info.scale)} ${info.unit}`;
        return h("tr", { dataset: { channel: ch }, class: hold.worse_channels.includes(ch) ? "error" : "" }, h("td", {}, info.label),
          h("td", { class: "num" }, v(hold.rms_nominal[ch])), h("td", { class: "num" }, v(hold.rms_calibrated[ch])));
      })));
}

function activation(c, id) {
  if (c.active) return null;
  if (!(c.activation_problems || []).length) {
    return h("p", {}, h("button", { class: "activate", onclick: () => activate(c.id).then(() => showCalibration(id)) }, "make it the rig's model"));
  }
  return h("div", { id: "cal-refused" },
    h("p", { class: "error" }, "The lab will not make this calibration the rig's model: ", c.activation_problems.join("; "), "."),
    h("p", {}, h("button", { class: "activate force", onclick: () => forceActivate(c) }, "make it the rig's model anyway (audited)")));
}

/** Per channel: the residual RMS on both models, its change, the noise level σ and residual/σ;
    a channel the calibration fits worse than the nominal model is marked and says so. */
function residualTable(id, rows, sigma) {
  return h("table", { id },
    h("tr", {}, ["channel", "residual RMS, nominal model", "residual RMS, calibrated", "change", "noise level σ",
      "calibrated / σ"].map((t) => h("th", {}, t))),
    rows.map(([ch, before, after]) => {
      const info = CHANNELS[ch] || { label: ch, unit: "", scale: 1 };
      const v = (x) => `${fmt(x * info.scale)} ${info.unit}`;
      const noise = sigma[ch];
      const worse = after > before;
      return h("tr", { dataset: { channel: ch }, class: worse ? "worse" : null }, h("td", {}, info.label),
        h("td", { class: "num" }, v(before)), h("td", { class: "num" }, v(after)),
        h("td", { class: "num change" }, before ? `${fmt(100 * (after / before - 1), 3)} %` : "–",
          worse ? h("span", { class: "worse-note" }, " worse: the fit favoured the other channels") : null),
        h("td", { class: "num noise" }, noise === undefined ? "–" : v(noise)),
        h("td", { class: "num ratio" }, noise ? fmt(after / noise, 3) : "–"));
    }));
}

const resultRows = (res) => Object.keys(res.residual_rms || {})
  .map((ch) => [ch, res.initial_residual_rms[ch], res.residual_rms[ch]]);

async function fitPlots(c, runId, box) {
  fill(box, h("p", {}, `re-simulating run ${runId} on both models…`));
  let view;
  try {
    view = await api(`/calibrations/${c.id}/fit?run_id=${runId}&max_points=1500`);
  } catch (e) {
    fill(box, h("p", { class: "error" }, reason(e)));
    return;
  }
  fill(box, h("p", {}, `Residuals of run ${runId} (all its samples):`),
    residualTable("cal-fit-residuals", Object.entries(view.channels).map(([ch, d]) => [ch, d.rms_nominal, d.rms_calibrated]),
      c.result.weights || {}));
  for (const [ch, d] of Object.entries(view.channels)) {
    const info = CHANNELS[ch];
    const s = (xs) => xs.map((x) => x * info.scale);
    plot(box, `cal-${ch}`, `run ${runId}: ${info.label} — measured and model (RMS misfit ${fmt(d.rms_nominal * info.scale)} → ${fmt(d.rms_calibrated * info.scale)} ${info.unit})`, {
      x: { label: "time [s]" }, sync: "calibration", runIds: [runId], height: 200,
      ys: [{ label: `${info.label} [${info.unit}]`, series: [{ label: "measured", stroke: "#000" },
        { label: "nominal model", stroke: "#ff7f0e", dash: [6, 4] }, { label: "calibrated model", stroke: "#1f77b4" }] }],
      data: [view.t_s, s(d.measured), s(d.nominal), s(d.calibrated)],
    });
    plot(box, `cal-${ch}-residual`, `run ${runId}: ${info.label} residual (measured − calibrated)`, {
      x: { label: "time [s]" }, sync: "calibration", runIds: [runId], height: 140,
      ys: [{ label: `residual [${info.unit}]`, series: [{ label: "residual", stroke: "#d62728" }] }],
      data: [view.t_s, s(d.residual)],
    });
  }
}

export async function showCalibration(id) {
  clearTimeout(follow);
  const box = $("#calibration");
  let c;
  try {
    c = await api(`/calibrations/${id}`);
  } catch (e) {
    fill(box, h("p", { class: "error", id: "cal-missing" }, e.status === 404 ? `There is no calibration ${id}.` : reason(e)));
    return;
  }
  const head = h("p", { id: "cal-summary" }, `Calibration ${c.id}: `, h("b", { class: `state-${c.status}` }, c.status),
    c.active ? h("b", { class: "active-mark" }, " (active)") : null,
    ` · runs ${c.run_ids.join(", ")}${(c.holdout_run_ids || []).length ? ` (held out: ${c.holdout_run_ids.join(", ")})` : ""}${c.filter ? ` (filter: ${c.filter})` : ""} · by ${c.created_by} · `,
    c.item_id ? h("a", { href: `#/queue?item=${c.item_id}` }, `queue item ${c.item_id}`) : null,
    c.note ? ` · ${c.note}` : "");
  if (c.status === "queued" || c.status === "running") {
    const item = c.item_id ? await api(`/queue/items/${c.item_id}`) : { progress: 0 };
    fill(box, head, h("p", { id: "cal-progress" }, `identifying… ${fmt(100 * item.progress, 3)} %`),
      h("progress", { max: 1, value: item.progress }));
    follow = setTimeout(() => { if (location.hash === `#/calibration/${id}`) showCalibration(id); }, 700);
    return;
  }
  if (c.status !== "completed") {
    fill(box, head, h("p", { class: "error", id: "cal-error" }, c.error || c.status));
    return;
  }
  const plots = h("div", { id: "cal-plots" });
  const pick = h("select", { id: "cal-run", onchange: (ev) => fitPlots(c, Number(ev.target.value), plots) },
    c.run_ids.map((r) => h("option", { value: r }, `run ${r}${(c.holdout_run_ids || []).includes(r) ? " (held out)" : ""}`)));
  fill(box, head, activation(c, id),
    help("cal-ids-help", IDS_HELP), help("cal-activate-help", ACTIVATE_HELP),
    h("h3", {}, "Verdict"), verdict(c), holdoutTable(c.result),
    h("h3", {}, "Parameters"), paramTable(c),
    h("p", { class: "hint" }, `${c.result.evaluations} simulations of the runs; standard errors allow for autocorrelated residuals and the encoder's resolution.`),
    h("h3", {}, "Residuals per channel"), residualTable("cal-residuals", resultRows(c.result), c.result.weights || {}),
    help("cal-residual-help", RESIDUAL_HELP),
    h("h3", {}, "Measured against model"), h("p", {}, "run: ", pick), plots);
  await fitPlots(c, c.run_ids[0], plots);
}
