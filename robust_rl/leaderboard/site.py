"""The static leaderboard site, rendered from the entry files by Jinja2 templates (never edited by hand).

``build_site(root, out)`` writes::

    out/index.html                 every track, and every entry of every track: the full entries in one sortable
                                   table, the quick ones in a second table below it
    out/tracks/<track>.html        one track: the ranked table (and, apart, the quick entries), the budget curves
                                   and the performance profiles (quick entries in a panel of their own),
                                   the probability of improvement between its entries, (protocol 4 entries)
                                   their robust success rates per budget and robustness radius, and (when any
                                   entry records them) each entry's training, claimed numbers and external
                                   evaluations
    out/cross-threat.html          every agent with entries on two or more tracks of one env: its robust AUC and
                                   middle-budget success under each threat, side by side (a dash where a track
                                   is missing; ``robust_rl.leaderboard.cross_threat``)
    out/entries/<track>/<name>.json  a copy of each entry, linked from the tables

Quick entries (3 episodes a cell, a short adversary training) are smoke tests: they are listed in tables of their
own, drawn in panels of their own and compared only with each other, so that no sort and no figure puts them
above or beside the ranked (full) entries.

Everything is relative links, inline SVG figures (matplotlib) and a few lines of inline JavaScript that sort a
table by the clicked column: the folder works offline from ``file://``, with no CDN and no server.
"""

from __future__ import annotations

import io
import itertools
import json
import shutil
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.errors import UserError, short
from robust_rl.leaderboard.cross_threat import budget_symbol, cross_threat_tables
from robust_rl.leaderboard.entry import DEFAULT_ROOT, find_entries, ranked, unranked_label
from robust_rl.leaderboard.normalise import normalise

__all__ = ["agent_label", "build_site", "track_rows", "split_quick", "poi_matrix", "markdown_tables", "survival_rows"]

TEMPLATES = Path(__file__).with_name("templates")
PROFILE_TAUS = np.linspace(-0.25, 1.25, 61)


def _fmt(x: float, digits: int = 1) -> str:
    return f"{x:,.{digits}f}"


def _training_text(t: dict[str, Any] | None) -> str:
    """One line on how the agent was trained (the entry's ``training`` block), or "" when it records none."""
    if not t:
        return ""
    r = t["recipe"]
    parts = [f"recipe {r['name']}" + (f" (sha256 {r['sha256'][:12]}…)" if r.get("sha256") else "")]
    if t.get("init_from"):
        parts.append(f"from {t['init_from']}")
    if t.get("seeds"):
        parts.append(f"seeds {', '.join(map(str, t['seeds']))}")
    if t.get("shipped_seed") is not None:
        parts.append(f"shipped seed {t['shipped_seed']}")
    sel = t.get("selection") or {}
    if sel.get("rule"):
        parts.append(f"chosen by: {sel['rule']}")
    return "; ".join(parts)


def _provenance(e: dict[str, Any], low: dict[str, Any] | None) -> dict[str, Any]:
    """What the track page shows of an entry's provenance: training, claimed numbers, external evaluations."""
    from robust_rl.leaderboard.provenance import lowest_score

    claimed = e.get("claimed") or {}
    said = []
    if "robust_auc" in claimed:
        said.append(f"robust AUC {_fmt(claimed['robust_auc'], 3)}")
    if "clean" in claimed:
        said.append(f"clean {_fmt(claimed['clean'])}")
    said += [f"worst B={w['budget']:g} {_fmt(w['mean'])}" for w in claimed.get("worst", [])]
    evals = []
    for i, ev in enumerate(e.get("external_evaluations") or []):
        alone = lowest_score({**e, "external_evaluations": [ev]})
        evals.append({"by": ev["by"], "attack": ev["attack"], "date": ev["date"], "url": ev.get("url"),
                      "commit": ev.get("commit"), "budgets": ", ".join(f"{c['budget']:g}" for c in ev["budgets"]),
                      "auc_text": _fmt(alone["robust_auc"]["mean"], 3),
                      "won": low is not None and i in low["lowered_by"]})
    return {"training": _training_text(e.get("training")),
            "selection": ((e.get("training") or {}).get("selection") or {}).get("how", ""),
            "source": (e.get("training") or {}).get("source", ""),
            "claimed": ", ".join(said),
            "claimed_source": claimed.get("source", ""), "evaluations": evals}


