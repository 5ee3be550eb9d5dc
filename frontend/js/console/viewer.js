// The console's embedded Rerun viewer, and how far its plots are behind the live numbers.

import { fmt, h } from "../ui.js";

export function viewerBox(viewer) {
  const el = h("section", { class: "viewer-box", "aria-labelledby": "viewer-title" },
    h("h2", { id: "viewer-title", class: "sr-only" }, "Rerun viewer"));
  // The model time of the newest data handed to the viewer (frame.viewer) against the tiles'.
  const lag = h("p", { class: "hint viewer-lag", id: "viewer-lag", "aria-live": "polite" }, "");
  let frame = null;
  let shownRun = null;
  if (viewer.enabled && viewer.web_url) {
    frame = h("iframe", { id: "rerun", title: "Rerun viewer: live signals of this bench", src: viewer.web_url, allow: "fullscreen" });
    el.append(lag, frame,
      h("a", { href: viewer.web_url, target: "_blank", rel: "noopener", class: "viewer-link" }, "Open the viewer in its own tab"));
  } else {
    el.append(h("p", { class: "empty" }, "The Rerun viewer is not running (HEVBENCH_RERUN_ENABLED=false)."));
  }

  function update(s, v) {
    if (!frame || !v) return;
    // A new run gets a fresh viewer server (it holds that run only): reconnect to it.
    if (shownRun !== null && v.run_id !== shownRun) frame.src = viewer.web_url;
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
