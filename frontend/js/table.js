// The dashboard's one table: <table class="data"> in a box that scrolls sideways inside
// the page (never the page itself), a caption, one header row (th scope="col") and a row
// per item; a column may hold the row's header (th scope="row"), be numeric (right
// aligned, header too) and label its cells for the phone layout (data-label).

import { el } from "./util.js";

/**
 * A column of a table.
 * @typedef {object} Column
 * @property {string|Node} head  what its header says
 * @property {(item: any) => any} cell  the content of its cell for one item (el() children)
 * @property {boolean} [rowHeader]  the cell is the row's header (th scope="row")
 * @property {boolean} [num]  a number: right-aligned, its header too
 * @property {string} [class]  more classes of its cells
 * @property {string} [label]  data-label of its cells (the phone layout's "label: value")
 * @property {(item: any) => object} [attrs]  more attributes of a cell (title, dataset…)
 */

/** The header row of `columns`. */
export function tableHead(columns) {
  return el("thead", {}, el("tr", {}, columns.map((c) =>
    el("th", { scope: "col", class: c.num ? "num" : null }, c.head))));
}

/** One row: the cells of `item` under `columns`; `attrs` are the row's (dataset, class). */
export function tableRow(item, columns, attrs = {}) {
  return el("tr", attrs, columns.map((c) => {
    const cls = [c.num ? "num" : "", c.class || ""].join(" ").trim() || null;
    return el(c.rowHeader ? "th" : "td", {
      scope: c.rowHeader ? "row" : null, class: cls, "data-label": c.label ?? null,
      ...(c.attrs ? c.attrs(item) : {}),
    }, c.cell(item));
  }));
}

/**
 * The table of `items` under `columns` in its scrolling box. Options: `id` and `class`
 * (added to "data") of the table, its `caption`, `row(item)` the attributes of an item's
 * row, `body` an existing tbody to fill (the runs list keeps its rows between polls).
 */
export function dataTable(items, columns, { id, class: cls, caption, row, body } = {}) {
  const tbody = body || el("tbody", {}, items.map((item) => tableRow(item, columns, row ? row(item) : {})));
  return el("div", { class: "table-scroll" },
    el("table", { class: cls ? `data ${cls}` : "data", id },
      caption ? el("caption", {}, caption) : null,
      tableHead(columns), tbody));
}
