"""What a first-time operator's trial found, checked in Debian's chromium against the real
backend + worker: history headline KPIs and abort reasons, duration and number formats, the
pace figure of accelerated runs, per-run events and drops, the sticky control bar, SOC in %
on the parameters page, one duration per cycle card.

Runs after test_console.py (same session stack), so history already holds runs.
"""

from __future__ import annotations

import re
from typing import Any

import pytest
from playwright.sync_api import expect

from tests.helpers import wait_for
from tests.ui.conftest import SHORT_CYCLE, WORKER, Stack, login, shot

pytestmark = pytest.mark.browser


def _ready_console(page: Any, stack: Stack) -> None:
    """The console with Start enabled (reset a finished/aborted bench first)."""
    page.goto(f"{stack.url}/#/console/{stack.bench}")
    expect(page.locator("#conn")).to_contain_text("live")
    if stack.bench_state() not in ("idle",) and page.locator("#btn-reset").is_enabled():
        page.locator("#btn-reset").click()
    expect(page.locator("#btn-start")).to_be_enabled(timeout=15_000)


def test_formats_in_the_browser(page: Any, stack: Stack) -> None:
    """The formatters as the pages import them (ES modules, evaluated in chromium)."""
    login(page, stack, "otto")
    out = page.evaluate("""async () => {
      const ui = await import('/js/ui.js');
      const hist = await import('/js/pages/history.js');
      const par = await import('/js/pages/params.js');
      const soc = { name: 'soc_edrive_min', unit: '1', type: 'float', lo: 0.05, hi: 0.95 };
      const lam = { name: 'ice_ecu_lambda_target', unit: '1', type: 'float', lo: 0.8, hi: 1.2 };
      return {
        d: [48 - 60, -75, -0.25, 0, 48, 359.6, 60, 3725].map(ui.fmtDuration),
        z: [ui.fmt(-0.3, 0), ui.fmt(-0.04, 1), ui.fmt(-0.6, 0)],
        k: [hist.kpiText('ice_starts', 3), hist.kpiText('gear_shifts', 12),
            hist.kpiText('fuel_l_per_100km', 5.0612), hist.kpiText('soc_end', 0.535),
            hist.kpiText('speed_error_max_kmh', 0.316), hist.kpiText('duration_s', 48 - 60),
            hist.kpiText('co2_g_per_km', 214.53), hist.kpiText('speed_factor', 4),
            hist.kpiText('electric_energy_kwh', 0.054)],
        socIn: par.validate(soc, '45'), socOut: par.validate(soc, '96'),
        socEdge: par.validate(soc, '5'), lamOut: par.validate(lam, '1.5'),
        units: [par.displayOf(soc).unit, par.displayOf(lam).unit,
                par.displayOf({ name: 'x_w', unit: 'W', type: 'float' }).unit],
        shown: par.shown(soc, 0.45),
        // a run stopped before it moved: no per-distance figure (null), still a fuel line
        still: hist.headlineKpis({ results: { fuel_l_per_100km: null, distance_km: 0,
                                              soc_start: 0.5, soc_end: 0.5 } }),
      };
    }""")
    assert out["d"] == ["-12 s", "-1 min 15 s", "-0.250 s", "0 s", "48 s", "6 min 0 s",
                        "1 min 0 s", "62 min 5 s"]
    assert out["z"] == ["0", "0.0", "-1"]
    assert out["k"] == ["3", "12", "5.06 l/100 km", "53.5 %", "0.32 km/h", "-12 s",
                        "214.5 g/km", "4x", "0.054 kWh"]
    assert out["socIn"] == [0.45, None]
    assert out["socOut"] == [None, "outside [5, 95] %"]
    assert out["socEdge"] == [0.05, None]
    assert out["lamOut"] == [None, "outside [0.8, 1.2]"]  # no stray "1" after the bounds
    assert out["units"] == ["%", "", "kW"]  # operator units (units.js)
    assert out["shown"] == "45"
    assert [k[0] for k in out["still"]] == ["fuel", "SOC", "distance"], out["still"]
    assert out["still"][0][1] == "— too short: 0.00 km", out["still"]


