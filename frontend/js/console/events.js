// The console's alarm list (with acknowledge) and event log of the current run.

import { fmt, fmtTime, h } from "../ui.js";
import { ACTIVE } from "./tiles.js";

// onAck(name) acknowledges an alarm; canAck: this user may.
export function alarmList(onAck, canAck) {
  const el = h("ul", { class: "alarm-list", id: "alarms", "aria-live": "polite" });
  function update(s) {
    const active = (s.status.alarms || []).map((name) => ({ name, message: "active", active: true }));
    const names = new Set(active.map((a) => a.name));
    // past alarms of this run only (as the event list): an earlier run's are in History
    const runId = s.status.run_id || s.lastRunId;
    const past = s.alarmEvents.filter((e) => !names.has(e.name) && (!e.run_id || !runId || e.run_id === runId));
    const all = [...active, ...past];
    if (!all.length) { el.replaceChildren(h("li", { class: "empty" }, "No alarms")); return; }
    el.replaceChildren(...all.map((a) => {
      const acked = s.acked.has(a.name);
      const may = canAck && !acked;
      return h("li", { class: `alarm ${a.active ? "active" : ""} ${acked ? "acked" : ""}` },
        h("span", { class: "alarm-name" }, a.active ? `⚠ ${a.name}` : a.name),
        h("span", { class: "alarm-msg" }, a.message),
        acked ? h("span", { class: "acked-tag" }, "acknowledged")
          : h("button", { type: "button", disabled: !may, title: may ? "" : "viewer role: read only",
            onclick: () => onAck(a.name) }, "Acknowledge"));
    }));
  }
  return { el, update };
}

export function eventLog() {
  const el = h("ol", { class: "event-list", id: "events", reversed: true,
    "aria-label": "Events of the current run, newest first" });

  // Events in arrival order (newest first), the current run's only. An event without a model
  // time (sent outside a run, where the worker stamps 0 s) shows its wall-clock time instead.
  function add(s, events, backlog) {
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
    render(s);
  }

  function render(s) {
    const runId = s.status.run_id || s.lastRunId;
    const shown = s.events.filter(({ e }) => !e.run_id || !runId || e.run_id === runId).slice(0, 60);
    if (!shown.length) { el.replaceChildren(h("li", { class: "empty" }, "No events for this run yet")); return; }
    el.replaceChildren(...shown.map(({ e, label, title, modelTime }) => h("li", { class: `ev ev-${e.kind} sev-${e.severity}`, "data-run": e.run_id || "" },
      h("span", { class: modelTime ? "ev-t" : "ev-t wall", title }, label),
      h("span", { class: "ev-kind" }, e.kind), h("span", {}, e.message))));
  }
  return { el, add, render };
}
