/* VSL Lab dashboard: sign in, rig panel, experiments, live queue, runs, plots, compare, 3D view.
   Talks only to the REST API under /api/v1 with the bearer token kept in sessionStorage. */
"use strict";

const API = "/api/v1";
const G = 9.8;
const state = { token: sessionStorage.getItem("vsl_token"), cursors: [null], page: 0,
                selected: new Set(), rig: null };
window.vsl = { plots: {}, series: null, ready: false };

const $ = (sel) => document.querySelector(sel);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const fmt = (v, d = 4) => (v === null || v === undefined ? "–" : Number(v).toPrecision(d));

async function api(path, opts = {}) {
  const headers = { Authorization: `Bearer ${state.token}`, ...(opts.headers || {}) };
  if (opts.json !== undefined) {
    headers["Content-Type"] = "application/json";
    opts = { ...opts, body: JSON.stringify(opts.json) };
  }
  const r = await fetch(API + path, { ...opts, headers });
  if (!r.ok) {
    let body = {};
    try { body = await r.json(); } catch { body = { message: r.statusText }; }
    const err = new Error(body.message || r.statusText);
    err.status = r.status; err.errors = body.errors || [];
    throw err;
  }
  return (r.headers.get("content-type") || "").includes("json") ? r.json() : r;
}
/* safety.js and viewer.js (ES modules) use these; a failed action is shown by safety.js */
window.vsl.api = api;
const fail = (what, e) => (window.vsl.fail ? window.vsl.fail(what, e) : alert(`${what} failed: ${e.message}`));

/* ---- sign in ------------------------------------------------------------------------ */
async function signIn(token) {
  state.token = token;
  try {
    const me = await api("/me");
    sessionStorage.setItem("vsl_token", token);
    $("#who").textContent = `${me.name} (${me.role})`;
    $("#signin").hidden = true; $("#app").hidden = false; $("#nav").hidden = false;
    pollRig(); streamEvents(); route();
  } catch (e) {
    state.token = null;
    $("#signin-error").textContent = e.status === 401 ? "That token is unknown or revoked." : e.message;
  }
}
$("#signin-form").addEventListener("submit", (ev) => { ev.preventDefault(); signIn($("#token").value.trim()); });
/* the server ends a revoked token's event stream (event: auth); the next connect gets a 401 */
function signOut(message) {
  state.token = null;
  sessionStorage.removeItem("vsl_token");
  $("#app").hidden = true; $("#nav").hidden = true; $("#signin").hidden = false;
  $("#signin-error").textContent = message;
}

/* ---- rig panel ---------------------------------------------------------------------- */
async function refreshRig() {
  const s = await api("/rig");
  state.rig = s;
  $("#rig-mode").textContent = s.mode;
  $("#rig-connected").textContent = s.connected ? "yes" : "no";
  $("#rig-k").textContent = fmt(s.k_link_n_per_m);
  $("#rig-p").textContent = s.pressure_pa === null ? "–" : fmt(s.pressure_pa / 1000, 3);
  $("#rig-vc").textContent = fmt(s.velocity_limit_rad_s);
  $("#rig-state").textContent = s.estopped ? "E-STOPPED — reset to continue" : (s.busy ? "running" : "idle");
  document.dispatchEvent(new CustomEvent("vsl:rig", { detail: s }));
}
window.vsl.refreshRig = () => refreshRig().catch(() => {});
async function pollRig() {
  while (state.token) { try { await refreshRig(); } catch { /* shown on the next poll */ } await sleep(1000); }
}
/* E-STOP stays here, in the classic script, so that it works even if a module fails to load */
$("#estop").addEventListener("click", async () => {
  let outcome;
  try { outcome = { ok: true, status: await api("/rig/estop", { method: "POST" }) }; } catch (e) { outcome = { ok: false, error: e }; }
  if (window.vsl.onEstop) window.vsl.onEstop(outcome);
  else if (!outcome.ok) alert(`E-STOP NOT CONFIRMED: ${outcome.error.message}`);
  window.vsl.refreshRig();
});
$("#reset").addEventListener("click", () => api("/rig/reset", { method: "POST" }).then(window.vsl.refreshRig).catch((e) => fail("Reset", e)));

