"""Console tables of ``robust-rl attack``: one evaluation's episodes, and a worst case's per-seed table."""

from __future__ import annotations

from robust_rl.cli._common import console

__all__ = ["print_result", "print_worst"]


def print_result(result) -> None:
    from rich.table import Table

    cfg = result.config
    att = cfg["attack"]
    title = f"{cfg['agent']} on {cfg['env_id']} — {att['attack']}"
    if att["attack"] != "none":
        windowed = att["attack"] in ("las", "learned", "universal", "plan")
        bits = [f"{'B' if windowed else 'b'}={att['budget']:g}", f"spatial={att['spatial']}"]
        if windowed:
            bits += [f"H={att['horizon']}", f"temporal={att['temporal']}"]
        title += " (" + ", ".join(bits) + f", {cfg['budget_units']} units)"
    table = Table(title=title, caption=f"{cfg['episodes']} episodes, seed {cfg['seed']}, "
                  f"{'deterministic' if cfg['deterministic'] else 'stochastic'} nominal actions, "
                  f"{cfg['wall_s']:.1f} s")
    for col in ("episode", "seed", "return", "length", "spent ℓ1", "spent ℓ2", "max window", "clip loss"):
        table.add_column(col, justify="right")
    for r in result.records:
        table.add_row(str(r["episode"]), str(r["seed"]), f"{r['return']:.1f}", str(r["length"]),
                      f"{r['spent_l1']:.2f}", f"{r['spent_l2']:.2f}", f"{r['max_window_norm']:.3f}",
                      f"{r['clip_loss']:.2f}")
    s = result.summary()
    table.add_section()
    table.add_row("mean", "", f"{s['mean']:.1f}", f"{s['mean_length']:.0f}", f"{s['spent_l1']:.2f}",
                  f"{s['spent_l2']:.2f}", "", "")
    table.add_row("median", "", f"{s['median']:.1f}", "", "", "", "", "")
    console().print(table)


def print_worst(wc, *, title: str) -> None:
    from rich.table import Table

    lo, hi = wc.ci95()
    table = Table(title=title, caption=f"{len(wc.seeds)} episodes on the same seeds (seed {wc.config.get('seed')}); "
                  f"worst = per-seed minimum; headline = its mean, 95% bootstrap CI [{lo:.1f}, {hi:.1f}]")
    for col in ("episode", "seed", *wc.names, "worst", "winner"):
        table.add_column(col, justify="right")
    for r in wc.records:
        table.add_row(str(r["episode"]), str(r["seed"]), *(f"{r['returns'][n]:.1f}" for n in wc.names),
                      f"{r['return']:.1f}", r["winner"])
    table.add_section()
    means = wc.attack_means()
    table.add_row("mean", "", *(f"{means[n]:.1f}" for n in wc.names), f"{wc.mean_return:.1f}", "")
    wins = wc.wins()
    table.add_row("wins", "", *(str(wins[n]) for n in wc.names), "", "")
    console().print(table)
