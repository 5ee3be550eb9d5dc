"""Every topology from the console, in Debian's chromium against the real backend + the REAL
worker: the start form's vehicle list names each vehicle's topology (its description as the
tooltip), and a series-hybrid run started there drives the short cycle with the engine on the
virtual bench, its MG1 tile-less channels recorded and its vehicle in the history."""

from __future__ import annotations

import re
from typing import Any

import pytest
from playwright.sync_api import expect

from tests.helpers import wait_for
from tests.ui.conftest import SHORT_CYCLE, WORKER, Stack, login, shot

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(WORKER != "real", reason="the worker double has one model")]


def test_vehicle_list_names_topologies_and_a_series_run_starts(page: Any, stack: Stack) -> None:
    stack.make_idle()
    login(page, stack, "otto")
    page.goto(f"{stack.url}/#/console/{stack.bench}")
    expect(page.locator("#conn")).to_contain_text("live")
    expect(page.locator("#btn-start")).to_be_enabled()
    vehicle = page.get_by_label("Vehicle", exact=True)
    labels = vehicle.locator("option").all_inner_texts()
    for text in ("golf_gte_p2 · parallel p2", "golf_tsi_conventional · conventional",
                 "prius3_power_split · power split", "qashqai_epower_series · series"):
        assert text in labels, labels
    title = vehicle.locator('option[value="qashqai_epower_series"]').get_attribute("title")
    assert title and "Series HEV" in title, title
    vehicle.select_option("qashqai_epower_series")
    page.get_by_label("Cycle", exact=True).select_option(SHORT_CYCLE)
    page.get_by_label("Pace", exact=True).select_option("accelerated")
    page.get_by_label("Speed factor", exact=True).fill("4")
    page.get_by_label("ICE source", exact=True).select_option("bench")
    shot(page, "20-start-series")
    page.get_by_role("button", name="Start run").click()
    expect(page.locator("#toast")).to_contain_text("started", timeout=20_000)
    api = stack.api("otto")
    run = wait_for(lambda: next(iter(api.get("/api/runs?limit=1").json()["items"]), None),
                   10.0, "the run listed")
    wait_for(lambda: stack.bench_state() in ("finished", "aborted", "failed", "fault"), 90.0,
             "the series run ended", poll_s=0.5)
    r = api.get(f"/api/runs/{run['id']}").json()
    assert r["status"] == "finished", r
    assert r["results"]["topology"] == "series" and r["ice_source"] == "bench", r["results"]
    assert r["results"]["trace_violation_share"] == 0.0
    page.get_by_role("link", name="History").click()
    row = page.locator(f'#runs tr[data-run="{run["id"]}"]')
    expect(row).to_contain_text(re.compile("qashqai_epower_series"))
    stack.make_idle()
