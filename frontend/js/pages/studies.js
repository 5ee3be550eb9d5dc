// Design studies (docs/studies.md): the study files the backend offers, launching one on the
// backend's scheduler (operators and admins), the studies with their state and progress, and
// one study's results table and plots (#/studies/<id>). Polls while the page is open.

import { del, get, post } from "../api.js";
import { field, fmtTime, h, progressBar, stateBadge, toast } from "../ui.js";

const POLL_MS = 1500;
const PAGE_ROWS = 50;
const ACTIVE = ["queued", "running", "cancelling"];
const RESUMABLE = ["cancelled", "failed", "interrupted"];
const VIEWER_WHY = "viewer role: read only";
const PICK_KEY = "hevbench.studyFile";  // the study file last launched (this tab)

const enc = encodeURIComponent;

function progressOf(s) {
  const p = s.progress || {};
  const total = p.total || 0;
  const done = p.done || 0;
  const bar = progressBar(total ? done / total : 0, `progress of study ${s.id}`);
  const bits = [`${done} / ${total} points`];
  if (p.failed) bits.push(`${p.failed} failed`);
  if (p.cached) bits.push(`${p.cached} from cache`);
  bar.querySelector(".progress-text").textContent = bits.join(" · ");
  bar.classList.add("study-progress");
  if (p.failed) bar.classList.add("with-failed");
  return bar;
}

function cell(v) {
  if (v === null || v === undefined) return "—";
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : String(Number(v.toPrecision(4)));
  return String(v);
}

// The launch form: pick a study file, see what it runs, launch it; upload another file.
function launchCard(ctx, files, pick, onLaunched, reload) {
  const canRun = ctx.me.role !== "viewer";
  const usable = files.filter((f) => !f.error);
  const select = h("select", { id: "study-file", name: "file", disabled: !files.length },
    files.map((f) => h("option", { value: f.name },
      f.error ? `${f.name} (does not validate)` : `${f.name} — ${f.design.replace("_", " ")}, ${f.points} points${f.source === "uploaded" ? `, uploaded by ${f.owner}` : ""}`)));
  const wanted = pick || sessionStorage.getItem(PICK_KEY);
  const first = usable.find((f) => f.name === wanted) || usable[0];
  if (first) select.value = first.name;
  const about = h("dl", { class: "kv compact", id: "study-file-about" });
  const launch = h("button", { type: "submit", class: "primary", id: "study-launch" }, "Launch study");
  const why = h("small", { class: "why", id: "launch-why" });
  const msg = h("div", { id: "launch-msg", "aria-live": "polite" });
  // what keeps Launch disabled, "" when nothing does
  const launchWhy = (f) => (!canRun ? VIEWER_WHY : !f ? "no study file" : f.error ? "this study file does not validate" : "");
  const showAbout = () => {
    const f = files.find((x) => x.name === select.value);
    const reason = launchWhy(f);
    launch.disabled = !!reason;
    launch.title = reason;
    why.textContent = reason;
    about.replaceChildren();
    if (!f) return;
    if (f.error) { about.append(h("dt", {}, "Problem"), h("dd", {}, h("pre", { class: "error reason" }, f.error))); return; }
    const row = (k, v) => [h("dt", {}, k), h("dd", {}, v)];
    about.append(...row("Description", f.description || "—"), ...row("Vehicle", f.vehicle),
      ...row("Cycles", f.cycles.join(", ")), ...row("Time step", `${f.dt_s * 1000} ms`),
      ...row("Factors", f.factors.join(", ")), ...row("Objectives", f.objectives.join(", ")));
  };
  select.addEventListener("change", showAbout);
  showAbout();
  const form = h("form", { class: "card", "aria-labelledby": "launch-title" },
    h("h2", { id: "launch-title" }, "Launch a study"),
    usable.length ? null : h("p", { class: "empty" }, "No study file validates: upload one."),
    field("Study file", select), about,
    h("div", { class: "form-actions" }, launch, why),
    msg);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    msg.replaceChildren();
    launch.disabled = true;
    try {
      sessionStorage.setItem(PICK_KEY, select.value);
      const s = await post("/api/studies", { file: select.value });
      toast(`Study ${s.id} launched`, "ok");
      onLaunched(s.id);
    } catch (e) {
      msg.append(h("pre", { class: "error reason", role: "alert" }, e.message));
    } finally { showAbout(); }
  });
  return h("div", { class: "study-top" }, form, uploadCard(ctx, reload));
}