/* ---- events stream (fetch, so that the token travels in a header) -------------------- */
async function streamEvents() {
  let last = null;
  while (state.token) {
    try {
      const headers = { Authorization: `Bearer ${state.token}` };
      if (last) headers["Last-Event-ID"] = String(last);
      const r = await fetch(`${API}/events`, { headers });
      if (r.status === 401) { signOut("Your token was revoked or is unknown: sign in again."); return; }
      const reader = r.body.getReader(); const dec = new TextDecoder(); let buf = "";
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buf += dec.decode(value, { stream: true });
        let i;
        while ((i = buf.indexOf("\n\n")) >= 0) {
          const block = buf.slice(0, i); buf = buf.slice(i + 2);
          const ev = {};
          for (const line of block.split("\n")) {
            if (line.startsWith("id: ")) ev.id = Number(line.slice(4));
            else if (line.startsWith("event: ")) ev.type = line.slice(7);
            else if (line.startsWith("data: ")) ev.data = JSON.parse(line.slice(6));
          }
          if (ev.id) last = ev.id;
          if (ev.type) onEvent(ev.type, ev.data);
        }
      }
    } catch { /* reconnect below */ }
    await sleep(1000);
  }
}
let queueTimer = null;
function onEvent(type, data) {
  if (type === "progress") {
    const bar = document.querySelector(`#queue-table progress[data-item="${data.item_id}"]`);
    if (bar) bar.value = data.percent;
    return;
  }
  clearTimeout(queueTimer);
  queueTimer = setTimeout(() => { if (!$("#page-queue").hidden) loadQueue(); }, 100);
  if (type === "item" && data.state === "completed" && !$("#page-runs").hidden) loadRuns(false);
}

/* ---- new experiment ------------------------------------------------------------------ */
for (const tab of document.querySelectorAll(".tab")) {
  tab.addEventListener("click", () => {
    for (const t of document.querySelectorAll(".tab")) t.classList.toggle("active", t === tab);
    for (const f of document.querySelectorAll("form.spec")) f.hidden = f.dataset.kind !== tab.dataset.form;
  });
}
function readForm(form) {
  const spec = { kind: form.dataset.kind };
  for (const el of form.elements) {
    if (!el.name) continue;
    let value = el.type === "checkbox" ? el.checked : el.value;
    if (el.type === "number") value = el.value === "" ? null : Number(el.value);
    let name = el.name;
    if (name === "target_angle_deg") { name = "target_angle_rad"; value = (value * Math.PI) / 180; }
    const parts = name.split(".");
    let obj = spec;
    while (parts.length > 1) { const p = parts.shift(); obj = obj[p] = obj[p] || {}; }
    obj[parts[0]] = value;
  }
  return spec;
}
function showErrors(form, err) {
  for (const el of form.querySelectorAll(".field-error")) el.remove();
  for (const el of form.querySelectorAll(".invalid")) el.classList.remove("invalid");
  form.querySelector(".form-error").textContent = err ? err.message : "";
  if (!err) return;
  for (const e of err.errors || []) {
    const path = e.path.replace(/^items\.\d+\./, "").replace("target_angle_rad", "target_angle_deg");
    const input = form.querySelector(`[name="${path}"]`);
    if (!input) continue;
    input.classList.add("invalid");
    const span = document.createElement("span");
    span.className = "field-error"; span.textContent = e.message;
    input.insertAdjacentElement("afterend", span);
  }
}
async function previewMotion() {
  const s = readForm($("#form-motion"));
  try {
    const p = await api("/plan", { method: "POST", json: { target_angle_rad: s.target_angle_rad,
      v_max_rad_s: s.v_max_rad_s, a_max_rad_s2: s.a_max_rad_s2, j_max_rad_s3: s.j_max_rad_s3 } });
    $("#motion-preview").textContent = `planned duration ${p.duration_s.toFixed(3)} s (profile ${p.profile}); ` +
      `safe velocity limit ${p.velocity_limit_rad_s.toFixed(3)} rad/s` +
      (p.within_limit ? "" : " — VC exceeds it: the server will refuse this");
  } catch (e) { $("#motion-preview").textContent = e.message; }
}
$("#form-motion").addEventListener("input", previewMotion);
for (const form of document.querySelectorAll("form.spec")) {
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    try {
      let items;
      if (form.dataset.kind === "sweep") {
        const sw = readForm(form);
        const base = readForm($(`#form-${sw.base}`));
        const n = Math.max(1, Math.round(sw.steps));
        const specs = [];
        for (let i = 0; i < n; i++) {
          const v = n === 1 ? sw.from : sw.from + ((sw.to - sw.from) * i) / (n - 1);
          specs.push({ ...base, [sw.field]: v });
        }
        items = (await api("/queue/batch", { method: "POST", json: { items: specs } })).items;
      } else {
        items = [await api("/queue/items", { method: "POST", json: readForm(form) })];
      }
      showErrors(form, null);
      $("#submitted").textContent = `queued item(s) ${items.map((i) => i.id).join(", ")}` +
        (window.vsl.queuePaused ? " — the queue is paused: they wait until an operator resumes it" : "");
    } catch (e) { showErrors(form, e); }
  });
}

