/* Campaigns: the list and a form to start one (#/campaigns), and one campaign (#/campaign/3):
   its state and buttons to pause, resume or cancel it, the Pareto front (violators greyed), the
   best-so-far curve, the parameters in parallel coordinates, and every trial linked to its runs
   and their 3D replay; a refused trial shows the field and the interlock's message. The page
   re-reads the campaign every few seconds while it is running. */

import { api, post, reason } from "../api.js";
import { $, fill, fmt, h } from "../dom.js";
import { attempt } from "../safety.js";
import { bestSoFar, parallel, pareto } from "./campaign_plots.js";

const REFRESH_MS = 2000;
let timer = null;

const EXAMPLE = {
  name: "fastest rigid impact with HIC15 <= 0.01",
  base: { kind: "impact", covering: "rigid", store_series: false },
  space: [{ field: "impact_speed_m_s", low: 0.2, high: 0.6 }],
  objectives: [{ metric: "impact_speed_m_s", direction: "maximize" }],
  constraints: [{ metric: "hic15", max: 0.01 }],
  n_trials: 20, parallel: 2, sampler: "tpe", seed: 0,
};

function listRow(c) {
  return h("tr", { dataset: { id: c.id } },
    h("td", {}, h("a", { href: `#/campaign/${c.id}` }, String(c.id))), h("td", {}, c.name),
    h("td", { class: `state-${c.state}` }, c.state), h("td", { class: "num" }, `${c.proposed} / ${c.n_trials}`),
    h("td", {}, Object.entries(c.counts).filter(([, n]) => n).map(([k, n]) => `${n} ${k}`).join(", ")),
    h("td", {}, c.created_by), h("td", {}, new Date(c.created_at).toLocaleString()));
}

function form() {
  const text = h("textarea", { id: "campaign-spec", rows: 14, cols: 80, spellcheck: "false" });
  text.value = JSON.stringify(EXAMPLE, null, 2);
  const error = h("p", { id: "campaign-error", class: "error form-error" });
  const submit = async (ev) => {
    ev.preventDefault();
    error.textContent = "";
    let spec;
    try { spec = JSON.parse(text.value); } catch (e) { error.textContent = `The spec is not JSON: ${e.message}`; return; }
    try {
      const c = await post("/campaigns", spec);
      location.hash = `#/campaign/${c.id}`;
    } catch (e) { error.textContent = reason(e); }
  };
  return h("form", { id: "campaign-form", onsubmit: submit },
    h("p", { class: "hint" }, "A campaign: a base spec, the fields to vary (space: low/high, log, int or categorical ",
      "choices), objectives and constraints over run metrics (of: \"paired\" reads the paired impact of a motion ",
      "trial), a trial budget and how many run at once. Every proposal passes the safety interlock first; a ",
      "refused one is kept as infeasible and never run."),
    text, h("div", {}, h("button", { type: "submit", id: "campaign-start" }, "Start campaign")), error);
}

export async function showCampaigns() {
  stopRefresh();
  const list = await api("/campaigns?limit=100");
  fill($("#campaigns"), form(), h("div", { class: "table-wrap" }, h("table", { id: "campaign-list" },
    h("tr", {}, ["id", "name", "state", "trials", "by state", "by", "created"].map((c) => h("th", {}, c))),
    list.items.map(listRow))));
}

async function replay(runId) {
  if (await attempt("Open in 3D", () => post("/viewer/replay", { run_id: runId, t_s: 0, speed: 1, playing: false }))) {
    location.hash = "#/view";
  }
}

function trialRow(view, t, focus) {
  const names = view.spec.space.map((d) => d.field);
  const why = t.refused_field ? [h("b", {}, t.refused_field), `: ${t.refused_message}`] : t.error || "";
  const runs = t.run_ids.map((id, i) => [i ? " " : "", h("a", { href: `#/run/${id}`, class: "trial-run" }, `run ${id}`),
    " ", h("button", { class: "trial-3d", title: "replay this run in the 3D view", onclick: () => replay(id) }, "3D")]);
  const cls = [t.feasible ? "" : "violator", view.best.includes(t.number) ? "best" : "", focus === t.number ? "focus" : ""];
  return h("tr", { dataset: { trial: t.number }, class: cls.join(" ").trim() || null },
    h("td", { class: "num" }, String(t.number), t.retry_of !== null ? h("span", { class: "hint" }, ` (retry of ${t.retry_of})`) : null),
    h("td", { class: `state-${t.state}` }, t.state),
    names.map((n) => h("td", { class: "num" }, fmt(t.params[n]))),
    (t.values || view.spec.objectives.map(() => null)).map((v) => h("td", { class: "num" }, fmt(v))),
    (t.constraints || view.spec.constraints.map(() => null)).map((v) => h("td", { class: `num ${v > 0 ? "broken" : ""}` }, fmt(v))),
    h("td", {}, runs), h("td", { class: "why" }, why));
}

function actions(view) {
  const act = (name) => async () => {
    if (await attempt(`${name[0].toUpperCase()}${name.slice(1)} campaign`, () => post(`/campaigns/${view.id}/${name}`))) showCampaign(view.id);
  };
  const live = view.state === "running" || view.state === "paused";
  return h("div", { class: "campaign-actions" },
    view.state === "running" ? h("button", { id: "campaign-pause", onclick: act("pause") }, "Pause") : null,
    view.state === "paused" ? h("button", { id: "campaign-resume", onclick: act("resume") }, "Resume") : null,
    live ? h("button", { id: "campaign-cancel", onclick: act("cancel") }, "Cancel") : null,
    " ", h("a", { href: `#/runs?filter=${encodeURIComponent(`campaign = ${view.id}`)}` }, `its runs (campaign = ${view.id})`));
}

function render(view, focus) {
  window.vsl.campaign = view;
  window.vsl.campaignPlots = {};
  const counts = Object.entries(view.counts).filter(([, n]) => n).map(([k, n]) => `${n} ${k}`).join(", ");
  const figures = h("div", { class: "campaign-figures" });
  const spec = view.spec;
  const head = ["#", "state", ...spec.space.map((d) => d.field), ...spec.objectives.map((o) => o.metric),
    ...spec.constraints.map((c) => `${c.metric} ${c.max !== null && c.max !== undefined ? `≤ ${c.max}` : `≥ ${c.min}`}`), "runs", "refused / error"];
  fill($("#campaign"),
    h("p", { id: "campaign-state" }, `Campaign ${view.id} “${view.name}”: `, h("b", { class: `state-${view.state}` }, view.state),
      `, ${view.proposed} of ${view.n_trials} trials (${counts || "none yet"}).`),
    actions(view), figures,
    h("div", { class: "table-wrap" }, h("table", { id: "campaign-trials" },
      h("tr", {}, head.map((c) => h("th", {}, c))), view.trials.map((t) => trialRow(view, t, focus)))));
  pareto(figures, view);
  bestSoFar(figures, view);
  parallel(figures, view);
}

function stopRefresh() { if (timer) { clearTimeout(timer); timer = null; } }

export async function showCampaign(id, params = new URLSearchParams()) {
  stopRefresh();
  let view;
  try { view = await api(`/campaigns/${id}`); } catch (e) {
    fill($("#campaign"), h("p", { class: "error" }, e.status === 404 ? `There is no campaign ${id}.` : reason(e)));
    return;
  }
  render(view, params.has("trial") ? Number(params.get("trial")) : null);
  if (view.state === "running" || view.counts.running) {
    timer = setTimeout(() => { if (!$("#page-campaign").hidden) showCampaign(id, params); }, REFRESH_MS);
  }
}
