/* The metrics and parameters of runs (names, labels, units, kinds, enum values) and the state
   words, from GET /api/v1/registry: the dashboard types none of them by hand. */

import { api } from "./api.js";

export const registry = { metrics: [], parameters: [], states: { queue: [], run: [] }, byName: new Map() };

export async function loadRegistry() {
  const r = await api("/registry");
  Object.assign(registry, r);
  registry.byName = new Map([...r.metrics.map((m) => [m.name, { ...m, role: "metric" }]),
    ...r.parameters.map((p) => [p.name, { ...p, role: "parameter" }])]);
  return registry;
}

export const field = (name) => registry.byName.get(name);

/** "HIC15", "impact speed [m/s]": a field's label with its unit, for axes and headers. */
export function label(name) {
  const f = field(name);
  if (!f) return name.replaceAll("_", " ");
  return f.unit ? `${f.label} [${f.unit}]` : f.label;
}

export const numeric = (f) => f.role === "metric" || f.type === "number" || f.type === "integer";
export const ofKind = (list, kind) => list.filter((f) => !f.kinds || !f.kinds.length || f.kinds.includes(kind));
