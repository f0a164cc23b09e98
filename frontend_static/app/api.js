/* The REST API under /api/v1, with the bearer token kept in sessionStorage. */

export const API = "/api/v1";
export const session = { token: sessionStorage.getItem("vsl_token"), me: null, ready: false };

/** An error answer: message, HTTP status and the per-field errors. */
export class ApiError extends Error {
  constructor(message, status, errors = []) {
    super(message);
    this.status = status;
    this.errors = errors;
  }
}

/** fetch API + path; `opts.json` is sent as a JSON body. JSON answers are parsed. */
export async function api(path, opts = {}) {
  const headers = { Authorization: `Bearer ${session.token}`, ...(opts.headers || {}) };
  const init = { ...opts, headers };
  if (opts.json !== undefined) {
    headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(opts.json);
    delete init.json;
  }
  const r = await fetch(API + path, init);
  if (!r.ok) {
    let body;
    try { body = await r.json(); } catch { body = { message: r.statusText }; }
    throw new ApiError(body.message || r.statusText || `HTTP ${r.status}`, r.status, body.errors || []);
  }
  return (r.headers.get("content-type") || "").includes("json") ? r.json() : r;
}

export const post = (path, json) => api(path, { method: "POST", ...(json === undefined ? {} : { json }) });

/** A whole error for a person: the message, the fields' messages and the HTTP status. */
export function reason(e) {
  if (e.status === undefined) return `could not reach the server (${e.message})`;
  const fields = (e.errors || []).filter((f) => f.message && !e.message.includes(f.message))
    .map((f) => `${f.path}: ${f.message}`);
  return `${e.message}${fields.length ? ` (${fields.join("; ")})` : ""} (HTTP ${e.status})`;
}
