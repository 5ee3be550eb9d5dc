// The console's embedded Rerun viewer, and how far its plots are behind the live numbers.
//
// The viewer page and its stream come from this origin only: the page from the backend's
// relay (viewer.web_url), its data from `rerun+<origin>/proxy`, which the backend relays to
// the Rerun process for logged-in users (backend/routers/rerun_proxy.py). Until the bench's
// run has data in the viewer, a plain "waiting for a run" box stands in for Rerun's own
// welcome page.

import { fmt, h } from "../ui.js";

// The viewer page for `url` (a recording or stream the viewer opens itself).
export function viewerSrc(viewer, url) {
  return `${viewer.web_url}&url=${encodeURIComponent(url)}`;
}

// The live stream, through this page's own origin (http or https, whatever the browser used).
export function liveStreamUrl() {
  return `rerun+${location.origin}/proxy`;
}

export function viewerBox(viewer) {
  const el = h("section", { class: "viewer-box", "aria-labelledby": "viewer-title" },
    h("h2", { id: "viewer-title", class: "sr-only" }, "Rerun viewer"));
  // The model time of the newest data handed to the viewer (frame.viewer) against the tiles'.
  const lag = h("p", { class: "hint viewer-lag", id: "viewer-lag", "aria-live": "polite" }, "");
  const enabled = Boolean(viewer.enabled && viewer.web_url);
  const src = enabled ? viewerSrc(viewer, liveStreamUrl()) : null;
  const waiting = h("div", { class: "viewer-waiting", id: "viewer-waiting", role: "status" },
    h("p", { class: "strong" }, "Waiting for a run"),
    h("p", { class: "hint" }, "The live plots of this bench appear here once a run sends data."));
  let frame = null;
  let shownRun = null;
  if (enabled) {
    el.append(lag, waiting);
  } else {
    el.append(h("p", { class: "empty" }, "The Rerun viewer is not running (HEVBENCH_RERUN_ENABLED=false)."));
  }

  function show() {
    frame = h("iframe", { id: "rerun", title: "Rerun viewer: live signals of this bench", src, allow: "fullscreen" });
    waiting.replaceWith(frame);
    el.append(h("a", { href: src, target: "_blank", rel: "noopener", class: "viewer-link" }, "Open the viewer in its own tab"));
  }

  function update(s, v) {
    if (!enabled || !v) return;
    if (!frame) show();
    // A new run gets a fresh viewer server (it holds that run only): reconnect to it.
    else if (v.run_id !== shownRun) frame.src = src;
    shownRun = v.run_id;
    const st = s.status || {};
    const running = st.run_id === v.run_id && ["running", "paused", "starting", "stopping"].includes(st.state);
    const behind = typeof s.tModel === "number" ? s.tModel - v.t_model_s : 0;
    lag.dataset.behindS = String(Math.max(0, behind));
    lag.textContent = !running ? `Plots: run ${v.run_id}, up to t = ${fmt(v.t_model_s, 1)} s`
      : behind > 1.5 ? `Plots are behind the live numbers by ${fmt(behind, 0)} s (model time)`
        : "Plots are live (within 1.5 s of the numbers)";
    lag.classList.toggle("warn", running && behind > 1.5);
  }
  return { el, update };
}
