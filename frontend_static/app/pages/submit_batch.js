/* A batch larger than the server checks inline is accepted (202) and checked in the
   background: its progress where it was submitted until it is queued or refused. */

import { api, ApiError } from "../api.js";
import { $, fill, h } from "../dom.js";

/** Follow a pending batch (GET /queue/batches/{id}) to its queued item ids, or throw an
    ApiError listing each refused item. */
export async function followBatch(batch) {
  for (;;) {
    fill($("#submitted"), h("span", { class: "checking" },
      `checking with the safety interlock: ${batch.checked} of ${batch.total} items…`));
    if (batch.state === "queued") return batch.item_ids;
    if (batch.state === "refused") {
      const n = batch.refused.length;
      throw new ApiError(`the interlock refused ${n} item${n === 1 ? "" : "s"} of ${batch.total}; ` +
        "nothing was queued: " + batch.refused.map((r) => `${r.path}: ${r.message}`).join("; "),
        422, batch.refused);
    }
    if (batch.state === "failed") throw new ApiError(batch.error, 500, []);
    await new Promise((done) => setTimeout(done, 500));
    batch = await api(`/queue/batches/${batch.id}`);
  }
}
