/* E-STOP, as a classic script with no imports: it works even if a module of the dashboard
   fails to load. The modules show the outcome (safety.js sets window.vsl.onEstop). */
"use strict";
(function estop() {
  const vsl = (window.vsl = window.vsl || {});
  async function press() {
    let outcome;
    try {
      const r = await fetch("/api/v1/rig/estop", {
        method: "POST", headers: { Authorization: `Bearer ${sessionStorage.getItem("vsl_token")}` } });
      let body = {};
      try { body = await r.json(); } catch { body = { message: r.statusText }; }
      outcome = r.ok ? { ok: true, status: body }
        : { ok: false, error: { message: body.message || r.statusText, status: r.status, errors: body.errors || [] } };
    } catch (e) {
      outcome = { ok: false, error: { message: e.message, status: undefined, errors: [] } };
    }
    if (vsl.onEstop) vsl.onEstop(outcome);
    else if (!outcome.ok) window.alert(`E-STOP NOT CONFIRMED: ${outcome.error.message}`);
    if (vsl.refreshRig) vsl.refreshRig();
  }
  document.getElementById("estop").addEventListener("click", press);
})();
