"""The console's start form is built from the RunSpec's JSON Schema the backend serves: each
enum select holds exactly the schema's values, the cold-start temperature shows only where
it applies (simulated, thermal ICE, no hot start), a number out of the schema's bounds is
refused before sending, and a run started from the form lands in the run detail with its
spec. In Debian's chromium against the real backend and the worker (real or double)."""

from __future__ import annotations

from typing import Any

import pytest
from playwright.sync_api import expect

from realtime_worker.contract import IceModel, IceSource, Pace
from tests.ui.conftest import SHORT_CYCLE, Stack, login, shot

pytestmark = pytest.mark.browser


def _options(page: Any, select_id: str) -> list[str]:
    return list(page.eval_on_selector(f"#{select_id}", "s => [...s.options].map(o => o.value)"))


def test_start_form_from_the_schema_and_a_run_with_its_spec(page: Any, stack: Stack) -> None:
    schema = stack.api("otto").get("/api/runspec/schema").json()
    assert schema["properties"]["start_temp_c"]["x-applies-when"]["ice_model"] == ["thermal"]
    login(page, stack, "otto")
    page.goto(f"{stack.url}/#/console/{stack.bench}")
    expect(page.locator("#conn")).to_contain_text("live")
    if stack.bench_state() != "idle" and page.locator("#btn-reset").is_enabled():
        page.locator("#btn-reset").click()
    expect(page.locator("#btn-start")).to_be_enabled(timeout=15_000)
    runs_before = stack.api("otto").get("/api/runs").json()["total"]
    # enum fields: exactly the schema's values (a nullable one first offers "the default")
    assert _options(page, "pace") == [p.value for p in Pace]
    assert _options(page, "ice-source") == [s.value for s in IceSource]
    assert _options(page, "ice-model") == ["", *(m.value for m in IceModel)]
    temp = page.get_by_label("Start temperature (°C)", exact=True)
    hot = page.get_by_label("Hot start", exact=True)
    model = page.get_by_label("ICE model", exact=True)
    source = page.get_by_label("ICE source", exact=True)
    assert temp.get_attribute("min") == "-40" and temp.get_attribute("max") == "120"
    # the cold-start temperature only where it applies
    model.select_option("")
    expect(temp).to_be_hidden()
    model.select_option("map")
    expect(temp).to_be_hidden()
    expect(hot).to_be_hidden()
    model.select_option("thermal")
    expect(temp).to_be_visible()
    hot.check()
    expect(temp).to_be_hidden()
    hot.uncheck()
    expect(temp).to_be_visible()
    source.select_option("bench")
    expect(temp).to_be_hidden()
    expect(model).to_be_hidden()
    source.select_option("simulated")
    expect(temp).to_be_visible()
    page.get_by_label("Pace", exact=True).select_option("realtime")
    expect(page.get_by_label("Speed factor", exact=True)).to_be_hidden()
    temp.fill("10")
    card = page.locator('section[aria-labelledby="start-title"]')
    card.scroll_into_view_if_needed()
    shot(card, "start-form-thermal")
    # out of the schema's bounds: refused in the browser, naming the field and its range
    temp.fill("200")
    page.get_by_role("button", name="Start run").click()
    expect(page.locator("#toast")).to_contain_text("Start temperature (°C) 200: give a number "
                                                   "from -40 to 120")
    assert stack.api("otto").get("/api/runs").json()["total"] == runs_before
    temp.fill("")
    model.select_option("map")
    page.get_by_label("Cycle", exact=True).select_option(SHORT_CYCLE)
    page.get_by_label("Pace", exact=True).select_option("accelerated")
    page.get_by_label("Speed factor", exact=True).fill("4")
    expect(page.locator("#why-start")).to_contain_text(f"{SHORT_CYCLE} · golf_gte_p2 · map ICE")
    shot(page, "start-form")
    page.get_by_role("button", name="Start run").click()
    expect(page.locator("#state .badge")).to_have_text("running")
    run_id = str(stack.api("otto").get(f"/api/benches/{stack.bench}").json()["status"]["run_id"])
    run = stack.api("otto").get(f"/api/runs/{run_id}").json()
    assert run["spec"] == {**run["spec"], "cycle": SHORT_CYCLE, "ice_model": "map",
                           "pace": "accelerated", "speed_factor": 4.0, "start_temp_c": None}
    expect(page.locator("#state .badge")).to_have_text("finished", timeout=60_000)
    page.goto(f"{stack.url}/#/runs/{run_id}")
    spec = page.locator("#run-spec")
    expect(spec.locator('dd[data-spec="cycle"]')).to_have_text(SHORT_CYCLE)
    expect(spec.locator('dd[data-spec="ice_model"]')).to_have_text("map")
    expect(spec.locator('dd[data-spec="speed_factor"]')).to_have_text("4")
    expect(spec.locator('dd[data-spec="start_temp_c"]')).to_have_count(0)  # null: left out
    shot(page, "run-detail", full_page=True)