/* ---- queue ---------------------------------------------------------------------------- */
async function loadQueue() {
  const [q, items] = await Promise.all([api("/queue"), api("/queue/items")]);
  $("#queue-state").textContent = `${q.paused ? "paused" : "running"} · ${q.queued} queued`;
  const body = $("#queue-table tbody"); body.innerHTML = "";
  for (const it of items.items) {
    const tr = document.createElement("tr");
    tr.innerHTML = `<td>${it.id}</td><td class="state">${it.state}</td><td>${it.position ?? "–"}</td>` +
      `<td>${it.kind}</td><td><progress max="100" value="${100 * it.progress}" data-item="${it.id}"></progress></td><td></td>`;
    const actions = tr.lastChild;
    if (it.state === "queued") {
      const up = document.createElement("button"); up.textContent = "↑";
      up.onclick = () => api(`/queue/items/${it.id}/move`, { method: "POST", json: { position: Math.max(1, it.position - 1) } }).then(loadQueue).catch((e) => fail("Move", e));
      const cancel = document.createElement("button"); cancel.textContent = "cancel";
      cancel.onclick = () => api(`/queue/items/${it.id}/cancel`, { method: "POST" }).then(loadQueue).catch((e) => fail("Cancel", e));
      actions.append(up, cancel);
    }
    body.append(tr);
  }
}
for (const [id, path, what] of [["#pause", "/queue/pause", "Pause"], ["#resume", "/queue/resume", "Resume"], ["#abort", "/queue/abort", "Abort"], ["#clear", "/queue/clear", "Clear"]]) {
  $(id).addEventListener("click", () => api(path, { method: "POST" }).then(() => { loadQueue(); window.vsl.refreshRig(); }).catch((e) => fail(what, e)));
}

