// The console's control bar: bench picker, state badge, run line, progress, connection, and
// the command buttons, each with a caption saying why it is disabled.

import { h, setCurrentBench } from "../ui.js";

export const LABELS = { start: "Start run", pause: "Pause", resume: "Resume", stop: "Stop", reset: "Reset", abort: "ABORT" };

// The worker's commands, in button order. Which of them it takes now comes with its status
// (status.allowed, and status.refused: the reason for each of the others, in the worker's
// words): the console keeps no copy of the worker's state table.
export const COMMANDS = ["start", "pause", "resume", "stop", "reset", "abort"];

// Why `cmd` cannot be sent now, or null when it can: the one place that decides the buttons.
// `v`: { role, username, alive, lock, status } of this browser's user and the bench.
export function blockedReason(cmd, v) {
  if (v.role === "viewer") return "viewer role: read only";
  if (!v.alive) return "bench offline";
  if (v.lock && v.lock !== v.username) return `locked by ${v.lock}`;
  const st = v.status || {};
  if ((st.allowed || []).includes(cmd)) return null;
  return (st.refused || {})[cmd] || `the worker does not say it takes ${cmd} now`;
}

function benchPicker(benches, current) {
  const sel = h("select", { id: "bench-select", class: "bench-select" },
    benches.map((b) => h("option", { value: b.name, selected: b.name === current }, b.name)));
  sel.addEventListener("change", () => { setCurrentBench(sel.value); location.hash = `#/console/${encodeURIComponent(sel.value)}`; });
  return sel;
}

// The bar; onCommand(cmd) runs when a button is pressed.
export function controlBar(benches, bench, onCommand) {
  const parts = { badge: h("span", { id: "state" }), runLine: h("span", { class: "run-line", id: "run-line" }),
    progress: h("div", { class: "progress-slot" }), conn: h("span", { class: "conn", id: "conn" }, "connecting…"),
    buttons: {}, captions: {} };
  const controls = h("div", { class: "controls", role: "group", "aria-label": "Run control" });
  for (const cmd of COMMANDS) {
    parts.captions[cmd] = h("small", { class: "why", id: `why-${cmd}` });
    const abort = cmd === "abort";
    parts.buttons[cmd] = h("button", { type: "button", id: `btn-${cmd}`, class: cmd === "start" ? "primary" : abort ? "abort" : "",
      "aria-describedby": `why-${cmd}`, "aria-keyshortcuts": abort ? "Escape" : null, onclick: () => onCommand(cmd) }, LABELS[cmd]);
    if (!abort) controls.append(h("div", { class: "control" }, parts.buttons[cmd], parts.captions[cmd]));
  }
  parts.el = h("section", { class: "control-bar", "aria-label": "Bench state and run control" },
    h("div", { class: "bar-info" },
      h("h1", {}, h("label", { for: "bench-select", class: "sr-only" }, "Bench"), benchPicker(benches, bench)),
      parts.badge, parts.runLine, parts.conn, parts.progress),
    controls,
    h("div", { class: "abort-box" }, parts.buttons.abort, parts.captions.abort));
  return parts;
}

// Enable each button as `reason(cmd)` says (null: allowed), with the reason as its caption.
export function updateButtons(bar, reason) {
  for (const cmd of COMMANDS) {
    const why = reason(cmd);
    bar.buttons[cmd].disabled = why !== null;
    bar.buttons[cmd].title = why || "";
    // the caption is short ("run is idle (allowed: start)"), the title the worker's words
    bar.captions[cmd].textContent = why ? why.replace(/^cannot \w+: /, "") : "";
  }
}