def test_history_headline_kpis_reason_and_compare(page: Any, stack: Stack) -> None:
    runs = stack.api("otto").get("/api/runs?limit=100").json()["items"]
    ended = [r for r in runs if r["results"]]
    assert len(ended) >= 2, [r["status"] for r in runs]
    login(page, stack, "otto")
    page.get_by_role("link", name="History").click()
    rows = page.locator("#runs tbody tr[data-run]")
    expect(rows.first).to_be_visible()
    for r in ended:
        row = page.locator(f'#runs tr[data-run="{r["id"]}"]')
        labels = row.locator(".kpis dt").all_inner_texts()
        wanted = [k for k in ("fuel", "fuel SOC-corr.", "SOC", "distance", "speed error max",
                              "ICE starts", "gear shifts") if k in labels]
        assert labels[:len(wanted)] == wanted and labels[0] == "fuel", labels
        assert not {"cycle", "dt s", "dt", "duration s", "co2 g per km"} & set(labels), labels
        assert ("bench fuel" in labels) == (r["ice_source"] == "bench"), labels
        values = dict(zip(labels, row.locator(".kpis dd").all_inner_texts(), strict=True))
        assert re.fullmatch(r"\d+", values["ICE starts"]), values
        assert re.fullmatch(r"\d+", values["gear shifts"]), values
        assert re.fullmatch(r"[\d.]+ % → [\d.]+ %", values["SOC"]), values
        # No value breaks inside a word: each is on one line.
        heights = row.locator(".kpis dd").evaluate_all(
            "els => els.map(e => e.getBoundingClientRect().height"
            " / parseFloat(getComputedStyle(e).fontSize))")
        assert max(heights) < 1.9, heights  # one line is ~1.2 em, two are ~2.4
        reason = r["status_reason"] or (r["results"] or {}).get("reason")
        if reason:
            expect(row.locator(".status-reason")).to_have_text(reason)
    shot(page, "11-history-kpis", full_page=True)
    rows.nth(0).get_by_role("checkbox").check()
    rows.nth(1).get_by_role("checkbox").check()
    page.locator("#compare").click()
    table = page.locator("#compare-table")
    expect(table.locator("tbody tr").first).to_be_visible()
    heads = table.locator("tbody th").all_inner_texts()
    assert "cycle" not in heads and "vehicle" not in heads, heads  # in the runs table
    facts = page.locator("#compare-runs tbody th").all_inner_texts()
    assert facts.count("cycle") == 1 and facts.count("vehicle") == 1, facts
    assert heads[0] == "fuel", heads  # the headline KPIs first
    table.scroll_into_view_if_needed()
    shot(page, "12-history-compare", full_page=True)