/* ---- runs ---------------------------------------------------------------------------- */
async function loadRuns(reset = true) {
  if (reset) { state.cursors = [null]; state.page = 0; }
  const params = new URLSearchParams({ filter: $("#runs-filter").value, sort: $("#runs-sort").value, limit: "20" });
  const cursor = state.cursors[state.page];
  if (cursor) params.set("cursor", cursor);
  try {
    const page = await api(`/runs?${params}`);
    $("#runs-error").textContent = "";
    state.cursors[state.page + 1] = page.next_cursor;
    $("#runs-count").textContent = `${page.count} run(s)`;
    const body = $("#runs-table tbody"); body.innerHTML = "";
    for (const r of page.items) {
      const tr = document.createElement("tr"); tr.className = "clickable"; tr.dataset.id = r.id;
      tr.innerHTML = `<td><input type="checkbox" ${state.selected.has(r.id) ? "checked" : ""}></td><td>${r.id}</td><td>${r.status}</td>` +
        `<td>${r.kind}</td><td>${r.controller ?? "–"}</td><td>${r.link_mode ?? "–"}</td><td>${r.covering ?? "–"}</td>` +
        `<td>${fmt(r.impact_speed_m_s, 3)}</td><td>${fmt(r.hic15, 3)}</td><td>${fmt(r.peak_force_n, 3)}</td>` +
        `<td>${fmt(r.tip_deflection_rms_mm, 3)}</td><td>${fmt(r.tracking_error_max_rad, 3)}</td>`;
      tr.querySelector("input").addEventListener("click", (ev) => {
        ev.stopPropagation();
        if (ev.target.checked) state.selected.add(r.id); else state.selected.delete(r.id);
      });
      tr.addEventListener("click", () => { location.hash = `#/run/${r.id}`; });
      body.append(tr);
    }
  } catch (e) { $("#runs-error").textContent = e.message; }
}
$("#runs-form").addEventListener("submit", (ev) => { ev.preventDefault(); loadRuns(true); });
$("#runs-next").addEventListener("click", () => { if (state.cursors[state.page + 1]) { state.page += 1; loadRuns(false); } });
$("#runs-compare").addEventListener("click", () => { location.hash = `#/compare/${[...state.selected].join(",")}`; });