function uploadCard(ctx, reload) {
  const canRun = ctx.me.role !== "viewer";
  const fileIn = h("input", { id: "study-upload-file", name: "file", type: "file", accept: ".yaml,.yml", required: true, disabled: !canRun });
  const msg = h("div", { id: "study-upload-msg", "aria-live": "polite" });
  const form = h("form", { class: "card", "aria-labelledby": "study-upload-title" },
    h("h2", { id: "study-upload-title" }, "Upload a study file"),
    h("p", { class: "hint" }, "A study YAML (docs/studies.md): checked before it is kept; a problem is named with its place."),
    field("Study YAML", fileIn),
    h("div", { class: "form-actions" },
      h("button", { type: "submit", disabled: !canRun, title: canRun ? "" : VIEWER_WHY }, "Upload"),
      canRun ? null : h("small", { class: "why" }, VIEWER_WHY)),
    msg);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    msg.replaceChildren();
    if (!fileIn.files.length) { msg.append(h("p", { class: "error" }, "Choose a file.")); return; }
    const fd = new FormData();
    fd.append("file", fileIn.files[0]);
    try {
      const f = await post("/api/studies/files", undefined, { form: fd });
      toast(`Study file ${f.name} uploaded`, "ok");
      await reload(f.name);
    } catch (e) {
      msg.append(h("pre", { class: "error reason", role: "alert" }, e.message));
    }
  });
  return form;
}

// Cancel / Resume / Delete of one study, as its state and the user's role allow.
function actions(ctx, s, refresh) {
  const canRun = ctx.me.role !== "viewer";
  const title = canRun ? "" : VIEWER_WHY;
  const act = (label, fn, cls = "") => h("button", { type: "button", class: cls, disabled: !canRun, title,
    "aria-label": `${label} study ${s.id}`, onclick: async () => {
      try { await fn(); await refresh(); } catch (e) { toast(e.message, "error"); }
    } }, label);
  const out = [];
  if (["queued", "running"].includes(s.state)) {
    out.push(act("Cancel", () => post(`/api/studies/${enc(s.id)}/cancel`), "danger"));
  }
  if (RESUMABLE.includes(s.state)) out.push(act("Resume", () => post(`/api/studies/${enc(s.id)}/resume`)));
  if (!ACTIVE.includes(s.state) && (s.started_by === ctx.me.username || ctx.me.role === "admin")) {
    out.push(act("Delete", async () => {
      if (!confirm(`Delete study ${s.id} and its results?`)) return;
      await del(`/api/studies/${enc(s.id)}`);
      if (location.hash.includes(s.id)) location.hash = "#/studies";
    }, "link danger"));
  }
  return out.length ? h("div", { class: "row-actions" }, out) : null;
}

function studiesTable(ctx, studies, selected, refresh) {
  if (!studies.length) return h("p", { class: "empty", id: "studies-empty" }, "No study launched yet.");
  return h("div", { class: "table-wrap" }, h("table", { class: "data studies", id: "studies" },
    h("thead", {}, h("tr", {}, ["Study", "File", "State", "Progress", "Launched", "By", ""].map((c) => h("th", { scope: "col" }, c)))),
    h("tbody", {}, studies.map((s) => h("tr", { "data-study": s.id, class: s.id === selected ? "selected" : "" },
      h("th", { scope: "row" }, h("a", { href: `#/studies/${enc(s.id)}` }, s.id)),
      h("td", {}, s.file),
      h("td", {}, stateBadge(s.state)),
      h("td", {}, progressOf(s)),
      h("td", {}, fmtTime(s.created_at)),
      h("td", {}, s.started_by),
      h("td", {}, actions(ctx, s, refresh)))))));
}

// One study: state, reason, progress, plots, the results table (paged).
const PLOT_NAMES = { "study.png": "Factor effects", "pareto.png": "Pareto front",
  "fig5_points.png": "ICE operating points of chosen points (paper Fig. 5)" };

