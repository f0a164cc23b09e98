/* The server's event stream (fetch, so that the token travels in a header), resumed with
   Last-Event-ID; each event goes to the listeners of its type. */

import { API, session } from "./api.js";
import { sleep } from "./dom.js";

const listeners = new Map();
let generation = 0;
let controller = null;

/** End the stream (on sign-out). */
export function stopEvents() {
  generation += 1;
  if (controller) controller.abort();
}

/** Call `fn(data)` for each event of `type` ("item", "progress", "queue", "rig"). */
export function on(type, fn) {
  if (!listeners.has(type)) listeners.set(type, []);
  listeners.get(type).push(fn);
}

function dispatch(block) {
  const ev = {};
  for (const line of block.split("\n")) {
    if (line.startsWith("id: ")) ev.id = Number(line.slice(4));
    else if (line.startsWith("event: ")) ev.type = line.slice(7);
    else if (line.startsWith("data: ")) ev.data = JSON.parse(line.slice(6));
  }
  if (ev.type) for (const fn of listeners.get(ev.type) || []) fn(ev.data);
  return ev.id;
}

/** Read the stream while signed in; `onRevoked()` when the server refuses the token. */
export async function streamEvents(onRevoked) {
  let last = null;
  const mine = ++generation;
  while (session.token && mine === generation) {
    try {
      controller = new AbortController();
      const headers = { Authorization: `Bearer ${session.token}` };
      if (last) headers["Last-Event-ID"] = String(last);
      const r = await fetch(`${API}/events`, { headers, signal: controller.signal });
      if (r.status === 401) { onRevoked(); return; }
      const reader = r.body.getReader();
      const dec = new TextDecoder();
      let buf = "";
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buf += dec.decode(value, { stream: true });
        let i;
        while ((i = buf.indexOf("\n\n")) >= 0) {
          const id = dispatch(buf.slice(0, i));
          buf = buf.slice(i + 2);
          if (id) last = id;
        }
      }
    } catch { /* reconnect below */ }
    await sleep(1000);
  }
}
