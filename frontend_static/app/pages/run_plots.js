/* The run page's charts: motion (angle, error, velocity vs VC, tip deflection, torque, stiffness
   and pressure on their own axes; every chart's plotting area lined up with the others') and
   impact (force and head acceleration with the HIC window shaded, tip deflection). Every axis
   is labelled with its quantity and unit. */

import { fmt } from "../dom.js";
import { plot, shade } from "../plots.js";

const G = 9.8; // m/s², as the paper (vsl.safety.G_PAPER)
const deg = (a) => a.map((x) => (x * 180) / Math.PI);

export function motionPlots(c, run, s) {
  const t = s.t_s, ch = s.channels, ids = [run.id];
  const x = { label: "time t [s]" };
  const err = ch.q1_rad.map((q, i) => ((q - ch.q1_ref_rad[i]) * 180) / Math.PI);
  plot(c, "angle", `run ${run.id}: hub angle vs reference`, { x, runIds: ids, alignRight: true, data: [t, deg(ch.q1_rad), deg(ch.q1_ref_rad)],
    ys: [{ label: "hub angle [deg]", series: [{ label: "q1 [deg]", stroke: "blue" }, { label: "q_d [deg]", stroke: "black", dash: [5, 5] }] }] });
  plot(c, "error", `run ${run.id}: tracking error`, { x, runIds: ids, alignRight: true, data: [t, err],
    ys: [{ label: "error q1 − q_d [deg]", series: [{ label: "e [deg]", stroke: "red" }] }] });
  const vc = run.v_max_rad_s;
  plot(c, "velocity", `run ${run.id}: hub velocity vs VC`, { x, runIds: ids, alignRight: true, data: [t, ch.q1_dot_rad_s, t.map(() => vc)],
    ys: [{ label: "hub velocity [rad/s]", series: [{ label: "q̇1 [rad/s]", stroke: "blue" }, { label: "VC [rad/s]", stroke: "red", dash: [4, 4] }] }] });
  plot(c, "tip", `run ${run.id}: tip deflection, ψ = ${fmt(run.tip_deflection_rms_mm)} mm`, { x, runIds: ids, alignRight: true,
    data: [t, ch.tip_deflection_m.map((v) => v * 1000)], ys: [{ label: "tip deflection δ_t [mm]", series: [{ label: "δ_t [mm]", stroke: "green" }] }] });
  plot(c, "torque", `run ${run.id}: motor torque`, { x, runIds: ids, alignRight: true, data: [t, ch.torque_nm],
    ys: [{ label: "torque τ [N·m]", series: [{ label: "τ [N·m]", stroke: "purple" }] }] });
  plot(c, "stiffness", `run ${run.id}: link stiffness and pressure`, { x, runIds: ids, alignRight: true,
    data: [t, ch.k_link_n_per_m, ch.pressure_pa.map((v) => v / 1000)],
    ys: [{ label: "link stiffness K_L [N/m]", scale: "k", series: [{ label: "K_L [N/m]", stroke: "brown" }] },
      { label: "pressure p [kPa]", scale: "kpa", series: [{ label: "p [kPa]", stroke: "#555", dash: [6, 3] }] }] });
}

export function impactPlots(c, run, s) {
  const t = s.t_s, ch = s.channels, ids = [run.id];
  const w = (run.metrics_extra || {}).hic_window_s || [0, 0];
  const ms = t.map((v) => v * 1000);
  const x = { label: "time t [ms]" };
  const hooks = shade(w[0] * 1000, w[1] * 1000);
  plot(c, "force", `run ${run.id}: contact force (HIC window shaded)`, { x, runIds: ids, hooks, data: [ms, ch.contact_force_n],
    ys: [{ label: "contact force F [N]", series: [{ label: "F [N]", stroke: "red" }] }] });
  plot(c, "accel", `run ${run.id}: head acceleration, HIC15 = ${fmt(run.hic15)} (window shaded)`, { x, runIds: ids, hooks,
    data: [ms, ch.head_accel_m_s2.map((v) => Math.abs(v) / G)],
    ys: [{ label: "head acceleration |a| [g]", series: [{ label: "|a| [g]", stroke: "blue" }] }] });
  plot(c, "impact-tip", `run ${run.id}: tip deflection`, { x, runIds: ids, data: [ms, ch.tip_deflection_m.map((v) => v * 1000)],
    ys: [{ label: "tip deflection δ_t [mm]", series: [{ label: "δ_t [mm]", stroke: "green" }] }] });
}
