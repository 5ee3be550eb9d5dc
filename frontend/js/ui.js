// Small DOM and formatting helpers shared by the pages (no framework).

export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === null || v === undefined || v === false) continue;
    if (k === "class") el.className = v;
    else if (k === "text") el.textContent = v;
    // through the CSSOM: a style attribute is inline style, which the console's CSP blocks
    else if (k === "style") el.style.cssText = String(v);
    else if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (v === true) el.setAttribute(k, "");
    else el.setAttribute(k, String(v));
  }
  for (const c of children.flat(Infinity)) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

export function fmt(value, digits = 1) {
  if (value === null || value === undefined || value === "") return "—";
  if (typeof value === "number") {
    if (!Number.isFinite(value)) return "—";
    // -0.3 at 0 digits is "0", not "-0" (an idle ICE's torque hovers around zero).
    if (Number(value.toFixed(digits)) === 0) value = 0;
    return value.toLocaleString("en-GB", { minimumFractionDigits: digits, maximumFractionDigits: digits });
  }
  return String(value);
}

// A parameter value as an engineer types it: up to 6 significant digits, no grouping.
export function fmtValue(value) {
  if (typeof value === "number" && Number.isFinite(value)) return String(Number(value.toPrecision(6)));
  if (value === null || value === undefined) return "—";
  return String(value);
}

// "ui_short" for ".../data/cycles/ui_short.csv" (uploads reach the worker as a path).
export function cycleLabel(cycle) {
  return cycle ? String(cycle).split("/").pop().replace(/\.csv$/, "") : "";
}

export function fmtTime(epochS) {
  if (!epochS) return "—";
  const d = new Date(epochS * 1000);
  return d.toISOString().replace("T", " ").slice(0, 19) + " UTC";
}

// Sign and magnitude: -12 s is "-12 s" (not "-1 min 48 s"); 359.6 s is "6 min 0 s".
export function fmtDuration(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return "—";
  const sign = s < 0 ? "-" : "";
  const a = Math.abs(s);
  const total = Math.round(a);  // round first: 359.6 s is 6 min 0 s, not 5 min 60 s
  if (a < 10 && a !== total) return `${sign}${fmt(a, 3)} s`;
  if (total === 0) return "0 s";
  const m = Math.floor(total / 60);
  const sec = total - m * 60;
  return sign + (m ? `${m} min ${sec} s` : `${sec} s`);
}

// Display state: "offline" when the bench is not alive, else the worker's run state.
export function benchState(bench) {
  if (!bench || !bench.alive) return "offline";
  return (bench.status && bench.status.state) || "idle";
}

export function stateBadge(state) {
  return h("span", { class: `badge state-${state}`, "data-state": state }, state);
}

export function progressBar(fraction, label) {
  const pct = Math.max(0, Math.min(100, (fraction || 0) * 100));
  return h("div", { class: "progress", role: "progressbar", "aria-label": label || "cycle progress",
    "aria-valuemin": 0, "aria-valuemax": 100, "aria-valuenow": pct.toFixed(0) },
  h("div", { class: "progress-fill", style: `width:${pct.toFixed(1)}%` }),
  h("span", { class: "progress-text" }, `${pct.toFixed(0)} %`));
}

let toastTimer = null;
export function toast(message, kind = "info") {
  const el = document.getElementById("toast");
  el.textContent = message;
  el.title = message;  // the bar shows two lines at most
  el.className = `show ${kind}`;
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => { el.className = ""; }, 4000);
}

// A small line plot as inline SVG: x/y arrays, fixed size, axes labelled with the maxima.
// `xLabel` overrides the right-hand label (the x span of the points): a decimated trace may end
// before the cycle does, so callers pass the cycle's own duration to show one figure.
export function linePlot(xs, ys, { width = 280, height = 80, label = "", yUnit = "", xLabel = null } = {}) {
  const ns = "http://www.w3.org/2000/svg";
  const svg = document.createElementNS(ns, "svg");
  svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
  svg.setAttribute("width", width);
  svg.setAttribute("height", height);
  svg.setAttribute("role", "img");
  svg.setAttribute("aria-label", label);
  svg.classList.add("plot");
  if (!xs.length) return svg;
  const pad = 4;
  const x0 = xs[0], x1 = xs[xs.length - 1] || 1;
  const yMax = Math.max(...ys, 1e-9);
  const sx = (x) => pad + ((x - x0) / (x1 - x0 || 1)) * (width - 2 * pad);
  const sy = (y) => height - pad - (y / yMax) * (height - 2 * pad - 10);
  const pts = xs.map((x, i) => `${sx(x).toFixed(1)},${sy(ys[i]).toFixed(1)}`).join(" ");
  const base = document.createElementNS(ns, "line");
  base.setAttribute("x1", pad); base.setAttribute("x2", width - pad);
  base.setAttribute("y1", height - pad); base.setAttribute("y2", height - pad);
  base.setAttribute("class", "axis");
  const line = document.createElementNS(ns, "polyline");
  line.setAttribute("points", pts);
  line.setAttribute("class", "trace");
  const top = document.createElementNS(ns, "text");
  top.setAttribute("x", pad); top.setAttribute("y", 10);
  top.setAttribute("class", "plot-label");
  top.textContent = `max ${yMax.toFixed(0)} ${yUnit}`;
  const right = document.createElementNS(ns, "text");
  right.setAttribute("x", width - pad); right.setAttribute("y", 10);
  right.setAttribute("text-anchor", "end");
  right.setAttribute("class", "plot-label");
  right.textContent = xLabel ?? `${Math.round(x1 - x0)} s`;
  svg.append(base, line, top, right);
  return svg;
}

export function field(labelText, input, hint) {
  const id = input.id || `f-${Math.random().toString(36).slice(2, 9)}`;
  input.id = id;
  return h("div", { class: "field" }, h("label", { for: id }, labelText), input,
    hint ? h("small", { class: "hint" }, hint) : null);
}

// Bench remembered across pages (console, parameters).
export function currentBench() { return localStorage.getItem("hevbench.bench"); }
export function setCurrentBench(name) { if (name) localStorage.setItem("hevbench.bench", name); }