/* ---- plots ---------------------------------------------------------------------------- */
function plot(container, name, title, xLabel, series, data, opts = {}) {
  const div = document.createElement("div"); div.className = "plot";
  container.append(div);
  const u = new uPlot({
    title, width: Math.min(900, container.clientWidth || 900), height: 220,
    cursor: { sync: { key: opts.sync || "run" } },
    scales: { x: { time: false } },
    axes: [{ label: xLabel }, { label: series.map((s) => s.label).join(", ") }],
    series: [{ label: xLabel }, ...series],
    hooks: opts.hooks || {},
    ...(opts.extra || {}),
  }, data, div);
  const png = document.createElement("button"); png.textContent = "PNG";
  png.onclick = () => { const a = document.createElement("a"); a.download = `${name}.png`; a.href = u.ctx.canvas.toDataURL("image/png"); a.click(); };
  div.append(png);
  window.vsl.plots[name] = u;
  return u;
}
function hicShade(t1, t2) {
  return { draw: [(u) => {
    const x1 = u.valToPos(t1, "x", true), x2 = u.valToPos(t2, "x", true);
    u.ctx.save(); u.ctx.fillStyle = "rgba(255, 80, 0, 0.15)";
    u.ctx.fillRect(x1, u.bbox.top, x2 - x1, u.bbox.height); u.ctx.restore();
  }] };
}
async function showRun(id) {
  window.vsl.ready = false; window.vsl.plots = {};
  const run = await api(`/runs/${id}`);
  const decimate = Math.max(1, Math.ceil(run.n_samples / 20000));
  const s = await api(`/runs/${id}/series?decimate=${decimate}`);
  window.vsl.series = s; window.vsl.run = run;
  $("#run-title").textContent = `Run ${run.id} — ${run.kind}, ${run.status}`;
  const c = $("#run-plots"); c.innerHTML = "";
  const t = s.t_s, ch = s.channels;
  if (run.kind === "motion") {
    $("#run-summary").textContent = `${run.controller}; max |e| ${fmt(run.tracking_error_max_rad)} rad; ` +
      `ψ = ${fmt(run.tip_deflection_rms_mm)} mm; peak q̇ ${fmt(run.peak_speed_rad_s)} rad/s; peak τ ${fmt(run.peak_torque_nm)} N·m`;
    const deg = (a) => a.map((x) => (x * 180) / Math.PI);
    const err = ch.q1_rad.map((q, i) => ((q - ch.q1_ref_rad[i]) * 180) / Math.PI);
    plot(c, "angle", "hub angle vs reference", "t [s]",
      [{ label: "q1 [deg]", stroke: "blue" }, { label: "q_d [deg]", stroke: "black", dash: [5, 5] }],
      [t, deg(ch.q1_rad), deg(ch.q1_ref_rad)]);
    plot(c, "error", "tracking error", "t [s]", [{ label: "e [deg]", stroke: "red" }], [t, err]);
    const vc = run.v_max_rad_s;
    plot(c, "velocity", "hub velocity vs VC", "t [s]",
      [{ label: "q̇1 [rad/s]", stroke: "blue" }, { label: "VC [rad/s]", stroke: "red", dash: [4, 4] }],
      [t, ch.q1_dot_rad_s, t.map(() => vc)]);
    plot(c, "tip", `tip deflection, ψ = ${fmt(run.tip_deflection_rms_mm)} mm`, "t [s]",
      [{ label: "δ_t [mm]", stroke: "green" }], [t, ch.tip_deflection_m.map((x) => x * 1000)]);
    plot(c, "torque", "motor torque", "t [s]", [{ label: "τ [N·m]", stroke: "purple" }], [t, ch.torque_nm]);
    plot(c, "stiffness", "link stiffness and pressure", "t [s]",
      [{ label: "K_L [N/m]", stroke: "brown" }, { label: "p [kPa]", stroke: "gray", scale: "kpa" }],
      [t, ch.k_link_n_per_m, ch.pressure_pa.map((x) => x / 1000)],
      { extra: { scales: { x: { time: false }, kpa: {} } } });
  } else {
    const x = run.metrics_extra || {};
    const w = x.hic_window_s || [0, 0];
    $("#run-summary").textContent = `${run.link_mode}, ${run.covering}, ${fmt(run.impact_speed_m_s, 3)} m/s; ` +
      `HIC15 = ${fmt(run.hic15)} (window ${fmt(w[0] * 1000, 3)}–${fmt(w[1] * 1000, 3)} ms); ` +
      `peak force ${fmt(run.peak_force_n)} N; peak head acceleration ${fmt(run.peak_head_accel_g)} g`;
    const ms = t.map((v) => v * 1000);
    plot(c, "force", "contact force", "t [ms]", [{ label: "F [N]", stroke: "red" }], [ms, ch.contact_force_n],
      { hooks: hicShade(w[0] * 1000, w[1] * 1000) });
    plot(c, "accel", `head acceleration, HIC15 = ${fmt(run.hic15)} (window shaded)`, "t [ms]",
      [{ label: "a [g]", stroke: "blue" }], [ms, ch.head_accel_m_s2.map((v) => Math.abs(v) / G)],
      { hooks: hicShade(w[0] * 1000, w[1] * 1000) });
    plot(c, "impact-tip", "tip deflection", "t [ms]", [{ label: "δ_t [mm]", stroke: "green" }],
      [ms, ch.tip_deflection_m.map((v) => v * 1000)]);
  }
  $("#run-csv").onclick = async () => {
    const r = await api(`/runs/${id}/series?format=csv`);
    const a = document.createElement("a"); a.download = `run-${id}.csv`; a.href = URL.createObjectURL(await r.blob()); a.click();
  };
  window.vsl.ready = true;
}

