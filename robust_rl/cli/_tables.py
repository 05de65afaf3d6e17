"""Console tables of ``robust-rl attack``: one evaluation's episodes, and a worst case's per-seed table."""

from __future__ import annotations

import numpy as np

from robust_rl.cli._common import console

__all__ = ["print_result", "print_worst"]


def _table(title: str, caption: str, columns: list[tuple[str, list[str]]], optional: tuple[str, ...] = ()):
    """A rich table of ``columns`` ((header, cells) pairs, cells per row) that fits the console: columns named in
    ``optional`` are dropped, in that order, while the table would be wider than the console (a note in the
    caption names them), and every cell folds rather than being cut with an ellipsis."""
    from rich.table import Table

    width = console().width
    kept = list(columns)

    def need(cols):
        return sum(max(len(h), *(len(c) for c in cells)) + 3 for h, cells in cols) + 1

    dropped = []
    for name in optional:
        if need(kept) <= width:
            break
        if any(h == name for h, _ in kept):
            kept = [(h, c) for h, c in kept if h != name]
            dropped.append(name)
    if dropped:
        caption += f"; not shown at {width} columns: {', '.join(dropped)} (widen the terminal, or see --json)"
    table = Table(title=title, caption=caption)
    for header, cells in kept:
        numeric = max(len(c) for c in cells) if cells else 0
        table.add_column(header, justify="right", overflow="fold", min_width=min(numeric, 12))
    return table, [cells for _, cells in kept]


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
        if windowed:
            bits = [f"B={att['budget']:g}", f"spatial={att['spatial']}", f"H={att['horizon']}",
                    f"temporal={att['temporal']}"]
        elif per_step is not None:
            bits = [f"b={per_step['b']:.4g} = {per_step['rule']} for B={per_step['B']:g}, H={per_step['H']}",
                    f"spatial={att['spatial']}"]
        else:
            bits = [f"b={att['budget']:g}", f"spatial={att['spatial']}"]
        title += " (" + ", ".join(bits) + f", {cfg['budget_units']} units)"
    caption = (f"{cfg['episodes']} episodes, seed {cfg['seed']}, "
               f"{'deterministic' if cfg['deterministic'] else 'stochastic'} nominal actions, {cfg['wall_s']:.1f} s")
    s = result.summary()
    recs = result.records
    cols: list[tuple[str, list[str]]] = [
        ("episode", [str(r["episode"]) for r in recs] + ["mean", "median"]),
        ("seed", [str(r["seed"]) for r in recs] + ["", ""]),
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
    table, cells = _table(title, caption, cols, optional=("clip loss", "spent ℓ1", "max window", "length",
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
        ("episode", [str(r["episode"]) for r in recs] + ["mean", "wins"]),
        ("seed", [str(r["seed"]) for r in recs] + ["", ""])]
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
    table, cells = _table(title, caption, cols, optional=("episode", "change"))
    _add_rows(table, cells, section_at=len(recs))
    console().print(table)