function detailView(ctx, s, refresh) {
  const base = `/api/studies/${enc(s.id)}/files`;
  const stamp = enc(String((s.progress && s.progress.updated_at) || s.ended_at || ""));
  const pics = s.plots.filter((p) => p.endsWith(".png"));
  const links = [];
  if (s.plots.includes("index.html")) links.push(h("a", { href: `${base}/index.html`, target: "_blank", rel: "noopener" }, "the study's page"));
  links.push(h("a", { href: `${base}/results.csv`, download: `${s.id}.csv` }, "results.csv"));
  links.push(h("a", { href: `${base}/study.log`, target: "_blank", rel: "noopener" }, "study.log"));
  return h("section", { class: "card study-detail", id: "study-detail", "data-study": s.id, "aria-labelledby": "study-title" },
    h("header", { class: "bench-head" }, h("h2", { id: "study-title" }, `Study ${s.id}`), stateBadge(s.state)),
    h("dl", { class: "kv compact" },
      h("dt", {}, "File"), h("dd", {}, `${s.file} (${s.source})`),
      h("dt", {}, "Launched"), h("dd", {}, `${fmtTime(s.created_at)} by ${s.started_by}`),
      h("dt", {}, "Ended"), h("dd", {}, fmtTime(s.ended_at))),
    s.reason ? h("pre", { class: `reason ${s.state === "failed" ? "error" : ""}`, id: "study-reason" }, s.reason) : null,
    progressOf(s),
    h("div", { class: "row-actions study-links" }, actions(ctx, s, refresh), links),
    pics.length ? h("div", { class: "study-plots", id: "study-plots" }, pics.map((p) =>
      h("figure", {}, h("img", { src: `${base}/${p}?v=${stamp}`, alt: `${PLOT_NAMES[p] || p} of study ${s.id}` }),
        h("figcaption", {}, PLOT_NAMES[p] || p))))
      : h("p", { class: "hint" }, ACTIVE.includes(s.state) ? "The plots come when the study ends." : "No plots."),
    h("div", { id: "study-results" }, h("p", { class: "hint" }, "Loading the results…")));
}

async function loadResults(slot, s, offset, again) {
  const r = await get(`/api/studies/${enc(s.id)}/results?offset=${offset}&limit=${PAGE_ROWS}`);
  const first = r.total ? offset + 1 : 0;
  const last = offset + r.rows.length;
  const pager = h("div", { class: "form-actions pager" },
    h("button", { type: "button", disabled: offset <= 0, onclick: () => again(Math.max(0, offset - PAGE_ROWS)) }, "Previous rows"),
    h("span", { id: "results-range" }, `rows ${first}–${last} of ${r.total}${r.complete ? "" : " so far"}`),
    h("button", { type: "button", disabled: last >= r.total, onclick: () => again(offset + PAGE_ROWS) }, "Next rows"));
  if (!r.columns.length) { slot.replaceChildren(h("p", { class: "empty" }, "No results yet.")); return; }
  slot.replaceChildren(h("h3", {}, "Results"), pager, h("div", { class: "table-wrap" },
    h("table", { class: "data results", id: "results-table" },
      h("thead", {}, h("tr", {}, r.columns.map((c) => h("th", { scope: "col" }, c.replace(/^factor\./, ""))))),
      h("tbody", {}, r.rows.map((row) => h("tr", { class: row.error ? "refused" : "" },
        r.columns.map((c) => h("td", { title: c === "error" && row.error ? row.error : null }, cell(row[c])))))))));
}

export async function render(root, ctx) {
  const selected = ctx.path[0] || null;
  const top = h("div", {});
  const list = h("section", { class: "card", "aria-labelledby": "studies-title" }, h("h2", { id: "studies-title" }, "Studies"));
  const listSlot = h("div", {});
  list.append(listSlot);
  const detailSlot = h("div", {});
  root.append(h("h1", {}, "Studies"), top, list, detailSlot);
  let timer = null;
  let gone = false;
  let shown = "";  // what the detail shows: re-drawn only when the study moved on
  let offset = 0;

  async function loadFiles(pick = null) {
    const files = await get("/api/studies/files");
    top.replaceChildren(launchCard(ctx, files, pick, (id) => { location.hash = `#/studies/${enc(id)}`; }, loadFiles));
  }

  async function refresh() {
    const studies = await get("/api/studies");
    if (gone) return;
    listSlot.replaceChildren(studiesTable(ctx, studies, selected, refresh));
    if (!selected) return;
    const s = studies.find((x) => x.id === selected);
    if (!s) { detailSlot.replaceChildren(h("p", { class: "error" }, `No study ${selected}.`)); return; }
    const key = JSON.stringify([s.state, s.progress, s.plots, s.reason]);
    if (key === shown) return;
    shown = key;
    const view = detailView(ctx, s, refresh);
    detailSlot.replaceChildren(view);
    const slot = view.querySelector("#study-results");
    const again = async (o) => { offset = o; await loadResults(slot, s, offset, again); };
    await again(offset);
  }

  async function poll() {
    try { await refresh(); } catch (e) { if (!gone) toast(e.message, "error"); }
    if (!gone) timer = setTimeout(poll, POLL_MS);
  }
  await loadFiles();
  await poll();
  return () => { gone = true; clearTimeout(timer); };
}
