/* The runs table's view in the address: #/runs?filter=…&sort=…&columns=a,b&page=N. Every
   change of view is a new history entry, so a view can be bookmarked, shared, reloaded, and
   the browser's back button walks through the views. */

export const DEFAULT_SORT = "-id";

/** The view a hash query names: {filter, sort, columns (null: the remembered ones), page}. */
export function viewOf(params) {
  const page = Number.parseInt(params.get("page") || "1", 10);
  const columns = params.get("columns");
  return {
    filter: params.get("filter") || "",
    sort: params.get("sort") || DEFAULT_SORT,
    columns: columns === null ? null : columns.split(",").filter(Boolean),
    page: Number.isFinite(page) && page >= 1 ? page : 1,
  };
}

/** The hash of a view (defaults left out, so #/runs is the plain table). */
export function hashOf(view) {
  const q = new URLSearchParams();
  if (view.filter) q.set("filter", view.filter);
  if (view.sort && view.sort !== DEFAULT_SORT) q.set("sort", view.sort);
  if (view.columns) q.set("columns", view.columns.join(","));
  if (view.page > 1) q.set("page", String(view.page));
  const s = q.toString();
  return s ? `#/runs?${s}` : "#/runs";
}