def test_accelerated_run_pace_events_and_layout(page: Any, stack: Stack) -> None:
    login(page, stack, "otto")
    _ready_console(page, stack)
    before = stack.api("otto").get(f"/api/benches/{stack.bench}").json()["status"]
    dropped_before = int(before.get("telemetry_dropped") or 0)
    page.get_by_label("Cycle", exact=True).select_option(SHORT_CYCLE)
    page.get_by_label("Pace", exact=True).select_option("accelerated")
    page.get_by_label("Speed factor", exact=True).fill("4")
    page.get_by_role("button", name="Start run").click()
    expect(page.locator("#state .badge")).to_have_text("running")
    run_id = str(stack.api("otto").get(f"/api/benches/{stack.bench}").json()["status"]["run_id"])
    loop = page.locator("#loop-health")
    # Accelerated: the achieved pace against the requested factor, no overrun figures.
    if WORKER == "real":
        expect(loop).to_have_text(re.compile(r"pace \d+\.\dx \(4x requested\)"), timeout=15_000)
    else:
        expect(loop).to_contain_text("4x requested")
    expect(loop).not_to_contain_text("overruns")
    expect(loop).to_contain_text("this run")
    expect(page.locator('[data-channel="loop"] .tile-label')).to_have_text("Pace (accelerated)")
    # Every disabled control of the form looks the same (the number input greyed too).
    colours = page.evaluate("""() => ['cycle', 'pace', 'speed-factor'].map(id => {
      const el = document.getElementById(id); const cs = getComputedStyle(el);
      return [el.disabled, cs.backgroundColor, cs.color]; })""")
    assert all(c[0] for c in colours), colours
    assert len({(c[1], c[2]) for c in colours}) == 1, colours
    # The sticky control bar: a tile scrolled to stops below it, not under it.
    page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
    page.evaluate("document.querySelector('.tiles').scrollIntoView({block: 'start'})")
    bar_bottom = page.evaluate(
        "document.querySelector('.control-bar').getBoundingClientRect().bottom")
    tile_top = page.evaluate("document.querySelector('.tiles').getBoundingClientRect().top")
    assert tile_top >= bar_bottom, (tile_top, bar_bottom)
    page.evaluate("window.scrollTo(0, 0)")
    shot(page, "13-console-accelerated")
    expect(page.locator("#state .badge")).to_have_text("finished", timeout=60_000)
    # Events: this run's only, in arrival order; the end-of-run note has no model time.
    events = page.locator("#events li.ev")
    expect(events.first).to_be_visible()
    runs_shown = set(events.evaluate_all("els => els.map(e => e.dataset.run)"))
    assert runs_shown <= {run_id, ""}, runs_shown
    if WORKER == "real":
        note = page.locator("#events li.ev", has_text=f"run {run_id} finished")
        expect(note).to_have_count(1, timeout=10_000)
        expect(note.locator(".ev-t")).to_have_class(re.compile(r"\bwall\b"))
        expect(note.locator(".ev-t")).not_to_have_text("0.00 s")
    # After the run: the worker's own figure over the whole run (results.realtime_factor).
    if WORKER == "real":
        expect(loop).to_have_text(re.compile(r"pace \d+\.\dx over the run \(4x requested\)"))
    # Drops are this run's: the worker's counter minus its value at the start.
    after = stack.api("otto").get(f"/api/benches/{stack.bench}").json()["status"]
    total = int(after.get("telemetry_dropped") or 0)
    expect(loop).to_contain_text(f"dropped {total - dropped_before} this run")
    shot(page, "14-console-finished-events", full_page=True)


def test_pace_of_a_run_started_through_the_api(page: Any, stack: Stack) -> None:
    """A run this browser did not start (here: through the HTTP API) shows its requested
    pace at once, from the worker's status, and the pace achieved against it."""
    login(page, stack, "vera")  # a viewer: this browser cannot have started it
    page.goto(f"{stack.url}/#/console/{stack.bench}")
    expect(page.locator("#conn")).to_contain_text("live")
    api = stack.api("otto")
    if stack.bench_state() != "idle":
        api.post(f"/api/benches/{stack.bench}/reset")
        wait_for(lambda: stack.bench_state() == "idle", 15.0, "bench idle")
    r = api.post(f"/api/benches/{stack.bench}/runs",
                 json={"cycle": SHORT_CYCLE, "pace": "accelerated", "speed_factor": 2.5})
    assert r.status_code == 201, r.text
    run_id = r.json()["id"]
    try:
        expect(page.locator("#state .badge")).to_have_text("running")
        st = api.get(f"/api/benches/{stack.bench}").json()["status"]
        assert (st["run_id"], st["pace"], st["speed_factor"]) == (run_id, "accelerated", 2.5)
        expect(page.locator("#run-line")).to_contain_text(f"run {run_id}")
        expect(page.locator("#run-line")).to_contain_text("2.5x accelerated")
        loop = page.locator("#loop-health")
        expect(loop).to_contain_text("(2.5x requested)")
        expect(loop).to_have_text(re.compile(r"^(⚠ )?pace \d+\.\dx \(2\.5x requested\)"),
                                  timeout=15_000)
        expect(page.locator('[data-channel="loop"] .tile-label')).to_have_text(
            "Pace (accelerated)")
        shot(page, "13b-console-pace-of-an-api-run")
    finally:
        api.post(f"/api/benches/{stack.bench}/abort")
    expect(page.locator("#state .badge")).to_have_text("aborted")


