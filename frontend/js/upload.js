// Upload a CSV: file picker or drag-and-drop, a preview table, and the server's
// validation error shown at its row and column.

import { api, ApiError } from "./api.js";
import { el, plural, setChildren } from "./util.js";

const PREVIEW_ROWS = 8;

/** Split CSV text into rows of cells (RFC 4180 quotes; CRLF or LF). */
export function parseCsv(text) {
  const rows = [];
  let row = [];
  let cell = "";
  let quoted = false;
  const src = text.replace(/^\uFEFF/, "");
  for (let i = 0; i < src.length; i++) {
    const c = src[i];
    if (quoted) {
      if (c === '"' && src[i + 1] === '"') { cell += '"'; i++; }
      else if (c === '"') quoted = false;
      else cell += c;
    } else if (c === '"') quoted = true;
    else if (c === ",") { row.push(cell); cell = ""; }
    else if (c === "\n" || c === "\r") {
      if (c === "\r" && src[i + 1] === "\n") i++;
      row.push(cell); rows.push(row); row = []; cell = "";
    } else cell += c;
  }
  if (cell !== "" || row.length) { row.push(cell); rows.push(row); }
  return rows;
}

/**
 * An upload panel. `kind` is "fleet" or "profile"; `endpoint` the POST URL; `onUploaded`
 * gets the created resource; `extra` (optional): `{ node, fields }`, a node shown beside
 * the name and a function returning more form fields `[[name, value], ...]`.
 */
export function uploadPanel({ kind, endpoint, templateHref, help, onUploaded, extra = null }) {
  const inputId = `${kind}-file`;
  const nameId = `${kind}-name`;
  const fileInput = el("input", { type: "file", id: inputId, accept: ".csv,text/csv",
    "aria-describedby": `${kind}-drop-help` });
  const nameInput = el("input", { type: "text", id: nameId, maxlength: 200,
    placeholder: "defaults to the file name", autocomplete: "off" });
  const submit = el("button", { type: "submit", class: "primary", disabled: true },
    `Upload ${kind}`);
  const status = el("p", { class: "upload-status", role: "status", "aria-live": "polite" });
  const errorBox = el("div", { class: "error-box", role: "alert", hidden: true });
  const preview = el("div", { class: "preview", "aria-live": "polite" });
  let file = null;
  let rows = [];

  const drop = el("div", { class: "dropzone", dataset: { kind } },
    el("p", { class: "dropzone-title" }, `Drop a ${kind} CSV here, or `,
      el("label", { for: inputId, class: "file-label" }, "choose a file")),
    fileInput,
    el("p", { id: `${kind}-drop-help`, class: "hint" }, help, " ",
      el("a", { href: templateHref, download: `${kind}_template.csv` },
        `Download a ${kind} CSV template`), "."));

  drop.addEventListener("dragover", (event) => {
    event.preventDefault();
    drop.classList.add("dragging");
  });
  drop.addEventListener("dragleave", () => drop.classList.remove("dragging"));
  drop.addEventListener("drop", (event) => {
    event.preventDefault();
    drop.classList.remove("dragging");
    const dropped = event.dataTransfer?.files?.[0];
    if (dropped) choose(dropped);
  });
  fileInput.addEventListener("change", () => {
    if (fileInput.files?.[0]) choose(fileInput.files[0]);
  });

  async function choose(chosen) {
    file = chosen;
    errorBox.hidden = true;
    status.textContent = "";
    if (!nameInput.value || nameInput.dataset.auto === "1") {
      nameInput.value = chosen.name.replace(/\.csv$/i, "");
      nameInput.dataset.auto = "1";
    }
    const text = await chosen.text();
    rows = parseCsv(text).filter((r) => r.some((c) => c.trim() !== ""));
    renderPreview(null);
    submit.disabled = false;
    status.textContent = `${chosen.name}: ${plural(Math.max(rows.length - 1, 0), "data row")} ready to upload.`;
  }
  nameInput.addEventListener("input", () => { nameInput.dataset.auto = "0"; });

  function renderPreview(error) {
    if (!rows.length) { setChildren(preview); return; }
    const [header, ...data] = rows;
    const badRow = error?.row ?? null;
    const badCol = error?.column ? header.findIndex((h) => h.trim() === error.column) : -1;
    const shown = new Set(data.slice(0, PREVIEW_ROWS).map((_, i) => i + 1));
    if (badRow && badRow >= 1 && badRow <= data.length) shown.add(badRow);
    const numbers = [...shown].sort((a, b) => a - b);
    const thead = el("tr", {}, el("th", { scope: "col" }, "row"),
      header.map((h, j) => el("th", { scope: "col", class: j === badCol ? "bad" : null }, h)));
    const body = [];
    let previous = 0;
    for (const n of numbers) {
      if (n > previous + 1) {
        body.push(el("tr", { class: "gap" },
          el("td", { colspan: header.length + 1 }, `… ${plural(n - previous - 1, "row")} …`)));
      }
      const cells = data[n - 1];
      const isBad = n === badRow;
      body.push(el("tr", { class: isBad ? "bad" : null, dataset: { row: n } },
        el("th", { scope: "row" }, String(n)),
        header.map((_, j) => el("td", {
          class: isBad && (badCol === -1 || j === badCol) ? "bad" : null,
        }, cells[j] ?? ""))));
      previous = n;
    }
    const caption = `Preview of ${file?.name ?? "the file"}: ${plural(data.length, "data row")}, ` +
      `${plural(header.length, "column")}` + (data.length > PREVIEW_ROWS ? `, first ${PREVIEW_ROWS} shown` : "");
    setChildren(preview, el("div", { class: "table-scroll" },
      el("table", { class: "preview-table" }, el("caption", {}, caption),
        el("thead", {}, thead), el("tbody", {}, body))));
    if (error?.row === 0 && badCol >= 0) preview.querySelector("th.bad")?.scrollIntoView?.({ block: "nearest" });
  }

  const form = el("form", { class: "upload-form", novalidate: true },
    drop,
    el("div", { class: "row" },
      el("label", { for: nameId }, "Name"), nameInput, extra ? extra.node : null, submit),
    status, errorBox, preview);

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    if (!file) return;
    const body = new FormData();
    body.append("file", file, file.name);
    if (nameInput.value.trim()) body.append("name", nameInput.value.trim());
    for (const [key, value] of extra ? extra.fields() : []) body.append(key, value);
    submit.disabled = true;
    status.textContent = `Uploading ${file.name}…`;
    errorBox.hidden = true;
    try {
      const created = await api(endpoint, { method: "POST", form: body });
      status.textContent = `Uploaded "${created.name}" (id ${created.id}).` +
        (created.duplicate_of ? ` Note: ${created.duplicate_of.message}.` : "");
      status.dataset.duplicateOf = created.duplicate_of ? String(created.duplicate_of.id) : "";
      file = null;
      rows = [];
      fileInput.value = "";
      nameInput.value = "";
      setChildren(preview);
      onUploaded?.(created);
    } catch (err) {
      status.textContent = "";
      showUploadError(err);
      submit.disabled = false;
    }
  });

  function showUploadError(err) {
    const located = err instanceof ApiError && (err.row !== null || err.column);
    setChildren(errorBox,
      el("p", { class: "error-title" }, "The server did not accept this file."),
      el("p", { class: "error-detail" }, err.message),
      located ? el("p", { class: "hint" }, "The problem is highlighted in the preview below.") : null);
    errorBox.hidden = false;
    renderPreview(err instanceof ApiError ? err.body : null);
  }

  return form;
}
