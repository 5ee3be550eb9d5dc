// Bench console: start a run (cycle, vehicle, ICE source, simulated ICE model and its start
// condition, pace), pause/resume/stop/abort/reset,
// live numbers from the WebSocket, alarms with acknowledge, event log, embedded Rerun viewer.
// Buttons the worker does not take now (its status says which it takes and why not the others:
// status.allowed / status.refused), or the role or the lock do not allow, are disabled and
// their title and caption say why.

import { get, post } from "../api.js";
import { LiveSocket } from "../live.js";
import { currentBench, cycleLabel, field, fmt, fmtTime, h, progressBar, setCurrentBench, stateBadge, toast } from "../ui.js";
import { completionText, iceLabel } from "./history.js";
import { displayOf, shown } from "./params.js";
import { display, formatValue } from "../units.js";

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

const ACTIVE = ["running", "paused", "armed", "stopping", "aborting"];
// Below this share of the requested speed factor the achieved pace is shown as a warning.
const PACE_WARN_SHARE = 0.9;

// What this browser knows about a run (from the worker's status, or kept when it started it):
// pace, requested factor and the worker's cumulative telemetry drop counter at the start (drops
// are shown per run).
function runMemo(runId) {
  try { return JSON.parse(localStorage.getItem(`hevbench.run.${runId}`) || "null"); } catch { return null; }
}
function setRunMemo(runId, memo) {
  try { localStorage.setItem(`hevbench.run.${runId}`, JSON.stringify(memo)); } catch { /* private mode */ }
}

const DEFAULT_CYCLE = "nedc";
const LABELS = { start: "Start run", pause: "Pause", resume: "Resume", stop: "Stop", reset: "Reset", abort: "ABORT" };

