"""The built site in a real browser: headless Debian Chromium driven through chromedriver's WebDriver HTTP API.

Checks, on the index and on a track page opened from ``file://``: no script errors (window errors and the
browser's SEVERE console log), every entry listed, and that clicking a column header reorders the rows.
Skipped, with the reason, only when chromium/chromedriver are absent and ``CI`` is not set (``.ci/run``
installs them: ``apt-get install -y chromium chromium-driver``).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
import urllib.request
from pathlib import Path

import pytest

from robust_rl.leaderboard import build_site, write_entry
from tests.test_leaderboard import make_entry

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
TRACK = "Hopper-v5__action-l2l2-h5"

if not (CHROMIUM and DRIVER) and not os.environ.get("CI"):
    pytest.skip("needs Debian's chromium and chromium-driver (apt-get install -y chromium chromium-driver); "
                "CI installs them", allow_module_level=True)


class Driver:
    def __init__(self, profile: Path):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.proc = subprocess.Popen([DRIVER, f"--port={self.port}"], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 20
        while True:
            try:
                self._call("GET", "/status")
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        args = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-dev-shm-usage",
                f"--user-data-dir={profile}"]
        caps = {"browserName": "chrome", "goog:chromeOptions": {"binary": CHROMIUM, "args": args},
                "goog:loggingPrefs": {"browser": "ALL"}}
        self.sid = self._call("POST", "/session", {"capabilities": {"alwaysMatch": caps}})["sessionId"]

    def _call(self, method: str, path: str, body: dict | None = None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(f"http://127.0.0.1:{self.port}{path}", data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=60) as r:
            return json.loads(r.read())["value"]

    def cmd(self, method: str, path: str, body: dict | None = None):
        return self._call(method, f"/session/{self.sid}{path}", body)

    def js(self, script: str):
        return self.cmd("POST", "/execute/sync", {"script": script, "args": []})

    def load(self, url: str, timeout: float = 30.0) -> str:
        """Navigate to ``url`` and wait until its document has finished loading (on a loaded machine the
        navigation can return first); returns the final ``document.readyState``."""
        self.cmd("POST", "/url", {"url": url})
        deadline = time.monotonic() + timeout
        state = self.js("return document.readyState;")
        while state != "complete" and time.monotonic() < deadline:
            time.sleep(0.1)
            state = self.js("return document.readyState;")
        return state

    def rows(self, table: str = "table.board") -> list[str]:
        return self.js(f"return Array.from(document.querySelector({table!r}).tBodies[0].rows)"
                       ".map(r => r.getAttribute('data-entry'));")

    def click_header(self, text: str, table: str = "table.board") -> None:
        xpath = f"(//table[contains(@class,'board')])[1]/thead//th[normalize-space(.)={text!r}]"
        el = self.cmd("POST", "/element", {"using": "xpath", "value": xpath})
        self.cmd("POST", f"/element/{next(iter(el.values()))}/click", {})

    def severe_logs(self) -> list[str]:
        logs = self.cmd("POST", "/se/log", {"type": "browser"})
        return [entry["message"] for entry in logs if entry["level"] == "SEVERE"]

    def close(self) -> None:
        try:
            self.cmd("DELETE", "")
        finally:
            self.proc.terminate()
            self.proc.wait(10)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("board")
    names = {"alpha-vanilla": (1000.0, 350.0, "ppo"), "bravo-hardened": (900.0, 100.0, "sac"),
             "charlie": (1100.0, 250.0, "td3")}
    for name, (level, drop, algo) in names.items():
        write_entry(make_entry(name, level=level, drop=drop, algo=algo), tmp / "root")
    write_entry(make_entry("delta-smoke", quick=True), tmp / "root")
    build_site(tmp / "root", tmp / "site")
    return tmp


def test_site_in_headless_chromium(site: Path) -> None:
    if not (CHROMIUM and DRIVER):
        pytest.fail("CI is set but chromium/chromedriver are missing: .ci/run must install them")
    driver = Driver(site / "profile")
    try:
        expected = {f"{TRACK}/{n}" for n in ("alpha-vanilla", "bravo-hardened", "charlie")}
        for page in ("index.html", f"tracks/{TRACK}.html"):
            driver.cmd("POST", "/url", {"url": (site / "site" / page).as_uri()})
            assert driver.js("return window.__errors;") == []
            order = driver.rows()
            assert set(order) == expected and len(order) == 3
            # board order: ranked by robust AUC (hardened drops least); the quick entry in a table of its own below
            assert order == [f"{TRACK}/{n}" for n in ("bravo-hardened", "charlie", "alpha-vanilla")]
            assert driver.rows("table.quick-board") == [f"{TRACK}/delta-smoke"]
            driver.click_header("agent")
            assert driver.rows() == sorted(expected)
            driver.click_header("agent")
            assert driver.rows() == sorted(expected, reverse=True)
            driver.click_header("clean")  # ascending clean return: 900 (bravo) < 1000 (alpha) < 1100 (charlie)
            assert driver.rows()[0] == f"{TRACK}/bravo-hardened" and driver.rows()[-1] == f"{TRACK}/charlie"
            driver.click_header("rank")  # ascending rank
            assert driver.rows() == order
            assert driver.rows("table.quick-board") == [f"{TRACK}/delta-smoke"]  # no sort moves it up
            links = driver.js("return Array.from(document.querySelectorAll('table.board a'))"
                              ".map(a => a.href).filter(h => h.endsWith('.json'));")
            assert len(links) == 4 and all(Path(h.removeprefix("file://")).is_file() for h in links)
            assert driver.js("return window.__errors;") == []
            assert driver.severe_logs() == []
    finally:
        driver.close()


def test_the_committed_board_fits_1280_pixels(tmp_path: Path) -> None:
    """The widest track (LunarLander: five budgets, nine entries) fits a 1280-px window without sideways scrolling."""
    if not (CHROMIUM and DRIVER):
        pytest.fail("CI is set but chromium/chromedriver are missing: .ci/run must install them")
    build_site(Path(__file__).resolve().parents[1] / "results" / "leaderboard", tmp_path / "site")
    driver = Driver(tmp_path / "profile")
    try:
        driver.cmd("POST", "/window/rect", {"width": 1280, "height": 1000})
        for page in ("index.html", "tracks/LunarLanderContinuous-v3__action-l2l2-h5.html"):
            driver.cmd("POST", "/url", {"url": (tmp_path / "site" / page).as_uri()})
            width = driver.js("return [document.documentElement.scrollWidth, document.documentElement.clientWidth,"
                              " Math.max(...Array.from(document.querySelectorAll('table')).map(t => "
                              "t.getBoundingClientRect().right))];")
            assert width[0] <= width[1] and width[2] <= width[1], (page, width)
    finally:
        driver.close()