def test_realtime_run_keeps_loop_figures(page: Any, stack: Stack) -> None:
    """Real time: overruns, lateness and jitter are what matters, and stay shown."""
    login(page, stack, "otto")
    _ready_console(page, stack)
    page.get_by_label("Cycle", exact=True).select_option(SHORT_CYCLE)
    page.get_by_label("Pace", exact=True).select_option("realtime")
    page.get_by_role("button", name="Start run").click()
    expect(page.locator("#state .badge")).to_have_text("running")
    loop = page.locator("#loop-health")
    expect(loop).to_contain_text("this run")
    if WORKER == "real":  # the worker double sends no loop statistics
        expect(loop).to_contain_text("overruns")
        expect(loop).to_contain_text("jitter p99")
    expect(loop).not_to_contain_text("pace")
    expect(page.locator('[data-channel="loop"] .tile-label')).to_have_text("Loop health")
    page.locator("#btn-abort").click()
    expect(page.locator("#state .badge")).to_have_text("aborted")


def test_parameters_soc_in_percent(page: Any, stack: Stack) -> None:
    defs = stack.api("otto").get(f"/api/benches/{stack.bench}/params").json()["parameters"]
    soc = next((p for p in defs if p["name"].startswith("soc_") and p["unit"] in ("1", "")
                and p["type"] == "float" and p["live"]), None)
    if soc is None:
        pytest.skip("this worker has no SOC parameter")
    login(page, stack, "otto")
    page.goto(f"{stack.url}/#/params/{stack.bench}")
    row = page.locator(f'[data-param="{soc["name"]}"]')
    box = row.get_by_role("textbox")
    expect(box).to_be_enabled()
    expect(row.locator(".unit-cell")).to_have_text("%")
    assert float(box.input_value()) == pytest.approx(soc["value"] * 100)
    expect(row.locator(".bounds")).to_have_text(
        f"{soc['lo'] * 100:g} … {soc['hi'] * 100:g}")
    box.fill(f"{soc['hi'] * 100 + 1:g}")
    box.press("Enter")
    expect(row.locator(".answer")).to_have_text(
        f"not sent: outside [{soc['lo'] * 100:g}, {soc['hi'] * 100:g}] %")
    new_pct = round((soc["lo"] + 0.5 * (soc["hi"] - soc["lo"])) * 100)
    box.fill(str(new_pct))
    box.press("Enter")
    expect(row.locator(".answer")).to_have_text(f"accepted: {new_pct} %")
    values = {p["name"]: p["value"] for p in
              stack.api("otto").get(f"/api/benches/{stack.bench}/params").json()["parameters"]}
    assert values[soc["name"]] == pytest.approx(new_pct / 100)  # the API got a fraction
    lam = page.locator('[data-param="ice_ecu_lambda_target"] .unit-cell')
    if lam.count():
        expect(lam).to_have_text("")
    shot(page, "15-parameters-percent", full_page=True)
    r = stack.api("otto").patch(f"/api/benches/{stack.bench}/params",
                                json={"values": {soc["name"]: soc["value"]}})
    assert r.status_code == 200, r.text


def test_cycle_card_one_duration(page: Any, stack: Stack) -> None:
    login(page, stack, "otto")
    page.get_by_role("link", name="Cycles").click()
    card = page.locator('[data-cycle="artemis_motorway130"]')
    expect(card.locator("svg polyline")).to_have_count(1)
    plot_label = card.locator("svg text").nth(1).text_content()
    duration = card.locator("dd").first.inner_text()
    assert plot_label == duration, (plot_label, duration)
    shot(page, "16-cycles")


def test_set_password_actions_spaced(page: Any, stack: Stack) -> None:
    """The set-password form (normally reached once, with the one-time token): the button and
    the "Later" link do not touch."""
    login(page, stack, "otto")
    page.evaluate("""async () => {
      const m = await import('/js/pages/login.js');
      const main = document.getElementById('main');
      main.hidden = true;  // the benches page keeps polling in there
      const box = document.createElement('main');
      box.id = 'pw-test';
      main.after(box);
      box.append(m.passwordForm({ username: 'otto' }));
    }""")
    button = page.get_by_role("button", name="Set password").bounding_box()
    later = page.get_by_role("link", name="Later").bounding_box()
    assert later["x"] - (button["x"] + button["width"]) >= 12, (button, later)
    shot(page, "17-set-password")

