"""``scmarl serve`` in a real browser: uvicorn on 127.0.0.1 in a thread, headless Chromium driven
by Selenium; the field page loads, the form posts a reading, the recommendation and the chart
show, and a screenshot is taken. Skipped only where Chromium or its driver is not installed
(CI installs Debian's ``chromium`` and ``chromium-driver``)."""

from __future__ import annotations

import fnmatch
import os
import shutil
import socket
import struct
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import date
from pathlib import Path

import pytest

from scmarl.cli import build_parser
from scmarl.field import Field

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
#: The server's today (the built-in 2022 weather covers it).
TODAY = date(2022, 6, 20)
#: What Chromium and its driver would leave in a temporary folder.
BROWSER_TEMP_NAMES = ("*chrom*", "*Chrom*", "scoped_dir*", "*crashpad*", "*Crashpad*")

pytestmark = pytest.mark.skipif(
    not (os.access(CHROMIUM, os.X_OK) and os.access(CHROMEDRIVER, os.X_OK)),
    reason=f"needs Chromium and chromedriver ({CHROMIUM}, {CHROMEDRIVER}): "
    "apt-get install chromium chromium-driver",
)


@contextmanager
def serving(app) -> Iterator[str]:
    """Run ``app`` with uvicorn on 127.0.0.1 and a free port in a thread; its base URL."""
    import uvicorn

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))  # bound here and handed over: no race for the port
    port = sock.getsockname()[1]
    config = uvicorn.Config(app, log_level="warning", lifespan="off", server_header=False)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 30
        while not server.started:
            assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
            time.sleep(0.02)
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=15)
        sock.close()
        assert not thread.is_alive(), "uvicorn did not stop"


#: The longest path of a Unix socket (``sun_path`` holds 108 bytes with its NUL).
UNIX_SOCKET_PATH_MAX = 107
#: What Chromium adds to its temporary folder for its singleton socket.
SINGLETON_SOCKET = "/org.chromium.Chromium.XXXXXX/SingletonSocket"


@contextmanager
def chromium(folder: Path, temp: Path, width: int = 1200, height: int = 1000):
    """Headless Chromium under Selenium, writing into ``folder`` (its profile, cache, crash
    dumps, the driver's log) and ``temp`` (its temporary folder: a short path, as Chromium
    puts a Unix socket there)."""
    from selenium import webdriver

    assert len(str(temp)) + len(SINGLETON_SOCKET) <= UNIX_SOCKET_PATH_MAX, (
        f"Chromium's socket would not fit under {temp}: give pytest a shorter --basetemp"
    )
    folder.mkdir(parents=True, exist_ok=True)
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-dev-shm-usage",
        "--disable-gpu",
        "--no-first-run",
        "--no-default-browser-check",
        "--disable-extensions",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        f"--window-size={width},{height}",
        f"--user-data-dir={folder / 'profile'}",
        f"--disk-cache-dir={folder / 'cache'}",
        f"--crash-dumps-dir={folder / 'crash'}",
    ):
        options.add_argument(arg)
    env = {**os.environ, "TMPDIR": str(temp), "HOME": str(folder), "SE_OFFLINE": "true"}
    service = webdriver.ChromeService(
        executable_path=CHROMEDRIVER, log_output=str(folder / "chromedriver.log"), env=env
    )
    driver = webdriver.Chrome(options=options, service=service)
    try:
        driver.set_page_load_timeout(60)
        yield driver
    finally:
        driver.quit()


def _browser_temp_entries() -> set[str]:
    real = Path("/tmp")
    if not real.is_dir():
        return set()
    return {n for n in os.listdir(real) if any(fnmatch.fnmatch(n, p) for p in BROWSER_TEMP_NAMES)}


def test_the_page_in_a_browser(tmp_path, tmp_path_factory, monkeypatch):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select, WebDriverWait

    from scmarl.web.app import LOOPBACK_HOSTS
    from scmarl.web.cli import build_app

    monkeypatch.setenv("SE_OFFLINE", "true")  # Selenium Manager must not download anything
    # tmp_path is too long a path for Chromium's socket: a short folder of pytest's basetemp.
    temp = tmp_path_factory.mktemp("ct")
    monkeypatch.setenv("TMPDIR", str(temp))
    temp_before = _browser_temp_entries()
    Field.lethbridge().to_csv(tmp_path / "field.csv")
    args = build_parser().parse_args(
        ["serve", "--field-csv", str(tmp_path / "field.csv"), "--store", str(tmp_path / "s.db")]
        + ["--day", TODAY.isoformat()]
    )
    app = build_app(args, today=args.day, allowed_hosts=LOOPBACK_HOSTS)
    shot = tmp_path / "page.png"
    with serving(app) as url, chromium(tmp_path / "browser", temp) as driver:
        wait = WebDriverWait(driver, 60)
        driver.get(url + "/")
        assert driver.title.startswith("field")
        zones = [e.text for e in driver.find_elements(By.CSS_SELECTOR, "#zone-table tbody th")]
        assert zones == ["MZ1", "MZ2", "MZ3"]
        # A refused reading (past the browser's own checks): the message shows on the page.
        driver.execute_script("document.getElementById('reading-form').noValidate = true")
        driver.find_element(By.ID, "theta").send_keys("1.5")
        driver.find_element(By.ID, "submit").click()
        wait.until(lambda d: d.find_elements(By.ID, "form-error"))
        error = driver.find_element(By.ID, "form-error").text
        assert error.startswith("Not stored: theta:") and "[0, 1]" in error, error
        assert driver.find_element(By.ID, "theta").get_attribute("value") == "1.5"
        driver.find_element(By.ID, "theta").clear()
        # Post a reading with the form (the day is today's by default).
        assert driver.find_element(By.ID, "day").get_attribute("value") == TODAY.isoformat()
        Select(driver.find_element(By.ID, "zone")).select_by_visible_text("MZ2")
        driver.find_element(By.ID, "theta").send_keys("0.19")
        driver.execute_script("arguments[0].value = '06:30'", driver.find_element(By.ID, "time"))
        driver.find_element(By.ID, "submit").click()
        wait.until(lambda d: "stored=1" in d.current_url or d.find_elements(By.ID, "form-error"))
        assert "stored=1" in driver.current_url, driver.find_element(By.TAG_NAME, "body").text
        assert "Stored 1 reading" in driver.find_element(By.ID, "notice").text
        row = driver.find_element(By.CSS_SELECTOR, "#readings-table tbody tr").text
        assert "2022-06-20" in row and "06:30" in row and "MZ2" in row and "0.190" in row
        decision = driver.find_element(By.ID, "decision").text
        assert decision.startswith(("Irrigate today", "No irrigation today")), decision
        assert driver.find_elements(By.CSS_SELECTOR, "#reasons li")
        # The chart: loaded, drawn by the server.
        wait.until(
            lambda d: d.execute_script(
                "const i = document.getElementById('figure'); return i.complete && i.naturalWidth"
            )
        )
        assert driver.execute_script("return document.getElementById('figure').naturalWidth") > 0
        # The whole page in one screenshot.
        full = int(driver.execute_script("return document.documentElement.scrollHeight"))
        extra = int(driver.execute_script("return window.outerHeight - window.innerHeight"))
        driver.set_window_size(1200, min(full + extra, 4000))
        assert driver.save_screenshot(str(shot))
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    assert width >= 800 and height >= 800 and len(data) > 50_000, (width, height, len(data))
    # Chromium and its driver wrote into tmp_path, not the system temporary folder.
    assert _browser_temp_entries() <= temp_before
