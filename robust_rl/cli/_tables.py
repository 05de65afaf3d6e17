"""Console tables of ``robust-rl attack``: one evaluation's episodes, and a worst case's per-seed table."""

from __future__ import annotations

import numpy as np

from robust_rl.cli._common import console

__all__ = ["fit_table", "print_result", "print_worst"]


def fit_table(title: str, caption: str, columns: list[tuple], optional: tuple[str, ...] = (), more: str = "--json"):
    """A rich table that fits the console. ``columns``: (header, cells) or (header, cells, "whole") pairs, cells
    per row; a "whole" column (agent names, env ids, seeds) is never broken, the others wrap at spaces and fold
    only as a last resort, never cut with an ellipsis. While even their narrowest layout is wider than the
    console, the columns named in ``optional`` are dropped, in that order, and the caption says which (and that
    ``more``, e.g. --json, has them).
    Returns (table, the kept columns' cells)."""
    from rich.table import Table

    width = console().width

    def narrowest(col) -> int:  # the widest unbreakable piece of the column
        header, cells = col[0], col[1]
        whole = len(col) > 2 and col[2] == "whole"
        pieces = [c for c in cells] if whole else [w for c in cells for w in c.split()]
        return max([*(len(w) for w in header.split()), *(len(p) for p in pieces), 1])

    def need(cols) -> int:
        return sum(narrowest(c) + 3 for c in cols) + 1

    kept, dropped = list(columns), []
    for name in optional:
        if need(kept) <= width:
            break
        if any(c[0] == name for c in kept):
            kept = [c for c in kept if c[0] != name]
            dropped.append(name)
    if dropped:
        note = f"not shown at {width} columns: {', '.join(dropped)} (widen the terminal, or see {more})"
        caption = f"{caption}; {note}" if caption else note
    # widths set here, not by rich (whose collapse can crop a column): the natural widths, the widest breakable
    # column narrowed first while the table is too wide, unbreakable ones only if nothing else is left
    natural = [max(len(c[0]), *(len(x) for x in c[1]), 1) for c in kept]
    floor = [narrowest(c) for c in kept]
    widths = list(natural)
    room = width - (3 * len(kept) + 1)
    for limit in (floor, [min(f, 4) for f in floor]):
        while sum(widths) > room:
            slack = [w - lo for w, lo in zip(widths, limit)]
            k = max(range(len(widths)), key=lambda i: (slack[i] > 0, widths[i]))
            if slack[k] <= 0:
                break
            widths[k] -= 1
    table = Table(title=title, caption=caption or None)
    for col, w in zip(kept, widths):
        numeric = all(_numeric(c) for c in col[1] if c)
        table.add_column(col[0], justify="right" if numeric else "left", overflow="fold", width=w)
    return table, [c[1] for c in kept]


def _numeric(text: str) -> bool:
    try:
        float(text.replace(",", "").replace("+", "").replace("−", "-"))
    except ValueError:
        return text in ("mean", "median", "wins", "")
    return True


def _add_rows(table, cells: list[list[str]], section_at: int | None = None) -> None:
    for i, row in enumerate(zip(*cells)):
        if i == section_at:
            table.add_section()
        table.add_row(*row)


