"""The Studies page in chromium against the real backend: an operator uploads a tiny study
file, launches it (a real study process on a real Dask LocalCluster), sees its progress reach
done, the results table and the plots; a viewer sees the same study but cannot launch,
cancel or upload (the buttons disabled, with the reason)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import expect

from tests.ui.conftest import Stack, login, shot

pytestmark = pytest.mark.browser

TINY = """name: ui_tiny
description: two DoH levels on the first 20 s of the NEDC (the console's test)
vehicle: golf_gte_p2
cycles: [nedc@0:20]
dt_s: 0.01
factors:
  - {path: hybridisation.doh, values: [0.2, 0.4]}
objectives: [fuel_l_per_100km, electric_energy_kwh]
"""
STUDY_MS = 300_000  # a bound for the study to end on the shared machine, not a speed check


def test_operator_launches_a_study_and_sees_it_done(page: Any, stack: Stack, browser: Any,
                                                    tmp_path: Path) -> None:
    login(page, stack, "otto")
    page.get_by_role("link", name="Studies").click()
    page.wait_for_url("**/#/studies")
    expect(page.get_by_role("heading", name="Studies", exact=True).first).to_be_visible()

    # a bad file first: refused, naming the problem
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nvehicle: batmobile\ncycles: [nedc]\n"
                   "factors:\n  - {path: body.mass_kg, values: [1400]}\n")
    page.get_by_label("Study YAML").set_input_files(str(bad))
    page.get_by_role("button", name="Upload", exact=True).click()
    expect(page.locator("#study-upload-msg")).to_contain_text("unknown vehicle 'batmobile'")

    good = tmp_path / "ui_tiny.yaml"
    good.write_text(TINY)
    page.get_by_label("Study YAML").set_input_files(str(good))
    page.get_by_role("button", name="Upload", exact=True).click()
    expect(page.locator("#study-file option[value=ui_tiny]")).to_have_count(1)
    expect(page.get_by_label("Study file", exact=True)).to_have_value("ui_tiny")  # the upload
    expect(page.locator("#study-file-about")).to_contain_text("nedc@0:20")
    page.get_by_role("button", name="Launch study").click()
    page.wait_for_url("**/#/studies/ui_tiny-*")
    detail = page.locator("#study-detail")
    expect(detail).to_be_visible()
    shot(page, "studies-01-launched")

    expect(detail.locator(".badge")).to_have_text("done", timeout=STUDY_MS)
    expect(detail.locator(".study-progress .progress-text")).to_have_text("2 / 2 points")
    expect(page.locator("#results-table tbody tr")).to_have_count(2)
    expect(page.locator("#results-range")).to_have_text("rows 1–2 of 2")
    expect(page.locator("#results-table thead")).to_contain_text("hybridisation.doh")
    plots = page.locator("#study-plots img")
    expect(plots).to_have_count(3)  # factor effects, Pareto front, Fig. 5 of its points
    for i in range(3):
        img = plots.nth(i)
        img.scroll_into_view_if_needed()
        # (no wait_for_function: its polling evaluates a string, which the console's CSP
        # forbids)
        expect(img).to_have_js_property("complete", True)
        assert img.evaluate("(el) => el.naturalWidth") > 0
    row = page.locator("#studies tbody tr").first
    expect(row.locator(".badge")).to_have_text("done")
    expect(row.get_by_role("button", name="Cancel")).to_have_count(0)
    page.evaluate("window.scrollTo(0, 0)")
    shot(page, "studies-02-done", full_page=True)

    # the study's own page (index.html, served with a CSP of its own): its pictures load
    study_id = page.url.rsplit("/", 1)[1]
    with page.context.expect_page() as opened:
        page.get_by_role("link", name="the study's page").click()
    own = opened.value
    own.wait_for_load_state()
    expect(own.locator("h1")).to_have_text("study ui_tiny")
    expect(own.locator("table tr")).to_have_count(3)
    own_imgs = own.locator("img")
    expect(own_imgs).to_have_count(3)
    for i in range(3):
        expect(own_imgs.nth(i)).to_have_js_property("complete", True)
        assert own_imgs.nth(i).evaluate("(el) => el.naturalWidth") > 0
    shot(own, "studies-04-own-page")
    own.close()

    # a viewer sees the study, its table and plots; launch, upload and delete are not theirs
    ctx = browser.new_context(viewport={"width": 1280, "height": 720})
    viewer = ctx.new_page()
    try:
        login(viewer, stack, "vera")
        viewer.goto(f"{stack.url}/#/studies/{study_id}")
        expect(viewer.locator("#study-detail .badge")).to_have_text("done")
        expect(viewer.locator("#results-table tbody tr")).to_have_count(2)
        expect(viewer.get_by_role("button", name="Launch study")).to_be_disabled()
        expect(viewer.get_by_role("button", name="Upload", exact=True)).to_be_disabled()
        expect(viewer.locator(".study-top")).to_contain_text("viewer role: read only")
        expect(viewer.get_by_role("button", name="Delete")).to_have_count(0)
        shot(viewer, "studies-03-viewer")
    finally:
        ctx.close()
