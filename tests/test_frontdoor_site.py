"""Quick leaderboard entries are listed and drawn apart from the ranked (full) ones, and never above them: on the
site (its tables, figures, probability-of-improvement pairs), in ``leaderboard list`` and in its Markdown."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from robust_rl.cli import main
from robust_rl.leaderboard import build_site, write_entry
from tests.test_leaderboard import make_entry

TRACK = "Hopper-v5__action-l2l2-h5"
FULL = ("alpha-vanilla", "bravo-hardened")
QUICK = ("zulu-smoke", "aaa-smoke")  # the quick ones have the best numbers and, one of them, the first name


def _entries() -> list[dict]:
    return [make_entry("alpha-vanilla", drop=300.0), make_entry("bravo-hardened", level=1500.0, drop=100.0),
            make_entry("zulu-smoke", quick=True, level=3000.0, drop=0.0),
            make_entry("aaa-smoke", quick=True, level=2500.0, drop=10.0)]


@pytest.fixture(scope="module")
def board(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("frontdoor-board")
    for e in _entries():
        write_entry(e, tmp / "root")
    build_site(tmp / "root", tmp / "site")
    return tmp


def _tables(html: str) -> list[tuple[str, list[str]]]:
    """(class attribute, entry names in order) of every board table of a page, in page order."""
    out = []
    for m in re.finditer(r'<table class="([^"]*)"(.*?)</table>', html, re.S):
        if "board" in m.group(1).split():
            out.append((m.group(1), re.findall(rf'data-entry="{TRACK}/([^"]+)"', m.group(2))))
    return out


@pytest.mark.parametrize("page", ["index.html", f"tracks/{TRACK}.html"])
def test_site_lists_quick_entries_in_a_table_of_their_own_after_the_ranked_one(board: Path, page: str) -> None:
    html = (board / "site" / page).read_text()
    tables = _tables(html)
    assert [cls for cls, _ in tables] == ["sortable board", "sortable board quick-board"]
    (_, full), (_, quick) = tables
    assert full == ["bravo-hardened", "alpha-vanilla"]  # ranked by robust AUC: the hardened one first
    assert quick == ["aaa-smoke", "zulu-smoke"]  # board order among the quick ones: by name
    heading = html.index("quick entries (smoke tests")
    assert html.index('data-entry="' + TRACK + '/alpha-vanilla"') < heading < html.index("zulu-smoke")


def test_track_page_counts_and_figures_keep_quick_entries_apart(board: Path) -> None:
    index = (board / "site" / "index.html").read_text()
    row = re.search(rf'<tr><td class="text"><a href="tracks/{TRACK}.html">.*?</tr>', index, re.S).group(0)
    assert re.findall(r"<td>(\d+)</td>", row) == ["2", "0", "2"]  # ranked, unranked full, quick
    page = (board / "site" / "tracks" / f"{TRACK}.html").read_text()
    assert page.count("<svg") == 3  # success rates, budget curves, profiles: one figure each, two panels inside
    assert page.count("(quick entries, never ranked)") == 3
    # survival: the quick entries' rates in a table of their own, after the full ones'
    assert page.index('id="survival"') < page.index('id="survival-quick"')
    full_part = page[page.index('id="survival"'):page.index('id="survival-quick"')]
    assert "zulu-smoke" not in full_part and "aaa-smoke" not in full_part


def test_figure_panels_hold_full_entries_first_and_quick_ones_apart() -> None:
    from robust_rl.leaderboard.site import _panels

    fig, panels = _panels(_entries())
    assert [[e["name"] for e in group] for _, group, _ in panels] == [["bravo-hardened", "alpha-vanilla"],
                                                                      ["aaa-smoke", "zulu-smoke"]]
    assert panels[0][2] == "" and "quick" in panels[1][2] and len(fig.axes) == 2
    fig, panels = _panels(_entries()[:2])  # no quick entry: one panel
    assert len(panels) == 1 and len(fig.axes) == 1


def test_probability_of_improvement_pairs_never_mix_quick_and_full() -> None:
    from robust_rl.leaderboard.site import poi_matrix

    quick = {e["name"]: e["quick"] for e in _entries()}
    pairs = poi_matrix(_entries(), n_boot=50)
    assert {(p["x"], p["y"]) for p in pairs} == {("alpha-vanilla", "bravo-hardened"),
                                                 ("bravo-hardened", "alpha-vanilla"),
                                                 ("zulu-smoke", "aaa-smoke"), ("aaa-smoke", "zulu-smoke")}
    assert all(quick[p["x"]] == quick[p["y"]] for p in pairs)


def test_markdown_puts_quick_entries_in_a_second_table() -> None:
    from robust_rl.leaderboard.site import markdown_tables

    text = markdown_tables(_entries())
    full, quick = text.split(f"**{TRACK}: quick entries")
    assert full.startswith(f"**{TRACK}**")
    assert "| 1 | bravo-hardened |" in full and "| 2 | alpha-vanilla |" in full
    assert "smoke" not in full
    assert "| quick (unranked) | aaa-smoke |" in quick and "| quick (unranked) | zulu-smoke |" in quick
    assert "vanilla" not in quick and "hardened" not in quick
    assert quick.index("aaa-smoke") < quick.index("zulu-smoke")


def test_markdown_of_a_track_with_only_quick_entries_has_no_empty_table() -> None:
    from robust_rl.leaderboard.site import markdown_tables

    text = markdown_tables(_entries()[2:])
    assert f"**{TRACK}**" not in text and text.count("| rank |") == 1 and "aaa-smoke" in text


def test_leaderboard_list_prints_quick_entries_apart_after_the_ranked_ones(board: Path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("COLUMNS", "200")
    assert main(["leaderboard", "list", "--root", str(board / "root")]) == 0
    out = capsys.readouterr().out
    title = out.index("quick entries (smoke tests")
    before, after = out[:title], out[title:]
    assert all(name in before for name in FULL) and not any(name in before for name in QUICK)
    assert all(name in after for name in QUICK) and not any(name in after for name in FULL)
    assert before.index("bravo-hardened") < before.index("alpha-vanilla")


def test_in_chromium_no_sort_puts_a_quick_entry_above_a_ranked_one(board: Path) -> None:
    from tests.test_leaderboard_browser import Driver  # skips (as that module does) without chromium

    driver = Driver(board / "profile")
    positions = ("return Array.from(document.querySelectorAll('tr.entry')).map(r => [r.getAttribute('data-entry'),"
                 " r.classList.contains('quick'), r.getBoundingClientRect().top]);")
    try:
        for page in ("index.html", f"tracks/{TRACK}.html"):
            driver.cmd("POST", "/url", {"url": (board / "site" / page).as_uri()})
            headers = driver.js("return Array.from(document.querySelector('table.board').tHead.rows[0].cells)"
                                ".map(h => h.textContent.trim());")
            assert "agent" in headers and "clean" in headers
            for text in headers:
                for table in (1, 2):  # the ranked table's header, then the quick table's, each twice (asc, desc)
                    for _ in range(2):
                        xpath = f"(//table[contains(@class,'board')])[{table}]/thead//th[normalize-space(.)={text!r}]"
                        el = driver.cmd("POST", "/element", {"using": "xpath", "value": xpath})
                        driver.cmd("POST", f"/element/{next(iter(el.values()))}/click", {})
                        rows = driver.js(positions)
                        lowest_full = max(top for _, quick, top in rows if not quick)
                        highest_quick = min(top for _, quick, top in rows if quick)
                        assert lowest_full < highest_quick, (page, text, rows)
            assert driver.js("return window.__errors;") == []
    finally:
        driver.close()