export async function render(root, ctx) {
  const benches = await get("/api/benches");
  let bench = ctx.path[0] || currentBench();
  if (!bench || !benches.some((b) => b.name === bench)) bench = benches[0] ? benches[0].name : null;
  if (!bench) {
    root.append(h("h1", {}, "Console"), h("p", { class: "empty" }, "No bench has connected yet."));
    return null;
  }
  setCurrentBench(bench);
  const [cycles, vehicles, viewer] = await Promise.all([
    get("/api/cycles"), get("/api/vehicles"), get("/api/viewer").catch(() => ({ enabled: false }))]);

  const me = ctx.me;
  const info = benches.find((b) => b.name === bench);
  const s = { alive: info.alive, status: info.status || {}, lock: info.locked_by, channels: {},
    events: [], acked: new Set(), alarmEvents: [], connected: false, backlog: true,
    runs: {}, paceRef: null, pace: null, lastRunId: null, edited: null, shownState: null };

  // --- control bar ---------------------------------------------------------------------
  const badgeSlot = h("span", { id: "state" });
  const runLine = h("span", { class: "run-line", id: "run-line" });
  const progressSlot = h("div", { class: "progress-slot" });
  const conn = h("span", { class: "conn", id: "conn" }, "connecting…");
  const buttons = {};
  const captions = {};
  const controls = h("div", { class: "controls", role: "group", "aria-label": "Run control" });
  for (const cmd of ["start", "pause", "resume", "stop", "reset"]) {
    captions[cmd] = h("small", { class: "why", id: `why-${cmd}` });
    buttons[cmd] = h("button", { type: "button", id: `btn-${cmd}`, class: cmd === "start" ? "primary" : "",
      "aria-describedby": `why-${cmd}`, onclick: () => command(cmd) }, LABELS[cmd]);
    controls.append(h("div", { class: "control" }, buttons[cmd], captions[cmd]));
  }
  captions.abort = h("small", { class: "why", id: "why-abort" });
  buttons.abort = h("button", { type: "button", id: "btn-abort", class: "abort", "aria-describedby": "why-abort",
    "aria-keyshortcuts": "Escape", onclick: () => command("abort") }, "ABORT");
  const bar = h("section", { class: "control-bar", "aria-label": "Bench state and run control" },
    h("div", { class: "bar-info" },
      h("h1", {}, h("label", { for: "bench-select", class: "sr-only" }, "Bench"), benchPicker(benches, bench)),
      badgeSlot, runLine, conn, progressSlot),
    controls,
    h("div", { class: "abort-box" }, buttons.abort, captions.abort));

  // --- start form ----------------------------------------------------------------------
  const cycleSel = h("select", { id: "cycle" },
    h("optgroup", { label: "Built-in" }, cycles.filter((c) => c.source === "builtin").map((c) => h("option", { value: c.name }, c.name))),
    h("optgroup", { label: "Uploaded" }, cycles.filter((c) => c.source !== "builtin").map((c) => h("option", { value: c.name }, c.name))));
  // The reference cycle is the default (the operator's last choice, below, wins).
  if ([...cycleSel.options].some((o) => o.value === DEFAULT_CYCLE)) cycleSel.value = DEFAULT_CYCLE;
  const vehicleSel = h("select", { id: "vehicle" }, vehicles.map((v) => h("option", { value: v.name }, v.name)));
  const iceSel = h("select", { id: "ice-source" }, h("option", { value: "simulated" }, "simulated (ICE model)"),
    h("option", { value: "bench" }, "bench (real engine)"));
  // The simulated ICE (issue 6): the vehicle's own model unless chosen here; for the thermal
  // model a cold start at a soak temperature or a hot (warmed-up) start.
  const modelSel = h("select", { id: "ice-model" }, h("option", { value: "" }, "vehicle default"),
    h("option", { value: "map" }, "map"), h("option", { value: "thermal" }, "thermal (cold/hot)"),
    h("option", { value: "fmu" }, "FMU"));
  const startSel = h("select", { id: "ice-start" }, h("option", { value: "cold" }, "cold start at"),
    h("option", { value: "hot" }, "hot start (warmed up)"));
  const tempIn = h("input", { id: "start-temp", type: "number", min: "-40", max: "120", step: "any", value: "23" });
  const fmuIn = h("input", { id: "fmu-path", type: "text", placeholder: "/path/engine.fmu", spellcheck: "false" });
  const fmuMapIn = h("input", { id: "fmu-mapping-path", type: "text", placeholder: "/path/mapping.yaml", spellcheck: "false" });
  const modelField = field("ICE model", modelSel, "simulated ICE only");
  const startField = field("Start", startSel);
  const tempField = field("Start temperature (°C)", tempIn, "soak of the whole engine, −40…120 °C");
  const fmuFields = [field("FMU file", fmuIn, "a path on the worker's machine"),
    field("FMU mapping", fmuMapIn, "its mapping YAML, on the worker's machine")];
  const paceSel = h("select", { id: "pace" }, h("option", { value: "realtime" }, "real time"),
    h("option", { value: "accelerated" }, "accelerated (virtual bench only)"));
  const factorIn = h("input", { id: "speed-factor", type: "number", min: "0.001", max: "10000", step: "any", value: "1" });
  // The parameter values edited away from the vehicle's defaults: the next run uses them.
  const editedLine = h("p", { class: "hint edited-params", id: "edited-params", "aria-live": "polite" });
  const startForm = h("section", { class: "card", "aria-labelledby": "start-title" },
    h("h2", { id: "start-title" }, "New run"),
    h("div", { class: "form-grid" }, field("Cycle", cycleSel), field("Vehicle", vehicleSel),
      field("ICE source", iceSel), modelField, startField, tempField, ...fmuFields,
      field("Pace", paceSel), field("Speed factor", factorIn, "for accelerated pace")),
    editedLine);

  // --- live numbers, alarms, events ----------------------------------------------------
  const tiles = h("div", { class: "tiles", "aria-live": "off" });
  const tileValues = {};
  for (const [name, label, siUnit] of TILES) {
    const { unit } = display(name, siUnit);
    tileValues[name] = h("span", { class: "tile-value" }, "—");
    tiles.append(h("div", { class: "tile", "data-channel": name }, h("span", { class: "tile-label" }, label),
      h("span", { class: "tile-reading" }, tileValues[name], unit ? h("span", { class: "unit" }, unit) : null)));
  }
  const loopValue = h("span", { class: "tile-value small", id: "loop-health" }, "—");
  const tileLabel = h("span", { class: "tile-label" }, "Loop health");
  tiles.append(h("div", { class: "tile wide", "data-channel": "loop" }, tileLabel, loopValue));
  const alarmList = h("ul", { class: "alarm-list", id: "alarms", "aria-live": "polite" });
  const eventList = h("ol", { class: "event-list", id: "events", reversed: true,
    "aria-label": "Events of the current run, newest first" });
  // Live numbers and alarms first: they must be on screen at 1280x720 while a run goes.
  const left = h("div", { class: "console-left" },
    h("section", { class: "card", "aria-labelledby": "live-title" }, h("h2", { id: "live-title" }, "Live"), tiles),
    h("section", { class: "card", "aria-labelledby": "alarm-title" }, h("h2", { id: "alarm-title" }, "Alarms"), alarmList),
    startForm,
    h("section", { class: "card", "aria-labelledby": "event-title" }, h("h2", { id: "event-title" }, "Events"),
      h("p", { class: "hint", id: "events-scope" }, "This run, newest first. Times are model time; events outside a run show the wall clock (UTC)."),
      eventList));

  // --- Rerun viewer ----------------------------------------------------------------------
  const viewerBox = h("section", { class: "viewer-box", "aria-labelledby": "viewer-title" },
    h("h2", { id: "viewer-title", class: "sr-only" }, "Rerun viewer"));
  // How far the plots are behind the live numbers: the model time of the newest data handed
  // to the viewer (frame.viewer) against the tiles' model time.
  const viewerLag = h("p", { class: "hint viewer-lag", id: "viewer-lag", "aria-live": "polite" }, "");
  let viewerFrame = null;
  let viewerRun = null;
  if (viewer.enabled && viewer.web_url) {
    viewerFrame = h("iframe", { id: "rerun", title: "Rerun viewer: live signals of this bench", src: viewer.web_url, allow: "fullscreen" });
    viewerBox.append(viewerLag, viewerFrame,
      h("a", { href: viewer.web_url, target: "_blank", rel: "noopener", class: "viewer-link" }, "Open the viewer in its own tab"));
  } else {
    viewerBox.append(h("p", { class: "empty" }, "The Rerun viewer is not running (HEVBENCH_RERUN_ENABLED=false)."));
  }

  root.append(bar, h("div", { class: "console-grid" }, left, viewerBox));
  // The control bar is sticky: scrolled-to elements stop below it, not under it.
  const setStickyH = () => document.documentElement.style.setProperty("--sticky-h", `${bar.offsetHeight + 12}px`);
  const barObserver = typeof ResizeObserver === "function" ? new ResizeObserver(setStickyH) : null;
  if (barObserver) barObserver.observe(bar);
  setStickyH();

  // --- behaviour ---------------------------------------------------------------------------
  function reason(cmd) {
    if (me.role === "viewer") return "viewer role: read only";
    if (!s.alive) return "bench offline";
    if (s.lock && s.lock !== me.username) return `locked by ${s.lock}`;
    const st = s.status;
    if ((st.allowed || []).includes(cmd)) return null;
    return (st.refused || {})[cmd] || `the worker does not say it takes ${cmd} now`;
  }

  function updateControls() {
    for (const cmd of Object.keys(buttons)) {
      const why = reason(cmd);
      buttons[cmd].disabled = why !== null;
      buttons[cmd].title = why || "";
      // the caption is short ("run is idle (allowed: start)"), the title the worker's words
      captions[cmd].textContent = why ? why.replace(/^cannot \w+: /, "") : "";
    }
    // What Start will run, since the form may be below the fold.
    const chosenIce = iceLabel(iceChoice());
    const edited = s.edited && s.edited.length ? ` · ${s.edited.length} edited parameter${s.edited.length > 1 ? "s" : ""}` : "";
    if (reason("start") === null) captions.start.textContent = `${cycleSel.value} · ${vehicleSel.value}${chosenIce ? ` · ${chosenIce}` : ""} · ${paceSel.value}${edited}`;
    const canStart = reason("start") === null;
    for (const el of [cycleSel, vehicleSel, iceSel, modelSel, startSel, tempIn, fmuIn, fmuMapIn, paceSel, factorIn]) el.disabled = !canStart;
    factorIn.disabled = !canStart || paceSel.value !== "accelerated";
    // Only what applies is shown: the ICE model with the simulated ICE, the start condition
    // with the thermal model, the temperature with a cold start, the paths with the FMU.
    const simulated = iceSel.value === "simulated";
    modelField.hidden = !simulated;
    startField.hidden = !simulated || modelSel.value !== "thermal";
    tempField.hidden = startField.hidden || startSel.value !== "cold";
    for (const f of fmuFields) f.hidden = !simulated || modelSel.value !== "fmu";
  }

  // The ICE part of the start request, from the visible fields only (the backend refuses a
  // model with the bench engine, a start condition with another model, paths without FMU).
  function iceChoice() {
    const out = { ice_source: iceSel.value };
    if (iceSel.value !== "simulated" || !modelSel.value) return out;
    out.ice_model = modelSel.value;
    if (modelSel.value === "thermal") {
      if (startSel.value === "hot") out.hot_start = true;
      else out.start_temp_c = tempIn.value === "" ? NaN : Number(tempIn.value);
    } else if (modelSel.value === "fmu") {
      if (fmuIn.value.trim()) out.fmu_path = fmuIn.value.trim();
      if (fmuMapIn.value.trim()) out.fmu_mapping_path = fmuMapIn.value.trim();
    }
    return out;
  }

  // Which edited values the next run starts with (the worker carries edits into later runs).
  async function loadEdited() {
    try {
      const data = await get(`/api/benches/${encodeURIComponent(bench)}/params`);
      s.edited = data.parameters.filter((p) => p.edited);
    } catch { s.edited = null; }
    // (not named "Parameters": the top bar's link is)
    const link = h("a", { href: `#/params/${encodeURIComponent(bench)}`, class: "edited-link" }, "parameter page");
    if (s.edited === null) editedLine.replaceChildren();
    else if (!s.edited.length) editedLine.replaceChildren("Parameters: the vehicle's defaults (none edited).");
    else {
      editedLine.replaceChildren(h("strong", {}, "The next run uses edited parameters: "),
        ...s.edited.flatMap((p, i) => {
          const unit = displayOf(p).unit;
          const u = unit ? ` ${unit}` : "";
          return [i ? ", " : "", h("span", { class: "edited-param", "data-param": p.name },
            `${p.name} ${shown(p, p.value)}${u} (default ${shown(p, p.default)}${u})`)];
        }), " · change or reset them on the ", link, ".");
    }
    updateControls();
  }

  function updateHeader() {
    const state = s.alive ? (s.status.state || "idle") : "offline";
    badgeSlot.replaceChildren(stateBadge(state));
    const st = s.status;
    // Model time: the status's, or the newest telemetry's when the status lags behind.
    const t = Math.max(st.t_s || 0, st.run_id && s.tModel ? s.tModel : 0);
    const pace = paceLabel(st.pace, st.speed_factor);
    const memo = st.run_id ? s.runs[st.run_id] : null;
    const ice = memo && memo.ice ? ` · ${memo.ice}` : "";
    const ended = ["finished", "aborted", "fault"].includes(st.state);
    const completion = ended && memo && memo.completion ? ` · ${memo.completion}` : "";
    runLine.textContent = st.run_id ? `run ${st.run_id} · ${cycleLabel(st.cycle)}${pace ? ` · ${pace}` : ""}${ice}${completion} · t = ${fmt(t, 1)} s` : "no run";
    progressSlot.replaceChildren(st.run_id ? progressBar(st.progress, "cycle progress") : "");
    conn.textContent = s.connected ? "● live" : "○ reconnecting…";
    conn.className = s.connected ? "conn ok" : "conn bad";
  }

  function updateTiles() {
    const ch = { ...s.channels };
    if (s.status.hev_mode) ch.hev_mode = s.status.hev_mode;
    if (ch.gear === undefined && s.status.gear !== undefined) ch.gear = s.status.gear;
    for (const [name, , siUnit, digits] of TILES) {
      const v = ch[name];
      tileValues[name].textContent = typeof v === "number"
        ? formatValue(name, siUnit, v, { unit: false, digits }) : (v === undefined ? "—" : String(v));
      if (OPTIONAL.has(name)) tileValues[name].closest(".tile").hidden = v === undefined;
    }
    // Last values stay readable after a run, greyed so nobody takes them for live ones.
    const st = s.alive ? (s.status.state || "idle") : "offline";
    tiles.classList.toggle("stale", !["running", "paused", "armed", "stopping", "aborting"].includes(st));
    tiles.title = tiles.classList.contains("stale") ? `last values (bench ${st})` : "";
    updateLoop();
  }

  // Pace and per-run drop figures for the current run (status t_s against the wall clock).
  function trackRun() {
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
        // the run record knows its ICE model (the worker's word once it has finished)
        if (!memo.ice) memo.ice = iceLabel(run);
        memo.completion = completionText(run);  // "stopped at 3 % of the cycle" once ended
        const res = run.results || {};
        if (typeof res.speed_factor === "number" && (memo.factor === null || memo.factor === undefined)) memo.factor = res.speed_factor;
        if (typeof res.realtime_factor === "number" && Number.isFinite(res.realtime_factor)) memo.final = res.realtime_factor;
        else if (ended && (memo.finalTries = (memo.finalTries || 0) + 1) < 5) memo.askedFinal = false;  // results not there yet
        updateLoop(); updateHeader();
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

  function updateLoop() {
    const st = s.status;
    const runId = st.run_id;
    const memo = runId ? s.runs[runId] : null;
    const tile = loopValue.parentElement;
    const total = st.telemetry_dropped ?? 0;
    const dropped = memo && typeof memo.dropped0 === "number"
      ? `dropped ${Math.max(0, total - memo.dropped0)} this run`
      : `dropped ${total} since worker start`;
    let bad = false;
    let text;
    if (!runId) {
      text = st.loop ? `no run · ${dropped}` : "no loop statistics from this worker";
    } else if (!memo || !memo.pace) {
      text = `pace … · ${dropped}`;
    } else if (memo.pace === "realtime") {
      const lp = st.loop || {};
      const runDropped = memo && typeof memo.dropped0 === "number" ? total - memo.dropped0 : total;
      bad = (lp.overruns || 0) > 0 || runDropped > 0;
      text = st.loop
        ? `${bad ? "⚠" : "OK"} · overruns ${lp.overruns ?? 0} · late>1 ms ${lp.late_1ms ?? 0} · jitter p99 ${us(lp.jitter_p99_us)} · step p99 ${us(lp.step_p99_us)} · ${dropped}`
        : "no loop statistics from this worker";
    } else {
      // Accelerated / offline: there is no deadline to overrun, so lateness figures mean
      // nothing; what matters is the pace achieved.
      const wanted = memo.pace === "offline" ? "as fast as possible"
        : typeof memo.factor === "number" ? `${fmtFactor(memo.factor)}x requested` : "factor not known here";
      const running = st.state === "running";
      const value = !running && typeof memo.final === "number" ? memo.final : s.pace;
      const achieved = typeof value !== "number" ? (running ? "pace measuring…" : "pace not measured")
        : !running && typeof memo.final === "number" ? `pace ${fmt(value, 1)}x over the run`
          : `pace ${fmt(value, 1)}x`;
      bad = memo.pace === "accelerated" && typeof value === "number" && typeof memo.factor === "number"
        && value < PACE_WARN_SHARE * memo.factor;
      text = `${bad ? "⚠ " : ""}${achieved} (${wanted}) · ${dropped}`;
    }
    loopValue.textContent = text;
    tile.classList.toggle("warn", bad);
    tile.dataset.pace = memo && memo.pace ? memo.pace : "";
    tileLabel.textContent = memo && memo.pace && memo.pace !== "realtime" ? `Pace (${memo.pace})` : "Loop health";
  }

  function updateAlarms() {
    const active = (s.status.alarms || []).map((name) => ({ name, message: "active", active: true }));
    const names = new Set(active.map((a) => a.name));
    // past alarms of this run only (as the event list): an earlier run's are in History
    const runId = s.status.run_id || s.lastRunId;
    const past = s.alarmEvents.filter((e) => !names.has(e.name) && (!e.run_id || !runId || e.run_id === runId));
    const all = [...active, ...past];
    if (!all.length) { alarmList.replaceChildren(h("li", { class: "empty" }, "No alarms")); return; }
    alarmList.replaceChildren(...all.map((a) => {
      const acked = s.acked.has(a.name);
      const canAck = me.role !== "viewer" && !acked;
      return h("li", { class: `alarm ${a.active ? "active" : ""} ${acked ? "acked" : ""}` },
        h("span", { class: "alarm-name" }, a.active ? `⚠ ${a.name}` : a.name),
        h("span", { class: "alarm-msg" }, a.message),
        acked ? h("span", { class: "acked-tag" }, "acknowledged")
          : h("button", { type: "button", disabled: !canAck, title: canAck ? "" : "viewer role: read only",
            onclick: () => ack(a.name) }, "Acknowledge"));
    }));
  }

  // Events in arrival order (newest first), the current run's only. An event without a model
  // time (sent outside a run, where the worker stamps 0 s) shows its wall-clock time instead.
  function addEvents(events, backlog) {
    const state = s.alive ? (s.status.state || "idle") : "offline";
    for (const e of events) {
      if (e.kind === "ack" && e.name) s.acked.add(e.name);
      if (e.kind === "alarm") {
        const name = e.name || e.message;
        if (!s.alarmEvents.some((a) => a.name === name && a.run_id === e.run_id)) s.alarmEvents.unshift({ name, message: e.message, run_id: e.run_id });
      }
      // 0 s is a model time only at a run's very start: once the run has advanced, an event at
      // 0 s was sent outside the stepping loop (end-of-run notes, edits between runs).
      const tRun = typeof s.status.t_s === "number" ? s.status.t_s : 0;
      const modelTime = typeof e.t_s === "number" && (e.t_s > 0 || (!backlog && ACTIVE.includes(state) && tRun < 0.5));
      let label, title;
      if (modelTime) { label = `${fmt(e.t_s, 2)} s`; title = "model time"; }
      else if (e.wall_time) { label = fmtTime(e.wall_time).slice(11, 19); title = "wall clock (UTC), outside the run's model time"; }
      else if (backlog) { label = "earlier"; title = "received before this page opened; no model time"; }
      else { label = fmtTime(Date.now() / 1000).slice(11, 19); title = "received at (wall clock, UTC); no model time"; }
      s.events.unshift({ e, label, title, modelTime });
    }
    s.events = s.events.slice(0, 120);
    renderEvents();
  }

  function renderEvents() {
    const runId = s.status.run_id || s.lastRunId;
    const shown = s.events.filter(({ e }) => !e.run_id || !runId || e.run_id === runId).slice(0, 60);
    if (!shown.length) { eventList.replaceChildren(h("li", { class: "empty" }, "No events for this run yet")); return; }
    eventList.replaceChildren(...shown.map(({ e, label, title, modelTime }) => h("li", { class: `ev ev-${e.kind} sev-${e.severity}`, "data-run": e.run_id || "" },
      h("span", { class: modelTime ? "ev-t" : "ev-t wall", title }, label),
      h("span", { class: "ev-kind" }, e.kind), h("span", {}, e.message))));
  }

  function refreshAll() {
    const before = s.lastRunId;
    const state = s.alive ? (s.status.state || "idle") : "offline";
    if (state !== s.shownState) { s.shownState = state; loadEdited(); }
    trackRun();
    updateHeader(); updateControls(); updateTiles(); updateAlarms();
    if (s.lastRunId !== before) renderEvents();
  }

  async function command(cmd) {
    if (reason(cmd) !== null) return;
    buttons[cmd].disabled = true;
    try {
      if (cmd === "start") {
        const body = { cycle: cycleSel.value, vehicle: vehicleSel.value, ...iceChoice(), pace: paceSel.value };
        if (paceSel.value === "accelerated") body.speed_factor = Number(factorIn.value) || 1;
        if ("start_temp_c" in body && !(Number.isFinite(body.start_temp_c) && body.start_temp_c >= -40 && body.start_temp_c <= 120)) {
          throw new Error(`start temperature ${tempIn.value || "(empty)"} °C: give a number from −40 to 120 °C`);
        }
        const dropped0 = typeof s.status.telemetry_dropped === "number" ? s.status.telemetry_dropped : null;
        const run = await post(`/api/benches/${bench}/runs`, body);
        s.runs[run.id] = { pace: body.pace, factor: body.pace === "accelerated" ? body.speed_factor : 1, dropped0,
          ice: iceLabel(run) };
        setRunMemo(run.id, s.runs[run.id]);
        s.lock = me.username;
        toast(`Run ${run.id} started`, "ok");
      } else {
        await post(`/api/benches/${bench}/${cmd}`);
        toast(`${LABELS[cmd]} sent`, cmd === "abort" ? "warn" : "ok");
        if (cmd === "reset") s.lock = null;
      }
    } catch (e) {
      toast(`${LABELS[cmd]} refused: ${e.message}`, "error");
    }
    updateControls();
  }

  async function ack(name) {
    try { await post(`/api/benches/${bench}/alarms/ack`, { name }); s.acked.add(name); updateAlarms(); }
    catch (e) { toast(`Acknowledge failed: ${e.message}`, "error"); }
  }

  paceSel.addEventListener("change", updateControls);
  for (const el of [tempIn, fmuIn, fmuMapIn]) el.addEventListener("input", updateControls);
  const lastTemp = localStorage.getItem("hevbench.startTemp");
  if (lastTemp !== null && Number.isFinite(Number(lastTemp))) tempIn.value = lastTemp;
  tempIn.addEventListener("change", () => localStorage.setItem("hevbench.startTemp", tempIn.value));
  // Remember the operator's last choices for the next run.
  for (const [sel, key] of [[cycleSel, "cycle"], [vehicleSel, "vehicle"], [iceSel, "ice"], [modelSel, "iceModel"],
    [startSel, "iceStart"], [paceSel, "pace"]]) {
    const last = localStorage.getItem(`hevbench.${key}`);
    if (last && [...sel.options].some((o) => o.value === last)) sel.value = last;
    sel.addEventListener("change", () => { localStorage.setItem(`hevbench.${key}`, sel.value); updateControls(); });
  }
  const onKey = (ev) => { if (ev.key === "Escape" && !buttons.abort.disabled) buttons.abort.focus(); };
  document.addEventListener("keydown", onKey);

  const sock = new LiveSocket(bench, (frame) => {
    s.alive = frame.alive;
    if (frame.status && Object.keys(frame.status).length) s.status = frame.status;
    Object.assign(s.channels, frame.channels || {});
    if (typeof frame.t_model_s === "number") s.tModel = frame.t_model_s;
    // The first frame of each connection replays the backend's event ring: start afresh.
    const backlog = s.backlog;
    s.backlog = false;
    if (backlog) s.events = [];
    trackRun();
    if (frame.events && frame.events.length) addEvents(frame.events, backlog);
    refreshAll();
    updateViewer(frame.viewer);
  }, (up) => { s.connected = up; if (up) s.backlog = true; updateHeader(); });

  function updateViewer(v) {
    if (!viewerFrame || !v) return;
    // A new run gets a fresh viewer server (it holds that run only): reconnect to it.
    if (viewerRun !== null && v.run_id !== viewerRun) viewerFrame.src = viewer.web_url;
    viewerRun = v.run_id;
    const st = s.status || {};
    const running = st.run_id === v.run_id && ["running", "paused", "starting", "stopping"].includes(st.state);
    const behind = typeof s.tModel === "number" ? s.tModel - v.t_model_s : 0;
    viewerLag.dataset.behindS = String(Math.max(0, behind));
    viewerLag.textContent = !running ? `Plots: run ${v.run_id}, up to t = ${fmt(v.t_model_s, 1)} s`
      : behind > 1.5 ? `Plots are behind the live numbers by ${fmt(behind, 0)} s (model time)`
        : "Plots are live (within 1.5 s of the numbers)";
    viewerLag.classList.toggle("warn", running && behind > 1.5);
  }

  // The frame has no lock owner: poll the bench record for it (and liveness when the socket is down).
  let stopped = false;
  let timer = null;
  async function poll() {
    try {
      const b = await get(`/api/benches/${bench}`);
      s.lock = b.locked_by;
      if (!s.connected) { s.alive = b.alive; s.status = b.status || s.status; }
      refreshAll();
    } catch { /* keep the last view */ }
    if (!stopped) timer = setTimeout(poll, 2000);
  }
  refreshAll();
  poll();
  return () => {
    stopped = true; clearTimeout(timer); sock.close(); document.removeEventListener("keydown", onKey);
    if (barObserver) barObserver.disconnect();
    document.documentElement.style.removeProperty("--sticky-h");
  };
}

// The requested pace as the worker's status states it ('' from a worker that does not say).
function paceLabel(pace, factor) {
  if (pace === "accelerated") return typeof factor === "number" ? `${fmtFactor(factor)}x accelerated` : "accelerated";
  if (pace === "realtime") return "real time";
  if (pace === "offline") return "offline, as fast as possible";
  return "";
}

function fmtFactor(f) {
  return Number.isInteger(f) ? String(f) : String(Number(f.toPrecision(3)));
}

function us(value) {
  if (typeof value !== "number") return "—";
  return value >= 10000 ? `${fmt(value / 1000, 0)} ms` : `${fmt(value, 0)} µs`;
}

function benchPicker(benches, current) {
  const sel = h("select", { id: "bench-select", class: "bench-select" },
    benches.map((b) => h("option", { value: b.name, selected: b.name === current }, b.name)));
  sel.addEventListener("change", () => { setCurrentBench(sel.value); location.hash = `#/console/${encodeURIComponent(sel.value)}`; });
  return sel;
}
