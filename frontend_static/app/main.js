/* VSL Lab dashboard: sign in and out, the page router (#/new, #/queue, #/runs, #/run/12,
   #/compare?ids=1,2, #/view,
   #/calibrations, #/calibration/3, #/campaigns, #/campaign/4), and the start of the rig panel and the event stream. */

import { api, session } from "./api.js";
import { $, $$ } from "./dom.js";
import { stopEvents, streamEvents } from "./events.js";
import { loadRegistry } from "./registry.js";
import { initRig, pollRig } from "./rig.js";
import { fail, initSafety } from "./safety.js";
import { showCalibration, showCalibrations } from "./pages/calibrations.js";
import { showCampaign, showCampaigns } from "./pages/campaign.js";
import { initCompare, showCompare } from "./pages/compare.js";
import { initHistory } from "./pages/history.js";
import { initQueue, showQueue } from "./pages/queue.js";
import { showRun } from "./pages/run.js";
import { initRuns, showRuns } from "./pages/runs.js";
import { initSubmit, showSubmit } from "./pages/submit.js";
import { initView, showView } from "./pages/view.js";

window.vsl = Object.assign(window.vsl || {}, { plots: {}, series: null, ready: false, api });

const PAGES = {
  new: ["#page-new", () => showSubmit()],
  queue: ["#page-queue", (_arg, params) => showQueue(params)],
  runs: ["#page-runs", (_arg, params) => showRuns(params)],
  run: ["#page-run", (arg) => showRun(Number(arg))],
  compare: ["#page-compare", (arg, params) => showCompare(arg ? new URLSearchParams({ ids: arg }) : params)],
  view: ["#page-view", () => showView()],
  calibrations: ["#page-calibrations", () => showCalibrations()],
  calibration: ["#page-calibration", (arg) => showCalibration(Number(arg))],
  campaigns: ["#page-campaigns", () => showCampaigns()],
  campaign: ["#page-campaign", (arg, params) => showCampaign(Number(arg), params)],
};

function route() {
  if (!session.token || !session.me || !session.ready) return; // signIn routes once ready
  const [path, query] = (location.hash || "#/new").slice(1).split("?");
  const [, name, arg] = path.split("/");
  const page = PAGES[name] ? name : "new";
  for (const p of $$(".page")) p.hidden = true;
  for (const a of $$("#nav a")) a.classList.toggle("current", a.getAttribute("href") === `#/${page}`);
  const [id, show] = PAGES[page];
  $(id).hidden = false;
  window.vsl.page = page;
  Promise.resolve(show(arg, new URLSearchParams(query || ""))).catch((e) => console.error(e));
}

function signedOut(message) {
  stopEvents();
  session.token = null;
  session.ready = false;
  session.me = null;
  sessionStorage.removeItem("vsl_token");
  $("#app").hidden = true; $("#nav").hidden = true; $("#signout").hidden = true; $("#signin").hidden = false;
  $("#who").textContent = "";
  $("#signin-error").textContent = message;
}

async function signIn(token) {
  session.token = token;
  const registryLoaded = loadRegistry().then(() => null, (e) => e); // in parallel with /me
  try {
    session.me = await api("/me");
  } catch (e) {
    session.token = null;
    session.me = null;
    $("#signin-error").textContent = e.status === 401 ? "That token is unknown or revoked." : e.message;
    return;
  }
  sessionStorage.setItem("vsl_token", token);
  $("#who").textContent = `${session.me.name} (${session.me.role})`;
  $("#signin").hidden = true; $("#app").hidden = false; $("#nav").hidden = false; $("#signout").hidden = false;
  $("#signin-error").textContent = "";
  pollRig();
  streamEvents(() => signedOut("Your token was revoked or is unknown: sign in again."));
  const failed = await registryLoaded;
  if (failed) fail("Loading the metric registry", failed);
  session.ready = true;
  route();
}

initSafety();
initRig();
initSubmit();
initQueue();
initHistory();
initRuns();
initCompare();
initView();
$("#signin-form").addEventListener("submit", (ev) => { ev.preventDefault(); signIn($("#token").value.trim()); });
$("#signout").addEventListener("click", () => signedOut("Signed out."));
window.addEventListener("hashchange", route);
if (session.token) signIn(session.token);
