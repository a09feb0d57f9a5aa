"""One participant through the lab in a real browser: the experimenter's console in one
browser context, the participant's tablet in a second one, the real server and rig behind.

Log in, create a study, add a participant (code, demographics, consent), pair a tablet, drive
a short simulated trial and watch the live values change, answer the NASA-TLX, nausea and
Van der Laan questionnaires on the tablet (an incomplete submit is refused; one answer is
sent after the network returns), check they are stored once, then open the statistics page
and download exports. Screenshots of every main page go to ``artifacts/screenshots``.
"""

from __future__ import annotations

import contextlib
import re
import zipfile
from collections.abc import Iterator

import httpx
import pyreadstat
import pytest
from browser_harness import CONSOLE_VIEWPORT, console_page
from server_harness import wait_for

from backend.questionnaires import nasa_tlx

pytestmark = pytest.mark.browser

TABLET_LANDSCAPE = {"width": 1280, "height": 800}
TABLET_PORTRAIT = {"width": 800, "height": 1280}
CSP_WATCH = """
window.__cspViolations = [];
document.addEventListener("securitypolicyviolation",
  (e) => window.__cspViolations.push(`${e.violatedDirective} ${e.blockedURI}`));
"""


def shot(page, screenshots, name: str, *, full_page: bool = True) -> None:
    page.screenshot(path=str(screenshots / f"{name}.png"), full_page=full_page)


def assert_fits_without_scrolling(page) -> None:
    """A questionnaire fits the tablet's screen (no scrolling for it)."""
    height = page.evaluate("document.documentElement.scrollHeight")
    assert height <= page.viewport_size["height"], (height, page.viewport_size)


@contextlib.contextmanager
def experimenter(lab, page) -> Iterator[httpx.Client]:
    """An HTTP client with the console page's login and CSRF token (to check and drive)."""
    cookies = {c["name"]: c["value"] for c in page.context.cookies()}
    with httpx.Client(base_url=lab.url, cookies=cookies, timeout=15.0) as client:
        client.headers["X-CSRF-Token"] = client.get("/api/auth/me").json()["csrf_token"]
        yield client


def quick_drive(
    client: httpx.Client,
    session_id: int,
    trial: dict,
    *,
    answer: tuple[str, ...] = ("nasa_tlx", "nausea"),
) -> None:
    """Drive ``trial`` for 0.5 s on the rig, then enter the ``answer`` questionnaires."""
    started = client.post(f"/api/trials/{trial['id']}/start", json={"duration": 0.5})
    assert started.status_code == 202, started.text

    def at_questionnaire():
        step = client.get(f"/api/sessions/{session_id}").json()["current_step"]
        return step["kind"] == "questionnaire" and step["trial_index"] == trial["index"]

    wait_for(at_questionnaire, 20, what=f"the end of drive {trial['index'] + 1}")
    answers = {
        "nasa_tlx": dict.fromkeys(nasa_tlx.NAMES, 50),
        "nausea": {"level": 1},
    }
    for name in answer:
        stored = client.post(
            f"/api/sessions/{session_id}/responses",
            json={
                "submission_id": f"paper-{trial['id']}-{name}",
                "questionnaire": name,
                "answers": answers[name],
            },
        )
        assert stored.status_code == 200, stored.text