def print_result(result, *, nominal=None, per_step: dict | None = None) -> None:
    """One evaluation's episodes; with ``nominal`` (the unattacked run on the same seeds) its return and the change
    per episode; ``per_step``: {"B", "H", "rule", "b"} of a per-step attack whose cap was derived from B."""
    cfg = result.config
    att = cfg["attack"]
    title = f"{cfg['agent']} on {cfg['env_id']} — {att['attack']}"
    if att["attack"] != "none":
        windowed = att["attack"] in ("las", "learned", "universal", "plan")
        if "spatial" not in att:  # a threat of another kind (PR-MDP, NR-MDP, faults, coupled): its own parameters
            bits = [f"{k}={v}" for k, v in att.items() if k != "attack" and isinstance(v, int | float | str)][:4]
        elif windowed:
            bits = [f"B={att['budget']:g}", f"spatial={att['spatial']}", f"H={att['horizon']}",
                    f"temporal={att['temporal']}"]
        elif per_step is not None:
            bits = [f"b={per_step['b']:.4g} = {per_step['rule']} for B={per_step['B']:g}, H={per_step['H']}",
                    f"spatial={att['spatial']}"]
        else:
            bits = [f"b={att['budget']:g}", f"spatial={att['spatial']}"]
        title += " (" + ", ".join(bits) + (f", {cfg['budget_units']} units)" if "budget_units" in cfg else ")")
    caption = (f"{cfg['episodes']} episodes, seed {cfg['seed']}, "
               f"{'deterministic' if cfg['deterministic'] else 'stochastic'} nominal actions, {cfg['wall_s']:.1f} s")
    s = result.summary()
    recs = result.records
    cols: list[tuple[str, list[str]]] = [
        ("episode", [str(r["episode"]) for r in recs] + ["", ""]),
        ("seed", [str(r["seed"]) for r in recs] + ["mean", "median"], "whole"),
        ("return", [f"{r['return']:.1f}" for r in recs] + [f"{s['mean']:.1f}", f"{s['median']:.1f}"])]
    if nominal is not None:
        base = nominal.returns
        change = result.returns - base
        cols += [("nominal", [f"{x:.1f}" for x in base] + [f"{base.mean():.1f}", f"{float(np.median(base)):.1f}"]),
                 ("change", [f"{x:+.1f}" for x in change] + [f"{change.mean():+.1f}", ""])]
        pct = f" ({100 * change.mean() / abs(base.mean()):+.0f}%)" if base.mean() != 0 else ""
        caption += (f"; nominal = the unattacked policy on the same seeds, change = return − nominal "
                    f"(mean {change.mean():+.1f}{pct})")
    cols += [("length", [str(r["length"]) for r in recs] + [f"{s['mean_length']:.0f}", ""]),
             ("spent ℓ1", [f"{r['spent_l1']:.2f}" for r in recs] + [f"{s['spent_l1']:.2f}", ""]),
             ("spent ℓ2", [f"{r['spent_l2']:.2f}" for r in recs] + [f"{s['spent_l2']:.2f}", ""]),
             ("max window", [f"{r['max_window_norm']:.3f}" for r in recs] + ["", ""]),
             ("clip loss", [f"{r['clip_loss']:.2f}" for r in recs] + ["", ""])]
    if att["attack"] == "none":
        cols = [c for c in cols if c[0] in ("episode", "seed", "return", "length")]
    table, cells = fit_table(title, caption, cols, optional=("clip loss", "spent ℓ1", "max window", "length",
                                                             "episode"))
    _add_rows(table, cells, section_at=len(recs))
    console().print(table)


def print_worst(wc, *, title: str, nominal=None) -> None:
    """A worst case's per-seed table: each attack's return, the per-seed minimum and its winner; with ``nominal``
    the unattacked return on the same seeds and the change."""
    lo, hi = wc.ci95()
    caption = (f"{len(wc.seeds)} episodes on the same seeds (seed {wc.config.get('seed')}); worst = per-seed "
               f"minimum; headline = its mean, 95% bootstrap CI [{lo:.1f}, {hi:.1f}]")
    recs, means, wins = wc.records, wc.attack_means(), wc.wins()
    cols: list[tuple[str, list[str]]] = [
        ("episode", [str(r["episode"]) for r in recs] + ["", ""]),
        ("seed", [str(r["seed"]) for r in recs] + ["mean", "wins"], "whole")]
    cols += [(n, [f"{r['returns'][n]:.1f}" for r in recs] + [f"{means[n]:.1f}", str(wins[n])]) for n in wc.names]
    cols += [("worst", [f"{r['return']:.1f}" for r in recs] + [f"{wc.mean_return:.1f}", ""]),
             ("winner", [r["winner"] for r in recs] + ["", ""])]
    if nominal is not None:
        base = nominal.returns
        change = wc.returns - base
        cols += [("nominal", [f"{x:.1f}" for x in base] + [f"{base.mean():.1f}", ""]),
                 ("change", [f"{x:+.1f}" for x in change] + [f"{change.mean():+.1f}", ""])]
        pct = f" ({100 * change.mean() / abs(base.mean()):+.0f}%)" if base.mean() != 0 else ""
        caption += (f"; nominal = the unattacked policy on the same seeds, change = worst − nominal "
                    f"(mean {change.mean():+.1f}{pct})")
    table, cells = fit_table(title, caption, cols, optional=("episode", "change", *reversed(wc.names)))
    shown = {str(c.header) for c in table.columns}
    hidden = [n for n in wc.names if n not in shown]
    if hidden:  # their means and wins still said, in the caption
        table.caption += "; " + ", ".join(f"{n}: mean {means[n]:.1f}, {wins[n]} win{'s' * (wins[n] != 1)}"
                                          for n in hidden)
    _add_rows(table, cells, section_at=len(recs))
    console().print(table)