/* ---- compare ------------------------------------------------------------------------- */
async function allRuns(filter) {
  const out = []; let cursor = null;
  do {
    const params = new URLSearchParams({ filter, sort: "id", limit: "1000" });
    if (cursor) params.set("cursor", cursor);
    const page = await api(`/runs?${params}`);
    out.push(...page.items); cursor = page.next_cursor;
  } while (cursor && out.length < 20000);
  return out;
}
async function showCompare(ids) {
  window.vsl.ready = false; window.vsl.plots = {};
  const c = $("#compare-plots"); c.innerHTML = "";
  const motions = await allRuns("kind = 'motion' and status = 'completed'");
  const controllers = ["PD", "PDESO", "PDESODF"];
  const psi = controllers.map((k) => {
    const v = motions.filter((r) => r.controller === k && r.tip_deflection_rms_mm !== null).map((r) => r.tip_deflection_rms_mm);
    return v.length ? v.reduce((a, b) => a + b, 0) / v.length : null;
  });
  plot(c, "psi", "tip-deflection RMS ψ per controller (mean over runs; 1 PD, 2 PDESO, 3 PDESODF)", "controller",
    [{ label: "ψ [mm]", stroke: "green", paths: uPlot.paths.bars({ size: [0.5] }), fill: "rgba(0,150,0,0.3)" }],
    [[1, 2, 3], psi], { sync: "cmp-psi" });
  const impacts = await allRuns("kind = 'impact' and status = 'completed'");
  const groups = [["CSL", "rigid", "red"], ["VSL", "rigid", "orange"], ["CSL", "foam", "blue"], ["VSL", "foam", "cyan"]];
  const speeds = [...new Set(impacts.map((r) => r.impact_speed_m_s))].sort((a, b) => a - b);
  const col = (key) => groups.map(([m, cov]) => speeds.map((v) => {
    const hit = impacts.filter((r) => r.link_mode === m && r.covering === cov && r.impact_speed_m_s === v);
    return hit.length ? hit.reduce((a, r) => a + r[key], 0) / hit.length : null;
  }));
  const series = groups.map(([m, cov, color]) => ({ label: `${m}, ${cov}`, stroke: color, points: { show: true }, spanGaps: true }));
  plot(c, "hic", "HIC15 against impact speed (Figs. 16, 18)", "v [m/s]", series, [speeds, ...col("hic15")], { sync: "cmp" });
  plot(c, "peakforce", "peak contact force against impact speed", "v [m/s]", series, [speeds, ...col("peak_force_n")], { sync: "cmp" });
  $("#compare-note").textContent = `${motions.length} motion and ${impacts.length} impact runs in the database`;
  const table = $("#compare-table"); table.innerHTML = "";
  if (ids.length) {
    const runs = await api(`/runs/compare?ids=${ids.join(",")}`);
    const fields = ["id", "kind", "controller", "link_mode", "covering", "impact_speed_m_s", "hic15", "peak_force_n", "tip_deflection_rms_mm", "tracking_error_max_rad"];
    table.innerHTML = `<tr>${fields.map((f) => `<th>${f}</th>`).join("")}</tr>` +
      runs.map((r) => `<tr>${fields.map((f) => `<td>${typeof r[f] === "number" && !Number.isInteger(r[f]) ? fmt(r[f]) : (r[f] ?? "–")}</td>`).join("")}</tr>`).join("");
  }
  window.vsl.ready = true;
}

/* ---- routing ------------------------------------------------------------------------- */
function route() {
  if (!state.token) return;
  const [, page, arg] = (location.hash || "#/new").split("/");
  for (const p of document.querySelectorAll(".page")) p.hidden = true;
  const show = (id) => { $(id).hidden = false; };
  window.vsl.page = page || "new";
  if (page === "queue") { show("#page-queue"); loadQueue(); }
  else if (page === "runs") { show("#page-runs"); loadRuns(true); }
  else if (page === "run") { show("#page-run"); showRun(Number(arg)); }
  else if (page === "compare") { show("#page-compare"); showCompare(arg ? arg.split(",").map(Number) : []); }
  else if (page === "view") { show("#page-view"); if (window.vsl.showView) window.vsl.showView(); }
  else { show("#page-new"); previewMotion(); }
}
window.addEventListener("hashchange", route);
if (state.token) signIn(state.token);
