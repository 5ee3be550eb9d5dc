"""A thermal-ICE cold start from the console, in Debian's chromium against the real backend +
the REAL worker: the ICE model and start fields (from the RunSpec's schema) show only where
they apply, a bad start temperature is refused before sending, a cold start at 10 degC fills
the coolant tile with a number near 10 degC, and the run line and the history name the ICE
model and start and show the thermal KPIs with units."""

from __future__ import annotations

import re
from typing import Any

import pytest
from playwright.sync_api import expect

from tests.helpers import wait_for
from tests.ui.conftest import SHORT_CYCLE, WORKER, Stack, login, shot

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(WORKER != "real", reason="the worker double has no thermal ICE")]

LABEL = "thermal ICE · cold 10 °C"


def _tile_number(page: Any, channel: str) -> float | None:
    text = str(page.locator(f'[data-channel="{channel}"] .tile-value').inner_text())
    try:
        return float(text.replace(",", ""))
    except ValueError:
        return None  # the dash


def test_thermal_cold_start_at_10c_from_the_console(page: Any, stack: Stack) -> None:
    login(page, stack, "otto")
    page.goto(f"{stack.url}/#/console/{stack.bench}")
    expect(page.locator("#conn")).to_contain_text("live")
    if stack.bench_state() != "idle" and page.locator("#btn-reset").is_enabled():
        page.locator("#btn-reset").click()
    expect(page.locator("#btn-start")).to_be_enabled(timeout=15_000)
    runs_before = stack.api("otto").get("/api/runs").json()["total"]
    model = page.get_by_label("ICE model", exact=True)
    hot = page.get_by_label("Hot start", exact=True)
    temp = page.get_by_label("Start temperature (°C)", exact=True)
    # only what applies is shown: no start choice for the vehicle default, no model for the
    # bench engine, no temperature for a hot start
    model.select_option("")
    expect(model).to_be_visible()
    expect(hot).to_be_hidden()
    page.get_by_label("ICE source", exact=True).select_option("bench")
    expect(model).to_be_hidden()
    page.get_by_label("ICE source", exact=True).select_option("simulated")
    model.select_option("thermal")
    expect(hot).to_be_visible()
    expect(temp).to_be_visible()
    hot.check()
    expect(temp).to_be_hidden()
    expect(page.locator("#why-start")).to_contain_text("thermal ICE · hot start")
    hot.uncheck()
    page.get_by_label("Cycle", exact=True).select_option(SHORT_CYCLE)
    page.get_by_label("Pace", exact=True).select_option("accelerated")
    page.get_by_label("Speed factor", exact=True).fill("4")
    # out of range: refused in the browser, naming the range; nothing started
    temp.fill("200")
    page.get_by_role("button", name="Start run").click()
    expect(page.locator("#toast")).to_contain_text("from -40 to 120")
    assert stack.api("otto").get("/api/runs").json()["total"] == runs_before
    temp.fill("10")
    expect(page.locator("#why-start")).to_contain_text(LABEL)
    shot(page, "20-console-thermal-form")
    page.get_by_role("button", name="Start run").click()
    expect(page.locator("#state .badge")).to_have_text("running")
    expect(page.locator("#run-line")).to_contain_text(LABEL)
    # the thermal ICE's coolant: a number, a 10 degC soak that has barely warmed
    coolant = wait_for(lambda: _tile_number(page, "coolant_temp_k"), 15.0,
                       "coolant tile shows a number")
    assert coolant == pytest.approx(10.0, abs=5.0)
    assert _tile_number(page, "catalyst_temp_k") is not None
    shot(page, "21-console-thermal-running")
    expect(page.locator("#state .badge")).to_have_text("finished", timeout=60_000)
    run_id = str(stack.api("otto").get(f"/api/benches/{stack.bench}").json()["status"]["run_id"])
    run = stack.api("otto").get(f"/api/runs/{run_id}").json()
    spec = run["spec"]
    assert (run["ice_model"], spec["start_temp_c"], spec["hot_start"]) == ("thermal", 10.0, None)
    # history: the ICE model and start by the vehicle, the thermal KPIs with units
    page.get_by_role("link", name="History").click()
    row = page.locator(f'#runs tbody tr[data-run="{run_id}"]')
    expect(row).to_have_attribute("data-status", "finished", timeout=10_000)
    expect(row.locator(".run-ice")).to_have_text(LABEL)
    wait_for(lambda: stack.api("otto").get(f"/api/runs/{run_id}").json()["results"], 10.0,
             "results in history")
    page.reload()
    kpi = row.locator('.thermal-kpis dd[data-kpi="coolant_temp_end_c"]')
    expect(kpi).to_have_text(re.compile(r"^-?\d+\.\d °C$"))
    expect(row.locator('.thermal-kpis dd[data-kpi="catalyst_heating_phases"]')).to_have_text(
        re.compile(r"^\d+$"))
    expect(row.locator('.thermal-kpis dd[data-kpi="friction_energy_j"]')).to_contain_text("kJ")
    expect(row.locator('.thermal-kpis dd[data-kpi="enrichment_fuel_kg"]')).to_contain_text(" g")
    shot(page, "22-history-thermal", full_page=True)