def test_one_participant_through_the_lab(lab, browser, screenshots):
    from playwright.sync_api import expect

    console_context = browser.new_context(viewport=CONSOLE_VIEWPORT, accept_downloads=True)
    # the 3D view is tested on its own (test_session_page_embeds_the_3d_view): here its
    # WebGL would only compete with the rig for the CPU
    console_context.route(f"{lab.viewer_origin}**", lambda route: route.abort())
    console = console_context.new_page()
    console.set_default_timeout(15000)
    page_errors: list[str] = []
    console_context.add_init_script(CSP_WATCH)
    console.on("pageerror", lambda error: page_errors.append(f"console: {error}"))

    # -- every console page needs the login: redirected, then back after logging in
    console.goto(f"{lab.url}/console")
    expect(console).to_have_url(re.compile(r"/login\?next=%2Fconsole$"))
    shot(console, screenshots, "01_login")
    console.fill("#username", "admin")
    console.fill("#password", "wrong-password")
    console.click("button[type=submit]")
    expect(console.locator("#login-error")).to_contain_text("Wrong username or password")
    console.fill("#password", lab.admin_password)
    console.click("button[type=submit]")
    expect(console).to_have_url(re.compile(r"/console$"))

    # -- a study
    console.fill("#study-name", "Browser study")
    expect(console.locator("#study-protocol option")).not_to_have_count(0)
    console.click("#study-form button[type=submit]")
    expect(console).to_have_url(re.compile(r"/console/studies/\d+$"))
    study_id = int(console.url.rsplit("/", 1)[1])

    # -- a participant with demographics and consent
    console.fill("#p-code", "P01")
    console.fill("#p-age", "24")
    console.select_option("#p-gender", "female")
    console.fill("#p-licence", "5")
    console.check("#p-consent")
    console.click("#participant-form button[type=submit]")
    row = console.locator('#participants-table tr[data-code="P01"]')
    expect(row).to_contain_text("#1")
    expect(row).to_contain_text("0 / 9 drives")
    shot(console, screenshots, "02_study")
    row.locator("a", has_text="Open session").click()
    expect(console).to_have_url(re.compile(r"/console/sessions/\d+$"))
    session_id = int(console.url.rsplit("/", 1)[1])
    expect(console.locator("#now-what")).to_have_text("Drive 1 of 9")

    # -- the rig's two nodes report health
    expect(console.locator('#health-mini [data-node="sim"]')).to_contain_text(
        "online", timeout=30000
    )
    expect(console.locator('#health-mini [data-node="controller"]')).to_contain_text("online")

    # -- pair a tablet in its own browser context with the code shown on the console
    console.click("#btn-pair")
    code = console.locator("#pair-code").inner_text().strip()
    assert re.fullmatch(r"[A-Z2-9]{6}", code)
    qr = console.locator(".pair-block img")
    expect(qr).to_have_attribute("src", re.compile("^blob:"))  # drawn from a POST body
    console.wait_for_function(
        "img => img.complete && img.naturalWidth > 100", arg=qr.element_handle()
    )
    shot(console, screenshots, "03a_session_pairing")
    tablet_context = browser.new_context(viewport=TABLET_LANDSCAPE, has_touch=True)
    tablet_context.add_init_script(CSP_WATCH)
    tablet = tablet_context.new_page()
    tablet.set_default_timeout(15000)
    tablet.on("pageerror", lambda error: page_errors.append(f"tablet: {error}"))
    tablet.goto(f"{lab.url}/tablet")
    expect(tablet.locator("#pair-code")).to_be_focused()
    shot(tablet, screenshots, "09_tablet_pairing")
    tablet.fill("#pair-code", "WRONG2")
    tablet.click("button[type=submit]")
    expect(tablet.locator("#pair-error")).to_contain_text("does not work")
    tablet.fill("#pair-code", code.lower())
    tablet.click("button[type=submit]")
    # once per pairing: a welcome, the instructions and a practice question (never sent)
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "welcome")
    tablet.locator('#practice .choice[data-value="2"]').click()
    expect(tablet.locator("#practice-note")).to_contain_text("tap the answer that fits")
    shot(tablet, screenshots, "09b_tablet_welcome")
    tablet.click("#welcome-ready")
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "wait")
    expect(tablet.locator("body")).not_to_contain_text("MAN")
    expect(console.locator("#tablet-state")).to_contain_text("paired", timeout=10000)
    expect(console.locator("#pair-code")).to_have_count(0)
    shot(tablet, screenshots, "10_tablet_wait")

    # -- drive 1: start it, see the live values change, and wait for its end
    console.click("#btn-start")
    elapsed = console.locator("#ro-elapsed")
    expect(elapsed).not_to_have_text("–", timeout=20000)
    first = float(elapsed.inner_text())
    expect(elapsed).not_to_have_text(f"{first:.1f}", timeout=5000)
    expect(console.locator("#ro-speed")).not_to_have_text("–")
    expect(console.locator("#lane-car")).to_be_visible()
    shot(console, screenshots, "03_session_live")
    expect(console.locator("#now-what")).to_have_text("NASA-TLX", timeout=30000)

    # -- NASA-TLX on the tablet: an incomplete submit is refused and names what is missing
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "nasa_tlx")
    expect(tablet.locator("#drive")).to_have_text("Drive 1 of 9")
    scales = tablet.locator(".tlx-scale")
    expect(scales).to_have_count(6)
    expect(tablet.locator(".tlx-scale").first.locator(".mark")).to_have_count(21)
    for index in range(5):
        box = scales.nth(index).bounding_box()
        tablet.mouse.click(box["x"] + box["width"] * (0.1 + 0.15 * index), box["y"] + 30)
    tablet.click("#submit")
    expect(tablet.locator("#missing")).to_contain_text("Frustration")
    expect(tablet.locator('[data-item="frustration"]')).to_have_class(re.compile("missing"))
    shot(tablet, screenshots, "11_tablet_tlx_missing")
    assert_fits_without_scrolling(tablet)
    box = scales.nth(5).bounding_box()
    tablet.mouse.click(box["x"] + box["width"], box["y"] + 30)
    expect(tablet.locator("#missing")).to_have_text("")
    with experimenter(lab, console) as client:
        assert client.get(f"/api/sessions/{session_id}/responses").json() == []
    tablet.click("#submit")

    # -- nausea: six large choices; answered while the network is down, sent when it returns
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "nausea")
    expect(tablet.locator(".choice")).to_have_count(6)
    expect(tablet.locator(".choice").nth(5)).to_contain_text("Vomiting")
    shot(tablet, screenshots, "12_tablet_nausea")
    assert_fits_without_scrolling(tablet)
    tablet_context.set_offline(True)
    tablet.locator('.choice[data-value="2"]').click()
    tablet.click("#submit")
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "sending")
    outbox = tablet.evaluate("localStorage.getItem('steerlab.tablet.outbox')")
    assert '"questionnaire":"nausea"' in outbox
    shot(tablet, screenshots, "13_tablet_offline")
    tablet_context.set_offline(False)

    # -- stored once each, with the right values (drive 1 is MAN: no Van der Laan)
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "wait", timeout=20000)
    assert tablet.evaluate("localStorage.getItem('steerlab.tablet.outbox')") == "[]"
    with experimenter(lab, console) as client:
        responses = client.get(f"/api/sessions/{session_id}/responses").json()
        view = client.get(f"/api/sessions/{session_id}").json()
    assert [t["condition"] for t in view["trials"][:4]] == ["MAN", "MAN", "MAN", "REF"]
    assert [r["questionnaire"] for r in responses] == ["nasa_tlx", "nausea"]
    tlx = responses[0]["answers"]
    assert tlx["frustration"] == 100
    assert all(v % 5 == 0 and 0 <= v <= 100 for v in tlx.values())
    assert tlx["mental_demand"] < tlx["physical_demand"] < tlx["temporal_demand"]
    assert responses[1]["answers"] == {"level": 2}
    expect(console.locator("#now-what")).to_have_text("Drive 2 of 9", timeout=10000)
    expect(console.locator('#trials-table tr[data-trial="0"]')).to_contain_text("completed")

    # -- drive 2 short, its answers typed on the console from a paper form (tablet fallback)
    with experimenter(lab, console) as client:
        quick_drive(client, session_id, view["trials"][1], answer=())
    expect(console.locator("#now-what")).to_have_text("NASA-TLX", timeout=10000)
    console.click("#btn-paper")
    selects = console.locator("#paper-form select[data-item]")
    expect(selects).to_have_count(6)
    console.select_option("#paper-language", "nl")  # a Dutch paper form: kept with the answers
    for index in range(5):
        selects.nth(index).select_option(str(20 * index))
    console.click("#paper-form button[type=submit]")
    expect(console.locator("#paper-form .form-error")).to_contain_text("Frustration")
    selects.nth(5).select_option("35")
    shot(console, screenshots, "04a_session_paper_form")
    console.click("#paper-form button[type=submit]")
    expect(console.locator("#now-what")).to_have_text("Nausea")
    console.click("#btn-paper")
    console.locator("#paper-form select[data-item]").select_option("3")
    console.click("#paper-form button[type=submit]")
    expect(console.locator("#now-what")).to_have_text("Drive 3 of 9")
    with experimenter(lab, console) as client:
        paper = [
            r
            for r in client.get(f"/api/sessions/{session_id}/responses").json()
            if r["trial_index"] == 1
        ]
        assert [r["answers"] for r in paper] == [
            {
                "mental_demand": 0,
                "physical_demand": 20,
                "temporal_demand": 40,
                "performance": 60,
                "effort": 80,
                "frustration": 35,
            },
            {"level": 3},
        ]
        assert all(r["source"] == "experimenter:admin" for r in paper)
        assert [r["language"] for r in paper] == ["nl", "en"]
        # -- drive 3 through the API alone
        quick_drive(client, session_id, view["trials"][2])

    # -- the break after block 1: timer on the console, a calm screen on the tablet
    expect(console.locator("#break-card")).to_be_visible(timeout=15000)
    expect(console.locator("#break-timer")).to_have_text(re.compile(r"^[45]:\d\d$"))
    expect(tablet.locator("#screen")).to_contain_text("Time for a break", timeout=10000)
    shot(console, screenshots, "04_session_break")
    console.once("dialog", lambda dialog: dialog.accept())
    console.click("#btn-end-break-early")
    expect(console.locator("#now-what")).to_have_text("Drive 4 of 9")
    expect(console.locator("#now-detail")).to_contain_text("REF")

    # -- drive 4 with guidance: NASA-TLX, nausea and Van der Laan on the tablet (portrait)
    console.click("#btn-start")
    expect(console.locator("#now-what")).to_have_text("NASA-TLX", timeout=30000)
    tablet.set_viewport_size(TABLET_PORTRAIT)
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "nasa_tlx")
    expect(tablet.locator("#drive")).to_have_text("Drive 4 of 9")
    shot(tablet, screenshots, "15_tablet_tlx_portrait")
    assert_fits_without_scrolling(tablet)
    for index in range(6):
        box = scales.nth(index).bounding_box()
        tablet.mouse.click(box["x"] + box["width"] / 2, box["y"] + 30)
    tablet.click("#submit")
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "nausea")
    tablet.locator('.choice[data-value="1"]').click()
    tablet.click("#submit")
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "van_der_laan")
    rows = tablet.locator(".vdl-row")
    expect(rows).to_have_count(9)
    expect(rows.first).to_contain_text("useful")
    expect(rows.first).to_contain_text("useless")
    for index in range(8):
        rows.nth(index).locator(".vdl-box").nth(index % 5).click()
    tablet.click("#submit")
    expect(tablet.locator("#missing")).to_contain_text("raising alertness – sleep-inducing")
    shot(tablet, screenshots, "14_tablet_van_der_laan")
    assert_fits_without_scrolling(tablet)
    rows.nth(8).locator(".vdl-box").nth(0).click()
    tablet.click("#submit")
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "wait")
    with experimenter(lab, console) as client:
        responses = client.get(f"/api/sessions/{session_id}/responses").json()
    vdl = [r for r in responses if r["questionnaire"] == "van_der_laan"]
    assert len(vdl) == 1 and vdl[0]["trial_index"] == 3
    assert vdl[0]["answers"] == {f"item_{i + 1}": i % 5 + 1 for i in range(8)} | {"item_9": 1}
    shot(console, screenshots, "03b_session_after_drives")

    # -- drive 5: a nausea answer of 4 halts the session and raises an alert on the console;
    # the experimenter confirms the stop
    with experimenter(lab, console) as client:
        quick_drive(client, session_id, view["trials"][4], answer=("nasa_tlx",))
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "nausea", timeout=15000)
    tablet.locator('.choice[data-value="4"]').click()
    tablet.click("#submit")
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "wait")
    alert = console.locator('#alerts .alert.critical[data-kind="stop_rule"]')
    expect(alert).to_contain_text("nausea", timeout=10000)
    expect(console.locator("#stop-rule-card")).to_be_visible(timeout=10000)
    expect(console.locator("#stop-rule-detail")).to_contain_text("nausea level = 4")
    expect(console.locator("#btn-start")).to_be_disabled()
    console.click("#btn-confirm-stop")
    expect(console.locator("#session-state")).to_contain_text("stopped", timeout=10000)
    # the alert asked for the confirmation: answered, it leaves the console by itself
    expect(alert).to_have_count(0, timeout=10000)
    expect(tablet.locator("#screen")).to_have_attribute("data-screen", "end", timeout=10000)
    expect(console.locator("#resume-card")).to_be_visible()
    shot(console, screenshots, "07_session_nausea_stop")
    shot(tablet, screenshots, "16_tablet_end")

    # -- rig health page
    console.goto(f"{lab.url}/console/rig")
    expect(console.locator('[data-node="controller"] .badge')).to_have_text("online")
    shot(console, screenshots, "05_rig")

    # -- statistics and exports
    console.goto(f"{lab.url}/console/studies/{study_id}/statistics")
    expect(console.locator("#stats-meta")).to_contain_text("5 recorded drives")
    expect(console.locator("#q-scores")).to_contain_text("NASA-TLX raw")
    expect(console.locator('img[data-figure="figure3"]')).to_be_visible()
    with console.expect_download() as info:
        console.click("text=Questionnaire answers (CSV)")
    answers_csv = info.value.path().read_text()
    assert "nasa_tlx,frustration,100" in answers_csv
    with console.expect_download() as info:
        console.click("text=Trials (CSV)")
    assert "P01" in info.value.path().read_text()
    with console.expect_download() as info:
        console.click("text=Wide table for SPSS (.sav)")
    _, sav_meta = pyreadstat.read_sav(str(info.value.path()))
    assert sav_meta.column_names_to_labels["participant"] == "Participant code (pseudonymous)"
    console.check("#f-paper")
    console.fill("#f-start", "0")
    console.fill("#f-end", "4")
    console.click("#filters button[type=submit]")
    expect(console.locator("#table-paper")).to_contain_text("Oudshoorn et al. (2018)")
    expect(console.locator("#table-paper")).to_contain_text("0.282 (0.079)")
    with console.expect_download() as info:
        console.click("text=Table 1 (CSV)")
    table = info.value.path().read_text()
    assert "Oudshoorn et al. (2018)" in table and "Mean abs. lateral position [m]" in table
    with console.expect_download(timeout=60000) as info:
        console.click("#dl-bundle")
    with zipfile.ZipFile(info.value.path()) as bundle:
        names = bundle.namelist()
    assert any(name.endswith(".csv") for name in names), names
    expect(console.locator("#download-error")).to_have_text("")
    expect(console.locator("#export-stage")).to_contain_text("Built")
    # the same data again: the bundle built is reused, not rebuilt
    with console.expect_download(timeout=30000) as info:
        console.click("#dl-bundle")
    expect(console.locator("#export-stage")).to_contain_text("Built earlier for the same data")
    # every figure also as PDF and PNG, from the page
    figure_pdf = console.locator('#figures a[data-format="pdf"]').first
    pdf = console.request.get(f"{lab.url}{figure_pdf.get_attribute('href')}")
    assert pdf.ok and pdf.headers["content-type"] == "application/pdf"
    shot(console, screenshots, "06_statistics")

    # -- the tablet learns nothing about conditions, and a tablet token opens no console API
    assert not re.search(r"\b(MAN|REF|TLC)\b", tablet.locator("body").inner_text())
    token = tablet.evaluate("localStorage.getItem('steerlab.tablet.token')")
    denied = httpx.get(
        f"{lab.url}/api/sessions/{session_id}", headers={"Authorization": f"Bearer {token}"}
    )
    assert denied.status_code == 403

    # -- the emergency stop: one click, a critical alert on the console, reset afterwards
    console.goto(f"{lab.url}/console/sessions/{session_id}")
    console.click("#btn-estop")
    estop = console.locator('#alerts .alert.critical[data-kind="estop"]').first
    expect(estop).to_contain_text("Emergency stop")
    shot(console, screenshots, "07b_session_estop", full_page=False)
    console.click("#btn-reset")
    with experimenter(lab, console) as client:

        def audited():
            actions = {e["action"] for e in client.get("/api/audit").json()}
            return {"rig.estop", "rig.reset"} <= actions

        wait_for(audited, timeout=10.0, what="the e-stop and reset in the audit log")
    # an event stays on the console until someone acknowledges it (the lab is shared with
    # other tests, whose e-stops may be on the console too: follow this one by its id)
    # (the stored event has an id; the live e-stop state shown beside it has none)
    stored = console.locator('#alerts .alert[data-kind="estop"][data-alert-id]').first
    expect(stored).to_be_visible(timeout=10000)
    ours = stored.get_attribute("data-alert-id")
    console.locator(f'#alerts .alert[data-alert-id="{ours}"] button').click()
    expect(console.locator(f'#alerts .alert[data-alert-id="{ours}"]')).to_have_count(0)

    # -- a rig node goes away: the console says so at once, on every page
    console.goto(f"{lab.url}/console/studies/{study_id}/statistics")
    lab.nodes["controller"].terminate()
    lab.nodes["controller"].wait(timeout=10)
    offline = console.locator('#alerts .alert[data-kind="rig_offline"]')
    expect(offline).to_contain_text("controller node offline", timeout=10000)
    shot(console, screenshots, "06b_statistics_rig_offline", full_page=False)
    # back again: the alert goes by itself, and the shared lab is whole for the next tests
    lab.restart("controller")
    expect(offline).to_have_count(0, timeout=60000)

    # -- no script error and no blocked resource on any page along the way
    assert page_errors == []
    assert console.evaluate("window.__cspViolations") == []
    assert tablet.evaluate("window.__cspViolations") == []

    tablet_context.close()
    console_context.close()


