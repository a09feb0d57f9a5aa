"""The Plan page in headless Chromium: a small power analysis of a study's protocol runs as
a background job, survives a reload, shows its table and curves, and can be cancelled."""

from __future__ import annotations

import re

import httpx
import pytest
from playwright.sync_api import expect

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def login(lab, page) -> None:
    page.goto(f"{lab.url}/console")
    page.fill("#username", "admin")
    page.fill("#password", lab.admin_password)
    page.click("button[type=submit]")
    expect(page).to_have_url(re.compile(r"/console$"))


def test_plan_page_runs_a_small_power_analysis(lab, browser, screenshots):
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    page.set_default_timeout(15000)
    login(lab, page)
    cookies = {c["name"]: c["value"] for c in page.context.cookies()}
    with httpx.Client(base_url=lab.url, cookies=cookies, timeout=15.0) as client:
        client.headers["X-CSRF-Token"] = client.get("/api/auth/me").json()["csrf_token"]
        study = client.post("/api/studies", json={"name": "Plan study"})
        assert study.status_code == 201, study.text
        study_id = study.json()["id"]

    page.goto(f"{lab.url}/console/studies/{study_id}")
    page.click("text=Plan (power)")
    expect(page).to_have_url(re.compile(rf"/console/studies/{study_id}/plan$"))
    page.fill("#p-n", "6,12")
    page.fill("#p-cohorts", "20")
    page.click("details summary")
    page.fill("#p-pool", "1")
    page.fill("#p-wend", "25")
    page.click("#plan-start")
    expect(page.locator("#plan-state")).to_contain_text("Running", timeout=10000)
    expect(page.locator("#plan-start")).to_be_disabled()

    # A reload finds the running (or already finished) analysis again.
    page.reload()
    expect(page.locator("#plan-state")).to_contain_text(re.compile("Running|Done"))
    expect(page.locator("#plan-state")).to_have_text("Done", timeout=240000)
    table = page.locator("#plan-sample-size")
    expect(table).to_contain_text("median_tlc")
    expect(table).to_contain_text("MAN–REF")
    expect(page.locator("#plan-figure")).to_have_attribute("src", re.compile("power_curves.svg"))
    expect(page.locator("#plan-downloads a")).to_have_count(6)
    page.screenshot(path=str(screenshots / "plan_done.png"), full_page=True)
    href = page.locator("#plan-downloads a").first.get_attribute("href")
    report = page.request.get(f"{lab.url}{href}")
    assert report.ok and "Smallest N for 80 % and 90 % power" in report.text()
    assert "only as good as the simulated cohort" in report.text()

    # Cancel: a new, larger analysis is stopped from the page.
    page.fill("#p-cohorts", "2000")
    page.evaluate("document.querySelector('details').open = true")
    page.fill("#p-pool", "")
    page.fill("#p-wend", "150")
    page.fill("#p-n", "8:48:4")
    page.click("#plan-start")
    expect(page.locator("#plan-state")).to_contain_text("Running")
    page.click("#plan-cancel")
    expect(page.locator("#plan-state")).to_have_text("Cancelled", timeout=20000)
    page.close()
