"""The front door: a short README, and a docs site that builds strictly, offline, and loads without script errors.

- ``mkdocs build --strict`` (mkdocs.yml: any warning fails it, internal links and anchors included, and the
  API pages are generated from the docstrings) into a temporary folder;
- no page, source or built, links outside the repository; no internal words;
- README.md at most 160 lines, its quick start unchanged, and every link in it names a file of the repository;
- a few built pages in headless Chromium, served from 127.0.0.1: no SEVERE browser log (script errors, failed
  loads). This reuses the leaderboard browser test's chromedriver client; .ci/run installs chromium.
"""

from __future__ import annotations

import functools
import http.server
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
SOURCES = [README, ROOT / "mkdocs.yml", *sorted(DOCS.rglob("*.md"))]
QUICK_START = (
    "make demo   # creates .venv, installs, sweeps random/MAS/LAS over a small grid on the shipped PPO LunarLander "
    "agent, writes a\n"
    "            # report, and ends with a console summary: each cell's median return and the HTML report's path\n"
    "make test   # creates .venv, installs, runs the test suite (CI runs exactly this: .ci/run)\n")
#: Files outside the repository (the design notes beside it), which no page may name or link.
OUTSIDE = [r"\.\./shared", r"\bshared/", r"ATTACKS\.md", r"DESIGN\.md", r"STYLE\.md"]
#: Words of the project's bookkeeping, which the README and the pages written for the site do not use.
INTERNAL = [r"\bissue \d+", r"\bthis round\b", r"\bthe issue's\b"]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HAS_MKDOCS = importlib.util.find_spec("mkdocs") is not None and importlib.util.find_spec("material") is not None
PAGES = ("index.html", "attacks.html", "reproducibility.html", "api/eval.html")


def _found(patterns: list[str], text: str) -> list[str]:
    return [m.group(0) for pattern in patterns for m in re.finditer(pattern, text)]


def test_readme_is_short_and_keeps_the_quick_start() -> None:
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 160, f"README.md has {len(text.splitlines())} lines; keep it at most 160"
    assert "make demo" in text and "make test" in text
    assert QUICK_START in text, "the two-command quick start of README.md changed"
    assert "source .venv/bin/activate" in text and "pip install -e ." in text


def test_readme_links_stay_inside_the_repository() -> None:
    for target in LINK.findall(README.read_text(encoding="utf-8")):
        assert not re.match(r"[a-z]+:", target), f"README.md links outside the repository: {target}"
        path = (ROOT / target.split("#")[0]).resolve()
        assert path.is_relative_to(ROOT) and path.exists(), f"README.md links to a missing file: {target}"


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_sources_name_nothing_outside_the_repository(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    hits = _found(OUTSIDE + INTERNAL, text)
    assert not hits, f"{path.relative_to(ROOT)}: {hits}"
    if path.suffix == ".md" and path != README:
        external = [t for t in LINK.findall(text) if re.match(r"[a-z]+:", t)]
        assert not external, f"{path.relative_to(ROOT)} links outside the repository: {external}"


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    if not HAS_MKDOCS:
        pytest.skip("mkdocs and mkdocs-material are not installed (pip install -e '.[dev]'; make test installs them)")
    out = tmp_path_factory.mktemp("docs") / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    run = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, f"mkdocs build --strict failed:\n{run.stdout}\n{run.stderr}"
    return out


def test_strict_build_has_every_page_and_the_api_reference(site: Path) -> None:
    for md in DOCS.rglob("*.md"):
        assert (site / md.relative_to(DOCS).with_suffix(".html")).is_file(), md
    api = (site / "api" / "eval.html").read_text(encoding="utf-8")
    for name in ("robust_rl.eval.evaluate_worst_case", "robust_rl.eval.episode_seeds", "robust_rl.eval.EvalResult"):
        assert f'id="{name}"' in api, f"the API page lost {name}"
    assert (site / "video" / "zoo-ppo-Hopper-v5_Hopper-v5_las_seed821328063.gif").is_file()


def test_built_site_is_offline_and_links_nothing_outside(site: Path) -> None:
    for page in site.rglob("*.html"):
        html = page.read_text(encoding="utf-8")
        remote = re.findall(r"""(?:href|src)=["'](https?:)?//(?!127\.0\.0\.1)[^"']+""", html)
        assert not remote, f"{page.relative_to(site)} refers to a remote resource or page: {remote[:3]}"
        # the API pages quote docstrings too: they may not point at the notes outside the repository either
        assert not _found(OUTSIDE, html), f"{page.relative_to(site)}: {_found(OUTSIDE, html)}"
    for css in site.rglob("*.css"):
        assert not re.search(r"@import\s+url\(\s*['\"]?https?:", css.read_text(encoding="utf-8")), css


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


def test_pages_load_in_headless_chromium_without_script_errors(site: Path, tmp_path: Path) -> None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if not (chromium and shutil.which("chromedriver")):
        if os.environ.get("CI"):
            pytest.fail("CI is set but chromium/chromedriver are missing: .ci/run must install them")
        pytest.skip("needs Debian's chromium and chromium-driver (apt-get install -y chromium chromium-driver)")
    from tests.test_leaderboard_browser import Driver

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(site)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    driver = Driver(tmp_path / "profile")
    try:
        for page in PAGES:
            assert driver.load(f"http://127.0.0.1:{server.server_address[1]}/{page}") == "complete", page
            assert driver.js("return document.querySelector('article h1') !== null;"), page
            assert driver.severe_logs() == [], page
        # the search box works: its worker loads the index and finds a page
        driver.js("const i = document.querySelector('input[data-md-component=search-query]'); i.value = 'snapshots';"
                  "i.dispatchEvent(new Event('focus')); i.dispatchEvent(new KeyboardEvent('keyup'));")
        hits = 0
        for _ in range(50):
            hits = driver.js("return document.querySelectorAll('.md-search-result__item').length;")
            if hits:
                break
            time.sleep(0.1)
        assert hits, "the site's search found nothing for 'snapshots'"
        assert driver.severe_logs() == []
    finally:
        driver.close()
        server.shutdown()
        server.server_close()
