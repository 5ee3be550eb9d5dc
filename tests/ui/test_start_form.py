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


def test_start_form_offers_the_stored_fmus(page: Any, stack: Stack,
                                           tmp_path_factory: pytest.TempPathFactory) -> None:
    """With ice_model fmu the form shows an FMU select of what the store holds (by name and
    short hash); no field takes a path."""
    import hashlib
    from pathlib import Path

    builder = pytest.importorskip("pythonfmu.builder")
    import yaml

    from tests.thermal.test_fmu_ice import FMU_SOURCE, GOOD

    d = tmp_path_factory.mktemp("ui_fmu")
    (d / "toy_engine.py").write_text(FMU_SOURCE)
    data = Path(builder.FmuBuilder.build_FMU(d / "toy_engine.py", dest=d)).read_bytes()
    svc = stack.app.state.services  # what POST /api/fmus does, without an admin login
    mapping = yaml.safe_dump(GOOD)
    sha, facts = svc.fmus.add(data, mapping)
    if svc.repo.fmu(sha) is None:
        svc.repo.add_fmu(sha, "toy engine", len(data), facts.fmi_version, facts.model_name,
                         list(facts.platforms), mapping, "admin")
    assert sha == hashlib.sha256(data).hexdigest()
    login(page, stack, "otto")
    page.goto(f"{stack.url}/#/console/{stack.bench}")
    expect(page.locator("#conn")).to_contain_text("live")
    fmu = page.get_by_label("FMU", exact=True)
    page.get_by_label("ICE source", exact=True).select_option("simulated")
    page.get_by_label("ICE model", exact=True).select_option("map")
    expect(fmu).to_be_hidden()
    page.get_by_label("ICE model", exact=True).select_option("fmu")
    expect(fmu).to_be_visible()
    assert _options(page, "fmu") == ["", sha]
    fmu.select_option(sha)
    expect(fmu.locator("option:checked")).to_have_text(f"toy engine ({sha[:12]})")
    assert page.locator("#fmu-path").count() == 0
    card = page.locator('section[aria-labelledby="start-title"]')
    card.scroll_into_view_if_needed()
    shot(card, "start-form-fmu")
    page.get_by_label("ICE model", exact=True).select_option("map")  # the next tests' default
