"""The web console in a real browser: Debian's chromium, headless, driven by Selenium through
Debian's chromedriver, against the real `facear run --web 0.0.0.0:PORT` on the synthetic face
video. The browser opens the token address (the cookie path a phone takes), sees the weight
bars move, clicks Calibrate, watches the progress reach completion and the ranges appear, and
takes a screenshot (written to $FACEAR_E2E_OUT/web-console.png when set)."""

import os
import threading
import time
from pathlib import Path

import pytest
from helpers import GUARD_S, JAW_YAW_CHANNELS, WebService, require, wait_until
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

from device.web.browser import headless_chromium, unavailable_reason
from hw_sim.serial_sim import ServoControllerSim, VirtualSerialPort


@pytest.fixture(autouse=True, scope="module")
def browser_installed() -> None:
    """A failure per test in CI (not a collection error that stops the whole run)."""
    require(not unavailable_reason(), f"no browser: {unavailable_reason()}")


def bar_values(driver, container: str) -> dict[str, float]:
    script = (
        f"return Array.from(document.querySelectorAll('#{container} .bar'))"
        ".map(b => [b.dataset.name, b.dataset.value]);"
    )
    return {n: float(v) for n, v in driver.execute_script(script) if v not in (None, "null")}


def test_browser_sees_weights_calibrates_and_screenshots(tmp_path, calib_test_video):
    port = VirtualSerialPort(tmp_path, "ttyFACEAR0")  # a pty pair with the servo board sim
    sim = ServoControllerSim(port, "facear").start()
    engine = BlockingOSCUDPServer(("127.0.0.1", 0), Dispatcher())  # a real OSC peer
    threading.Thread(target=engine.serve_forever, daemon=True).start()
    osc_port = engine.server_address[1]
    outputs = (
        f'[serial]\nport = "{port.path}"\n'
        + JAW_YAW_CHANNELS
        + f'[osc]\nhost = "127.0.0.1"\nport = {osc_port}\nprotocol = "plain"\n'
    )
    svc = WebService(tmp_path, calib_test_video, host="0.0.0.0", config=outputs)
    driver = headless_chromium()
    try:
        driver.set_page_load_timeout(GUARD_S)
        driver.get(svc.url(f"/?token={svc.token}"))  # -> cookie, redirect to /
        assert driver.current_url == svc.url("/")
        assert wait_until(lambda: len(bar_values(driver, "weights")) >= 20), svc.log()
        assert driver.find_element("id", "token-box").get_attribute("hidden") is not None

        history = []
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            history.append(bar_values(driver, "weights"))
            time.sleep(0.1)
        moved = {
            n: max(h.get(n, 0) for h in history) - min(h.get(n, 0) for h in history)
            for n in history[-1]
        }
        assert max(moved.values()) > 0.05, f"weight bars must move: {moved}"
        assert set(bar_values(driver, "angles")) == {"pitch", "yaw", "roll"}
        outputs_text = driver.find_element("id", "outputs").text
        assert "serial" in outputs_text and "connected" in outputs_text, outputs_text
        assert f"127.0.0.1:{osc_port}" in outputs_text, outputs_text

        calibrate = driver.find_element("id", "calibrate")
        calibrate.click()
        progress: list[str] = []

        def calibrated() -> bool:
            progress.append(driver.find_element("id", "cal-count").text)
            state = driver.find_element("id", "cal-state").text
            return state == "calibrated" and "take" in progress[-1]

        assert wait_until(calibrated, GUARD_S, 0.1), (progress[-5:], svc.log()[-2000:])
        counts = [p for p in progress if "samples" in p]
        assert counts, "progress (collected / needed) was shown during the take"
        assert counts[-1].split(" / ")[1].startswith("60"), counts[-1]
        assert wait_until(lambda: len(driver.find_elements("css selector", "#cal-table tr")) >= 7)
        assert calibrate.is_enabled()
        driver.find_element("css selector", "#cal-result summary").click()
        assert wait_until(
            lambda: (
                driver.execute_script("return document.getElementById('camera').naturalWidth") > 0
            )
        )
        time.sleep(1.0)  # the streams' next frames
        out = Path(os.environ.get("FACEAR_E2E_OUT") or tmp_path)
        out.mkdir(parents=True, exist_ok=True)
        shot = out / "web-console.png"
        assert driver.save_screenshot(str(shot)) and shot.stat().st_size > 20000
        print(f"screenshot: {shot} (calibration progress seen: {counts[0]} .. {counts[-1]})")

        driver.set_window_size(390, 844)  # a phone: one column, nothing wider than the screen
        time.sleep(0.5)
        width = driver.execute_script(
            "return [document.documentElement.scrollWidth, window.innerWidth]"
        )
        assert width[0] <= width[1], f"page {width[0]} px wide on a {width[1]} px screen"
        phone = out / "web-console-phone.png"
        assert driver.save_screenshot(str(phone))
        print(f"phone screenshot: {phone}")
    finally:
        driver.quit()
        assert svc.stop() == 0, svc.log()
        sim.stop()
        engine.shutdown()
        engine.server_close()
        port.close()
