"""previewctl tune in a real browser: headless Chromium (the system's) driven by selenium.

One server and one browser for the module. The test drags the Q slider with the
mouse, sees the metrics table change, pins the first design, exports, and runs
``previewctl simulate`` on the exported file: the CLI prints the page's table to
the last digit. Skipped, with the reason, only where no browser is installed
(``apt-get install chromium chromium-driver``; ``.ci/run`` installs them).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from previewctl.cli import cli
from previewctl.tune import Session, default_document, start
from previewctl.tune.browser import chromium, missing

pytestmark = [pytest.mark.skipif(missing() is not None, reason=f"no browser to drive: {missing()}"),
              pytest.mark.xdist_group("browser")]  # one worker, one browser for the module

TIMEOUT = 30  # s: each wait for the page


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> Any:
    srv, thread = start(Session(default_document()))
    driver = chromium(tmp_path_factory.mktemp("chromium-profile"))
    driver.set_page_load_timeout(TIMEOUT)
    try:
        driver.get(srv.url)
        yield driver
    finally:
        driver.quit()
        srv.shutdown()
        srv.server_close()
        thread.join(5)


def wait(driver: Any, condition: Any) -> Any:
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, TIMEOUT, poll_frequency=0.05).until(condition)


def settled(driver: Any, after: int) -> dict[str, Any]:
    """The page's counters once a settled run after run number ``after`` is drawn and nothing is queued."""
    def done(d: Any) -> Any:
        s = d.execute_script("return window.tuneStats")
        return s if s["runs"] > after and s["settled"] and not d.execute_script("return busy") else False
    return wait(driver, done)


def summary(driver: Any) -> list[str]:
    return driver.execute_script("return document.getElementById('summary').textContent").split("\n")


def test_drag_a_slider_pin_export_and_reproduce(page: Any, tmp_path: Path) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    first = settled(page, 0)
    assert first["error"] is None
    before = summary(page)
    assert before[1].split()[:2] == ["theta_L", "3.347"]  # the servo at 1.1 x minimal gamma
    wait(page, lambda d: "minimal gamma =" in d.find_element(By.ID, "minimal-gamma").text)

    page.find_element(By.ID, "pin").click()
    pinned = page.execute_script("return document.getElementById('pinned-summary').textContent")
    assert pinned.split("\n") == before

    slider = page.find_element(By.ID, "ctl-Q-0")
    ActionChains(page).click_and_hold(slider).move_by_offset(40, 0).release().perform()
    after = settled(page, first["runs"])
    assert after["error"] is None
    moved = summary(page)
    assert moved != before
    # the pinned design stays beside it
    assert page.execute_script("return document.getElementById('pinned-summary').textContent").split("\n") == before
    q = float(page.find_element(By.ID, "ctl-Q-0-value").get_attribute("value"))
    assert q > 20  # dragged to the right: a larger tracking weight

    page.find_element(By.ID, "export").click()
    text = wait(page, lambda d: d.find_element(By.ID, "export-toml").get_attribute("value"))
    assert tomllib.loads(text)["design"]["Q"] == q
    (tmp_path / "tuned.toml").write_text(text, encoding="utf-8")
    res = CliRunner().invoke(cli, ["simulate", str(tmp_path / "tuned.toml"), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    printed = res.output.splitlines()
    k = next(i for i, line in enumerate(printed) if "overshoot [%]" in line)
    assert printed[k:k + len(moved)] == moved


def test_bad_input_shows_the_library_message(page: Any) -> None:
    from selenium.webdriver.common.by import By

    runs = settled(page, 0)["runs"]  # the first run drawn (this test may be the module's first)
    box = page.find_element(By.ID, "ctl-R-0-value")
    page.execute_script("arguments[0].value = '-1'; arguments[0].dispatchEvent(new Event('change'))", box)
    wait(page, lambda d: d.execute_script("return window.tuneStats.runs") > runs
         and d.execute_script("return window.tuneStats.error"))
    shown = page.find_element(By.ID, "error").text
    assert shown == "design.R must be positive definite (smallest eigenvalue -1)"
    # and the page goes on: a good value again
    runs = page.execute_script("return window.tuneStats.runs")
    page.execute_script("arguments[0].value = '1'; arguments[0].dispatchEvent(new Event('change'))", box)
    wait(page, lambda d: d.execute_script("return window.tuneStats.runs") > runs
         and not d.execute_script("return window.tuneStats.error"))
    assert not page.find_element(By.ID, "error").is_displayed()
    assert "Traceback" not in page.page_source


def test_the_estimator_panel_reads_the_outputs_and_reproduces(page: Any, tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    runs = settled(page, 0)["runs"]
    before = summary(page)
    # switch output feedback on: the panel writes an [estimator] table (V the noise's variance, W on the
    # inputs) and noise on the measured outputs; the design is then read through the filter
    page.find_element(By.ID, "ctl-est-on").click()
    after = settled(page, runs)
    assert after["error"] is None
    assert page.find_element(By.ID, "describe").text.startswith("output feedback")
    assert summary(page) != before
    # the controls of the table's schema are there, and a choice among them reruns
    for name in ("V", "W", "form", "disturbance", "integrate"):
        assert page.find_elements(By.ID, f"ctl-est-{name}"), name
    runs = after["runs"]
    Select(page.find_element(By.ID, "ctl-est-integrate")).select_by_value("estimate")
    after = settled(page, runs)
    assert after["error"] is None
    shown = summary(page)

    page.find_element(By.ID, "export").click()
    wait(page, lambda d: 'integrate = "estimate"' in d.find_element(By.ID, "export-toml").get_attribute("value"))
    text = page.find_element(By.ID, "export-toml").get_attribute("value")
    table = tomllib.loads(text)
    assert table["estimator"]["integrate"] == "estimate" and table["noise"]["std"] == 0.01
    (tmp_path / "tuned.toml").write_text(text, encoding="utf-8")
    res = CliRunner().invoke(cli, ["simulate", str(tmp_path / "tuned.toml"), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    printed = res.output.splitlines()
    k = next(i for i, line in enumerate(printed) if "overshoot [%]" in line)
    assert printed[k:k + len(shown)] == shown

    # and off again: the state-feedback design, the same table as before the panel was used
    runs = after["runs"]
    page.find_element(By.ID, "ctl-est-on").click()
    settled(page, runs)
    assert not page.find_elements(By.ID, "ctl-est-V")
    assert not page.find_element(By.ID, "describe").text.startswith("output feedback")
