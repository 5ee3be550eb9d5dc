// The console's live numbers: one tile per channel (in operator units) and the loop-health
// tile (real time: overruns, lateness, jitter; accelerated/offline: the pace achieved), with
// what this browser knows about each run (pace, factor, telemetry drops at its start).

import { get } from "../api.js";
import { fmt, h } from "../ui.js";
import { display, formatValue } from "../units.js";
import { completionText, iceLabel } from "../pages/history.js";

// name, label, SI unit (shown in operator units, units.js), digits; OPTIONAL tiles only show
// when the run's frames carry them (the thermal ICE's temperatures: not with map/FMU/bench).
const TILES = [
  ["speed_target_mps", "Speed target", "m/s", 1],
  ["speed_mps", "Speed actual", "m/s", 1],
  ["soc", "SOC", "1", 2],
  ["battery_power_w", "Battery power", "W", 1],
  ["ice_torque_nm", "ICE torque", "N*m", 0],
  ["ice_speed_rad_s", "ICE speed", "rad/s", 0],
  ["em_torque_nm", "EM torque", "N*m", 0],
  ["em_speed_rad_s", "EM speed", "rad/s", 0],
  ["gear", "Gear", "1", 0],
  ["hev_mode", "HEV mode", "1", 0],
  ["fuel_mass_kg", "Fuel used", "kg", 1],
  ["coolant_temp_k", "Coolant", "K", 1],
  ["catalyst_temp_k", "Catalyst", "K", 0],
];
const OPTIONAL = new Set(["coolant_temp_k", "catalyst_temp_k"]);
export const ACTIVE = ["running", "paused", "armed", "stopping", "aborting"];
// Below this share of the requested speed factor the achieved pace is shown as a warning.
const PACE_WARN_SHARE = 0.9;

// What this browser knows about a run, kept across page loads.
export function runMemo(runId) {
  try { return JSON.parse(localStorage.getItem(`hevbench.run.${runId}`) || "null"); } catch { return null; }
}
export function setRunMemo(runId, memo) {
  try { localStorage.setItem(`hevbench.run.${runId}`, JSON.stringify(memo)); } catch { /* private mode */ }
}

export function fmtFactor(f) {
  return Number.isInteger(f) ? String(f) : String(Number(f.toPrecision(3)));
}

function us(value) {
  if (typeof value !== "number") return "—";
  return value >= 10000 ? `${fmt(value / 1000, 0)} ms` : `${fmt(value, 0)} µs`;
}

export function liveTiles() {
  const el = h("div", { class: "tiles", "aria-live": "off" });
  const values = {};
  for (const [name, label, siUnit] of TILES) {
    const { unit } = display(name, siUnit);
    values[name] = h("span", { class: "tile-value" }, "—");
    el.append(h("div", { class: "tile", "data-channel": name }, h("span", { class: "tile-label" }, label),
      h("span", { class: "tile-reading" }, values[name], unit ? h("span", { class: "unit" }, unit) : null)));
  }
  const loopValue = h("span", { class: "tile-value small", id: "loop-health" }, "—");
  const loopLabel = h("span", { class: "tile-label" }, "Loop health");
  el.append(h("div", { class: "tile wide", "data-channel": "loop" }, loopLabel, loopValue));

  function update(s) {
    const ch = { ...s.channels };
    if (s.status.hev_mode) ch.hev_mode = s.status.hev_mode;
    if (ch.gear === undefined && s.status.gear !== undefined) ch.gear = s.status.gear;
    for (const [name, , siUnit, digits] of TILES) {
      const v = ch[name];
      values[name].textContent = typeof v === "number"
        ? formatValue(name, siUnit, v, { unit: false, digits }) : (v === undefined ? "—" : String(v));
      if (OPTIONAL.has(name)) values[name].closest(".tile").hidden = v === undefined;
    }
    // Last values stay readable after a run, greyed so nobody takes them for live ones.
    const st = s.alive ? (s.status.state || "idle") : "offline";
    el.classList.toggle("stale", !ACTIVE.includes(st));
    el.title = el.classList.contains("stale") ? `last values (bench ${st})` : "";
    updateLoop(s);
  }

  function updateLoop(s) {
    const { text, bad, memo } = loopText(s);
    loopValue.textContent = text;
    loopValue.parentElement.classList.toggle("warn", bad);
    loopValue.parentElement.dataset.pace = memo && memo.pace ? memo.pace : "";
    loopLabel.textContent = memo && memo.pace && memo.pace !== "realtime" ? `Pace (${memo.pace})` : "Loop health";
  }
  return { el, update, updateLoop };
}

