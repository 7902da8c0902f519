"""Benchmark of ``scmarl serve`` (``scmarl/web``): the field page, the advice API, posting readings.

The Lethbridge field (the built-in 2022 weather, the ``triggered`` rule) is served by uvicorn on
127.0.0.1 and a free port, in a thread of this process, with "today" fixed to ``--day``. Before
the server starts, the ``--history-days`` days before today are advised into the store (as
``scmarl advise`` run every morning would have), so the page has a season to show. Then, over
real HTTP (httpx):

* **page, first**: the first ``GET /`` and ``GET /figure.png`` (what a browser loads): today's
  advice is computed (the EKF resumes from yesterday's stored state) and stored, the chart is
  drawn;
* **page, warm**: the same again, median of ``--repeats`` (the same inputs: the advice is
  recomputed from the stored state of today, the chart comes from the server's cache);
* **GET /api/advice**: median of ``--repeats``;
* **POST /api/readings**: one new reading of today per post, median of ``--repeats``; and
  **GET /api/advice after a post** (today's inputs changed: the EKF runs again from the last
  stored morning whose inputs still match, and a new version is stored).

With ``--screenshot PATH`` it then drives headless Chromium (Selenium, the system's
``chromium`` and ``chromedriver``): opens the page, posts a reading with the form, waits for
the chart and saves a screenshot of the whole page to PATH (``docs/img/serve_page.png`` is made
so).

Everything is written in a new folder under ``--dir`` (default: the current directory), removed
at the end (``--keep`` keeps it). About 15-30 s on 2 cores.

Usage::

    python benchmarks/serve_page.py
    python benchmarks/serve_page.py --screenshot docs/img/serve_page.png
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import socket
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
from datetime import date, timedelta
from pathlib import Path

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


@contextmanager
def serving(app):
    """uvicorn on 127.0.0.1 and a free port, in a thread; yields the base URL."""
    import uvicorn

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    config = uvicorn.Config(app, log_level="warning", lifespan="off", server_header=False)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 30
        while not server.started:
            if not thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(timeout=15)
        sock.close()


def timed(fn: Callable[[], object]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def ok(response, status: int = 200):
    if response.status_code != status:
        raise RuntimeError(f"{response.request.url}: {response.status_code} {response.text[:300]}")
    return response


def screenshot(url: str, folder: Path, path: Path, day: date) -> tuple[int, int]:
    """Post a reading with the page's form in headless Chromium and save the whole page."""
    from selenium import webdriver
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select, WebDriverWait

    temp = folder / "ct"  # short: Chromium puts a Unix socket in its temporary folder
    temp.mkdir()
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-dev-shm-usage",
        "--disable-gpu",
        "--no-first-run",
        "--disable-extensions",
        "--disable-background-networking",
        "--disable-component-update",
        "--hide-scrollbars",
        "--window-size=1200,1000",
        f"--user-data-dir={folder / 'profile'}",
        f"--crash-dumps-dir={folder / 'crash'}",
    ):
        options.add_argument(arg)
    env = {**os.environ, "TMPDIR": str(temp), "HOME": str(folder), "SE_OFFLINE": "true"}
    service = webdriver.ChromeService(
        executable_path=CHROMEDRIVER, log_output=str(folder / "chromedriver.log"), env=env
    )
    driver = webdriver.Chrome(options=options, service=service)
    try:
        wait = WebDriverWait(driver, 60)
        driver.get(url + "/")
        Select(driver.find_element(By.ID, "zone")).select_by_visible_text("MZ2")
        driver.find_element(By.ID, "theta").send_keys("0.214")
        driver.execute_script("arguments[0].value = '06:45'", driver.find_element(By.ID, "time"))
        driver.find_element(By.ID, "submit").click()
        wait.until(lambda d: "stored=" in d.current_url)
        wait.until(
            lambda d: d.execute_script(
                "const i = document.getElementById('figure'); return i.complete && i.naturalWidth"
            )
        )
        height = int(driver.execute_script("return document.documentElement.scrollHeight"))
        # The window's size counts what is not the page (the viewport is smaller by that).
        extra = int(driver.execute_script("return window.outerHeight - window.innerHeight"))
        driver.set_window_size(1200, min(height + extra, 4000))
        time.sleep(0.2)
        path.parent.mkdir(parents=True, exist_ok=True)
        driver.save_screenshot(str(path))
        return 1200, height
    finally:
        driver.quit()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dir", default=".", help="where the benchmark's folder is created")
    p.add_argument("--day", type=date.fromisoformat, default=date(2022, 7, 12), help="today")
    p.add_argument("--history-days", type=int, default=28, help="days advised before today")
    p.add_argument("--repeats", type=int, default=5, help="timed calls per measurement")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--screenshot", type=Path, default=None, help="save a screenshot here")
    p.add_argument("--keep", action="store_true", help="keep the benchmark's folder")
    args = p.parse_args(argv)

    import httpx
    import torch

    from scmarl.cli import build_parser
    from scmarl.field import Field
    from scmarl.web.app import LOOPBACK_HOSTS
    from scmarl.web.cli import build_app

    torch.set_num_threads(args.threads)
    folder = Path(tempfile.mkdtemp(prefix="serve-page-", dir=args.dir)).resolve()
    try:
        Field.lethbridge().to_csv(folder / "lethbridge.csv")
        serve = build_parser().parse_args(
            ["serve", "--field-csv", str(folder / "lethbridge.csv")]
            + ["--store", str(folder / "advice.sqlite"), "--day", args.day.isoformat()]
        )
        t0 = time.perf_counter()
        app = build_app(serve, today=args.day, allowed_hosts=LOOPBACK_HOSTS)
        t_setup = time.perf_counter() - t0
        service = app.state.service
        t0 = time.perf_counter()
        for k in range(args.history_days, 0, -1):
            service.advise(args.day - timedelta(days=k))
        t_history = time.perf_counter() - t0
        rows = []
        with serving(app) as url, httpx.Client(base_url=url, timeout=120) as client:

            def page() -> None:
                ok(client.get("/"))
                ok(client.get("/figure.png"))

            first_html = timed(lambda: ok(client.get("/")))
            first_fig = timed(lambda: ok(client.get("/figure.png")))
            warm = [timed(page) for _ in range(args.repeats)]
            warm_html = [timed(lambda: ok(client.get("/"))) for _ in range(args.repeats)]
            advice = [timed(lambda: ok(client.get("/api/advice"))) for _ in range(args.repeats)]
            posts, after = [], []
            for i in range(args.repeats):
                body = {
                    "readings": [
                        {"day": args.day.isoformat(), "zone": "MZ1", "theta": 0.21 + 0.002 * i}
                    ]
                }
                posts.append(timed(lambda b=body: ok(client.post("/api/readings", json=b), 201)))
                after.append(timed(lambda: ok(client.get("/api/advice"))))
            version = client.get("/api/advice").json()["version"]
            rows = [
                ("page, first (HTML + figure)", first_html + first_fig),
                ("  of which HTML / figure", None, f"{first_html:.3f} / {first_fig:.3f}"),
                ("page, warm (HTML + figure), median", statistics.median(warm)),
                ("page, warm (HTML only), median", statistics.median(warm_html)),
                ("GET /api/advice, median", statistics.median(advice)),
                ("POST /api/readings (1 reading), median", statistics.median(posts)),
                ("GET /api/advice after a post, median", statistics.median(after)),
            ]
            shot = None
            if args.screenshot is not None:
                shot = screenshot(url, folder, args.screenshot.resolve(), args.day)
        print(
            f"scmarl serve benchmark: Lethbridge field, today {args.day}, {args.history_days} "
            f"days advised before; torch threads {args.threads}; {platform.machine()}, "
            f"{os.cpu_count()} CPUs, Python {platform.python_version()}"
        )
        print(f"app setup (field, scheduler, store; imports excluded): {t_setup:.3f} s")
        print(f"history: {args.history_days} days advised in {t_history:.2f} s")
        for row in rows:
            name, value = row[0], row[1]
            shown = row[2] if value is None else f"{value:.3f}"
            print(f"{name:<42} {shown} s")
        print(f"today's advice after {args.repeats} posts: version {version}")
        if shot is not None:
            print(f"screenshot: {args.screenshot} ({shot[0]}x{shot[1]} CSS px)")
    finally:
        if args.keep:
            print(f"kept: {folder}")
        else:
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