def track_rows(entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Table rows of one track in board order: display strings and the numbers the table sorts by.

    An entry with external evaluations shows its lowest score (``provenance.lowest_score``, what it is ranked
    by) as its AUC and worst cases, with the measured AUC beside it when an evaluation lowered it."""
    from robust_rl.leaderboard.provenance import lowest_score, recorded_names

    rows = []
    for rank, e in ranked(entries):
        low = lowest_score(e) if e.get("external_evaluations") else None
        auc = low["robust_auc"] if low is not None else e["robust_auc"]
        worst = ([{"budget": b["budget"], "mean": b["mean"]} for b in low["budgets"]] if low is not None else
                 [{"budget": b["budget"], "mean": b["worst"]["mean"]} for b in e["budgets"]])
        notes = []
        if low is not None and low["lowered"]:
            notes.append(f"measured {_fmt(e['robust_auc']['mean'], 3)}; lowest of "
                         f"{len(e['external_evaluations'])} external")
        if (e.get("claimed") or {}).get("robust_auc") is not None:
            notes.append(f"claimed {_fmt(e['claimed']['robust_auc'], 3)}")
        rows.append({
            "rank": rank, "name": e["name"], "label": agent_label(e), "memory": e.get("prev_action") is True,
            "algo": e["algo"], "quick": e["quick"],
            "protocol": e["protocol_version"], "unranked": None if rank is not None else unranked_label(e),
            "json": f"entries/{e['track']}/{e['name']}.json",
            "clean": e["clean"]["mean"], "clean_text": _fmt(e["clean"]["mean"]),
            "clean_ci": "[{}, {}]".format(*(_fmt(v) for v in e["clean"]["ci95"])),
            "auc": auc["mean"], "auc_text": _fmt(auc["mean"], 3),
            "auc_ci": "[{}, {}]".format(*(_fmt(v, 3) for v in auc["ci95"])),
            "auc_note": "; ".join(notes),
            "lowered_by": recorded_names(e.get("external_evaluations") or [], low["lowered_by"]) if low else [],
            "worst": [{"budget": b["budget"], "value": b["mean"], "text": _fmt(b["mean"])} for b in worst],
            "provenance": _provenance(e, low),
            "flags": ", ".join(sorted({f["flag"] for f in e["flags"]})), "n_flags": len(e["flags"]),
            "flag_messages": "; ".join(f["message"] for f in e["flags"]),
        })
    return rows


def agent_label(e: dict[str, Any]) -> str:
    """The agent's name as the tables print it: with " (memory)" when it sees the previous executed action
    (the entry's ``prev_action: true``)."""
    return f"{e['name']} (memory)" if e.get("prev_action") is True else e["name"]


def split_quick(rows: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """``track_rows`` (or ``survival_rows``) split into the full entries' rows and the quick entries' rows, each in
    board order: the two are listed apart, the quick ones after (and never among) the full ones."""
    return [r for r in rows if not r["quick"]], [r for r in rows if r["quick"]]


#: The title of a track's second table (and panel): quick entries, listed apart from the ranked ones.
QUICK_TITLE = "quick entries (smoke tests: 3 episodes a cell, never ranked)"


def markdown_tables(entries: list[dict[str, Any]]) -> str:
    """The board as Markdown, one table per track (the README's; ``robust-rl leaderboard list --markdown``), and
    below it, apart, a table of the track's quick entries when it has any."""
    by_track: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for e in entries:
        by_track[e["track"]].append(e)
    parts = []
    for track in sorted(by_track):
        rows = track_rows(by_track[track])
        budgets = sorted({w["budget"] for r in rows for w in r["worst"]})
        sym = budget_symbol(by_track[track][0])
        head = ["rank", "agent", "algo", "clean", "robust AUC [95% CI]", *[f"worst {sym}={b:g}" for b in budgets],
                "flags"]
        for title, group in zip((f"**{track}**", f"**{track}: {QUICK_TITLE}**"), split_quick(rows)):
            if not group:
                continue
            lines = [title, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            for r in group:
                worst = {w["budget"]: w["text"] for w in r["worst"]}
                cells = [r["unranked"] if r["rank"] is None else str(r["rank"]), r["label"], r["algo"],
                         r["clean_text"], f"{r['auc_text']} {r['auc_ci']}", *[worst.get(b, "–") for b in budgets],
                         r["flags"] or "—"]
                lines.append("| " + " | ".join(cells) + " |")
            parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def _per_seed_norm(e: dict[str, Any]) -> np.ndarray:
    """(budgets, seeds) normalised worst-case returns of an entry."""
    return np.array([normalise(e["env"], b["worst"]["returns"]) for b in e["budgets"]])


def poi_matrix(entries: list[dict[str, Any]], *, n_boot: int = 1000) -> list[dict[str, Any]]:
    """Probability of improvement under the worst case for every ordered pair of entries with the same grid, full
    entries with full ones and quick entries with quick ones (a 3-seed smoke test is no rival of a ranked entry)."""
    from robust_rl.stats.profiles import probability_of_improvement

    out = []
    for a, b in itertools.permutations(entries, 2):
        if [x["budget"] for x in a["budgets"]] != [x["budget"] for x in b["budgets"]] or a["quick"] != b["quick"]:
            continue
        r = probability_of_improvement(_per_seed_norm(a), _per_seed_norm(b), n_boot=n_boot, seed=0)
        out.append({"x": a["name"], "y": b["name"], **r})
    return out


def _svg(fig) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight")
    text = buf.getvalue()
    return text[text.index("<svg"):]  # drop the XML prolog and doctype: the SVG sits inline in HTML


def _panels(entries: list[dict[str, Any]]):
    """A figure with one panel for the full entries and, when there are quick ones, a second panel below it for
    them: (figure, [(axes, entries in board order, "" or " (quick entries)"), ...]). A panel of quick entries
    never holds a full one, and the full entries' panel always comes first."""
    from matplotlib.figure import Figure

    board = [e for _, e in ranked(entries)]
    groups = [(g, tag) for g, tag in (([e for e in board if not e["quick"]], ""),
                                      ([e for e in board if e["quick"]], " (quick entries, never ranked)")) if g]
    fig = Figure(figsize=(7.0, 4.2 if len(groups) == 1 else 7.8))
    axes = fig.subplots(len(groups), 1, squeeze=False, sharex=True)[:, 0]
    return fig, [(ax, g, tag) for ax, (g, tag) in zip(axes, groups)]


def _axis(entries: list[dict[str, Any]]) -> str:
    """The budget axis of a track's figures: α on a kind track, the window budget B on a δ track."""
    return "α" if budget_symbol(entries[0]) == "α" else "window budget B"


def _curves_svg(track: str, entries: list[dict[str, Any]]) -> str:
    fig, panels = _panels(entries)
    for ax, group, tag in panels:
        for e in group:
            budgets = [0.0] + [b["budget"] for b in e["budgets"]]
            env = e["env"]
            means = normalise(env, [e["clean"]["mean"]] + [b["worst"]["mean"] for b in e["budgets"]])
            lows = normalise(env, [e["clean"]["ci95"][0]] + [b["worst"]["ci95"][0] for b in e["budgets"]])
            highs = normalise(env, [e["clean"]["ci95"][1]] + [b["worst"]["ci95"][1] for b in e["budgets"]])
            line = ax.plot(budgets, means, marker="o", ls="--" if e["quick"] else "-", label=e["name"])[0]
            ax.fill_between(budgets, lows, highs, color=line.get_color(), alpha=0.15, lw=0)
        ax.set_ylabel("normalised worst-case return")
        ax.set_title(f"{track}{tag}: budget curves (bands: 95% bootstrap CI)", fontsize=9)
        ax.axhline(0.0, color="#999", lw=0.8)
        ax.axhline(1.0, color="#999", lw=0.8, ls=":")
        ax.legend(fontsize=7, loc="best")
    panels[-1][0].set_xlabel(_axis(entries) + " (0 = clean)")
    return _svg(fig)


def _profiles_svg(track: str, entries: list[dict[str, Any]]) -> str:
    from robust_rl.stats.profiles import performance_profile

    fig, panels = _panels(entries)
    for ax, group, tag in panels:
        for e in group:
            p = performance_profile(_per_seed_norm(e), PROFILE_TAUS, n_boot=500, seed=0)
            line = ax.plot(p["tau"], p["profile"], ls="--" if e["quick"] else "-", label=e["name"])[0]
            ax.fill_between(p["tau"], p["ci_low"], p["ci_high"], color=line.get_color(), alpha=0.15, lw=0)
        ax.set_ylabel("fraction of (budget, seed) runs > τ")
        ax.set_title(f"{track}{tag}: performance profiles over the budget grid", fontsize=9)
        ax.legend(fontsize=7, loc="best")
    panels[-1][0].set_xlabel("normalised worst-case return τ")
    return _svg(fig)


def survival_rows(entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per entry with a ``survival`` block (protocol 4), in board order: its robust success rate per budget and
    its robustness radius (the median breaking budget with its CI; "beyond the grid" where it is past the top)."""
    rows = []
    for _, e in ranked(entries):
        sv = e.get("survival")
        if not sv:
            continue
        r = sv["radius"]
        if r["median"] is None:
            radius = f"> {e['budgets'][-1]['budget']:g} (beyond the grid)"
        else:
            hi = "beyond" if r["ci95"][1] is None else f"{r['ci95'][1]:g}"
            lo = "–" if r["ci95"][0] is None else f"{r['ci95'][0]:g}"
            radius = f"{r['median']:g} [{lo}, {hi}]"
        rows.append({"name": e["name"], "memory": e.get("prev_action") is True, "quick": e["quick"],
                     "failure_return": sv["failure_return"],
                     "success": [{"budget": b["budget"], "text": f"{v:.2f}"}
                                 for b, v in zip(e["budgets"], sv["success_rate"])],
                     "radius": radius, "beyond": r["beyond_grid"], "seeds": len(sv["breaking_budget"])})
    return rows


def _success_svg(track: str, entries: list[dict[str, Any]]) -> str:
    """Robust success rate against the budget, one line per protocol-4 entry, the quick ones in a panel of their
    own ("" when there is none)."""
    shown = [e for e in entries if e.get("survival")]
    if not shown:
        return ""
    fig, panels = _panels(shown)
    failure = next(e for _, e in ranked(shown))["survival"]["failure_return"]
    for ax, group, tag in panels:
        for e in group:
            budgets = [b["budget"] for b in e["budgets"]]
            ax.plot(budgets, e["survival"]["success_rate"], marker="o", ls="--" if e["quick"] else "-",
                    label=e["name"])
        ax.set_ylabel("robust success rate")
        ax.set_ylim(-0.03, 1.03)
        ax.set_title(f"{track}{tag}: seeds whose worst case is at least the failure return ({failure:g})",
                     fontsize=9)
        ax.legend(fontsize=7, loc="best")
    panels[-1][0].set_xlabel(_axis(entries))
    return _svg(fig)


def _env():
    from jinja2 import Environment, FileSystemLoader, StrictUndefined, select_autoescape

    return Environment(loader=FileSystemLoader(TEMPLATES), autoescape=select_autoescape(["html"]),
                       undefined=StrictUndefined, trim_blocks=True, lstrip_blocks=True)


def build_site(root: str | Path = DEFAULT_ROOT, out: str | Path = "site") -> Path:
    """Render the site for every entry under ``root`` into ``out``; returns ``out/index.html``."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UserError("building the site needs matplotlib: pip install 'robust-rl[plots]'") from None
    out = Path(out)
    for folder in (out, out / "entries", out / "tracks"):
        if folder.exists() and not folder.is_dir():
            raise UserError(f"site folder {short(str(folder))} is a file, not a folder; pass --out a folder "
                            "(it is created if missing)")
    found = find_entries(root)
    if not found:
        raise UserError(f"no entries under {str(root)!r}: submit one first (robust-rl leaderboard submit ...)")
    by_track: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for path, e in found:
        by_track[e["track"]].append(e)
        dest = out / "entries" / e["track"] / f"{e['name']}.json"
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, dest)
    env = _env()
    tracks = []
    for track in sorted(by_track):
        entries = by_track[track]
        rows = track_rows(entries)
        first = entries[0]
        budgets = [b["budget"] for b in max(entries, key=lambda e: len(e["budgets"]))["budgets"]]
        full, quick = split_quick(rows)
        info = {"track": track, "env": first["env"], "threat": track.split("__", 1)[1], "rows": full,
                "symbol": budget_symbol(first),
                "quick_rows": quick, "quick_title": QUICK_TITLE, "budgets": budgets,
                "n_ranked": sum(r["rank"] is not None for r in rows),
                "n_unranked": sum(r["rank"] is None for r in full), "n_quick": len(quick),
                "page": f"tracks/{track}.html",
                "protocol": sorted({e["protocol_version"] for e in entries}),
                "any_provenance": any(r["provenance"]["training"] or r["provenance"]["claimed"]
                                      or r["provenance"]["evaluations"] for r in rows)}
        tracks.append(info)
        page = env.get_template("track.html").render(
            title=f"{track} — robust_rl leaderboard", base="../", t=info,
            curves_svg=_curves_svg(track, entries), profiles_svg=_profiles_svg(track, entries),
            poi=poi_matrix(entries), survival=split_quick(survival_rows(entries)),
            success_svg=_success_svg(track, entries))
        (out / "tracks").mkdir(parents=True, exist_ok=True)
        (out / "tracks" / f"{track}.html").write_text(page)
    index = env.get_template("index.html").render(title="robust_rl leaderboard", base="", tracks=tracks)
    (out / "index.html").write_text(index)
    cross = env.get_template("cross_threat.html").render(title="across threats — robust_rl leaderboard", base="",
                                                         tables=cross_threat_tables([e for _, e in found]))
    (out / "cross-threat.html").write_text(cross)
    (out / "entries.json").write_text(json.dumps(
        [{"track": e["track"], "name": e["name"]} for _, e in found], indent=1) + "\n")
    return out / "index.html"