def test_session_page_embeds_the_3d_view(lab, browser):
    from playwright.sync_api import expect

    context, page, csrf_token = console_page(browser, lab)
    csrf = {"X-CSRF-Token": csrf_token}
    study = page.request.post(
        f"{lab.url}/api/studies", data={"name": "Viewer study"}, headers=csrf
    ).json()
    participant = page.request.post(
        f"{lab.url}/api/studies/{study['id']}/participants", data={"code": "V01"}, headers=csrf
    ).json()
    page.goto(f"{lab.url}/console/sessions/{participant['session_id']}")
    frame = page.locator("#viewer-frame")
    expect(frame).to_have_attribute("src", lab.viewer_url)
    expect(page.locator("#viewer-link")).to_have_attribute("href", lab.viewer_url)
    canvas = page.frame_locator("#viewer-frame").locator("canvas").first
    expect(canvas).to_be_visible()
    assert httpx.get(lab.viewer_origin, timeout=10).status_code == 401  # no token, no view
    # Paused, the frame draws nothing (a blank page), also after a reload; shown again, the view.
    page.locator("#viewer-pause").click()
    expect(frame).to_have_attribute("src", "about:blank")
    expect(frame).to_be_hidden()
    expect(page.locator("#viewer-paused")).to_be_visible()
    page.reload()
    expect(frame).to_have_attribute("src", "about:blank")
    page.locator("#viewer-pause").click()
    expect(frame).to_have_attribute("src", lab.viewer_url)
    expect(canvas).to_be_visible()
    # no screenshot here: capturing software-rendered WebGL takes ~10 s on this machine
    context.close()