// The loop-health tile's text for the current run: { text, bad, memo }.
function loopText(s) {
  const st = s.status;
  const runId = st.run_id;
  const memo = runId ? s.runs[runId] : null;
  const total = st.telemetry_dropped ?? 0;
  const dropped = memo && typeof memo.dropped0 === "number"
    ? `dropped ${Math.max(0, total - memo.dropped0)} this run`
    : `dropped ${total} since worker start`;
  if (!runId) return { text: st.loop ? `no run · ${dropped}` : "no loop statistics from this worker", bad: false, memo };
  if (!memo || !memo.pace) return { text: `pace … · ${dropped}`, bad: false, memo };
  if (memo.pace === "realtime") {
    const lp = st.loop || {};
    const runDropped = typeof memo.dropped0 === "number" ? total - memo.dropped0 : total;
    const bad = (lp.overruns || 0) > 0 || runDropped > 0;
    const text = st.loop
      ? `${bad ? "⚠" : "OK"} · overruns ${lp.overruns ?? 0} · late>1 ms ${lp.late_1ms ?? 0} · jitter p99 ${us(lp.jitter_p99_us)} · step p99 ${us(lp.step_p99_us)} · ${dropped}`
      : "no loop statistics from this worker";
    return { text, bad, memo };
  }
  // Accelerated / offline: there is no deadline to overrun, so lateness figures mean
  // nothing; what matters is the pace achieved.
  const wanted = memo.pace === "offline" ? "as fast as possible"
    : typeof memo.factor === "number" ? `${fmtFactor(memo.factor)}x requested` : "factor not known here";
  const running = st.state === "running";
  const final = !running && typeof memo.final === "number";
  const value = final ? memo.final : s.pace;
  const achieved = typeof value !== "number" ? (running ? "pace measuring…" : "pace not measured")
    : final ? `pace ${fmt(value, 1)}x over the run` : `pace ${fmt(value, 1)}x`;
  const bad = memo.pace === "accelerated" && typeof value === "number" && typeof memo.factor === "number"
    && value < PACE_WARN_SHARE * memo.factor;
  return { text: `${bad ? "⚠ " : ""}${achieved} (${wanted}) · ${dropped}`, bad, memo };
}

// Pace and per-run drop figures for the current run (status t_s against the wall clock);
// onRecord() runs when the run record has told more (pace, ICE, completion, final pace).
export function trackRun(s, onRecord) {
  const st = s.status;
  const runId = st.run_id;
  if (!runId) return;
  s.lastRunId = runId;
  const ended = ["finished", "aborted", "fault"].includes(st.state);
  if (!s.runs[runId]) s.runs[runId] = runMemo(runId) || { pace: null, factor: null, dropped0: null };
  const memo = s.runs[runId];
  // The worker's status carries the pace and requested factor of its run, whoever started
  // it (another browser, the API): no need to have started it here.
  if (typeof st.pace === "string" && st.pace) memo.pace = st.pace;
  if (typeof st.speed_factor === "number" && Number.isFinite(st.speed_factor)) memo.factor = st.speed_factor;
  // A worker without those: the run record knows the pace; once the run has ended, its
  // results hold the worker's own figure over the whole run.
  if (((!memo.pace || memo.ice === undefined) && !memo.asked) || (ended && !memo.askedFinal)) {
    memo.asked = true;
    if (ended) memo.askedFinal = true;
    get(`/api/runs/${encodeURIComponent(runId)}`).then((run) => {
      if (!memo.pace) memo.pace = run.pace;
      if (!memo.ice) memo.ice = iceLabel(run);  // the worker's word once it has finished
      memo.completion = completionText(run);  // "stopped at 3 % of the cycle" once ended
      const res = run.results || {};
      if (typeof res.speed_factor === "number" && (memo.factor === null || memo.factor === undefined)) memo.factor = res.speed_factor;
      if (typeof res.realtime_factor === "number" && Number.isFinite(res.realtime_factor)) memo.final = res.realtime_factor;
      else if (ended && (memo.finalTries = (memo.finalTries || 0) + 1) < 5) memo.askedFinal = false;  // results not there yet
      onRecord();
    }).catch(() => { memo.asked = false; });
  }
  if (s.paceRef && s.paceRef.runId !== runId) { s.paceRef = null; s.pace = null; }
  const wall = typeof st.wall_time_s === "number" && st.wall_time_s > 0 ? st.wall_time_s : Date.now() / 1000;
  const t = typeof st.t_s === "number" ? st.t_s : 0;
  if (st.state !== "running") { if (s.paceRef) s.paceRef.held = true; return; }
  // (Re)start the reference when the run (re)starts running: a pause is not slow pace.
  if (!s.paceRef || s.paceRef.held) s.paceRef = { runId, t0: t, w0: wall, held: false };
  const dw = wall - s.paceRef.w0;
  if (dw >= 1.0) s.pace = (t - s.paceRef.t0) / dw;
}
