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

const RETRIES_429 = 5;

/** fetch, retried after `Retry-After` while the answer is 429: the server keeps a budget of
    expensive requests per token (VSL_LAB_EXPENSIVE_REQUESTS_PER_TOKEN), and a page that asks
    for many series at once waits its turn rather than failing. Other answers pass through. */
async function fetchWithin(url, init) {
  for (let attempt = 0; ; attempt += 1) {
    const r = await fetch(url, init);
    const after = r.headers.get("Retry-After"); // budgets say when; the sign-in limiter not
    if (r.status !== 429 || after === null || attempt >= RETRIES_429) return r;
    const wait = Math.min(10, Math.max(0.2, Number(after) || 1));
    await new Promise((done) => setTimeout(done, 1000 * wait * (0.5 + Math.random())));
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
  const r = await fetchWithin(API + path, init);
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
